"""Two-parameter class maps (`rubjax._attractors.classmap`) and their drawing.

One small lateral map (4 x 3 points, 80 revolutions) is computed once per
module; everything else is checked on it or on maps built by hand.
"""

from __future__ import annotations

import io
import json

import matplotlib
import numpy as np
import pytest

import rubjax as rj
from rubjax._attractors import classmap as cm
from rubjax._attractors.plot import CLASS_MAP_COLORS, draw_class_map
from rubjax._chaos.classify import (
    CHAOTIC,
    FAILED,
    PERIODIC,
    QUASI_PERIODIC,
    UNRESOLVED,
    Classification,
)
from rubjax._results import load_result, save_result

#: class maps (sweeps with Lyapunov exponents): tens of seconds each
pytestmark = pytest.mark.slow

matplotlib.use("Agg")

# Lateral model, Table 1, s = 0.68-0.80, mu = 0.3-0.7: period-1 (the speeds
# of docs/identification.md, period-1 for mu = 0.25..0.75). After 80
# revolutions the 1-repeat error is below 0.1 of the 1e-3 tolerance at
# every point, and the exponents sit near -Cl/(2M) = -19.3 1/s.
S = np.array([0.68, 0.72, 0.76, 0.80])
MU = np.array([0.3, 0.5, 0.7])
KW = dict(model="lateral", n_rev=80, n_keep=24, max_period=8, progress=False)
KW_SWEEP = {k: v for k, v in KW.items() if k != "max_period"}


@pytest.fixture(scope="module")
def low_speed():
    return cm.class_map(None, {"s": S, "mu": MU}, **KW)


def test_code_table_matches_classify_names():
    assert cm.CLASS_NAMES[cm.FAILED_CODE] == "failed"
    assert cm.CLASS_NAMES[cm.QUASI_PERIODIC_CODE] == "quasi-periodic"
    assert cm.CLASS_NAMES[cm.CHAOTIC_CODE] == "chaotic"
    assert cm.CLASS_NAMES[cm.UNRESOLVED_CODE] == "unresolved"
    assert len(set(cm.CLASS_NAMES)) == len(cm.CLASS_NAMES) == cm.MAX_PERIOD + 4
    labels = np.array([PERIODIC, PERIODIC, QUASI_PERIODIC, CHAOTIC, UNRESOLVED, FAILED])
    periods = np.array([1, 12, 0, 0, 0, 0])
    c = Classification(labels, periods, np.zeros(6), np.zeros(6))
    codes = cm.class_codes(c)
    np.testing.assert_array_equal(codes, [1, 12, 13, 14, 15, 0])
    # the same names as Classification.names, code by code
    assert [cm.CLASS_NAMES[k] for k in codes] == c.names
    with pytest.raises(ValueError, match="periods"):
        cm.class_codes(Classification(labels, periods + 13, np.zeros(6), np.zeros(6)))


def test_lateral_low_speed_is_period_1(low_speed):
    m = low_speed
    assert m.names == ("s", "mu")
    np.testing.assert_array_equal(m.x, S)
    np.testing.assert_array_equal(m.y, MU)
    assert m.shape == m.code.shape == m.period.shape == m.lyapunov.shape == (3, 4)
    assert np.all(m.code == 1), m.code
    assert np.all(m.period == 1)
    assert m.counts() == {"period-1": 12}
    # attracting: every exponent near -Cl/(2M) = -19.3 1/s
    assert np.all((m.lyapunov < -15.0) & (m.lyapunov > -25.0)), m.lyapunov
    proto = m.meta["protocol"]
    assert (proto["n_rev"], proto["n_keep"]) == (80, 24)
    assert m.meta["model"] == "lateral" and m.meta["swept"] == ["s", "mu"]
    assert m.meta["params"]["mu"] == rj.Params().mu
    assert m.meta["classification"]["max_period"] == 8
    json.dumps(m.meta)  # JSON-ready


