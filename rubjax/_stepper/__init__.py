"""Steppers: one step of a model on the lane layout (the lane engine's plug-ins).

* `SolverStepper`: any diffrax solver, its state threaded (RK4 by default);
* `EmbeddedPair`: Tsit5, Dopri5 and ode45's pair as straight-line stages;
* `Tangent`: any stepper with tangent vectors carried along (forward AD);
* `Switching`: any stepper with its steps cut where they cross a model's
  switching surface (the switched contact law's r = R0);
* `StopAtSwitch`: `Switching(stop=True)`'s tries, the rotor's contact circle
  located cheaply (`AdaptiveStep(events=True)`).
"""

from .base import AbstractStepper, Step
from .pair import EmbeddedPair, PairState, Tableau, stages
from .rk4 import RK4, TableauRK4
from .solver import SolverStepper
from .stop_at_switch import StopAtSwitch
from .switching import Switching, SwitchState
from .tangent import Tangent, TangentState

__all__ = [
    "RK4",
    "AbstractStepper",
    "EmbeddedPair",
    "PairState",
    "SolverStepper",
    "Step",
    "StopAtSwitch",
    "SwitchState",
    "Switching",
    "Tableau",
    "TableauRK4",
    "Tangent",
    "TangentState",
    "stages",
]
