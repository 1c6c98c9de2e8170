"""Plots of attractors: continued branches over a bifurcation diagram, basin maps,
two-parameter class maps, a bifurcation's sensitivities (a tornado chart).

Each function draws into a given matplotlib `Axes`, or into a new
`matplotlib.figure.Figure` (never pyplot's global state), and returns the
axes. Displacements are shown in micrometres.
"""

from __future__ import annotations

import math

import numpy as np

from .shooting import STABLE

__all__ = [
    "BIF_MARKERS",
    "CLASS_MAP_COLORS",
    "CODIM2_MARKERS",
    "CURVE_STYLES",
    "PERIOD_COLORS",
    "basins",
    "bifset",
    "branches",
    "draw_class_map",
    "sensitivity_tornado",
]

#: (matplotlib marker, colour) of each bifurcation type of `BranchResult.bif_type`
BIF_MARKERS = {
    "fold": ("s", "tab:blue"),
    "period-doubling": ("o", "tab:red"),
    "neimark-sacker": ("D", "tab:green"),
    "grazing": ("v", "tab:gray"),
}

#: (line style, colour) of each curve type of a `BifSet`
CURVE_STYLES = {
    "fold": ("-", "tab:blue"),
    "period-doubling": ("-", "tab:red"),
    "neimark-sacker": ("--", "tab:green"),
    "grazing": (":", "white"),
}

#: (marker, colour) of each codimension-two point of a `BifSet`
CODIM2_MARKERS = {
    "cusp": ("^", "yellow"),
    "grazing": ("o", "white"),
    "pd-ns": ("s", "magenta"),
}

_PARAM_LABELS = {
    "s": "speed ratio $s$",
    "rts": "relative torsional stiffness RTS",
    "mu": r"friction coefficient $\mu$",
    "beta": r"stiffness ratio $\beta$",
}

_UM = 1e6

#: the matplotlib colour of a branch of each period k (other periods: grey)
PERIOD_COLORS = {
    1: "k",
    2: "tab:orange",
    3: "tab:purple",
    4: "tab:cyan",
    5: "tab:green",
    6: "tab:brown",
    8: "tab:pink",
    10: "tab:olive",
}


#: the colour of each class of a `ClassMap` (`classmap.CLASS_NAMES`): periods
#: 1-8 in distinct hues (tab10), 9-12 in their light tab20 partners, the
#: non-periodic classes in greys (chaotic darkest), failed points red
CLASS_MAP_COLORS = {
    "failed": "tab:red",
    "period-1": "tab:blue",
    "period-2": "tab:orange",
    "period-3": "tab:green",
    "period-4": "tab:purple",
    "period-5": "tab:brown",
    "period-6": "tab:pink",
    "period-7": "tab:olive",
    "period-8": "tab:cyan",
    "period-9": "#aec7e8",
    "period-10": "#ffbb78",
    "period-11": "#98df8a",
    "period-12": "#c5b0d5",
    "quasi-periodic": "0.6",
    "chaotic": "0.12",
    "unresolved": "0.85",
}


def _new_axes(ax, size=(6.4, 4.2)):
    if ax is not None:
        return ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig.add_subplot()


def _is_length(name: str) -> bool:
    return name in ("x", "y")


def _runs(mask):
    """(start, stop) index pairs of the runs of True in a 1-D mask."""
    m = np.r_[False, np.asarray(mask, bool), False]
    d = np.diff(m.astype(int))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def branches(
    result,
    brute=None,
    *,
    component: str = "y",
    ax=None,
    title=None,
    brute_color="0.6",
    colors=None,
):
    """Continued branches (stable solid, unstable dashed) over a brute-force diagram.

    Args:
        result: a `BranchResult` (its `points` in SI units; each period-k
            branch draws k curves, one per Poincaré point).
        brute: optional brute-force diagram under the branches: a `SweepResult`
            over the same parameter, or a pair (values (n,), samples (n, m)) of
            the same component in SI units. None (default) for none.
        component: the state component drawn (default "y"; "x", "theta", ...);
            given in SI units, x and y drawn in µm, others as given.
        ax: the axes to draw in; None (default) makes a new 6.4 x 4.2 in
            `Figure`.
        title: axes title; None (default) for none.
        brute_color: colour of the brute-force points (default "0.6", grey).
        colors: a dict period -> colour; None (default) uses `PERIOD_COLORS`
            (periods missing from the dict are grey).

    Returns:
        The matplotlib `Axes` drawn in.

    Raises:
        ValueError: if `component` is not one of `result.state_names`.

    Bifurcation points are marked by type (`BIF_MARKERS`), with a legend;
    non-smooth folds (turning points where the switched law's Jacobian
    jumps, `BranchResult.bif_smooth` False) in small grey markers.
    """
    ax = _new_axes(ax)
    i = result.state_names.index(component)
    f = _UM if _is_length(component) else 1.0
    if brute is not None:
        _draw_brute(ax, brute, component, f, brute_color)
    for b in range(result.n_branches):
        _draw_branch(ax, result, result.branch == b, i, f, colors or PERIOD_COLORS)
    _draw_bifurcations(ax, result, i, f)
    ax.set_xlabel(_PARAM_LABELS.get(result.param, result.param))
    ax.set_ylabel(f"${component}$ (µm)" if _is_length(component) else component)
    _dedupe_legend(ax)
    if title:
        ax.set_title(title)
    return ax


