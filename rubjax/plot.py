"""Plots: bifurcation diagrams and orbits, in the units of the paper (metres).

Each function draws into a given matplotlib `Axes` (or a new one) and returns
it, and sets nothing globally. Grid points whose runs failed (status != 0)
are left out of the data and marked along the bottom axis with red crosses,
so a gap in a diagram is never mistaken for a quiet speed.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LABELS", "bifurcation", "orbit"]

LABELS = {
    "s": "speed ratio $s$",
    "rts": "relative torsional stiffness RTS",
    "mu": r"friction coefficient $\mu$",
    "beta": r"stiffness ratio $\beta$",
    "x": "$x$ (m)",
    "y": "$y$ (m)",
    "theta": r"$\theta$ (rad)",
}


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
):
    """Poincaré samples against the swept parameter.

    Args:
        values: swept values, (n,).
        samples: samples at each value, (n, n_keep).
        status: optional status codes, (n,); non-zero points are left out and
            marked.
        ax: axes to draw in (a new figure if None).
        xlabel, ylabel: keys of `LABELS` or literal labels.
    """
    values = np.asarray(values, dtype=float)
    samples = np.asarray(samples, dtype=float)
    if values.ndim != 1 or samples.ndim != 2 or samples.shape[0] != values.shape[0]:
        raise ValueError(
            "'samples' must have shape (len(values), n_keep) with a 1-D 'values', "
            f"got values {values.shape} and samples {samples.shape}"
        )
    if status is not None and np.shape(status) != values.shape:
        raise ValueError(
            f"'status' must have shape {values.shape}, got {np.shape(status)}"
        )
    good = np.ones(values.shape, bool) if status is None else np.asarray(status) == 0
    # A run that reports OK yet holds NaN/inf would vanish silently from the
    # scatter; mark it with the failed runs instead.
    good &= np.all(np.isfinite(samples), axis=-1)
    ax = _axes(ax)
    xs = np.repeat(values[good], samples.shape[-1])
    ax.scatter(
        xs,
        samples[good].ravel(),
        s=size,
        c=color,
        marker=".",
        linewidths=0,
        rasterized=True,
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
        ax.legend(loc="upper right", fontsize="small")
    ax.set_xlabel(LABELS.get(xlabel, xlabel))
    ax.set_ylabel(LABELS.get(ylabel, ylabel))
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    if title:
        ax.set_title(title)
    return ax


def orbit(x, y, *, ax=None, title=None, color="k", lw=0.5):
    """An orbit: y against x over the kept revolutions (metres)."""
    ax = _axes(ax)
    ax.plot(np.asarray(x), np.asarray(y), "-", color=color, lw=lw)
    ax.set_xlabel(LABELS["x"])
    ax.set_ylabel(LABELS["y"])
    ax.ticklabel_format(style="sci", scilimits=(-3, 3))
    if title:
        ax.set_title(title)
    return ax
