"""Finite-element rotors with a rub, on rubjax's model contract.

* `model.py`: `FERotor` (the model), `RubParams` (what sweeps can sweep),
  `fe_rotor` (a model from the mass, stiffness, damping and gyroscopic
  matrices, reduced);
* `reduction.py`: the reduction on the rub node (modal truncation with
  residual flexibility there, in the rub node's own displacements);
* `beam.py`: a small Euler-Bernoulli beam rotor's matrices (shaft elements,
  discs, bearings as springs), for tests and examples;
* `example.py`: the beam rotor of the tests and of docs/fe_rotor.md.
"""

from .beam import RotorMatrices, beam_rotor
from .model import DEFAULT_MODES, FERotor, RubCoefficients, RubParams, fe_rotor
from .reduction import Reduction, reduce_on_rub

__all__ = [
    "DEFAULT_MODES",
    "FERotor",
    "Reduction",
    "RotorMatrices",
    "RubCoefficients",
    "RubParams",
    "beam_rotor",
    "fe_rotor",
    "reduce_on_rub",
]
