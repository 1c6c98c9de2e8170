"""Step-size controllers: how lanes advance towards their next instant.

* `ConstantSteps`: a whole number of equal steps per revolution, in blocks;
* `PIController`: diffrax's PI rule per lane, steps clipped onto instants;
* `Ode45`: MATLAB's and Octave's ode45 rules, global time, outputs interpolated.
"""

from .base import AbstractController, Advance, Target
from .constant import ConstantState, ConstantSteps
from .ode45 import FLAVORS, Ode45, hermite_quartic, ntrp45
from .pi import PIController, PIState

__all__ = [
    "FLAVORS",
    "AbstractController",
    "Advance",
    "ConstantState",
    "ConstantSteps",
    "Ode45",
    "PIController",
    "PIState",
    "Target",
    "hermite_quartic",
    "ntrp45",
]
