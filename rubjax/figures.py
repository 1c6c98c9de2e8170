"""The paper's Figures 3 and 4: protocols, result files and plots.

* Figure 3: both models, drive speeds 4-410 Hz in 1 Hz steps (407 values of
  s), 500 revolutions from rest, the last 125 sampled once per revolution;
  orbits at s = 1.4, 2.5, 2.85, 3.85.
* Figure 4: torsional model at s = 2.5, RTS from 0.01 to 5.00 in steps of 0.01.

`reduced=True` thins the grids (for notebooks and tests); the protocol in the
metadata says which was run.
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from . import _io
from ._chaos.classify import classify
from ._methods import AdaptiveStep
from ._params import Params
from ._results import SweepResult
from ._solve import Solution, simulate
from ._sweep import Progress, sweep
from ._vector_field import make_model
from .plot import _params_note, bifurcation, orbit, orbit_legend_handles

__all__ = ["ORBIT_SPEEDS", "figure3", "figure3_speeds", "figure4", "figure4_rts"]

ORBIT_SPEEDS = (1.4, 2.5, 2.85, 3.85)

#: Figure 3's models, panel (a) then panel (b)
_MODELS = ("lateral", "torsional")
_PANELS = ("(a) without torsion", "(b) with torsion")


def _figure3_hz(reduced: bool) -> np.ndarray:
    """Figure 3's drive speeds, Hz (ints): 4..410 in 1 Hz steps (10 if reduced)."""
    return np.arange(4, 411, 10 if reduced else 1)


def figure3_speeds(params: Params, reduced: bool = False) -> np.ndarray:
    """Speed ratios of 4..410 Hz in 1 Hz steps (every 10th Hz if reduced)."""
    return np.asarray(params.speed_ratio(_figure3_hz(reduced).astype(float)))


def figure4_rts(reduced: bool = False) -> np.ndarray:
    """RTS from 0.01 to 5.00 in steps of 0.01 (of 0.1 if reduced)."""
    if reduced:
        return np.round(np.arange(0.1, 5.0001, 0.1), 10)
    return np.round(np.arange(1, 501) * 0.01, 10)


def figure3(
    out_dir,
    params: Params | None = None,
    *,
    reduced: bool = False,
    n_rev: int = 500,
    n_keep: int = 125,
    method=None,
    progress: bool = True,
    checkpoint=None,
    resume: bool = False,
    client=None,
    lyapunov: bool = False,
):
    """Run Figure 3 and write figure3.npz, figure3.png, figure3_classes.png and
    orbits.png to `out_dir`.

    Args:
        out_dir: the output folder (created; checked writable before computing).
        params: parameters (Table 1 by default).
        reduced: every 10th Hz instead of every Hz (a quick look).
        n_rev, n_keep: revolutions from rest, and kept (the paper: 500, 125).
        method: `AdaptiveStep()` (default; the orbit speeds ride along in the
            same compiled sweep), `FixedStep()` or `Classic()`.
        progress: progress lines on stderr.
        checkpoint, resume: a folder for finished chunks, and continue from it.
        client: run the chunks on a Dask cluster (see `rubjax.sweep`).
        lyapunov: also compute every point's largest Lyapunov exponent (about
            1.9x the CPU time) and classify by exponents and samples together;
            by default figure3_classes.png classifies from the Poincaré
            samples alone (period detection, then the 0-1 test for chaos).

    Returns:
        A dict with the two `SweepResult`s ("lateral", "torsional": (407,) or
        (41,) speeds) and "orbits": {(model, s): `Solution` with `orbit`}.
    """
    out = _io.check_output_dir(out_dir)
    params = Params() if params is None else params
    method = AdaptiveStep() if method is None else method
    s = figure3_speeds(params, reduced)
    lat, tor, orbits = _figure3_sweeps(
        params,
        s,
        method,
        checkpoint,
        n_rev=n_rev,
        n_keep=n_keep,
        progress=progress,
        resume=resume,
        client=client,
        lyapunov=lyapunov,
    )
    _save_figure3_npz(out / "figure3.npz", s, lat, tor, reduced)
    _io.save_figure(_figure3_panels(lat, tor, params), out / "figure3.png")
    _io.save_figure(
        _figure3_panels(lat, tor, params, lyapunov), out / "figure3_classes.png"
    )
    _missing_orbits(orbits, params, n_rev, n_keep, method, progress)
    _io.save_figure(_orbits_figure(orbits, params, n_rev, n_keep), out / "orbits.png")
    return {"lateral": lat, "torsional": tor, "orbits": orbits}


