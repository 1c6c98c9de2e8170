"""Plots: bifurcation diagrams, orbits, exponents, waterfalls and run-ups.

Each function draws into a given matplotlib `Axes` (or a new one) and returns
it, and sets nothing globally. Displacements are passed in metres (SI, as
every rubjax result holds them) and drawn in µm. Without an `ax`,
`bifurcation` and `orbit` open a new pyplot figure (6 x 4 in); the chaos,
spectra and attractor plots (`lyapunov`, `waterfall`, `runup`, `basins`,
`branches`, `bifset`) make a new `matplotlib.figure.Figure` (never pyplot's global
state). Grid points whose runs failed (a status other than `Status.OK`) are
left out of the data and marked along the bottom axis with red crosses, so a
gap in a diagram is never mistaken for a quiet speed. Axes that share a unit
(x against y in an orbit) are equal-aspect, and every marker and line style
drawn has a legend entry or a label on the plot.
"""

from __future__ import annotations

import numpy as np

from ._status import Status

__all__ = [
    "CLASS_COLORS",
    "LABELS",
    "basins",
    "bifset",
    "bifurcation",
    "branches",
    "lyapunov",
    "orbit",
    "orbit_legend_handles",
    "risk",
    "runup",
    "sensitivity_tornado",
    "waterfall",
]

#: Matplotlib colours of the non-periodic classes of `rubjax.classify`, by class
#: name ("quasi-periodic", "chaotic", "unresolved"), used when a plot is given
#: `classes=`; periodic points ("period-k") are coloured by their period k
#: from a fixed cycle of twelve colours instead (`rubjax.classify` looks for
#: periods up to 12 by default, so no two of its classes share a colour).
CLASS_COLORS = {
    "quasi-periodic": "tab:green",
    "chaotic": "tab:red",
    "unresolved": "0.6",
}
_PERIOD_COLORS = (
    "k",
    "tab:blue",
    "tab:orange",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    # periods 9-12: the light partners (tab20) of blue, orange, purple, brown
    "#aec7e8",
    "#ffbb78",
    "#c5b0d5",
    "#c49c94",
)


#: displacements are given in metres and drawn in micrometres
_MICRONS = {"x", "y"}

#: Axis labels by key: a swept parameter ("s", "rts", "mu", "beta") or a state
#: component ("x", "y" in µm, "theta" in rad). The `xlabel`/`ylabel` arguments
#: of the plots look their value up here; a key not in it is used as the
#: literal label.
LABELS = {
    "s": "speed ratio $s$",
    "rts": "relative torsional stiffness RTS",
    "mu": r"friction coefficient $\mu$",
    "beta": r"stiffness ratio $\beta$",
    "x": "$x$ (µm)",
    "y": "$y$ (µm)",
    "theta": r"$\theta$ (rad)",
}


def _ok(status) -> np.ndarray:
    """Which runs succeeded: a status of `Status.OK`."""
    return np.asarray(status) == Status.OK


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(6.0, 4.0), layout="constrained")
    return ax