def test_map_rows_run_along_y(low_speed):
    """The (ny, nx) arrays are the sweep's (nx, ny) ones transposed."""
    res = rj.sweep(None, {"s": S, "mu": MU}, lyapunov=True, **KW_SWEEP)
    assert res.lyapunov.shape == (4, 3)
    np.testing.assert_array_equal(low_speed.lyapunov, res.lyapunov.T)
    # and the exponents do vary over the grid, so the check can fail
    assert np.ptp(low_speed.lyapunov) > 0.1


def _assert_maps_equal(a: cm.ClassMap, b: cm.ClassMap) -> None:
    assert a.names == b.names
    for key in ("x", "y", "code", "period", "lyapunov"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert a.meta == b.meta


def test_arrays_round_trip(low_speed, tmp_path):
    arrays = low_speed.arrays()
    assert list(arrays) == list(cm.ARRAY_NAMES)
    assert arrays["map_names"].dtype == np.dtype("U16")
    assert arrays["map_class_names"].dtype == np.dtype("U24")
    assert tuple(arrays["map_class_names"]) == cm.CLASS_NAMES
    assert arrays["map_code"].shape == (3, 4)
    _assert_maps_equal(cm.ClassMap.from_arrays(arrays, low_speed.meta), low_speed)
    # through a results file (numbers and strings, never pickles)
    path = save_result(tmp_path / "m.npz", low_speed.meta, arrays, strings=True)
    loaded, meta = load_result(path, cm.ARRAY_NAMES)
    _assert_maps_equal(cm.ClassMap.from_arrays(loaded, meta), low_speed)


def _mixed_map() -> cm.ClassMap:
    """A 3 x 5 map with five classes, built by hand."""
    code = np.array([[1, 1, 2, 14, 14], [1, 2, 2, 13, 0], [3, 3, 2, 15, 14]])
    period = np.where((code >= 1) & (code <= cm.MAX_PERIOD), code, 0)
    return cm.ClassMap(
        names=("s", "mu"),
        x=np.linspace(2.4, 2.7, 5),
        y=np.array([0.3, 0.5, 0.7]),
        code=code,
        period=period,
        lyapunov=np.where(code == 14, 50.0, -5.0),
        meta={"model": "torsional"},
    )


@pytest.mark.parametrize(
    "key, change, message",
    [
        ("map_code", None, "is missing"),
        ("map_code", lambda a: a[:, :-1], "shape"),
        ("map_code", lambda a: a.astype(float), "dtype"),
        ("map_code", lambda a: a + 40, "codes outside"),
        ("map_period", lambda a: a * 0, "does not match"),
        ("map_lyapunov", lambda a: a[None], "shape"),
        ("map_x", lambda a: a[:1], "1-D"),
        ("map_y", lambda a: np.r_[a[:-1], np.nan], "NaN"),
        ("map_names", lambda a: a[:1], "2 strings"),
        ("map_class_names", lambda a: a[::-1], "table"),
    ],
)
def test_from_arrays_names_the_bad_array(key, change, message):
    arrays = _mixed_map().arrays()
    if change is None:
        del arrays[key]
    else:
        arrays[key] = change(arrays[key])
    with pytest.raises(ValueError, match=f"'{key}' .*{message}"):
        cm.ClassMap.from_arrays(arrays, {})


class Traced(Exception):
    """Raised where a class map would start a simulation or compile."""


@pytest.fixture
def nothing_runs(monkeypatch):
    import rubjax._lanes as lanes
    import rubjax._vector_field as vf

    def refuse(*args, **kwargs):
        raise Traced

    monkeypatch.setattr(cm, "sweep", refuse)
    monkeypatch.setattr(cm, "point_coefficients", refuse)
    monkeypatch.setattr(vf, "point_coefficients", refuse)
    monkeypatch.setattr(lanes, "_compiled", refuse)


GOOD = np.linspace(2.4, 2.7, 4)


@pytest.mark.parametrize(
    "over, kw, named",
    [
        ({"s": GOOD}, {}, "exactly two"),
        ({"s": GOOD, "mu": GOOD, "beta": GOOD}, {}, "exactly two"),
        ([("s", GOOD), ("mu", GOOD)], {}, "exactly two"),
        ({"s": GOOD, "muu": [0.3, 0.5]}, {}, "'muu'.*did you mean 'mu'"),
        ({"s": GOOD, "mu": [[0.3, 0.5], [0.6, 0.7]]}, {}, "grid 'mu' must be 1-D"),
        ({"s": GOOD, "mu": 0.5}, {}, "grid 'mu' must be 1-D"),
        ({"s": [2.4, np.nan, 2.6], "mu": [0.3, 0.5]}, {}, "grid 's'.*NaN"),
        ({"s": GOOD, "mu": [0.5]}, {}, "grid 'mu' needs at least 2 points"),
        ({"s": GOOD, "mu": []}, {}, "grid 'mu' is empty"),
        ({"s": [2.4, 2.6, 2.5], "mu": [0.3, 0.5]}, {}, "grid 's' must be increasing"),
        ({"mu": [0.3, 0.5], "beta": [0.03, 0.05]}, {}, "pass s="),
        ({"s": GOOD, "mu": [0.3, 0.5]}, {"s": 2.5}, "'s' is one of the mapped"),
        ({"s": GOOD, "mu": [0.3, 0.5]}, {"n_keep": 20}, "'max_period' = 12"),
        ({"s": GOOD, "mu": [0.3, 0.5]}, {"max_period": 13}, "'max_period'"),
    ],
)
def test_bad_input_raises_before_tracing(nothing_runs, over, kw, named):
    with pytest.raises(ValueError, match=named):
        cm.class_map(None, over, progress=False, **kw)


def test_good_input_would_run(nothing_runs):
    """The guard is real: valid input reaches the (refused) sweep."""
    with pytest.raises(Traced):
        cm.class_map(None, {"s": GOOD, "mu": [0.3, 0.5]}, progress=False)


def test_draw_class_map_labels_and_colours(low_speed):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import to_rgba
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot()
    mesh, leg = draw_class_map(ax, low_speed)
    assert "$s$" in ax.get_xlabel()
    assert r"$\mu$" in ax.get_ylabel()
    assert [t.get_text() for t in leg.get_texts()] == ["period-1"]
    np.testing.assert_array_equal(np.asarray(mesh.get_array()).ravel(), 1)
    want = to_rgba(CLASS_MAP_COLORS["period-1"])
    rgba = mesh.to_rgba(np.asarray(mesh.get_array()).ravel())
    np.testing.assert_allclose(rgba, [want] * 12)
    # cells are centred on the grid points
    x0, x1 = ax.get_xlim()
    assert x0 == pytest.approx(0.66) and x1 == pytest.approx(0.82)
    FigureCanvasAgg(fig).print_png(io.BytesIO())  # renders with Agg


def test_draw_class_map_legend_lists_present_classes_only():
    m = _mixed_map()
    mesh, leg = draw_class_map(None, m)
    assert [t.get_text() for t in leg.get_texts()] == [
        "failed",
        "period-1",
        "period-2",
        "period-3",
        "quasi-periodic",
        "chaotic",
        "unresolved",
    ]
    rgba = mesh.to_rgba(np.asarray(mesh.get_array()).ravel())
    # one colour per class, distinct between classes; chaotic is the darkest
    by_code = {int(c): tuple(rgba[i]) for i, c in enumerate(m.code.ravel())}
    assert len(set(by_code.values())) == len(by_code) == 7
    luminance = {
        c: 0.3 * r + 0.59 * g + 0.11 * b for c, (r, g, b, _) in by_code.items()
    }
    assert min(luminance, key=luminance.get) == cm.CHAOTIC_CODE
    ax = mesh.axes
    assert ax.get_xlabel() == "speed ratio $s$"
    assert ax.get_ylabel() == r"friction coefficient $\mu$"
    _, no_legend = draw_class_map(ax, m, legend=False)
    assert no_legend is None
