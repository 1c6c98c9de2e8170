"""rubjax: a differentiable, vectorised JAX simulator of rotor/stator rub.

Importing rubjax turns on JAX's 64-bit mode (`jax_enable_x64`): the responses
are micrometres inside a millimetre clearance, and float64 is the default. It
also keeps compiled programs in a persistent compilation cache (in
$RUBJAX_CACHE_DIR where set, else one configured already, else
~/.cache/rubjax/xla; RUBJAX_CACHE_DIR set to an empty string turns it off),
so a new process or notebook kernel skips compiling what an earlier one
compiled.

The public names are imported on first use (`rubjax.sweep` imports the sweep
and JAX with it): `import rubjax` alone imports no JAX, so that the command
line can check its arguments first. Where JAX is not imported yet, the two
settings above are made through the environment variables JAX reads when it
is (`JAX_ENABLE_X64`, `JAX_COMPILATION_CACHE_DIR`,
`JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS`); processes started from this
one inherit them.
"""

import importlib as _importlib
import os as _os
from typing import TYPE_CHECKING

from ._runtime import compilation_cache_configured as _cache_configured
from ._runtime import use_compilation_cache as _use_compilation_cache
from ._runtime import use_float64 as _use_float64

# Responses are ~1e-6 m inside a 1e-3 m clearance: r - R0 is a small difference
# of nearly equal numbers, so float64 is the default (documented in the README).
_use_float64()
# RUBJAX_CACHE_DIR, where set, wins over a JAX cache folder already set: that
# may be one inherited from the process that started this one (see above).
if not _cache_configured() or "RUBJAX_CACHE_DIR" in _os.environ:
    _use_compilation_cache()

#: public name -> the module that defines it (imported on first use); a
#: module's own name (`figures`, `plot`, `examples`) maps to itself
_WHERE = {
    **dict.fromkeys(("BasinResult", "basins"), "._attractors.basins"),
    **dict.fromkeys(("BifSet", "bifset"), "._attractors.bifset"),
    **dict.fromkeys(
        ("BifurcationUncertainty", "bifurcation_uncertainty"),
        "._attractors.bif_uncertainty",
    ),
    **dict.fromkeys(
        ("BifurcationSensitivity", "bifurcation_sensitivity", "locate_bifurcation"),
        "._attractors.sensitivity",
    ),
    **dict.fromkeys(("RedesignResult", "redesign"), "._attractors.redesign"),
    "BranchResult": "._attractors.branch_result",
    **dict.fromkeys(("ClassMap", "class_map"), "._attractors.classmap"),
    "continuation": "._attractors.continuation",
    **dict.fromkeys(
        ("PeriodicOrbit", "ShootingError", "detect_period", "periodic_orbit"),
        "._attractors.shooting",
    ),
    **dict.fromkeys(
        ("Classification", "classify", "distinct_values"), "._chaos.classify"
    ),
    **dict.fromkeys(("LyapunovResult", "lyapunov"), "._chaos.lyapunov"),
    **dict.fromkeys(("RiskResult", "regime_probability"), "._chaos.risk"),
    **dict.fromkeys(
        ("RampLateral", "RampTorsional", "RunupResult", "runup"), "._chaos.runup"
    ),
    **dict.fromkeys(("WaterfallResult", "waterfall"), "._chaos.spectra"),
    "Classic": "._classic",
    **dict.fromkeys(
        ("CONTACTS", "AbstractContact", "Smooth", "Switched", "make_contact"),
        "._contact",
    ),
    **dict.fromkeys(
        (
            "IdentifyResult",
            "Measurements",
            "Recording",
            "design",
            "identify",
            "load_measurements",
            "load_recording",
            "make_loss",
            "process_recording",
            "save_measurements",
            "save_recording",
            "simulate_recording",
            "synthesize",
        ),
        "._identify",
    ),
    "FitSummary": "._identify.fit_file",
    **dict.fromkeys(("AdaptiveStep", "FixedStep"), "._methods"),
    **dict.fromkeys(("Coefficients", "Params"), "._params"),
    "Reference": "._reference",
    "SweepResult": "._results",
    **dict.fromkeys(("Solution", "simulate"), "._solve"),
    "Status": "._status",
    "fixed_step_count": "._step_policy",
    "RK4": "._stepper",
    "sweep": "._sweep",
    **dict.fromkeys(
        (
            "MODELS",
            "AbstractModel",
            "AbstractRotorModel",
            "Lateral",
            "Torsional",
            "make_model",
        ),
        "._vector_field",
    ),
    # submodules: matplotlib alone costs ~1-2 s of import
    **{name: f".{name}" for name in ("examples", "figures", "plot")},
}

