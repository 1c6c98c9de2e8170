"""Finite-element rotors with a rub, on rubjax's model contract.

* `model.py`: `FERotor` (the model), `RubParams` (what sweeps can sweep),
  `fe_rotor` (a model from the mass, stiffness, damping and gyroscopic
  matrices, reduced);
* `reduction.py`: the reduction on the rub node (Craig-Bampton: constraint
  modes, exact for a static force at the rub node, and rub-fixed modes);
* `beam.py`: a small Euler-Bernoulli beam rotor's matrices (shaft elements,
  discs, bearings as springs), for tests and examples.
"""

from .beam import RotorMatrices, beam_rotor
from .model import DEFAULT_MODES, FERotor, RubCoefficients, RubParams, fe_rotor
from .reduction import Reduction, craig_bampton

__all__ = [
    "DEFAULT_MODES",
    "FERotor",
    "Reduction",
    "RotorMatrices",
    "RubCoefficients",
    "RubParams",
    "beam_rotor",
    "craig_bampton",
    "fe_rotor",
]
