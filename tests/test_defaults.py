"""One default model, contact law and equations for every entry point.

A user who calls `periodic_orbit(p, 2.6)` after `sweep(p, ...)` must get the
same equations: every public function that takes a model defaults to the
model, contact law and equations of `make_model`, and its command-line
subcommand agrees (`tests/test_cli.py::test_defaults_are_the_librarys`).
"""

from __future__ import annotations

import inspect

import pytest

import rubjax as rj
from rubjax._vector_field import make_model


def _defaults(fn) -> dict[str, object]:
    params = inspect.signature(fn).parameters
    keys = ("model", "contact", "equations")
    return {
        k: params[k].default
        for k in keys
        if k in params and params[k].default is not params[k].empty
    }


def _entry_points():
    """Every public callable of rubjax (and its figures and examples) with a
    `model` argument, and the methods of the public result classes that
    take one."""
    import rubjax.figures

    found = {}
    for module in (rj, rubjax.figures):
        for name in getattr(module, "__all__", dir(module)):
            obj = getattr(module, name, None)
            if inspect.isfunction(obj) and "model" in _defaults(obj):
                found[f"{module.__name__}.{name}"] = obj
            elif inspect.isclass(obj):
                for meth_name, meth in vars(obj).items():
                    if inspect.isfunction(meth) and "model" in _defaults(meth):
                        found[f"{name}.{meth_name}"] = meth
    return found


ENTRY_POINTS = _entry_points()


def test_the_entry_points_are_found():
    # the ones the issue names, so a change of the discovery cannot empty the list
    named = {
        "rubjax.simulate", "rubjax.sweep", "rubjax.lyapunov", "rubjax.class_map",
        "rubjax.bifset", "rubjax.periodic_orbit", "rubjax.continuation",
        "rubjax.basins", "rubjax.runup", "rubjax.waterfall", "rubjax.identify",
        "rubjax.synthesize", "rubjax.design", "PeriodicOrbit.multipliers",
    }  # fmt: skip
    assert named <= set(ENTRY_POINTS), named - set(ENTRY_POINTS)


#: entry points that work on an input made with a model (a branches file,
#: a fit): their `model=None` is "the input's own", not a choice of theirs
FROM_INPUT = {"rubjax.bifurcation_sensitivity", "rubjax.regime_probability"}


@pytest.mark.parametrize("name", sorted(ENTRY_POINTS))
def test_every_entry_point_defaults_to_make_models_choice(name):
    expected = _defaults(make_model)
    got = _defaults(ENTRY_POINTS[name])
    if name in FROM_INPUT:
        assert got.pop("model") is None, name
    assert got == {k: expected[k] for k in got}, name


def test_the_default_is_the_torsional_model_with_the_switched_law():
    m = make_model()
    assert isinstance(m, rj.Torsional) and isinstance(m.contact, rj.Switched)
    assert m.equations == "printed"
