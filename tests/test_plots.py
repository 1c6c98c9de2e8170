"""The plots as a reader sees them: properties, not pixels, and no simulation.

* orbits are equal-aspect (x and y share their unit) with the stator's
  surface, the clearance circle r = R0 about (0, delta), drawn in µm;
* every marker drawn has a legend entry (a handle of the same marker and
  colour), in the orbit, Figure 3, run-up and basin plots;
* no two classes of a classified diagram share a colour;
* axis labels carry their units; titles say at which parameters.

Every input is synthetic (a few hundred numbers), so the file runs in about
a second of matplotlib.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.patches import Circle

import rubjax
from rubjax import Params
from rubjax._attractors.basins import BasinResult
from rubjax._attractors.plot import basins as plot_basins
from rubjax.figures import ORBIT_SPEEDS, _figure3_panels, _orbits_figure

#: a synthetic orbit: an ellipse of 4 x 8 µm about (1, 2) µm, in metres
_T = np.linspace(0.0, 2 * np.pi, 400)
X = 1e-6 * (1.0 + 2.0 * np.cos(_T))
Y = 1e-6 * (2.0 + 4.0 * np.sin(_T))


def _axes():
    return Figure(layout="constrained").add_subplot()


def _legend_handles(ax):
    """Every legend handle of `ax`: its own legends (a second one added as an
    artist included) and its figure's."""
    from matplotlib.legend import Legend

    legends = [a for a in ax.get_children() if isinstance(a, Legend)]
    legends += list(ax.figure.legends)
    return [h for leg in legends for h in leg.legend_handles]


def _marker_key(artist):
    """(marker, face colour) of a marker-drawing Line2D, the colour as RGBA."""
    return str(artist.get_marker()), to_rgba(artist.get_markerfacecolor())


def _unexplained_markers(ax, colour: bool = True) -> list:
    """The lines of `ax` that draw markers with no legend handle of the same
    marker and colour (`colour` False: of the same marker, for plots whose
    colours have a legend of their own)."""

    def key(artist):
        return _marker_key(artist) if colour else str(artist.get_marker())

    keys = {
        key(h)
        for h in _legend_handles(ax)
        if hasattr(h, "get_marker") and h.get_marker() not in ("None", "", None)
    }
    return [
        line
        for line in ax.get_lines()
        if line.get_marker() not in ("None", "", None)
        and len(line.get_xdata())
        and key(line) not in keys
    ]


def _circles(ax) -> list:
    return [p for p in ax.patches if isinstance(p, Circle)]