def bifurcation(
    values,
    samples,
    status=None,
    *,
    ax=None,
    xlabel="s",
    ylabel="y",
    title=None,
    size=3.0,
    color="k",
    classes=None,
    hz_per_s=None,
):
    """Poincaré samples against the swept parameter.

    Args:
        values: swept values, (n,), in the parameter's unit (s dimensionless).
        samples: samples at each value, (n, n_keep), in the component's SI
            unit (m for "x", "y"; e.g. `SweepResult.y`).
        status: optional status codes, (n,); non-zero points (and points
            with NaN/inf samples) are left out and marked with red crosses
            along the bottom. None (default): every finite point is drawn.
        ax: axes to draw in; None (default) opens a new pyplot figure.
        xlabel, ylabel: keys of `LABELS` or literal labels (defaults "s"
            and "y").
        title: axes title; None (default) for none.
        size: marker size of the scatter, points^2 (default 3.0).
        color: marker colour when `classes` is None (default "k").
        classes: optional `rubjax.Classification` of the n points (or a list
            of n class names such as "period-2", "chaotic"): each point is
            coloured by its class (periodic ones by period), with a legend.
        hz_per_s: drive frequency (Hz) of s = 1 (`params.Omega_s1 / 2 pi`):
            adds a second speed axis in Hz on top. None (default) for none.

    Displacements (`ylabel` "x" or "y") are given in metres and drawn in µm.

    Returns:
        The matplotlib `Axes` drawn in.

    Raises:
        ValueError: if the shapes of `values`, `samples`, `status` or
            `classes` do not agree.
    """
    values = np.asarray(values, dtype=float)
    samples = np.asarray(samples, dtype=float)
    if ylabel in _MICRONS:
        samples = samples * 1e6
    if values.ndim != 1 or samples.ndim != 2 or samples.shape[0] != values.shape[0]:
        raise ValueError(
            "'samples' must have shape (len(values), n_keep) with a 1-D 'values', "
            f"got values {values.shape} and samples {samples.shape}"
        )
    if status is not None and np.shape(status) != values.shape:
        raise ValueError(
            f"'status' must have shape {values.shape}, got {np.shape(status)}"
        )
    good = np.ones(values.shape, bool) if status is None else _ok(status)
    # A run that reports OK yet holds NaN/inf would vanish silently from the
    # scatter; mark it with the failed runs instead.
    good &= np.all(np.isfinite(samples), axis=-1)
    ax = _axes(ax)
    if classes is None:
        groups = [(None, color, good)]
    else:
        groups = _class_groups(classes, good)
    for label, col, mask in groups:
        ax.scatter(
            np.repeat(values[mask], samples.shape[-1]),
            samples[mask].ravel(),
            s=size,
            c=col,
            marker=".",
            linewidths=0,
            rasterized=True,
            label=label,
        )
    if not np.all(good):
        ax.plot(
            values[~good],
            np.full((~good).sum(), 0.0),
            "x",
            color="red",
            transform=ax.get_xaxis_transform(),
            clip_on=False,
            label=f"failed runs ({(~good).sum()})",
        )
    if classes is not None or not np.all(good):
        loc = "upper left" if classes is not None else "upper right"
        ax.legend(loc=loc, fontsize="small", markerscale=3)
    ax.set_xlabel(LABELS.get(xlabel, xlabel))
    ax.set_ylabel(LABELS.get(ylabel, ylabel))
    if hz_per_s is not None:
        f = float(hz_per_s)
        top = ax.secondary_xaxis("top", functions=(lambda v: v * f, lambda v: v / f))
        top.set_xlabel("drive speed (Hz)")
    if title:
        ax.set_title(title)
    return ax


def orbit(
    x,
    y,
    *,
    ax=None,
    title=None,
    color="k",
    lw=0.5,
    params=None,
    samples=None,
    legend=True,
):
    """An orbit: y against x over the kept revolutions, on equal axes.

    x and y share their unit (µm), so the axes are equal-aspect (a circle is
    drawn as a circle); the limits are the orbit's, widened along one axis to
    fill the axes.

    Args:
        x, y: displacements along the orbit, metres, (n,) each (drawn in µm).
        ax: axes to draw in; None (default) opens a new pyplot figure.
        title, color, lw: title (default None: none), line colour (default
            "k") and line width in points (default 0.5).
        params: the run's `Params`: draws the stator's surface, the clearance
            circle r = R0 about the stator centre (0, delta) (the contact law's
            r; R0 and delta in m, drawn in µm), with the stator beyond it
            shaded grey. Only the part of the circle inside the orbit's limits
            shows: with Table 1's delta = R0 = 1 mm it passes through the
            rest position (0, 0), nearly flat at the scale of an orbit. None
            (default): not drawn.
        samples: optional Poincaré samples `(x, y)`, metres, (n_keep,) each
            (e.g. `Solution.x, Solution.y`), drawn as red dots. None (default)
            for none.
        legend: add a legend of the lines and markers drawn (default True;
            a figure of several orbits passes False and draws one legend for
            all, from `orbit_legend_handles`).

    Returns:
        The matplotlib `Axes` drawn in.
    """
    ax = _axes(ax)
    ax.plot(
        1e6 * np.asarray(x), 1e6 * np.asarray(y), "-", color=color, lw=lw, label="orbit"
    )
    if samples is not None:
        sx, sy = (1e6 * np.asarray(v, dtype=float) for v in samples)
        ax.plot(sx, sy, ".", color="tab:red", ms=5, label=_SAMPLES_LABEL)
    # Equal aspect by moving the data limits, not by shrinking the axes box, so
    # panels of one figure keep their size whatever their orbit's shape.
    ax.set_aspect("equal", adjustable="datalim")
    if params is not None:
        _draw_stator(ax, float(params.R0), float(params.delta))
    ax.set_xlabel(LABELS["x"])
    ax.set_ylabel(LABELS["y"])
    if legend:
        ax.legend(
            *orbit_legend_handles(ax), loc="best", fontsize="small", framealpha=0.8
        )
    if title:
        ax.set_title(title)
    return ax


