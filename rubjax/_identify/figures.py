"""Pictures of an identification: the recording, the orbits, the fit, the
profiles and the design (notebook 04 and docs/identification.md draw these).

Each function draws into a given matplotlib `Axes` and returns it, setting
nothing globally; displacements are passed in metres and drawn in µm.
matplotlib is imported by the caller's axes only: importing this module costs
nothing.
"""

from __future__ import annotations

import numpy as np

from .recordings import Recording

__all__ = ["design_gains", "dwell_orbits", "fitted_orbit", "probe_traces", "profile"]

_UM = 1e6


def probe_traces(ax, recording: Recording, segment: int, revolutions: int = 3):
    """Both probes' readings and the keyphasor pulses over the first
    `revolutions` revolutions of dwell `segment` (time in ms from its start)."""
    chosen = recording.segment == segment
    t = recording.time_s[chosen]
    pulses = recording.keyphasor_s[
        (recording.keyphasor_s >= t[0]) & (recording.keyphasor_s <= t[-1])
    ]
    end = pulses[min(revolutions, pulses.size - 1)]
    shown = t <= end
    a, b = recording.probe_angles_deg
    ms = 1e3 * (t[shown] - t[0])
    ax.plot(
        ms, _UM * recording.probe_a_m[chosen][shown], lw=0.6, label=f"probe a ({a:g}°)"
    )
    ax.plot(
        ms, _UM * recording.probe_b_m[chosen][shown], lw=0.6, label=f"probe b ({b:g}°)"
    )
    for tp in pulses[pulses <= end]:
        ax.axvline(1e3 * (tp - t[0]), color="0.5", lw=0.8, ls="--")
    ax.set_xlabel("time in the dwell (ms); dashed: keyphasor pulses")
    ax.set_ylabel("reading (µm)")
    ax.legend(loc="upper right", fontsize="small")
    return ax


def dwell_orbits(ax, dwell, model_orbit=None):
    """A dwell's resampled revolutions (thin), their average (thick) and, if
    given, the model's fitted orbit (dashed), as y against x."""
    for rev in dwell.revolutions:
        closed = np.vstack([rev, rev[:1]])
        ax.plot(_UM * closed[:, 0], _UM * closed[:, 1], color="0.75", lw=0.4)
    avg = np.vstack([dwell.orbit, dwell.orbit[:1]])
    ax.plot(_UM * avg[:, 0], _UM * avg[:, 1], "k.-", lw=1.2, ms=3, label="average")
    if model_orbit is not None:
        fit = np.vstack([model_orbit, model_orbit[:1]])
        ax.plot(
            _UM * fit[:, 0],
            _UM * fit[:, 1],
            "--",
            color="tab:red",
            lw=1.2,
            label="model at the fit",
        )
    ax.set_title(f"{dwell.speed_hz:.4g} Hz, period {dwell.period}", fontsize="medium")
    ax.set_xlabel("$x$ (µm)")
    ax.set_ylabel("$y$ (µm)")
    ax.set_aspect("equal", adjustable="datalim")
    return ax


def fitted_orbit(ax, dwell, model_orbit):
    """x and y of a dwell's average against shaft angle, with the model's and
    the average's standard error band (2 standard errors)."""
    n = dwell.orbit.shape[0]
    angle = 360.0 * np.arange(1, n + 1) / dwell.points_per_rev
    for axis, name, color in ((0, "x", "tab:blue"), (1, "y", "tab:orange")):
        band = 2 * _UM * dwell.stderr_m[axis]
        ax.fill_between(
            angle,
            _UM * dwell.orbit[:, axis] - band,
            _UM * dwell.orbit[:, axis] + band,
            color=color,
            alpha=0.3,
        )
        ax.plot(
            angle,
            _UM * dwell.orbit[:, axis],
            ".",
            color=color,
            ms=3,
            label=f"{name}: average",
        )
        ax.plot(
            angle,
            _UM * model_orbit[:, axis],
            "-",
            color=color,
            lw=0.8,
            label=f"{name}: model",
        )
    ax.set_xlabel("shaft angle from the keyphasor (deg)")
    ax.set_ylabel("displacement (µm)")
    ax.legend(loc="upper right", fontsize="small", ncols=2)
    return ax


def profile(ax, prof, value: float, stderr: float):
    """A profile likelihood (points) against the covariance's parabola (line),
    in standard errors from the fit."""
    offset = (prof.values - value) / stderr
    grid = np.linspace(offset.min(), offset.max(), 101)
    ax.plot(grid, grid**2, color="0.5", lw=1, label="covariance")
    ax.plot(offset, prof.delta_chi2, "o", color="tab:blue", label="profile")
    ax.set_title(prof.name, fontsize="medium")
    ax.set_xlabel("(value - fit) / stderr")
    ax.set_ylabel(r"$\Delta\chi^2$")
    return ax


def design_gains(ax, plan):
    """How much each candidate alone would add to the criterion, with the
    chosen speeds marked: log det with it minus log det without it."""
    base = plan.log_det_of([])
    usable = plan.periods > 0
    gains = np.array(
        [
            plan.log_det_of([c]) - base if ok else np.nan
            for c, ok in zip(plan.candidates_hz, usable, strict=True)
        ]
    )
    ax.plot(plan.candidates_hz, gains, "o-", color="0.3", ms=4)
    chosen = np.isin(plan.candidates_hz, plan.speeds_hz)
    ax.plot(
        plan.candidates_hz[chosen],
        gains[chosen],
        "*",
        color="tab:red",
        ms=14,
        label="chosen",
    )
    ax.set_xlabel("candidate speed (Hz)")
    ax.set_ylabel("gain in log det of the information")
    ax.legend(loc="best", fontsize="small")
    return ax