#: former names, still answered (with a DeprecationWarning)
_RENAMED = {"Adaptive": "Reference"}

if TYPE_CHECKING:  # what editors and type checkers see: the names, eagerly
    from . import examples as examples
    from . import figures, plot
    from ._attractors.basins import BasinResult, basins
    from ._attractors.bif_uncertainty import (
        BifurcationUncertainty,
        bifurcation_uncertainty,
    )
    from ._attractors.bifset import BifSet, bifset
    from ._attractors.branch_result import BranchResult
    from ._attractors.classmap import ClassMap, class_map
    from ._attractors.continuation import continuation
    from ._attractors.redesign import RedesignResult, redesign
    from ._attractors.sensitivity import (
        BifurcationSensitivity,
        bifurcation_sensitivity,
        locate_bifurcation,
    )
    from ._attractors.shooting import (
        PeriodicOrbit,
        ShootingError,
        detect_period,
        periodic_orbit,
    )
    from ._chaos.classify import Classification, classify, distinct_values
    from ._chaos.lyapunov import LyapunovResult, lyapunov
    from ._chaos.risk import RiskResult, regime_probability
    from ._chaos.runup import RampLateral, RampTorsional, RunupResult, runup
    from ._chaos.spectra import WaterfallResult, waterfall
    from ._classic import Classic
    from ._contact import CONTACTS, AbstractContact, Smooth, Switched, make_contact
    from ._identify import (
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
    from ._identify.fit_file import FitSummary
    from ._methods import AdaptiveStep, FixedStep
    from ._params import Coefficients, Params
    from ._reference import Reference
    from ._results import SweepResult
    from ._solve import Solution, simulate
    from ._status import Status
    from ._step_policy import fixed_step_count
    from ._stepper import RK4
    from ._sweep import sweep
    from ._vector_field import (
        MODELS,
        AbstractModel,
        AbstractRotorModel,
        Lateral,
        Torsional,
        make_model,
    )


def __getattr__(name):
    if name in _WHERE:
        module = _importlib.import_module(_WHERE[name], __name__)
        value = module if _WHERE[name] == f".{name}" else getattr(module, name)
        globals()[name] = value  # the next access is a plain lookup
        return value
    if name in _RENAMED:
        import warnings

        warnings.warn(
            f"rubjax.{name} is now rubjax.{_RENAMED[name]} (the diffrax reference "
            "solver, not to be confused with AdaptiveStep)",
            DeprecationWarning,
            stacklevel=2,
        )
        return __getattr__(_RENAMED[name])
    if name == "__version__":
        from importlib import metadata

        try:
            version = metadata.version("rubjax")
        except metadata.PackageNotFoundError:  # pragma: no cover - a source tree
            version = "0+unknown"
        globals()["__version__"] = version
        return version
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_WHERE, "__version__"})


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
    "BifurcationSensitivity",
    "BifurcationUncertainty",
    "BranchResult",
    "ClassMap",
    "Classic",
    "Classification",
    "Coefficients",
    "FitSummary",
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
    "RedesignResult",
    "Reference",
    "RiskResult",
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
    "bifurcation_sensitivity",
    "bifurcation_uncertainty",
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
    "locate_bifurcation",
    "lyapunov",
    "make_contact",
    "make_loss",
    "make_model",
    "periodic_orbit",
    "plot",
    "process_recording",
    "redesign",
    "regime_probability",
    "runup",
    "save_measurements",
    "save_recording",
    "simulate",
    "simulate_recording",
    "sweep",
    "synthesize",
    "waterfall",
]
