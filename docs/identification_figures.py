"""The pictures and numbers of docs/identification.md, from the tests' rig.

Run from the repository root:

    .venv/bin/python docs/identification_figures.py

It fits the recording of tests/rig_recording.py (five parameters off Table 1,
six dwells, probes at 52 and 141 degrees, keyphasor mark at 137 degrees,
19 997.3 Hz, 2 % noise) from Table 1, as notebooks/04_identification.ipynb
does, and writes docs/figures/identification_*.png and
docs/identification_numbers.json. About a minute on a two-core machine.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # tests.rig_recording: the recording the tests fit

import rubjax as rj  # noqa: E402
from rubjax._identify import FIT_CONTACT, design, identify, process_recording  # noqa: E402
from rubjax._identify import figures as draw  # noqa: E402
from tests.rig_recording import EXPECTED, TRUTH, rig_recording  # noqa: E402

FIGS = ROOT / "docs" / "figures"
FREE = "mu,beta,zeta_l,me"


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def save(fig: Figure, name: str) -> None:
    fig.savefig(FIGS / f"identification_{name}.png", dpi=120)
    log(f"wrote docs/figures/identification_{name}.png")


def main() -> None:
    FIGS.mkdir(parents=True, exist_ok=True)
    log("recording ...")
    recording = rig_recording()
    dwells = process_recording(recording)
    log("fit from Table 1, with profiles ...")
    fit = identify(
        dwells,
        rj.Params(),
        FREE,
        profile_points=5,
        model="lateral",
        contact=FIT_CONTACT,
    )
    log("design ...")
    plan = design(
        np.linspace(60.0, 160.0, 21), 3, prior=fit, model="lateral", contact=FIT_CONTACT
    )
    log("speeds that never touch ...")
    far = {"delta": 0.97e-3}
    untouched = identify(
        rig_recording(TRUTH.replace(**far)),
        rj.Params(**far),
        FREE,
        model="lateral",
        contact=FIT_CONTACT,
    )

    fig = Figure(figsize=(8, 3.2), layout="constrained")
    draw.probe_traces(fig.add_subplot(), recording, segment=2)
    save(fig, "probes")

    fig = Figure(figsize=(11, 6.5), layout="constrained")
    for i, (dwell, model) in enumerate(zip(dwells, fit.model_orbits, strict=True)):
        ax = draw.dwell_orbits(fig.add_subplot(2, 3, i + 1), dwell, model)
        if i == 0:
            ax.legend(loc="lower left", fontsize="small")
    save(fig, "orbits")

    fig = Figure(figsize=(8, 3.5), layout="constrained")
    draw.fitted_orbit(fig.add_subplot(), dwells[2], fit.model_orbits[2])
    save(fig, "fit")

    fig = Figure(figsize=(12, 2.8), layout="constrained")
    for i, name in enumerate(fit.free):
        ax = fig.add_subplot(1, len(fit.free), i + 1)
        draw.profile(ax, fit.profiles[name], fit.values[i], fit.stderr[name])
    save(fig, "profiles")

    fig = Figure(figsize=(7, 3.5), layout="constrained")
    draw.design_gains(fig.add_subplot(), plan)
    save(fig, "design")

    numbers = dict(
        truth=EXPECTED,
        estimates=fit.estimates,
        stderr=fit.stderr,
        z={n: (fit.estimates[n] - EXPECTED[n]) / fit.stderr[n] for n in fit.free},
        correlation=fit.correlation.round(3).tolist(),
        sigma=fit.sigma,
        iterations=fit.iterations,
        seconds=fit.seconds,
        periods=list(fit.period),
        speeds_hz=fit.speeds_hz.tolist(),
        scatter_m=fit.protocol["scatter_m"],
        design=plan.to_dict(),
        untouched_warnings=list(untouched.warnings),
    )
    path = ROOT / "docs" / "identification_numbers.json"
    path.write_text(json.dumps(numbers, indent=2) + "\n")
    log(f"wrote {path.relative_to(ROOT)}")
    print(json.dumps({k: numbers[k] for k in ("estimates", "stderr", "z")}, indent=2))


if __name__ == "__main__":
    main()
