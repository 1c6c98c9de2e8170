"""Periodic orbits and what they do: shooting, lane shooting, continuation, basins."""

import importlib as _importlib

#: public name -> the module of this package that defines it, imported on
#: first use (as the top-level package does: importing a module of this
#: package imports no other)
_LAZY = dict.fromkeys(
    (
        "BifurcationSensitivity",
        "bifurcation_sensitivity",
        "locate_bifurcation",
        "sensitivity_at",
    ),
    ".sensitivity",
)

__all__ = sorted(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        return getattr(_importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
