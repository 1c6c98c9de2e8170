"""rubjax: a differentiable, vectorised JAX simulator of rotor/stator rub.

Importing rubjax turns on JAX's 64-bit mode (`jax_enable_x64`): the responses
are micrometres inside a millimetre clearance, and float64 is the default. It
also keeps compiled programs in a persistent compilation cache (unless one is
configured already, or RUBJAX_CACHE_DIR is set to an empty string), so a new
process or notebook kernel skips compiling what an earlier one compiled.
"""

import importlib as _importlib
from importlib import metadata as _metadata

import jax

# Responses are ~1e-6 m inside a 1e-3 m clearance: r - R0 is a small difference
# of nearly equal numbers, so float64 is the default (documented in the README).
jax.config.update("jax_enable_x64", True)

from ._runtime import use_compilation_cache as _use_compilation_cache  # noqa: E402

if not jax.config.jax_compilation_cache_dir:
    _use_compilation_cache()
from ._attractors.basins import BasinResult, basins  # noqa: E402
from ._attractors.bifset import BifSet, bifset  # noqa: E402
from ._attractors.branch_result import BranchResult  # noqa: E402
from ._attractors.classmap import ClassMap, class_map  # noqa: E402
from ._attractors.continuation import continuation  # noqa: E402
from ._attractors.shooting import (  # noqa: E402
    PeriodicOrbit,
    ShootingError,
    detect_period,
    periodic_orbit,
)
from ._chaos.classify import Classification, classify, distinct_values  # noqa: E402
from ._chaos.lyapunov import LyapunovResult, lyapunov  # noqa: E402
from ._chaos.runup import RampLateral, RampTorsional, RunupResult, runup  # noqa: E402
from ._chaos.spectra import WaterfallResult, waterfall  # noqa: E402
from ._classic import Classic  # noqa: E402
from ._contact import CONTACTS, AbstractContact, Smooth, Switched, make_contact  # noqa: E402
from ._identify import (  # noqa: E402
    IdentifyResult,
    Measurements,
    Recording,
    design,
    identify,
    load_measurements,
    load_recording,
    make_loss,
    process_recording,
    save_measurements,
    save_recording,
    simulate_recording,
    synthesize,
)
from ._methods import AdaptiveStep, FixedStep  # noqa: E402
from ._params import Coefficients, Params  # noqa: E402
from ._reference import Reference  # noqa: E402
from ._results import SweepResult  # noqa: E402
from ._solve import Solution, simulate  # noqa: E402
from ._status import Status  # noqa: E402
from ._step_policy import fixed_step_count  # noqa: E402
from ._stepper import RK4  # noqa: E402
from ._sweep import sweep  # noqa: E402
from ._vector_field import (  # noqa: E402
    MODELS,
    AbstractModel,
    AbstractRotorModel,
    Lateral,
    Torsional,
    make_model,
)

#: submodules imported on first use (matplotlib alone costs ~1-2 s of import)
_LAZY = ("examples", "figures", "plot")


#: former names, still answered (with a DeprecationWarning)
_RENAMED = {"Adaptive": "Reference"}


def __getattr__(name):
    if name in _LAZY:
        return _importlib.import_module(f"{__name__}.{name}")
    if name in _RENAMED:
        import warnings

        warnings.warn(
            f"rubjax.{name} is now rubjax.{_RENAMED[name]} (the diffrax reference "
            "solver, not to be confused with AdaptiveStep)",
            DeprecationWarning,
            stacklevel=2,
        )
        return globals()[_RENAMED[name]]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


try:
    __version__ = _metadata.version("rubjax")
except _metadata.PackageNotFoundError:  # pragma: no cover - run from a source tree
    __version__ = "0+unknown"

__all__ = [
    "CONTACTS",
    "MODELS",
    "RK4",
    "AbstractContact",
    "AbstractModel",
    "AbstractRotorModel",
    "AdaptiveStep",
    "BasinResult",
    "BifSet",
    "BranchResult",
    "ClassMap",
    "Classic",
    "Classification",
    "Coefficients",
    "FixedStep",
    "IdentifyResult",
    "Lateral",
    "LyapunovResult",
    "Measurements",
    "Params",
    "PeriodicOrbit",
    "RampLateral",
    "RampTorsional",
    "Recording",
    "Reference",
    "RunupResult",
    "ShootingError",
    "Smooth",
    "Solution",
    "Status",
    "SweepResult",
    "Switched",
    "Torsional",
    "WaterfallResult",
    "basins",
    "bifset",
    "class_map",
    "classify",
    "continuation",
    "design",
    "detect_period",
    "distinct_values",
    "figures",
    "fixed_step_count",
    "identify",
    "load_measurements",
    "load_recording",
    "lyapunov",
    "make_contact",
    "make_loss",
    "make_model",
    "periodic_orbit",
    "plot",
    "process_recording",
    "runup",
    "save_measurements",
    "save_recording",
    "simulate",
    "simulate_recording",
    "sweep",
    "synthesize",
    "waterfall",
]
