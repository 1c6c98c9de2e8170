"""Plots: bifurcation diagrams, orbits, exponents, waterfalls and run-ups.

Each function draws into a given matplotlib `Axes` (or a new one) and returns
it, and sets nothing globally. Displacements are passed in metres (SI, as
every rubjax result holds them) and drawn in µm. Without an `ax`,
`bifurcation` and `orbit` open a new pyplot figure (6 x 4 in); the chaos,
spectra and attractor plots (`lyapunov`, `waterfall`, `runup`, `basins`,
`branches`, `bifset`) make a new `matplotlib.figure.Figure` (never pyplot's global
state). Grid points whose runs failed (a status other than `Status.OK`) are
left out of the data and marked along the bottom axis with red crosses, so a
gap in a diagram is never mistaken for a quiet speed.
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
    "runup",
    "waterfall",
]

#: Matplotlib colours of the non-periodic classes of `rubjax.classify`, by class
#: name ("quasi-periodic", "chaotic", "unresolved"), used when a plot is given
#: `classes=`; periodic points ("period-k") are coloured by their period k
#: from a fixed cycle of eight colours instead.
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


def orbit(x, y, *, ax=None, title=None, color="k", lw=0.5):
    """An orbit: y against x over the kept revolutions.

    Args:
        x, y: displacements along the orbit, metres, (n,) each (drawn in µm).
        ax: axes to draw in; None (default) opens a new pyplot figure.
        title, color, lw: title (default None: none), line colour (default
            "k") and line width in points (default 0.5).

    Returns:
        The matplotlib `Axes` drawn in.
    """
    ax = _axes(ax)
    ax.plot(1e6 * np.asarray(x), 1e6 * np.asarray(y), "-", color=color, lw=lw)
    ax.set_xlabel(LABELS["x"])
    ax.set_ylabel(LABELS["y"])
    if title:
        ax.set_title(title)
    return ax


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
            )
    if naturals:
        nat = result.natural_hz
        for key, ls in (("in_contact", "-"), ("out_of_contact", ":")):
            if key in nat:
                ax.axhline(nat[key], color="tab:red", ls=ls, lw=0.8)
                ax.annotate(
                    (
                        "$\\Omega_2/2\\pi$"
                        if key == "in_contact"
                        else "$\\sqrt{K_1/M}/2\\pi$"
                    ),
                    (s[0], nat[key]),
                    color="tab:red",
                    fontsize="x-small",
                    va="bottom",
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
            None (default) for a new 7 x 5.5 in `Figure` with both.
        labels: legend label per result; None (default) gives
            "run-up"/"coast-down" and the rate in Hz/s.
        title: title of the amplitude axes; None (default) for none.

    Returns:
        The amplitude `Axes` (the phase axes, in degrees, share its x axis).
    """
    if not isinstance(results, list | tuple):
        results = [results]
    if axes is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7.0, 5.5), layout="constrained")
        axes = fig.subplots(2, 1, sharex=True, height_ratios=(2, 1))
    if not isinstance(axes, list | tuple | np.ndarray):
        axes = (axes, None)
    ax_a, ax_p = axes[0], axes[1]
    colors = ("tab:blue", "tab:red", "tab:green", "tab:purple")
    for i, r in enumerate(results):
        col = colors[i % len(colors)]
        kind = "run-up" if r.rate_hz_per_s > 0 else "coast-down"
        lab = labels[i] if labels else f"{kind}, {abs(r.rate_hz_per_s):g} Hz/s"
        lo = getattr(r, f"{component}_min") * 1e6
        hi = getattr(r, f"{component}_max") * 1e6
        ax_a.fill_between(r.speeds_s, lo, hi, color=col, alpha=0.2, lw=0)
        ax_a.plot(
            r.speeds_s,
            getattr(r, f"amp_1x_{component}") * 1e6,
            "-",
            color=col,
            lw=1.0,
            label=f"{lab}: 1x amplitude (band: envelope)",
        )
        ax_a.plot(
            r.speeds_s,
            getattr(r, component) * 1e6,
            ".",
            color=col,
            ms=1.5,
        )
        if ax_p is not None:
            ax_p.plot(
                r.speeds_s, getattr(r, f"phase_1x_{component}"), ".", color=col, ms=1.5
            )
    ax_a.set_ylabel(f"${component}$ (µm)")
    ax_a.legend(loc="best", fontsize="x-small")
    if ax_p is not None:
        ax_p.set_ylabel("1x phase (deg)")
        ax_p.set_ylim(-180, 180)
        ax_p.set_xlabel(LABELS["s"])
    else:
        ax_a.set_xlabel(LABELS["s"])
    if title:
        ax_a.set_title(title)
    return ax_a


# Attractor plots live in their own module; they are part of this namespace.
from ._attractors.plot import basins, bifset, branches  # noqa: E402