def _figure3_sweeps(params, s, method, checkpoint, *, n_rev, n_keep, **kw):
    """Both models' sweeps over `s`, and the orbits recorded on the way.

    On the adaptive engine the orbit speeds ride along in the same compiled
    sweep, their lanes recording the dense orbit: one program per model.
    Other methods record none (`_missing_orbits` runs them).

    Returns:
        `(lateral, torsional, orbits)`: the two `SweepResult`s over `s`, and
        {(model, s): `Solution`} of the orbits recorded.
    """
    ride_along = method.records_dense
    s_run = np.concatenate([s, ORBIT_SPEEDS]) if ride_along else s
    dense = range(len(s), len(s_run)) if ride_along else ()
    results, orbits = {}, {}
    progress = kw.pop("progress")
    for name in _MODELS:
        ck = None if checkpoint is None else Path(checkpoint) / f"figure3_{name}"
        # the count names the orbits riding along: "411 points" alone
        # disagrees with the 407 speeds that the help and figure3.npz give
        unit = f"points ({len(s)} speeds + {len(dense)} orbits)" if dense else "points"
        prog = Progress(len(s_run), f"{name} sweep", enabled=progress, unit=unit)
        res = sweep(
            params,
            {"s": s_run},
            model=name,
            n_rev=n_rev,
            n_keep=n_keep,
            method=method,
            checkpoint=ck,
            dense=dense,
            progress=prog,
            **kw,
        )
        results[name] = _take(res, slice(0, len(s)))
        if ride_along:
            for i, sv in zip(dense, ORBIT_SPEEDS, strict=True):
                orbits[(name, sv)] = _orbit_solution(res, i, n_rev, n_keep)
    return results["lateral"], results["torsional"], orbits


def _save_figure3_npz(path: Path, s, lat: SweepResult, tor: SweepResult, reduced):
    """figure3.npz: `s`, then x, y (and theta) and the status of both models."""
    meta = {
        **tor.meta,
        "figure": 3,
        "models": list(_MODELS),
        "reduced": reduced,
        "hz": _figure3_hz(reduced).tolist(),
    }
    meta.pop("model", None)
    runs = dict(zip(_MODELS, (lat, tor), strict=True))
    arrays = {"s": s}
    for comp in ("y", "x"):
        arrays.update({f"{comp}_{name}": r.component(comp) for name, r in runs.items()})
    arrays["theta_torsional"] = tor.theta
    arrays.update({f"status_{name}": r.status for name, r in runs.items()})
    _io.save_npz_safely(path, meta, **arrays)


def _figure3_panels(lat: SweepResult, tor: SweepResult, params, lyapunov=None):
    """Figure 3: the lateral (a) and torsional (b) diagrams, one above the other.

    With `lyapunov` None the samples are drawn in black; with True or False
    every speed is coloured by its class (`rubjax.classify`), from the
    Lyapunov exponents and the samples, or from the samples alone.
    """
    fig = Figure(figsize=(7.0, 7.0), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True, sharey=True)
    for ax, r, label in zip(axes, (lat, tor), _PANELS, strict=True):
        classes, title = None, label
        if lyapunov is not None:
            period = np.asarray(params.period(r.values))
            classes = classify(r.samples, r.lyapunov, period=period, status=r.status)
            title = f"{label}; classes from {_CLASSES_FROM[bool(lyapunov)]}"
        bifurcation(
            r.values,
            r.y,
            r.status,
            ax=ax,
            title=title,
            classes=classes,
            hz_per_s=float(params.Omega_s1) / (2 * np.pi),
        )
    axes[0].set_xlabel("")
    fig.suptitle(_samples_title(tor, params))
    return fig


def _samples_title(r: SweepResult, params, swept: tuple[str, ...] = ()) -> str:
    """What a diagram shows, and at which parameters: "Poincaré samples of y
    over the last 125 of 500 revolutions from rest (Table 1)"."""
    prot = r.meta["protocol"]
    return (
        f"Poincaré samples of $y$, last {prot['n_keep']} of {prot['n_rev']}"
        f" revolutions from rest ({_params_note(params, swept)})"
    )


#: what the classes figure's classes come from, with Lyapunov exponents or without
_CLASSES_FROM = {
    True: "Lyapunov exponents and samples",
    False: "samples (non-periodic: 0-1 test)",
}


def _orbits_figure(orbits, params, n_rev: int, n_keep: int) -> Figure:
    """The orbits at `ORBIT_SPEEDS` (columns): lateral above, torsional below.

    Each panel is equal-aspect (x and y both in µm) with the stator's surface
    r = R0 drawn and the Poincaré samples marked; one legend serves all.
    """
    fig = Figure(figsize=(12.0, 6.6), layout="constrained")
    axes = fig.subplots(2, len(ORBIT_SPEEDS))
    for j, sv in enumerate(ORBIT_SPEEDS):
        for i, name in enumerate(_MODELS):
            sol = orbits[(name, sv)]
            orbit(
                sol.orbit[:, 0],
                sol.orbit[:, 1],
                ax=axes[i, j],
                title=f"{_PANELS[i]}, s = {sv}",
                params=params,
                samples=(sol.x, sol.y),
                legend=False,
            )
    fig.legend(
        *orbit_legend_handles(axes[0, 0]),
        loc="outside lower center",
        ncols=3,
        fontsize="small",
    )
    fig.suptitle(
        f"Orbits over the last {n_keep} of {n_rev} revolutions from rest"
        f" ({_params_note(params)})"
    )
    return fig