def _draw(fig):
    """Draw on an Agg canvas (applies the aspect, lays out the legends), as
    saving would, and check that no text or legend is clipped by the figure's
    edge."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.legend import Legend

    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    page = fig.bbox
    parts = [*fig.legends, *fig.texts]
    for ax in fig.axes:
        parts += [a for a in ax.get_children() if isinstance(a, Legend)]
        parts += [ax.title, ax.xaxis.label, ax.yaxis.label]
        parts += _ticklabels_in_view(ax)
    for part in parts:
        if not part.get_visible() or getattr(part, "get_text", lambda: "x")() == "":
            continue
        box = part.get_window_extent(renderer)
        assert (
            box.x0 >= page.x0 - 1
            and box.x1 <= page.x1 + 1
            and box.y0 >= page.y0 - 1
            and box.y1 <= page.y1 + 1
        ), f"clipped by the figure's edge: {part}"
    return fig


def _ticklabels_in_view(ax) -> list:
    """The tick labels drawn: those of ticks inside the axis limits."""
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    xs = [t for t in ax.get_xticklabels() if x0 <= t.get_position()[0] <= x1]
    ys = [t for t in ax.get_yticklabels() if y0 <= t.get_position()[1] <= y1]
    return xs + ys


def test_orbit_is_equal_aspect_with_the_clearance_circle_in_microns():
    p = Params(R0=2e-3, delta=1.5e-3)
    ax = rubjax.plot.orbit(X, Y, ax=_axes(), params=p, samples=(X[::50], Y[::50]))
    _draw(ax.figure)
    assert ax.get_aspect() == 1.0
    (circle,) = _circles(ax)
    assert circle.get_radius() == pytest.approx(2000.0)  # R0 in µm
    assert circle.center == pytest.approx((0.0, 1500.0))  # (0, delta) in µm
    # the 2 mm circle does not widen the limits: they stay the orbit's (x
    # -1..3 µm, y -2..6 µm), widened along one axis only, to fill the box
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < -1 and x1 > 3 and y0 < -2 and y1 > 6
    assert max(x1 - x0, y1 - y0) < 30 and min(x1 - x0, y1 - y0) < 9
    # equal aspect: one µm is as long on screen along x as along y
    box = ax.get_window_extent()
    assert box.width / (x1 - x0) == pytest.approx(box.height / (y1 - y0), rel=1e-3)
    assert "(µm)" in ax.get_xlabel() and "(µm)" in ax.get_ylabel()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0] == "orbit" and "Poincaré" in labels[1]
    assert "$R_0$ = 2000 µm" in labels[2] and "1500 µm" in labels[2]
    assert not _unexplained_markers(ax)


def test_orbit_without_parameters_draws_no_circle():
    ax = rubjax.plot.orbit(X, Y, ax=_axes(), legend=False)
    assert ax.get_aspect() == 1.0 and not _circles(ax) and ax.get_legend() is None


def test_orbits_figure_every_panel_equal_with_one_legend_and_its_parameters():
    orbits = {
        (m, s): SimpleNamespace(orbit=np.stack([X, Y], -1), x=X[:3], y=Y[:3])
        for m in ("lateral", "torsional")
        for s in ORBIT_SPEEDS
    }
    fig = _draw(_orbits_figure(orbits, Params(rts=0.5), n_rev=500, n_keep=125))
    assert len(fig.axes) == 2 * len(ORBIT_SPEEDS)
    for ax in fig.axes:
        assert ax.get_aspect() == 1.0
        assert [c.get_radius() for c in _circles(ax)] == [pytest.approx(1000.0)]
        assert ax.get_legend() is None
        assert not _unexplained_markers(ax)
    (legend,) = fig.legends
    assert len(legend.get_texts()) == 3
    title = fig.get_suptitle()
    assert "125 of 500 revolutions" in title and "rts = 0.5" in title


def test_classified_diagram_gives_twelve_periods_twelve_colours():
    """classify looks for periods up to 12: none may share a colour (with the
    failed-run crosses in the legend too)."""
    names = [f"period-{k}" for k in range(1, 13)] + ["chaotic", "quasi-periodic"]
    n = len(names)
    status = np.zeros(n, int)
    status[-1] = 1  # one failed run: red crosses, in the legend
    ax = rubjax.plot.bifurcation(
        np.linspace(0.5, 3.5, n),
        1e-6 * np.ones((n, 3)),
        status,
        ax=_axes(),
        classes=names,
    )
    colours = [to_rgba(c.get_facecolor()[0]) for c in ax.collections]
    assert len(colours) == n - 1 and len(set(colours)) == n - 1
    assert not _unexplained_markers(ax)
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "failed runs (1)" in texts
    assert "(µm)" in ax.get_ylabel()


def test_figure3_panels_title_says_the_protocol_and_parameters():
    r = SimpleNamespace(
        values=np.array([1.0, 2.0]),
        y=1e-6 * np.ones((2, 4)),
        status=np.zeros(2, int),
        meta={"protocol": {"n_rev": 500, "n_keep": 125}},
    )
    fig = _figure3_panels(r, r, Params())
    assert fig.get_suptitle() == (
        "Poincaré samples of $y$, last 125 of 500 revolutions from rest (Table 1)"
    )


def test_runup_every_style_and_ramp_in_a_legend():
    m = 50
    s = np.linspace(2.3, 2.7, m)

    def ramp(rate):
        y = 1e-6 * (2.0 + np.sin(8 * s))
        return SimpleNamespace(
            rate_hz_per_s=rate,
            speeds_s=s,
            y=y,
            y_min=y - 1e-6,
            y_max=y + 1e-6,
            amp_1x_y=np.abs(y),
            phase_1x_y=np.full(m, 30.0),
        )

    ax = rubjax.plot.runup([ramp(5.0), ramp(-5.0)])
    _draw(ax.figure)
    # two legends: the ramps by colour, what is drawn by style (in grey)
    assert not _unexplained_markers(ax, colour=False)
    handles = _legend_handles(ax)
    ramp_colours = {to_rgba(h.get_color()) for h in handles if hasattr(h, "get_color")}
    for line in ax.get_lines() + ax.figure.axes[1].get_lines():
        assert to_rgba(line.get_color()) in ramp_colours
    texts = [t.get_text() for t in _legend_texts(ax)]
    assert "run-up, 5 Hz/s" in texts and "coast-down, 5 Hz/s" in texts
    assert any("envelope" in t for t in texts) and any("1x" in t for t in texts)
    assert "(µm)" in ax.get_ylabel()
    assert "(deg)" in ax.figure.axes[1].get_ylabel()


def _legend_texts(ax):
    from matplotlib.legend import Legend

    return [
        t for a in ax.get_children() if isinstance(a, Legend) for t in a.get_texts()
    ]


def test_basins_equal_aspect_points_and_stator_in_the_legend():
    n = 4
    labels = np.zeros((n, n), int)
    labels[2:] = 1
    labels[0, 0] = -1  # a failed start
    points = np.full((2, 5, 6), np.nan)
    points[0, :2, :2] = [[1e-6, 2e-6], [-1e-6, 3e-6]]
    points[1, :5, :2] = 1e-6 * np.arange(10.0).reshape(5, 2) / 4
    res = BasinResult(
        x0=np.linspace(-5e-6, 5e-6, n),
        y0=np.linspace(-5e-6, 5e-6, n),
        labels=labels,
        periods=np.array([2, 5]),
        fractions=np.array([0.5, 0.4375]),
        points=points,
        max_modulus=np.array([0.9, 0.8]),
        stable=np.array([1, 1]),
        final=np.zeros((n, n, 6)),
        s=2.5,
        state_names=("x", "y", "vx", "vy", "theta", "omega"),
        meta={"params": {"R0": 1e-3, "delta": 1e-3}},
    )
    ax = plot_basins(res)
    _draw(ax.figure)
    assert ax.get_aspect() == 1.0
    marked = [line for line in ax.get_lines() if line.get_marker() not in ("None",)]
    assert len(marked) == 2  # one marker set per periodic attractor
    assert not _unexplained_markers(ax)
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("period-2: Poincaré" in t for t in texts)
    assert any("failed" in t for t in texts)
    assert any("$r = R_0$" in t and "1000 µm" in t for t in texts)
    (circle,) = _circles(ax)
    assert circle.get_radius() == pytest.approx(1000.0)
    assert circle.center == pytest.approx((0.0, 1000.0))
    assert "(µm)" in ax.get_xlabel() and "(µm)" in ax.get_ylabel()


def test_waterfall_every_line_is_labelled_on_the_map():
    s = np.linspace(0.5, 4.0, 8)
    f = np.linspace(0.0, 1000.0, 64)
    rot = 102.6 * s
    res = SimpleNamespace(
        speeds_s=s,
        frequencies_hz=f,
        rotation_hz=rot,
        amplitude_y=1e-6 * np.exp(-((f[None] - rot[:, None]) ** 2) / 200.0),
        natural_hz={"in_contact": 307.8, "out_of_contact": 61.6},
    )
    ax = rubjax.plot.waterfall(res, title="lateral model (Table 1)\nspectra")
    _draw(ax.figure)
    lines = [line for line in ax.get_lines() if line.get_linestyle() != "None"]
    labels = [t.get_text() for t in ax.texts]
    assert len(lines) == 5 + 2  # the orders, and the two natural frequencies
    assert {"1x", "1/2x", "1/3x", "2x", "3x"} <= set(labels)
    assert sum("contact" in t for t in labels) == 2
    assert "(Hz)" in ax.get_ylabel()
