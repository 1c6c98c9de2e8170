"""The numbers and figures of docs/attractors.md.

Run from the repository root:

    .venv/bin/python docs/attractors_study.py            # everything
    .venv/bin/python docs/attractors_study.py --part basins

Writes docs/attractors_numbers.json (merged part by part, so parts can be
rerun alone) and docs/figures/attractors_*.png. Each number in the page
names its key here as `[key]`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import rubjax as rj
from rubjax._attractors.basins import basins
from rubjax._attractors.continuation import continuation
from rubjax._attractors.plot import basins as plot_basins
from rubjax._attractors.plot import branches as plot_branches
from rubjax._attractors.shooting import periodic_orbit

HERE = Path(__file__).parent
OUT = HERE / "attractors_numbers.json"
FIG = HERE / "figures"
P = rj.Params()
T0 = time.perf_counter()


def log(msg: str) -> None:
    print(f"[{time.perf_counter() - T0:7.1f} s] {msg}", flush=True)


def r(v, sig=6):
    if isinstance(v, dict):
        return {k: r(x, sig) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [r(x, sig) for x in v]
    if isinstance(v, np.ndarray):
        return r(v.tolist(), sig)
    if isinstance(v, float | np.floating):
        return float(f"{float(v):.{sig}g}") if np.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def merge(part: str, numbers: dict) -> None:
    old = json.loads(OUT.read_text()) if OUT.exists() else {}
    old[part] = r(numbers)
    OUT.write_text(json.dumps(old, indent=1, sort_keys=True) + "\n")


def branch_summary(res) -> dict:
    out = {"bifurcations": res.bifurcations(), "branches": []}
    for b in range(res.n_branches):
        d = res.select(b)
        st = d["stability"] == 1
        v = d["values"]
        out["branches"].append(
            {
                "branch": b,
                "period": int(d["period"][0]),
                "range": [float(v.min()), float(v.max())],
                "points": int(v.size),
                "stable_fraction": float(st.mean()),
                "max_modulus_range": [
                    float(np.abs(d["multipliers"]).max(axis=1).min()),
                    float(np.abs(d["multipliers"]).max(axis=1).max()),
                ],
                "y_range_m": [
                    float(np.nanmin(d["points"][..., 1])),
                    float(np.nanmax(d["points"][..., 1])),
                ],
                "stable_range": [float(v[st].min()), float(v[st].max())]
                if st.any()
                else None,
            }
        )
    out["test_function_jumps"] = res.meta["protocol"]["test_function_jumps"]
    out["ends"] = res.meta["protocol"].get("branch_ends")
    return out


def _bifs(res) -> list:
    return [(b["type"], round(b["param"], 4)) for b in res.bifurcations()]


def run_up(model, values, n_steps, param="s", s=2.5, start=None):
    import jax.numpy as jnp

    from rubjax._attractors.shooting import with_param

    u, ys = start, []
    for v in values:
        prm, sv = with_param(P, s, param, jnp.asarray(float(v)))
        sol = rj.simulate(
            prm,
            float(sv),
            model=model,
            n_rev=500,
            n_keep=60,
            steps_per_rev=n_steps,
            y0=u,
        )
        u = np.asarray(sol.state[-1])
        ys.append(np.asarray(sol.y))
    return np.asarray(values, float), np.array(ys)


# ---------------------------------------------------------------------------


def part_checks() -> dict:
    """The accuracy checks of the tests, with their numbers."""
    out = {}
    # smooth -> switched multipliers at s = 1.4 (lateral, period 1)
    sw = periodic_orbit(
        P, 1.4, contact="switched", n_warmup=300, record=False, model="lateral"
    )
    ref = np.sort_complex(sw.multipliers())
    conv = {}
    for w in (1e-7, 1e-8, 1e-9, 1e-10, 1e-11):
        po = periodic_orbit(
            P,
            1.4,
            contact=rj.Smooth(width=w),
            y0=sw.state,
            period=1,
            record=False,
            model="lateral",
        )
        conv[f"{w:g}"] = float(np.max(np.abs(np.sort_complex(po.multipliers()) - ref)))
    out["smooth_to_switched_s1.4"] = {
        "switched_moduli": np.abs(ref).tolist(),
        "max_multiplier_difference_by_width_m": conv,
    }
    log(f"smooth -> switched: {conv}")
    # Mathieu crossings at q = 1 against scipy
    from scipy.special import mathieu_a, mathieu_b

    from rubjax.examples import Mathieu, MathieuParams

    q = 1.0
    res = continuation(
        MathieuParams(a=-1.0, q=q),
        "a",
        -1.0,
        5.0,
        model=Mathieu(),
        steps_per_rev=400,
        switch=False,
    )
    want = sorted(
        [
            mathieu_a(0, q),
            mathieu_b(1, q),
            mathieu_a(1, q),
            mathieu_b(2, q),
            mathieu_a(2, q),
        ]
    )
    got = sorted(res.bif_param)
    out["mathieu_q1"] = {
        "types": [
            str(t) for _, t in sorted(zip(res.bif_param, res.bif_type, strict=True))
        ],
        "located_a": got,
        "scipy_a": want,
        "max_error": float(np.max(np.abs(np.array(got) - np.array(want)))),
    }
    log(f"Mathieu max error {out['mathieu_q1']['max_error']:.2e}")
    # the period-1 doubling near s = 1.46 with each contact law
    pd = {}
    for law in ("switched", "smooth"):
        res = continuation(
            P, "s", 1.40, 1.49, period=1, model="lateral", contact=law, switch=False
        )
        pd[law] = {
            "period_doublings": [
                float(p)
                for p, t in zip(res.bif_param, res.bif_type, strict=True)
                if t == "period-doubling"
            ],
            "test_function_jumps": res.meta["protocol"]["test_function_jumps"],
            "points": int(res.values.size),
        }
    out["period1_doubling_by_law"] = pd
    log(f"period-1 doubling by law: {pd}")
    return out


def part_basins() -> dict:
    out = {}
    for s in (1.4, 2.5):
        fig = Figure(figsize=(11, 4.6), layout="constrained")
        axes = fig.subplots(1, 2)
        for ax, model in zip(axes, ("lateral", "torsional"), strict=True):
            row = {}
            small = basins(P, s, grid=5, model=model)
            row["grid5_pm10um"] = small.table()
            big = basins(P, s, grid=25, model=model, reference=small)
            row["grid25_pm10um"] = big.table()
            n = 25 * 25
            row["grid25_sampling_error"] = [
                float(np.sqrt(f * (1 - f) / n)) for f in big.fractions
            ]
            out[f"s{s:g}_{model}"] = row
            plot_basins(big, ax=ax, title=f"{model}, s = {s:g}")
            log(
                f"basins s={s:g} {model}: 5x5 "
                f"{[(d['class'], d['fraction']) for d in small.table()]}, 25x25 "
                f"{[(d['class'], round(d['fraction'], 3)) for d in big.table()]}"
            )
        fig.savefig(FIG / f"attractors_basins_s{str(s).replace('.', 'p')}.png", dpi=130)
    return out


def _orbit_state(s, model, period):
    """A state on the period-k attractor at s, from the 5 x 5 basin grid."""
    b = basins(P, s, grid=5, model=model, floquet=False)
    i = int(np.flatnonzero(b.periods == period)[0])
    return b.points[i, period - 1]


def part_branches_s() -> dict:
    out = {}
    windows = {"1.2-1.8": (1.2, 1.8, 1.4, (1, 3)), "2.3-2.7": (2.3, 2.7, 2.5, (5, 2))}
    for name, (lo, hi, s_mid, periods) in windows.items():
        for model in ("lateral", "torsional"):
            runs = []
            for k in periods:
                u = _orbit_state(s_mid, model, k)
                for stop in (hi, lo):
                    res = continuation(
                        P,
                        "s",
                        s_mid,
                        stop,
                        period=k,
                        model=model,
                        orbit=u,
                        ds_max=0.05,
                        max_points=300,
                    )
                    runs.append((k, stop, res))
            n_steps = runs[0][2].meta["protocol"]["steps_per_rev"]
            vals = np.linspace(lo, hi, 61)
            brute = run_up(model, vals, n_steps)
            fig = Figure(figsize=(7.5, 4.8), layout="constrained")
            ax = fig.add_subplot()
            for j, run in enumerate(runs):
                plot_branches(run[2], brute if j == 0 else None, ax=ax)
            ax.set_title(f"{model}: branches through s = {lo:g}-{hi:g}")
            fig.savefig(
                FIG / f"attractors_branches_{name.replace('.', 'p')}_{model}.png",
                dpi=130,
            )
            out[f"{name}_{model}"] = {
                f"period{k}_from_{s_mid:g}_to_{stop:g}": branch_summary(res)
                for k, stop, res in runs
            }
            log(
                f"branches {name} {model}: "
                + "; ".join(f"P{k}->{stop:g}: {_bifs(res)}" for k, stop, res in runs)
            )
    return out


def part_figure4() -> dict:
    out = {}
    fig = Figure(figsize=(7.5, 4.8), layout="constrained")
    ax = fig.add_subplot()
    first = True
    for k in (5, 2):
        u = _orbit_state(2.5, "torsional", k)
        for stop in (5.0, 0.1):
            res = continuation(
                P,
                "rts",
                1.0,
                stop,
                period=k,
                s=2.5,
                model="torsional",
                orbit=u,
                ds_max=1.0,  # the mean twist (scaled) dominates the arclength
                max_points=800,
            )
            out[f"period{k}_rts1_to_{stop:g}"] = branch_summary(res)
            if first:
                n_steps = res.meta["protocol"]["steps_per_rev"]
                vals = np.geomspace(0.1, 5.0, 25)
                brute = run_up("torsional", vals, n_steps, param="rts")
            plot_branches(res, brute if first else None, ax=ax)
            first = False
            log(f"figure 4 P{k} rts 1->{stop:g}: {res.bifurcations()}")
    ax.set_xscale("log")
    ax.set_title("torsional, s = 2.5: period-5 and period-2 branches against RTS")
    fig.savefig(FIG / "attractors_figure4_branches.png", dpi=130)
    return out


PARTS = {
    "checks": part_checks,
    "basins": part_basins,
    "branches_s": part_branches_s,
    "figure4": part_figure4,
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", choices=tuple(PARTS), action="append")
    args = ap.parse_args()
    FIG.mkdir(exist_ok=True)
    for name in args.part or PARTS:
        log(f"part {name}")
        merge(name, PARTS[name]())
    log(f"done -> {OUT}")


if __name__ == "__main__":
    main()