def _draw_brute(ax, brute, component: str, f: float, color) -> None:
    """The brute-force diagram (a `SweepResult` or (values, samples)), times `f`."""
    if hasattr(brute, "component"):
        bv, bs = brute.values, brute.component(component)
    else:
        bv, bs = (np.asarray(a, dtype=float) for a in brute)
    bv = np.repeat(np.asarray(bv, float), np.asarray(bs).shape[-1])
    ax.scatter(
        bv,
        np.asarray(bs).ravel() * f,
        s=1.5,
        c=color,
        lw=0,
        label="simulation: Poincaré samples",
        rasterized=True,
    )


def _draw_branch(ax, result, sel, i: int, f: float, colors: dict) -> None:
    """The branch of the points `sel`: k curves of component `i` (times `f`),
    solid where stable and dashed where not."""
    if not np.any(sel):
        return
    v = result.values[sel]
    pts = result.points[sel][:, :, i] * f
    stable = result.stability[sel] == STABLE
    k = int(result.period[sel][0])
    col = colors.get(k, "tab:gray")
    for lo, hi, style, ok in _segments(stable):
        label = f"period {k}" + (" (stable)" if ok else " (unstable)")
        for j in range(k):
            ax.plot(
                v[lo:hi],
                pts[lo:hi, j],
                style,
                color=col,
                lw=1.2,
                label=label if j == 0 else None,
            )


def _draw_bifurcations(ax, result, i: int, f: float) -> None:
    """A marker per bifurcation (`BIF_MARKERS`); small grey ones where not smooth."""
    smooth = getattr(result, "bif_smooth", None)
    if smooth is None:
        smooth = np.ones(len(result.bif_param), bool)
    for kind, p, st, sm in zip(
        result.bif_type,
        result.bif_param,
        result.bif_state,
        smooth,
        strict=True,
    ):
        mk, col = BIF_MARKERS.get(str(kind), ("x", "k"))
        ax.plot(
            [p],
            [st[i] * f],
            mk,
            ms=6 if sm else 4,
            mfc="none",
            mec=col if sm else "0.45",
            mew=1.5 if sm else 0.8,
            label=str(kind) if sm else f"{kind} (non-smooth)",
            # the small markers on top: a large one at a nearby point would
            # hide them
            zorder=3.0 if sm else 3.5,
        )


def _segments(stable):
    """Runs of equal stability, each extended by one point to join its neighbour."""
    out = []
    n = len(stable)
    for ok in (True, False):
        for lo, hi in _runs(stable == ok):
            out.append(
                (max(lo - (0 if ok else 1), 0), min(hi + 1, n), "-" if ok else "--", ok)
            )
    return out


def _dedupe_legend(ax):
    handles, labels = ax.get_legend_handles_labels()
    keep = {}
    for h, lab in zip(handles, labels, strict=True):
        if lab and not lab.startswith("_") and lab not in keep:
            keep[lab] = h
    if keep:
        ax.legend(keep.values(), keep.keys(), fontsize="small", loc="best")