def _params_note(params, swept: tuple[str, ...] = ()) -> str:
    """The parameters in words, for a title's "at which parameters": "Table 1",
    or "Table 1 but NAME = VALUE UNIT, ..." for the fields of `params` (a
    `Params`) that differ from it, the `swept` ones left out."""
    from ._params import PARAM_RANGES, Params

    table1 = Params()
    changed = []
    for name in Params.NUMERIC:
        if name in swept:
            continue
        value, default = getattr(params, name), getattr(table1, name)
        if value is None or (default is not None and np.array_equal(value, default)):
            continue
        unit = PARAM_RANGES[name][4]
        changed.append(
            f"{name} = {float(value):g}" + ("" if unit == "-" else f" {unit}")
        )
    if params.kt_length != table1.kt_length:
        changed.append(f"Kt from the {params.kt_length} length")
    return "Table 1" + (" but " + ", ".join(changed) if changed else "")


#: legend label of the Poincaré samples drawn over an orbit
_SAMPLES_LABEL = "Poincaré samples, t = mT"
#: colours of the stator (beyond r = R0) and of its surface, in an orbit plot
_STATOR_FILL, _STATOR_EDGE = "0.88", "0.35"


def _draw_stator(ax, R0: float, delta: float) -> None:
    """The clearance circle r = R0 about (0, delta) (m; drawn in µm), its inside
    white over a grey axes background (the stator).

    Added with `add_artist`, not `add_patch`: a circle of 1000 µm must not
    enter the data limits, which stay the orbit's."""
    from matplotlib.patches import Circle

    ax.set_facecolor(_STATOR_FILL)
    ax.add_artist(
        Circle(
            (0.0, 1e6 * delta),
            1e6 * R0,
            facecolor="white",
            edgecolor=_STATOR_EDGE,
            lw=0.9,
            zorder=0,
            label=_stator_label(R0, delta),
        )
    )


def _stator_label(R0: float, delta: float) -> str:
    """The legend label of the clearance circle, R0 and delta in µm."""
    return (
        f"stator, outside the clearance circle of radius $R_0$ = {1e6 * R0:g} µm"
        f" about (0, $\\delta$ = {1e6 * delta:g} µm)"
    )


def orbit_legend_handles(ax):
    """(handles, labels) of what `orbit` drew in `ax`, one each: the orbit line,
    the samples, and a grey box standing for the stator (the clearance
    circle's own handle would be a white one)."""
    from matplotlib.patches import Circle, Patch

    handles, labels = ax.get_legend_handles_labels()
    keep = {}
    for h, lab in zip(handles, labels, strict=True):
        if isinstance(h, Circle):
            h = Patch(facecolor=_STATOR_FILL, edgecolor=_STATOR_EDGE, lw=0.9)
        keep.setdefault(lab, h)
    return list(keep.values()), list(keep)


def _class_groups(classes, good):
    """(label, colour, mask) per class present among the good points."""
    names = classes.names if hasattr(classes, "names") else [str(c) for c in classes]
    names = np.asarray(names)
    if names.shape != good.shape:
        raise ValueError(f"'classes' must name {good.size} points, got {names.size}")
    groups = []
    periodic = sorted(
        {n for n in names[good] if n.startswith("period-")},
        key=lambda n: int(n.split("-")[1]),
    )
    for n in periodic:
        k = int(n.split("-")[1])
        groups.append(
            (n, _PERIOD_COLORS[(k - 1) % len(_PERIOD_COLORS)], good & (names == n))
        )
    for n, col in CLASS_COLORS.items():
        mask = good & (names == n)
        if mask.any():
            groups.append((n, col, mask))
    return groups


def _new_axes(ax, figsize=(6.0, 4.0)):
    """`ax`, or the axes of a new `matplotlib.figure.Figure` (no pyplot)."""
    if ax is not None:
        return ax
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained").add_subplot()


