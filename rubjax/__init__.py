"""rubjax: a differentiable, vectorised JAX simulator of rotor/stator rub.

Importing rubjax turns on JAX's 64-bit mode (`jax_enable_x64`): the responses
are micrometres inside a millimetre clearance, and float64 is the default.
"""

import jax

# Responses are ~1e-6 m inside a 1e-3 m clearance: r - R0 is a small difference
# of nearly equal numbers, so float64 is the default (documented in the README).
jax.config.update("jax_enable_x64", True)

from . import figures, plot  # noqa: E402
from ._contact import AbstractContact, Smooth, Switched  # noqa: E402
from ._identify import (  # noqa: E402
    IdentifyResult,
    Measurements,
    identify,
    load_measurements,
    make_loss,
    save_measurements,
    synthesize,
)
from ._params import Coefficients, Params  # noqa: E402
from ._results import SweepResult  # noqa: E402
from ._rk4 import RK4, TableauRK4  # noqa: E402
from ._shooting import PeriodicOrbit, ShootingError, detect_period, periodic_orbit  # noqa: E402
from ._solve import (  # noqa: E402
    Adaptive,
    FixedStep,
    Solution,
    Status,
    make_model,
    simulate,
    steps_per_rev,
)
from ._sweep import sweep  # noqa: E402
from ._vector_field import AbstractModel, Lateral, Torsional  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "RK4",
    "AbstractContact",
    "AbstractModel",
    "Adaptive",
    "Coefficients",
    "FixedStep",
    "IdentifyResult",
    "Lateral",
    "Measurements",
    "Params",
    "PeriodicOrbit",
    "ShootingError",
    "Smooth",
    "Solution",
    "Status",
    "SweepResult",
    "Switched",
    "TableauRK4",
    "Torsional",
    "detect_period",
    "figures",
    "identify",
    "load_measurements",
    "make_loss",
    "make_model",
    "periodic_orbit",
    "plot",
    "save_measurements",
    "simulate",
    "steps_per_rev",
    "sweep",
    "synthesize",
]