def basins(result, *, ax=None, title=None, cmap="tab10", points=True):
    """The basin map: each start coloured by the attractor it reaches.

    Args:
        result: a `BasinResult` (starts x0, y0 in m, drawn in µm, on equal
            axes: both are displacements).
        ax: the axes to draw in; None (default) makes a new 8.2 x 4.6 in
            `Figure`.
        title: axes title; None (default) gives "basins at s = ...".
        cmap: name of a matplotlib colormap; attractor i gets its colour i
            (modulo its size). Default "tab10".
        points: also mark each periodic attractor's Poincaré points (x, y)
            that fall inside the grid, as circles filled with its colour
            (default True).

    The legend, right of the map, gives each attractor's class, basin
    fraction and stability, its Poincaré points' marker, the failed starts
    (label -1, left blank) if any, and the stator's surface r = R0 (the
    clearance circle about (0, delta), from the result's parameters) where
    it crosses the grid: starts beyond it begin in contact.

    Returns:
        The matplotlib `Axes` drawn in.
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    ax = _new_axes(ax, size=(8.2, 4.6))
    import matplotlib as mpl

    base = mpl.colormaps[cmap]
    n = max(result.n_attractors, 1)
    colours = [base(i % base.N) for i in range(n)]
    lab = np.asarray(result.labels, dtype=float)
    failed = lab < 0
    lab = np.where(failed, np.nan, lab)
    x, y = result.x0 * _UM, result.y0 * _UM
    dx = (x[1] - x[0]) / 2 if x.size > 1 else 0.5
    dy = (y[1] - y[0]) / 2 if y.size > 1 else 0.5
    extent = (x[0] - dx, x[-1] + dx, y[0] - dy, y[-1] + dy)
    ax.imshow(
        lab,
        origin="lower",
        extent=extent,
        cmap=ListedColormap(colours),
        vmin=-0.5,
        vmax=n - 0.5,
        interpolation="nearest",
        aspect="equal",  # x0 and y0 share their unit
    )
    handles = []
    for row in result.table():
        i = row["label"]
        stab = f", {row['stability']}" if row["stability"] else ""
        handles.append(
            Patch(
                color=colours[i],
                label=f"{row['class']}: {100 * row['fraction']:.0f} % of starts{stab}",
            )
        )
    if np.any(failed):
        handles.append(
            Patch(facecolor="white", edgecolor="0.5", label="failed run (blank)")
        )
    if points:
        handles += _draw_basin_points(ax, result, colours)
    handles += _draw_stator_surface(ax, result.meta.get("params"))
    ax.set_xlim(extent[0], extent[1])  # Poincaré points outside the grid are cut
    ax.set_ylim(extent[2], extent[3])
    ax.legend(
        handles=handles,
        fontsize="small",
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        borderaxespad=0.0,
    )
    ax.set_xlabel(r"start $x_0$ (µm)")
    ax.set_ylabel(r"start $y_0$ (µm)")
    ax.set_title(title if title is not None else f"basins at s = {result.s:g}")
    return ax


def _draw_basin_points(ax, result, colours) -> list:
    """Each periodic attractor's Poincaré points, circles filled with its colour
    (black edges: they show on their own basin too); their legend handles."""
    handles = []
    for row in result.table():
        if not row["period"]:
            continue
        p = np.asarray(row["points_xy_m"]) * _UM
        (line,) = ax.plot(
            p[:, 0],
            p[:, 1],
            "o",
            ms=6,
            mfc=colours[row["label"]],
            mec="k",
            mew=1.0,
            label=f"{row['class']}: Poincaré points",
        )
        handles.append(line)
    return handles


def _draw_stator_surface(ax, params) -> list:
    """The clearance circle r = R0 about the stator centre (0, delta), dashed,
    from a result's `meta["params"]` (m; drawn in µm); its legend handle (none
    without parameters). Added with `add_artist`: it stays out of the data
    limits, so only its part inside the map shows."""
    if not params or "R0" not in params or "delta" not in params:
        return []
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    R0, delta = float(params["R0"]) * _UM, float(params["delta"]) * _UM
    style = {"edgecolor": "k", "lw": 1.0, "ls": "--"}
    ax.add_artist(Circle((0.0, delta), R0, facecolor="none", zorder=3, **style))
    label = (
        f"stator surface $r = R_0$\n(radius {R0:g} µm"
        f" about (0, $\\delta$ = {delta:g} µm))"
    )
    return [Line2D([], [], color="k", lw=1.0, ls="--", label=label)]


def _cell_edges(v) -> np.ndarray:
    """(n + 1,) cell edges around the (n,) monotonic grid `v`: the midpoints,
    and half a step beyond each end."""
    v = np.asarray(v, dtype=float)
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def draw_class_map(ax, cmap, *, legend: bool = True):
    """A two-parameter class map: one cell per grid point, coloured by class.

    Args:
        ax: the axes to draw in; None makes a new 6.4 x 4.2 in `Figure`.
        cmap: a `ClassMap` (`rubjax._attractors.classmap`); cells are centred
            on its grid points, x and y in each parameter's own unit.
        legend: add a legend of the classes present (default True), outside
            the axes on the right.

    Colours are fixed per class (`CLASS_MAP_COLORS`), so two maps compare by
    eye: periods in distinct hues, quasi-periodic mid grey, unresolved light
    grey, chaotic near black, failed red. The axes are labelled with the
    parameter names.

    Returns:
        `(mesh, legend)`: the `QuadMesh` drawn and the `Legend` (None without).
    """
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    from .classmap import CLASS_NAMES

    ax = _new_axes(ax)
    n = len(CLASS_NAMES)
    colours = [CLASS_MAP_COLORS[name] for name in CLASS_NAMES]
    mesh = ax.pcolormesh(
        _cell_edges(cmap.x),
        _cell_edges(cmap.y),
        np.asarray(cmap.code),
        cmap=ListedColormap(colours),
        norm=BoundaryNorm(np.arange(n + 1) - 0.5, n),
        shading="flat",
        rasterized=True,
    )
    xname, yname = cmap.names
    ax.set_xlabel(_PARAM_LABELS.get(xname, xname))
    ax.set_ylabel(_PARAM_LABELS.get(yname, yname))
    leg = None
    if legend:
        handles = [
            Patch(facecolor=colours[int(c)], edgecolor="0.3", label=CLASS_NAMES[int(c)])
            for c in np.unique(cmap.code)
        ]
        leg = ax.legend(
            handles=handles,
            fontsize="small",
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
            title="class of each grid point",
            title_fontsize="small",
        )
    return mesh, leg


def bifset(result, *, ax=None, title=None):
    """A two-parameter chart: the bifurcation curves over the class map.

    Args:
        result: a `BifSet` (`rubjax.bifset`); its class map, if any, is the
            background (`draw_class_map`), its curves lines (`CURVE_STYLES`,
            each labelled with its type and the period of the orbit that
            bifurcates), its codimension-two points markers
            (`CODIM2_MARKERS`).
        ax: the axes to draw in; None makes a new 8 x 4.8 in `Figure`.
        title: optional title.

    Returns:
        The `Axes`, x the first parameter, y the second, each in its unit.
    """
    import matplotlib.patheffects as pe

    ax = _new_axes(ax, size=(8.0, 4.8))
    classes = None
    if result.class_map is not None:
        _, classes = draw_class_map(ax, result.class_map)
    halo = [pe.withStroke(linewidth=3.0, foreground="0.2")]
    base = int(result.meta.get("protocol", {}).get("period", 0))
    for i, (kind, k) in enumerate(
        zip(result.curve_type, result.curve_period, strict=True)
    ):
        c = result.curve(i)
        ls, col = CURVE_STYLES.get(str(kind), ("-", "k"))
        if int(k) != base and ls == "-":
            ls = "--"  # a curve of a switched branch (a doubled period)
        ax.plot(
            c["p1"],
            c["p2"],
            ls,
            color=col,
            lw=1.8,
            marker=".",
            ms=4,
            path_effects=halo,
            # dotted curves (grazing) on top: a solid or dashed one drawn over
            # a near-coincident dotted one would hide it
            zorder=2.5 if ls == ":" else 2.0,
            label=f"{kind} (period {int(k)})",
        )
    for kind, p1, p2 in zip(
        result.codim2_type, result.codim2_p1, result.codim2_p2, strict=True
    ):
        mk, col = CODIM2_MARKERS.get(str(kind), ("x", "k"))
        ax.plot([p1], [p2], mk, color=col, mec="k", ms=8, label=f"{kind} (codim 2)")
    xname, yname = result.names
    ax.set_xlabel(_PARAM_LABELS.get(xname, xname))
    ax.set_ylabel(_PARAM_LABELS.get(yname, yname))
    handles, labels = ax.get_legend_handles_labels()
    keep = dict(zip(labels, handles, strict=True))
    if classes is not None:
        ax.add_artist(classes)  # a second legend would replace it
    if keep:
        ax.legend(
            keep.values(),
            keep.keys(),
            fontsize="small",
            loc="lower left",
            bbox_to_anchor=(1.01, 0.0) if classes is not None else (0.0, 0.0),
            borderaxespad=0.0,
            title="bifurcation curves",
            title_fontsize="small",
        )
    if title:
        ax.set_title(title)
    return ax


#: the tornado chart's x axis is symmetric-log when its largest bar is more
#: than this many times its smallest non-zero one
SYMLOG_RATIO = 100.0


def sensitivity_tornado(sens, *, ax=None, title=None, top: int | None = 12):
    """A tornado chart of a bifurcation's relative sensitivities.

    One horizontal bar per parameter, theta / p * dp / d theta (p the
    bifurcation's location in the branch's parameter), the largest |value|
    on top: a bar of 0.1 says that a 1 % change of that parameter moves the
    bifurcation by 0.1 % of its location. Positive bars (a larger parameter
    moves it up) in red, negative in blue; each bar is labelled with its
    value. Where the bars span more than `SYMLOG_RATIO`, the x axis is
    symmetric-log (linear, shaded, below the smallest bar).

    Args:
        sens: a `BifurcationSensitivity`, or its `to_dict()` (the JSON of
            `rubjax sensitivity`): its `relative`, `type`, `param` and
            `value` are drawn.
        ax: the axes to draw in; None makes a new `Figure` (6.4 in wide, its
            height from the number of bars).
        title: optional title; None names the bifurcation and its place.
        top: the most bars (the largest |value|; default 12; None: all).
            Parameters with a NaN sensitivity are left out.

    Returns:
        The `Axes`, x the relative sensitivity (dimensionless).
    """
    import matplotlib.ticker

    d = sens if isinstance(sens, dict) else sens.to_dict()
    rel = {
        k: float(v)
        for k, v in d["relative"].items()
        if v is not None and np.isfinite(float(v))
    }
    order = sorted(rel, key=lambda k: abs(rel[k]), reverse=True)
    order = order if top is None else order[: int(top)]
    ax = _new_axes(ax, size=(6.4, 1.2 + 0.32 * max(len(order), 1)))
    values = [rel[k] for k in order]
    y = np.arange(len(order))[::-1]  # the largest at the top
    colours = ["tab:red" if v > 0 else "tab:blue" for v in values]
    ax.barh(y, values, color=colours, height=0.7)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(y, order)
    span = max((abs(v) for v in values), default=1.0) or 1.0
    for yi, v in zip(y, values, strict=True):
        ax.annotate(
            f"{v:+.3g}",
            (v, yi),
            xytext=(4 if v >= 0 else -4, 0),
            textcoords="offset points",
            ha="left" if v >= 0 else "right",
            va="center",
            fontsize="small",
        )
    small = min((abs(v) for v in values if v != 0), default=span)
    if span > SYMLOG_RATIO * small:
        # Sensitivities span decades (a clearance's hundreds, a damping's
        # 1e-4): on a linear axis all but the largest bars vanish. A
        # symmetric-log axis, linear below the smallest bar, shows each.
        thresh = max(small, span * 1e-9)
        ax.set_xscale("symlog", linthresh=thresh)
        ax.set_xlim(-30 * span, 30 * span)
        ax.axvspan(-thresh, thresh, color="0.92", zorder=0)
        # a tick every few decades (matplotlib's one per decade crowd)
        lo, hi = math.ceil(math.log10(thresh)), math.floor(math.log10(30 * span))
        every = max(1, math.ceil((hi - lo + 1) / 3))
        exps = list(range(hi, lo - 1, -every))[::-1]
        ticks = [-(10.0**e) for e in exps[::-1]] + [0.0] + [10.0**e for e in exps]
        labels = [f"$-10^{{{e}}}$" for e in exps[::-1]] + ["0"]
        ax.set_xticks(ticks, labels + [f"$10^{{{e}}}$" for e in exps])
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    else:
        ax.set_xlim(-1.3 * span, 1.3 * span)
    param = str(d.get("param", "p"))
    ax.set_xlabel(
        rf"relative sensitivity $(\theta/{param})\,\partial {param}/\partial\theta$"
    )
    if title is None:
        title = f"{d.get('type', 'bifurcation')} at {param} = {float(d['value']):.6g}"
    ax.set_title(title)
    return ax