def lyapunov(
    values,
    exponents,
    status=None,
    *,
    ax=None,
    classes=None,
    xlabel="s",
    title=None,
    size=12.0,
):
    """The largest Lyapunov exponent (1/s) against the swept parameter.

    Args:
        values: (n,) swept values, in the parameter's unit.
        exponents: (n,) largest exponents, 1/s (e.g. `SweepResult.lyapunov` of
            a 1-D sweep); NaN/inf points are left out.
        status: optional (n,) status codes (failed points are left out);
            None (default) keeps every finite point.
        ax: axes to draw in; None (default) makes a new `Figure`.
        classes: optional classification of the points (colours, as in
            `bifurcation`); None (default) draws them all in black.
        xlabel: key of `LABELS` or literal label (default "s").
        title: axes title; None (default) for none.
        size: marker size, points^2 (default 12.0).

    Returns:
        The matplotlib `Axes` drawn in (a dashed line marks lambda = 0).

    Raises:
        ValueError: if `exponents` and `values` differ in shape.
    """
    values = np.asarray(values, dtype=float)
    lam = np.asarray(exponents, dtype=float)
    if lam.shape != values.shape:
        raise ValueError(f"'exponents' must have shape {values.shape}, got {lam.shape}")
    good = np.isfinite(lam)
    if status is not None:
        good &= _ok(status)
    ax = _new_axes(ax)
    groups = [(None, "k", good)] if classes is None else _class_groups(classes, good)
    ax.plot(values[good], lam[good], "-", color="0.75", lw=0.6, zorder=1)
    for label, col, mask in groups:
        ax.scatter(values[mask], lam[mask], s=size, c=col, label=label, zorder=2)
    ax.axhline(0.0, color="0.3", lw=0.6, ls="--")
    ax.set_xlabel(LABELS.get(xlabel, xlabel))
    ax.set_ylabel(r"largest Lyapunov exponent $\lambda_1$ (1/s)")
    if classes is not None:
        ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def waterfall(
    result,
    *,
    component="y",
    ax=None,
    orders=(1.0, 1 / 2, 1 / 3, 2.0, 3.0),
    naturals=True,
    floor=1e-3,
    title=None,
):
    """Cascade plot: speed x frequency x amplitude (µm, log colour scale).

    Args:
        result: a `WaterfallResult` (amplitudes in m, frequencies in Hz).
        component: "x" or "y" (default "y").
        ax: axes to draw in; None (default) makes a new 7 x 4.5 in `Figure`.
        orders: engine orders k drawn as lines f = k Omega / 2 pi (default
            1, 1/2, 1/3, 2, 3).
        naturals: mark Omega2 / 2 pi (in contact) and sqrt(K1/M) / 2 pi (out)
            as horizontal lines (default True).
        floor: lower end of the colour scale, µm (default 1e-3); smaller
            amplitudes are drawn at the floor.
        title: axes title; None (default) for none.

    Returns:
        The matplotlib `Axes` of the cascade (its colour bar is added to the
        same figure).
    """
    from matplotlib.colors import LogNorm

    amp = np.asarray(getattr(result, f"amplitude_{component}"), dtype=float) * 1e6
    s = np.asarray(result.speeds_s, dtype=float)
    f = np.asarray(result.frequencies_hz, dtype=float)
    ax = _new_axes(ax, (7.0, 4.5))
    top = np.nanmax(amp) if np.any(np.isfinite(amp)) else 1.0
    mesh = ax.pcolormesh(
        s,
        f,
        np.clip(amp, floor, None).T,
        shading="nearest",
        norm=LogNorm(vmin=floor, vmax=max(top, 10 * floor)),
        cmap="viridis",
        rasterized=True,
    )
    ax.figure.colorbar(mesh, ax=ax, label=f"amplitude of ${component}$ (µm)")
    rot = np.asarray(result.rotation_hz, dtype=float)
    # Labels on the map itself (a Campbell diagram's custom), each on a dark
    # box so that it reads over bright and dark cells alike.
    box = {"boxstyle": "round,pad=0.15", "fc": "k", "alpha": 0.55, "lw": 0}
    for k in orders:
        lab = f"{k:g}x" if k >= 1 else f"1/{round(1 / k)}x"
        ax.plot(s, k * rot, "--", color="w", lw=0.6, alpha=0.8)
        inside = np.nonzero(k * rot <= 0.97 * f[-1])[0]
        if inside.size:
            j = int(inside[-1])
            ax.annotate(
                lab,
                (s[j], k * rot[j]),
                color="w",
                fontsize="x-small",
                ha="right",
                va="bottom",
                bbox=box,
            )
    if naturals:
        nat = result.natural_hz
        names = {
            "in_contact": ("-", r"$\Omega_2/2\pi$ (in contact)"),
            "out_of_contact": (":", r"$\sqrt{K_1/M}/2\pi$ (out of contact)"),
        }
        for key, (ls, text) in names.items():
            if key in nat:
                ax.axhline(nat[key], color="tab:red", ls=ls, lw=0.9)
                # at the middle speed: the orders' labels sit at the ends
                ax.annotate(
                    text,
                    (0.5, nat[key]),
                    xycoords=("axes fraction", "data"),
                    color="#ff9896",
                    fontsize="x-small",
                    ha="center",
                    va="bottom",
                    bbox=box,
                )
    ax.set_ylim(f[0], f[-1])
    ax.set_xlabel(LABELS["s"])
    ax.set_ylabel("frequency (Hz)")
    if title:
        ax.set_title(title)
    return ax


