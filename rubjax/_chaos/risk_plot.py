"""The drawing of a `RiskResult`: the probability of each regime along speed."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["regime_colours", "risk"]

#: colours of the regimes that are not a period (periods take tab10's)
_OTHER_COLOURS = {
    "quasi-periodic": "tab:olive",
    "chaotic": "0.15",
    "unresolved": "0.7",
    "failed": "tab:red",
}


def regime_colours(regimes) -> dict[str, object]:
    """A colour per regime: period k a colour of its own, chaos near black,
    unresolved grey, failed red."""
    from matplotlib import colormaps

    periodic = colormaps["tab10"]
    out = {}
    for name in regimes:
        if name.startswith("period-"):
            k = int(name.split("-")[1])
            # tab10 without its red (failed) and olive (quasi-periodic)
            out[name] = periodic([0, 1, 2, 4, 5, 6, 7, 9][(k - 1) % 8])
        else:
            out[name] = _OTHER_COLOURS[name]
    return out


def risk(result, *, ax=None, title=None, intervals: bool = True):
    """Stacked probability of each regime vs speed, with the contact probability.

    Args:
        result: a `RiskResult`.
        ax: the matplotlib Axes to draw on (default: a new figure's).
        title: the title (default: what was run: samples, model, protocol).
        intervals: draw the contact probability's Wilson interval (error bars).

    Returns:
        The Axes (its `.figure` is the figure to save).
    """
    if ax is None:
        from matplotlib.figure import Figure

        ax = Figure(figsize=(7.2, 4.4), layout="constrained").add_subplot()
    x = np.asarray(result.grid, dtype=float)
    seen = result.seen()
    colours = regime_colours(seen)
    p = result.probability
    layers = [p[:, result.regimes.index(r)] for r in seen]
    # each speed is its own estimate: a bar as wide as a grid step, centred
    # on it, not a curve through the speeds
    width = float(np.min(np.diff(x))) if x.size > 1 else 0.1 * x[0]
    bottom = np.zeros(x.size)
    for r, layer in zip(seen, layers, strict=True):
        ax.bar(x, layer, width, bottom=bottom, color=colours[r], label=r, lw=0)
        bottom = bottom + layer
    pc = result.contact_probability
    yerr = None
    if intervals:
        iv = result.contact_interval
        yerr = np.stack([pc - iv[:, 0], iv[:, 1] - pc])
    ax.errorbar(
        x, pc, yerr=yerr, fmt="o-", color="tab:pink", mec="k", mew=0.6, ms=4,
        lw=1.2, capsize=2, zorder=4, label="in contact",
    )  # fmt: skip
    unit = "speed ratio s (-)" if result.unit == "s" else "drive frequency (Hz)"
    ax.set_xlabel(unit)
    ax.set_ylabel("probability (-)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlim(x[0] - width / 2, x[-1] + width / 2)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    if title is None:
        title = default_title(result)
    ax.set_title(title, fontsize=9)
    return ax


def default_title(result) -> str:
    """What was run, for a title: the model, the draws, the fit's free
    parameters and the protocol."""
    meta = result.meta
    proto = meta.get("protocol", {})
    se = (meta.get("fit") or {}).get("stderr", {})
    free = ", ".join(f"{n} ± {se[n]:.3g}" if n in se else n for n in result.free)
    half = np.max(np.diff(result.interval, axis=-1)) / 2 if result.free else 0.0
    return (
        f"{meta.get('model', '')} model, {result.n_samples} draws of the fit"
        f" ({free or 'no free parameter'})\n"
        f"from rest, last {proto.get('n_keep')} of {proto.get('n_rev')} revolutions"
        f" classified; {100 * math.erf(result.z / math.sqrt(2)):.0f} % intervals"
        f" up to ±{half:.2f}"
    )