def _take(res: SweepResult, index) -> SweepResult:
    """The points `index` of a 1-D sweep result, as a result of their own."""
    return dataclasses.replace(
        res,
        axes=(res.axes[0][index],),
        samples=res.samples[index],
        status=res.status[index],
        final=res.final[index],
        n_steps=res.n_steps[index],
        lyapunov=None if res.lyapunov is None else res.lyapunov[index],
        dense=None,
        revolutions=None if res.revolutions is None else res.revolutions[index],
        fields={k: v[index] for k, v in res.fields.items()},
    )


def _orbit_solution(res: SweepResult, i: int, n_rev: int, n_keep: int):
    """Point `i` of a sweep with its dense orbit, as a `Solution` (None if absent)."""
    if not res.dense or i not in res.dense:
        return None  # e.g. its chunk came from a checkpoint: rerun below
    T = float(2 * np.pi / res.meta["derived"]["Omega_s1"] / res.values[i])
    orbit = res.dense[i]
    k = np.arange(1, orbit.shape[0] + 1)
    return Solution(
        np.arange(n_rev - n_keep + 1, n_rev + 1) * T,
        res.samples[i],
        np.int32(res.status[i]),
        (n_rev - n_keep) * T + k * (T * n_keep / orbit.shape[0]),
        orbit,
        state_names=res.state_names,
    )


def _missing_orbits(orbits, params, n_rev, n_keep, method, progress) -> None:
    """Run the orbits the sweep did not record (other methods, resumed chunks).

    They are independent and mostly compile time, which overlaps well on two
    threads (measured in benchmarks/results/designs.md).
    """
    cases = [
        (name, sv)
        for sv in ORBIT_SPEEDS
        for name in _MODELS
        if orbits.get((name, sv)) is None
    ]
    if not cases:
        return

    def run(case):
        name, sv = case
        return simulate(
            params,
            sv,
            model=make_model(name),
            n_rev=n_rev,
            n_keep=n_keep,
            method=method,
            dense=True,
        )

    prog = Progress(len(cases), label="figure 3 orbits", enabled=progress)
    prog.total_work = float(len(cases))
    with ThreadPoolExecutor(max_workers=min(len(cases), os.cpu_count() or 1)) as pool:
        futures = {pool.submit(run, case): case for case in cases}
        for done, future in enumerate(as_completed(futures), start=1):
            orbits[futures[future]] = future.result()
            prog.update(done, done, final=done == len(cases))


def figure4(
    out_dir,
    params: Params | None = None,
    *,
    reduced: bool = False,
    s: float = 2.5,
    n_rev: int = 500,
    n_keep: int = 125,
    method=None,
    progress: bool = True,
    checkpoint=None,
    resume: bool = False,
    client=None,
):
    """Run Figure 4 and write figure4.npz and figure4.png to `out_dir`.

    Torsional model at `s`, RTS 0.01..5.00 in steps of 0.01 (0.1 if
    `reduced`), 500 revolutions from rest, 125 kept; the other arguments as
    in `figure3`. Returns the `SweepResult` ((500,) or (50,) RTS values).
    """
    out = _io.check_output_dir(out_dir)
    params = Params() if params is None else params
    rts = figure4_rts(reduced)
    ck = None if checkpoint is None else Path(checkpoint) / "figure4"
    r = sweep(
        params,
        {"rts": rts},
        s=s,
        model="torsional",
        n_rev=n_rev,
        n_keep=n_keep,
        method=method,
        progress=progress,
        checkpoint=ck,
        resume=resume,
        client=client,
    )
    meta = {**r.meta, "figure": 4, "reduced": reduced}
    _io.save_npz_safely(
        out / "figure4.npz", meta, rts=rts, y=r.y, x=r.x, theta=r.theta, status=r.status
    )
    fig = Figure(figsize=(7.0, 4.5), layout="constrained")
    ax = fig.subplots()
    bifurcation(
        rts, r.y, r.status, ax=ax, xlabel="rts", title=f"torsional model, s = {s:g}"
    )
    fig.suptitle(_samples_title(r, params, swept=("rts",)))
    _io.save_figure(fig, out / "figure4.png")
    return r