def runup(results, *, component="y", axes=None, labels=None, title=None):
    """Run-up / coast-down: envelope and 1x amplitude (µm), 1x phase, against s.

    Args:
        results: a `RunupResult` or a list (or tuple) of them (e.g. a run-up
            and a coast-down), drawn in turn.
        component: "x" or "y" (default "y"); amplitudes in m, drawn in µm.
        axes: (amplitude axes, phase axes), or one axes (amplitude only), or
            None (default) for a new 8.5 x 5.5 in `Figure` with both.
        labels: legend label per result; None (default) gives
            "run-up"/"coast-down" and the rate in Hz/s. Two legends, right of
            the amplitude axes, give the colour of each result and what the
            band, the line and the dots stand for.
        title: title of the amplitude axes; None (default) for none.

    Returns:
        The amplitude `Axes` (the phase axes, in degrees, share its x axis).
    """
    if not isinstance(results, list | tuple):
        results = [results]
    if axes is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(8.5, 5.5), layout="constrained")
        axes = fig.subplots(2, 1, sharex=True, height_ratios=(2, 1))
    if not isinstance(axes, list | tuple | np.ndarray):
        axes = (axes, None)
    ax_a, ax_p = axes[0], axes[1]
    colors = ("tab:blue", "tab:red", "tab:green", "tab:purple")
    legs = []
    for i, r in enumerate(results):
        col = colors[i % len(colors)]
        kind = "run-up" if r.rate_hz_per_s > 0 else "coast-down"
        lab = labels[i] if labels else f"{kind}, {abs(r.rate_hz_per_s):g} Hz/s"
        legs.append((col, lab))
        lo = getattr(r, f"{component}_min") * 1e6
        hi = getattr(r, f"{component}_max") * 1e6
        ax_a.fill_between(r.speeds_s, lo, hi, color=col, alpha=0.2, lw=0)
        # One short dash per revolution, not a joined line: where the response
        # is not 1-periodic the 1x amplitude alternates from one revolution to
        # the next, and a line between them would fill the band solid.
        ax_a.plot(
            r.speeds_s,
            getattr(r, f"amp_1x_{component}") * 1e6,
            "_",
            color=col,
            ms=3.0,
            mew=0.8,
        )
        ax_a.plot(r.speeds_s, getattr(r, component) * 1e6, ".", color=col, ms=1.5)
        if ax_p is not None:
            ax_p.plot(
                r.speeds_s, getattr(r, f"phase_1x_{component}"), ".", color=col, ms=1.5
            )
    _runup_legends(ax_a, legs)
    ax_a.set_ylabel(f"${component}$ (µm)")
    if ax_p is not None:
        ax_p.set_ylabel(f"1x phase of ${component}$ (deg)")
        ax_p.set_ylim(-180, 180)
        ax_p.set_xlabel(LABELS["s"])
    else:
        ax_a.set_xlabel(LABELS["s"])
    if title:
        ax_a.set_title(title)
    return ax_a


def _runup_legends(ax, legs) -> None:
    """Two legends right of `ax`: the colour of each ramp (`legs`: (colour,
    label) pairs) and, below it, what each style stands for (band, line,
    dots), drawn in grey; outside the axes, where they hide no data."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    outside = {"fontsize": "x-small", "borderaxespad": 0.0, "loc": "upper left"}
    ramps = ax.legend(
        [Line2D([], [], color=c, lw=2.0) for c, _ in legs],
        [lab for _, lab in legs],
        bbox_to_anchor=(1.02, 1.0),
        title="ramp",
        title_fontsize="x-small",
        **outside,
    )
    ax.add_artist(ramps)  # the next legend would replace it
    grey = "0.35"
    ax.legend(
        [
            Patch(facecolor=grey, alpha=0.2, lw=0),
            Line2D([], [], color=grey, ls="none", marker="_", ms=6, mew=1.0),
            Line2D([], [], color=grey, ls="none", marker=".", ms=4),
        ],
        [
            "envelope: min to max\nover each revolution",
            "1x amplitude of\neach revolution",
            "sample at the start\nof each revolution",
        ],
        bbox_to_anchor=(1.02, 0.55),
        title="drawn",
        title_fontsize="x-small",
        **outside,
    )


# Attractor plots live in their own module; they are part of this namespace.
from ._attractors.plot import (  # noqa: E402
    basins,
    bifset,
    branches,
    sensitivity_tornado,
)
from ._chaos.risk_plot import risk  # noqa: E402
