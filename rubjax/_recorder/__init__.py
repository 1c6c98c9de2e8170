"""Recorders: what the lane engine keeps of each point's run.

* `Samples`: the Poincaré samples of the kept revolutions;
* `Dense`: whole orbits of flagged points at equally spaced instants;
* `StepCounts`: accepted and rejected tries per point;
* `Lyapunov`: running sums of the tangents' growth, the exponents at the end;
* `Periods`: lag differences and the last samples (basin maps, bounded memory).

Each declares its outputs (`fields()`, `Field`: name, shape per point, dtype,
unit); a recorder of one's own subclasses `AbstractRecorder` (or
`AbstractStatelessRecorder`) and is passed as `rubjax.sweep(...,
recorders=...)`.
"""

from .base import (
    AbstractRecorder,
    AbstractStatelessRecorder,
    Field,
    Moment,
    Sizes,
    gather_points,
    put,
)
from .dense import Dense
from .lyapunov import Lyapunov
from .periods import Periods
from .samples import Samples, StepCounts

__all__ = [
    "AbstractRecorder",
    "AbstractStatelessRecorder",
    "Dense",
    "Field",
    "Lyapunov",
    "Moment",
    "Periods",
    "Samples",
    "Sizes",
    "StepCounts",
    "gather_points",
    "put",
]
