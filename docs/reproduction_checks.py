"""Every number quoted in docs/reproduction.md, recomputed.

Run from the repository root:

    .venv/bin/python docs/reproduction_checks.py

It reads the full-protocol results in out/ (running `rubjax figures --out out/`
first if they are missing), runs the extra checks (torsion coupling, the
torsional-stiffness convention, sampling phase, solver accuracy, run-up and
coast-down sweeps, transient length, the consistent sign variant), writes
docs/reproduction_numbers.json (updated after each section) and the extra
figures in docs/figures/, and prints progress. It takes several minutes on
two CPU cores.

Counting rule used throughout: the number of distinct Poincaré values of a
run is the number of groups left after merging sorted samples that lie
within 1e-3 of the response amplitude max(ptp(y), max|y|) of each other.
A run is called periodic when it has at most 10 distinct values.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

# Spread sweeps over the CPU cores, as the `rubjax` command does; this must be
# set before JAX starts.
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "")
        + f" --xla_force_host_platform_device_count={os.cpu_count() or 1}"
    ).strip()

import jax
import numpy as np

import rubjax as rj
from rubjax.figures import figure4_rts

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out"
DOCS = ROOT / "docs"
FIGS = DOCS / "figures"
JSON_PATH = DOCS / "reproduction_numbers.json"
REL = 1e-3  # merging tolerance, relative to the amplitude
PERIODIC_MAX = 10  # at most this many distinct values: "periodic"

T0 = time.perf_counter()
NUMBERS: dict = {}


def log(msg: str) -> None:
    print(f"[{time.perf_counter() - T0:7.1f} s] {msg}", flush=True)


def save() -> None:
    JSON_PATH.write_text(json.dumps(NUMBERS, indent=1, default=_jsonable) + "\n")


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(type(v))


def r3(v, sig: int = 3):
    """Round a float (or list) to `sig` significant digits for the JSON."""
    if isinstance(v, list | tuple | np.ndarray):
        return [r3(x, sig) for x in v]
    v = float(v)
    return float(f"{v:.{sig}g}") if np.isfinite(v) else None


# ---------------------------------------------------------------------------
# measures


def amplitude(y) -> float:
    y = np.asarray(y)
    return float(max(np.ptp(y), np.max(np.abs(y))))


def distinct(y, amp: float | None = None) -> int:
    v = np.sort(np.asarray(y).ravel())
    if not np.all(np.isfinite(v)):
        return 0
    amp = amplitude(v) if amp is None else amp
    return int(1 + np.sum(np.diff(v) > REL * max(amp, 1e-300)))


def counts(Y) -> np.ndarray:
    return np.array([distinct(y) for y in Y])


def hausdorff(a, b) -> float:
    """Hausdorff distance between two 1-D sample sets."""
    d = np.abs(np.asarray(a)[:, None] - np.asarray(b)[None, :])
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def rel_set_diff(a, b) -> float:
    return hausdorff(a, b) / max(amplitude(a), 1e-300)


def nearest(grid, value) -> int:
    return int(np.argmin(np.abs(np.asarray(grid) - value)))


P = rj.Params()


# ---------------------------------------------------------------------------
# 0. the full-protocol files


def load_outputs():
    if not (OUT / "figure3.npz").exists() or not (OUT / "figure4.npz").exists():
        log("out/ has no figure files: running `rubjax figures --out out/`")
        exe = Path(sys.executable).with_name("rubjax")
        subprocess.run([str(exe), "figures", "--out", str(OUT)], check=True)
    f3 = dict(np.load(OUT / "figure3.npz", allow_pickle=False))
    f4 = dict(np.load(OUT / "figure4.npz", allow_pickle=False))
    FIGS.mkdir(parents=True, exist_ok=True)
    for name in ("figure3.png", "orbits.png", "figure4.png"):
        shutil.copyfile(OUT / name, FIGS / name)
    return f3, f4


# ---------------------------------------------------------------------------
# 1. Figure 3 statements


def figure3_statements(f3):
    s = f3["s"]
    yl, yt = f3["y_lateral"], f3["y_torsional"]
    nl, nt = counts(yl), counts(yt)
    out = {
        "n_points": len(s),
        "failed_lateral": int(np.sum(f3["status_lateral"] != 0)),
        "failed_torsional": int(np.sum(f3["status_torsional"] != 0)),
    }

    def window(lo, hi):
        m = (s > lo) & (s < hi)
        sc_l, sc_t = nl[m] > PERIODIC_MAX, nt[m] > PERIODIC_MAX
        ptp_l = np.ptp(yl[m], axis=1)
        ptp_t = np.ptp(yt[m], axis=1)
        return {
            "points": int(m.sum()),
            "scattered_lateral": int(sc_l.sum()),
            "scattered_torsional": int(sc_t.sum()),
            "scattered_either": int((sc_l | sc_t).sum()),
            "scattered_both": int((sc_l & sc_t).sum()),
            "max_count_lateral": int(nl[m].max()),
            "max_count_torsional": int(nt[m].max()),
            "mean_ptp_scattered_lateral_m": r3(ptp_l[sc_l].mean() if sc_l.any() else 0),
            "mean_ptp_scattered_torsional_m": r3(
                ptp_t[sc_t].mean() if sc_t.any() else 0
            ),
            "y_range_lateral_m": r3([yl[m].min(), yl[m].max()]),
            "y_range_torsional_m": r3([yt[m].min(), yt[m].max()]),
            "s_scattered_lateral": r3(s[m][sc_l], 4),
            "s_scattered_torsional": r3(s[m][sc_t], 4),
        }

    out["st1_below_1"] = window(0.0, 1.0)
    out["st3_1_to_2"] = window(1.0, 2.0)
    # (2) the grid points either side of s = 1 (102 and 103 Hz) and around it
    near1 = {}
    for i in np.where(np.abs(s - 1.0) < 0.06)[0]:
        near1[f"{s[i]:.4f}"] = {
            "lateral": int(nl[i]),
            "torsional": int(nt[i]),
            "y_lateral_m": r3([yl[i].min(), yl[i].max()]),
            "y_torsional_m": r3([yt[i].min(), yt[i].max()]),
        }
    out["st2_near_1"] = near1
    # (3) the windows around the paper's minor peaks
    peaks = {}
    for c in (1.4, 1.6, 1.7):
        m = np.abs(s - c) <= 0.05
        peaks[str(c)] = {
            "counts_lateral": nl[m].tolist(),
            "counts_torsional": nt[m].tolist(),
            "s": r3(s[m], 4),
            "max_y_lateral_m": r3(yl[m].max()),
            "max_y_torsional_m": r3(yt[m].max()),
        }
    out["st3_peaks"] = peaks
    # (4) and (5): s = 2.5 and the cluster near 2.6
    for key, lo, hi in (("st4_2p5", 2.45, 2.55), ("st5_2p6", 2.55, 2.66)):
        m = (s >= lo) & (s <= hi)
        out[key] = {
            "s": r3(s[m], 4),
            "counts_lateral": nl[m].tolist(),
            "counts_torsional": nt[m].tolist(),
            "max_y_lateral_m": r3(yl[m].max(axis=1)),
            "max_y_torsional_m": r3(yt[m].max(axis=1)),
        }
    # whole-grid comparison of the two models
    per = (nl <= PERIODIC_MAX) & (nt <= PERIODIC_MAX)
    amp = np.array([amplitude(y) for y in yl])
    d = np.abs(yl - yt).max(axis=1) / amp
    dset = np.array([rel_set_diff(a, b) for a, b in zip(yl, yt, strict=True)])
    out["whole_grid"] = {
        "periodic_both": int(per.sum()),
        "nonperiodic_either": int((~per).sum()),
        "same_count": int(np.sum(nl == nt)),
        "same_count_periodic": int(np.sum((nl == nt) & per)),
        "max_rel_diff_periodic": r3(d[per].max()),
        "median_rel_diff_periodic": r3(np.median(d[per])),
        "s_of_max_rel_diff_periodic": r3(s[per][np.argmax(d[per])], 4),
        "max_rel_diff_nonperiodic": r3(d[~per].max()),
        "median_rel_diff_nonperiodic": r3(np.median(d[~per])),
        "max_rel_setdiff_periodic": r3(dset[per].max()),
        "median_rel_setdiff_nonperiodic": r3(np.median(dset[~per])),
        "points_periodic_rel_diff_above_1e-3": r3(s[per & (d > 1e-3)], 4),
        "counts_differ_at": [
            {"s": r3(s[i], 4), "lateral": int(nl[i]), "torsional": int(nt[i])}
            for i in np.where(
                (nl != nt) & ((nl <= PERIODIC_MAX) | (nt <= PERIODIC_MAX))
            )[0]
        ],
        "max_abs_theta_samples_rad": r3(np.abs(f3["theta_torsional"]).max()),
        "periodic_setdiff_above_1e-3": [
            {
                "s": r3(s[i], 4),
                "lateral": int(nl[i]),
                "torsional": int(nt[i]),
                "rel_setdiff": r3(dset[i]),
            }
            for i in np.where(per & (dset > 1e-3))[0]
        ],
    }
    return out, nl, nt, dset, per


# ---------------------------------------------------------------------------
# orbits (statement 6) and coupling sizes (check a)


def orbit_stats():
    out = {}
    c_lat = {}
    for sv in rj.figures.ORBIT_SPEEDS:
        row = {}
        n = rj.fixed_step_count(P, sv)
        sols = {
            m: rj.simulate(P, sv, model=m, dense=True) for m in ("lateral", "torsional")
        }
        ya = np.asarray(sols["lateral"].y)
        amp = amplitude(ya)
        for m, sol in sols.items():
            orb = np.asarray(sol.orbit)
            xy = orb[:, :2]
            a = amplitude(xy[:, 1])
            rep = []
            for per in range(1, 11):
                k = per * n
                rep.append(float(np.abs(xy[k:] - xy[:-k]).max() / a))
            best = int(np.argmin(rep)) + 1
            first = next((p + 1 for p, e in enumerate(rep) if e < 1e-3), None)
            row[m] = {
                "distinct_y": distinct(sol.y),
                "ptp_x_m": r3(np.ptp(xy[:, 0])),
                "ptp_y_m": r3(np.ptp(xy[:, 1])),
                "aspect_ptp_x_over_ptp_y": r3(np.ptp(xy[:, 0]) / np.ptp(xy[:, 1])),
                "period_revs": first,
                "repeat_error_at_period": r3(rep[(first or best) - 1]),
                "min_repeat_error_1_to_10": r3(min(rep)),
            }
        lo, to = np.asarray(sols["lateral"].orbit), np.asarray(sols["torsional"].orbit)
        row["orbit_xy_rel_diff"] = r3(np.abs(lo[:, :2] - to[:, :2]).max() / amp)
        row["poincare_rel_diff"] = r3(
            np.abs(ya - np.asarray(sols["torsional"].y)).max() / amp
        )
        row["width_ratio_torsional_over_lateral_y"] = r3(
            np.ptp(to[:, 1]) / np.ptp(lo[:, 1]), 6
        )
        row["width_ratio_torsional_over_lateral_x"] = r3(
            np.ptp(to[:, 0]) / np.ptp(lo[:, 0]), 6
        )
        # coupling sizes along the torsional orbit
        c = P.coefficients(sv)
        model = rj.Torsional()
        tt = np.asarray(sols["torsional"].orbit_t)
        du = jax.vmap(lambda t, u, model=model, c=c: model(t, u, c))(
            tt % float(P.period(sv)), to
        )
        phi_dd = np.asarray(du[:, 5])
        pen = np.hypot(to[:, 0], to[:, 1] - float(P.delta)) - float(P.R0)
        Fc = (float(P.K2) - float(P.K1)) * np.maximum(pen, 0)
        Om = float(P.drive_speed(sv))
        row["coupling"] = {
            "Omega_rad_s": r3(Om, 5),
            "max_abs_theta_rad": r3(np.abs(to[:, 4]).max()),
            "max_abs_omega_rad_s": r3(np.abs(to[:, 5]).max()),
            "omega_over_Omega": r3(np.abs(to[:, 5]).max() / Om),
            "max_abs_phi_dd_rad_s2": r3(np.abs(phi_dd).max()),
            "phi_dd_over_Omega2": r3(np.abs(phi_dd).max() / Om**2),
            "max_Fc_N": r3(Fc.max()),
            "static_twist_a_mu_Fcmax_over_Kt_rad": r3(
                float(P.a) * float(P.mu) * Fc.max() / float(P.Kt)
            ),
            "contact_fraction_of_time": r3(np.mean(pen > 0)),
        }
        out[str(sv)] = row
        c_lat[sv] = sols
        log(
            f"orbits s = {sv}: {row['lateral']['distinct_y']} / "
            f"{row['torsional']['distinct_y']} distinct, diff "
            f"{row['orbit_xy_rel_diff']}"
        )
    return out, c_lat


# ---------------------------------------------------------------------------
# Figure 4 statements and the torsional-stiffness checks (check b)


def figure4_statements(f4, y_lat_25):
    rts, y = f4["rts"], f4["y"]
    n = counts(y)
    amp = amplitude(y_lat_25)
    d = np.abs(y - y_lat_25[None, :]).max(axis=1) / amp
    out = {
        "failed": int(np.sum(f4["status"] != 0)),
        "count_histogram": {
            str(k): int(v)
            for k, v in zip(*np.unique(n, return_counts=True), strict=True)
        },
        "count_lateral_s2p5": distinct(y_lat_25),
        "y_values_lateral_s2p5_m": r3(np.unique(np.round(y_lat_25, 9))),
        "y_range_m": r3([y.min(), y.max()]),
        "rts_below_0p3": {
            "counts": sorted(set(n[rts < 0.3].tolist())),
            "max_rel_diff_to_lateral": r3(d[rts < 0.3].max()),
        },
        "rts_above_3": {
            "counts": sorted(set(n[rts > 3].tolist())),
            "n_with_2_values": int(np.sum(n[rts > 3] == 2)),
        },
        "max_rel_diff_to_lateral": r3(d.max()),
        "rts_of_max_rel_diff": r3(rts[np.argmax(d)], 3),
        "samples_within_0p3um_of_1p6um": int(np.sum(np.abs(y - 1.6e-6) < 0.3e-6)),
        "samples_within_0p3um_of_3p6um": int(np.sum(np.abs(y - 3.6e-6) < 0.3e-6)),
        "counts_at": {f"{v:g}": int(n[nearest(rts, v)]) for v in (0.66, 0.94, 1.19)},
    }
    return out, d


def rts_scan():
    """Torsional model at s = 2.5 over a wide RTS grid, against the lateral model."""
    s = 2.5
    lat = rj.simulate(P, s, model="lateral")
    y_lat = np.asarray(lat.y)
    amp = amplitude(y_lat)
    Om = float(P.drive_speed(s))
    wt1 = float(P.omega_t)  # torsional natural frequency at RTS = 1
    out = {
        "Omega_rad_s": r3(Om, 5),
        "omega_t_rts1_rad_s": r3(wt1, 5),
        "Kt_rts1_N_m_rad": r3(float(P.Kt), 5),
    }
    period = distinct(y_lat)
    out["lateral_period"] = period
    # torsional resonance with the k-th harmonic of Omega/period
    pred = [(k * Om / period / wt1) ** 2 for k in range(1, 7)]
    out["predicted_resonance_rts"] = r3(pred)

    grid = np.round(np.arange(1, 1001) * 0.02, 10)  # 0.02 .. 20
    res = rj.sweep(P, {"rts": grid}, s=s, model="torsional", progress=False)
    n = counts(res.y)
    d = np.abs(res.y - y_lat[None, :]).max(axis=1) / amp
    peaks = []
    for k, r in enumerate(pred, start=1):
        m = np.abs(grid - r) < 0.25 * r
        if not m.any():
            continue
        i = np.where(m)[0][np.argmax(d[m])]
        far = (np.abs(grid - r) > 0.3 * r) & (np.abs(grid - r) < 0.6 * r)
        peaks.append(
            {
                "k": k,
                "predicted_rts": r3(r),
                "rts_of_peak": r3(grid[i]),
                "peak_rel_diff": r3(d[i]),
                "background_rel_diff": r3(np.median(d[far])) if far.any() else None,
                "count_at_peak": int(n[i]),
            }
        )
    out["fine_grid"] = {
        "rts": [0.02, 20.0, 1000],
        "counts": sorted(set(n.tolist())),
        "max_rel_diff": r3(d.max()),
        "median_rel_diff": r3(np.median(d)),
        "peaks": peaks,
        "count_at_rts20": int(n[nearest(grid, 20.0)]),
        "rel_diff_at_rts20": r3(d[nearest(grid, 20.0)]),
    }
    log(f"rts fine grid: counts {sorted(set(n.tolist()))}, max diff {d.max():.2e}")

    # very soft shafts
    low = np.array([1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3])
    rl = rj.sweep(P, {"rts": low}, s=s, model="torsional", progress=False)
    out["low_rts"] = {
        "rts": low.tolist(),
        "counts": counts(rl.y).tolist(),
        "rel_diff_to_lateral": r3(np.abs(rl.y - y_lat[None]).max(axis=1) / amp),
        "rel_setdiff_to_lateral": r3([rel_set_diff(y_lat, yy) for yy in rl.y]),
        "y_range_m": [r3([yy.min(), yy.max()]) for yy in rl.y],
        "max_abs_theta_rad": r3(np.abs(rl.theta).max(axis=1)),
        "status": rl.status.tolist(),
    }
    log(f"low rts: counts {counts(rl.y).tolist()}")

    # kt_length = "half": Kt doubles, so RTS r there is RTS 2r here
    ph = P.replace(kt_length="half")
    rh = rj.sweep(
        ph, {"rts": figure4_rts(reduced=True)}, s=s, model="torsional", progress=False
    )
    rd = rj.sweep(
        P,
        {"rts": 2 * figure4_rts(reduced=True)},
        s=s,
        model="torsional",
        progress=False,
    )
    nh = counts(rh.y)
    out["kt_half"] = {
        "Kt_ref_half_N_m_rad": r3(float(ph.Kt), 5),
        "counts": sorted(set(nh.tolist())),
        "max_rel_diff_to_lateral": r3(
            (np.abs(rh.y - y_lat[None]).max(axis=1) / amp).max()
        ),
        "max_abs_diff_to_shaft_at_2rts_m": float(np.abs(rh.y - rd.y).max()),
    }
    return out, grid, d, n, low, rl


# ---------------------------------------------------------------------------
# check c: sampling phase


def sampling_phase(speeds):
    out = {}
    for sv in speeds:
        row = {}
        for m in ("lateral", "torsional"):
            sol = rj.simulate(P, sv, model=m, dense=True)
            n = rj.fixed_step_count(P, sv)
            orb = np.asarray(sol.orbit)
            y_half = orb[n // 2 - 1 :: n, 1]  # t = (m + 1/2) T
            y_end = orb[n - 1 :: n, 1]  # t = m T, same as sol.y
            assert np.array_equal(y_end, np.asarray(sol.y))
            row[m] = {
                "at_mT": distinct(sol.y),
                "at_m_plus_half_T": distinct(y_half),
                "y_range_mT_m": r3([y_end.min(), y_end.max()]),
                "y_range_half_m": r3([y_half.min(), y_half.max()]),
            }
        out[f"{sv:g}"] = row
        log(f"phase s = {sv:g}: {row}")
    return out


# ---------------------------------------------------------------------------
# check d: solver accuracy


def solver_accuracy(speeds):
    methods = {
        "fixed48": rj.FixedStep(),
        "fixed96": rj.FixedStep(steps_per_period=96),
        "fixed192": rj.FixedStep(steps_per_period=192),
        "adaptive1e-10": rj.Reference(rtol=1e-10, atol=1e-10),
    }
    out = {}
    for sv in speeds:
        row = {}
        for m in ("lateral", "torsional"):
            ref = None
            cell = {}
            for name, meth in methods.items():
                t = time.perf_counter()
                sol = rj.simulate(P, sv, model=m, method=meth)
                y = np.asarray(sol.y)
                if ref is None:
                    ref = y
                cell[name] = {
                    "distinct": distinct(y),
                    "y_min_m": r3(y.min(), 4),
                    "y_max_m": r3(y.max(), 4),
                    "rel_diff_to_fixed48": r3(np.abs(y - ref).max() / amplitude(ref)),
                    "rel_setdiff_to_fixed48": r3(rel_set_diff(ref, y)),
                    "status": int(sol.status),
                    "seconds": r3(time.perf_counter() - t, 2),
                }
            row[m] = cell
        out[f"{sv:g}"] = row
        log(
            f"solver s = {sv:g}: "
            + ", ".join(
                f"{m}: " + "/".join(str(row[m][k]["distinct"]) for k in methods)
                for m in row
            )
        )
    return out


# ---------------------------------------------------------------------------
# check e: run-up / coast-down against fresh starts


def continuation(f3, windows):
    s = f3["s"]
    out = {}
    for lo, hi in windows:
        m = (s >= lo) & (s <= hi)
        grid = s[m]
        key = f"{lo:g}-{hi:g}"
        out[key] = {"points": int(m.sum())}
        for model in ("lateral", "torsional"):
            indep = f3[f"y_{model}"][m]
            res = {
                d: rj.sweep(
                    P,
                    {"s": grid},
                    model=model,
                    mode="continuation",
                    direction=d,
                    progress=False,
                ).y
                for d in ("up", "down")
            }
            n_i = counts(indep)
            n_u, n_d = counts(res["up"]), counts(res["down"])
            per = lambda n: n <= PERIODIC_MAX  # noqa: E731
            diff = {}
            for a, b, A, B in (
                ("indep", "up", indep, res["up"]),
                ("indep", "down", indep, res["down"]),
                ("up", "down", res["up"], res["down"]),
            ):
                na, nb = counts(A), counts(B)
                both_per = per(na) & per(nb)
                dset = np.array([rel_set_diff(x, y) for x, y in zip(A, B, strict=True)])
                moved = both_per & (dset > 1e-2)
                diff[f"{a}_vs_{b}"] = {
                    "periodic_both_but_different_attractor_s": r3(grid[moved], 4),
                    "periodic_vs_nonperiodic_s": r3(grid[per(na) != per(nb)], 4),
                }
            out[key][model] = {
                "periodic_points": {
                    "indep": int(per(n_i).sum()),
                    "up": int(per(n_u).sum()),
                    "down": int(per(n_d).sum()),
                },
                "counts": {
                    "indep": n_i.tolist(),
                    "up": n_u.tolist(),
                    "down": n_d.tolist(),
                },
                **diff,
            }
            log(
                f"continuation {key} {model}: periodic indep/up/down = "
                f"{per(n_i).sum()}/{per(n_u).sum()}/{per(n_d).sum()} of {m.sum()}"
            )
        out[key]["s"] = r3(grid, 4)
    return out


# ---------------------------------------------------------------------------
# coexisting attractors: which one a start from rest picks


def attractors():
    out = {}
    g = np.linspace(-1e-5, 1e-5, 5)
    X, Y = np.meshgrid(g, g)
    basins = {}
    first_start = {}  # (s, model) -> {count: first start that reaches it}
    for sv in (1.0, 1.4, 2.5):
        row = {}
        for m, ns in (("lateral", 4), ("torsional", 6)):
            U = np.zeros((25, ns))
            U[:, 0], U[:, 1] = X.ravel(), Y.ravel()
            ys = jax.vmap(lambda u, m=m, sv=sv: rj.simulate(P, sv, model=m, y0=u).y)(U)
            c = [distinct(y) for y in np.asarray(ys)]
            first_start[(sv, m)] = {k: U[c.index(k)] for k in set(c)}
            row[m] = {
                str(k): int(v)
                for k, v in zip(*np.unique(c, return_counts=True), strict=True)
            }
        basins[f"{sv:g}"] = row
        log(f"basins s = {sv:g}: {row}")
    out["basins_5x5_x0_y0_pm10um"] = basins

    # the period-3 orbit at s = 1.4 (the first basin-grid start that reaches it) and the
    # period-2 orbit at s = 2.5 (start from the final state at s = 2.47)
    u_p2 = np.asarray(rj.simulate(P, 2.47, model="lateral").state[-1])
    u_p3 = first_start[(1.4, "torsional")][3]
    out["period3_start_s1p4_x0_y0_m"] = r3(u_p3[:2])
    starts = {
        1.4: {"rest": np.zeros(6), "other": u_p3},
        2.5: {"rest": np.zeros(6), "other": np.r_[u_p2, 0, 0]},
    }
    orbits = {}
    for sv, st in starts.items():
        row = {}
        for key, u0 in st.items():
            for m in ("lateral", "torsional"):
                sol = rj.simulate(
                    P, sv, model=m, dense=True, y0=u0[: 4 if m == "lateral" else 6]
                )
                xy = np.asarray(sol.orbit)[:, :2]
                row[f"{key}_{m}"] = {
                    "distinct_y": distinct(sol.y),
                    "y_values_m": r3(np.unique(np.round(np.asarray(sol.y), 9))[:6]),
                    "ptp_x_m": r3(np.ptp(xy[:, 0])),
                    "ptp_y_m": r3(np.ptp(xy[:, 1])),
                    "aspect_ptp_x_over_ptp_y": r3(np.ptp(xy[:, 0]) / np.ptp(xy[:, 1])),
                    "x_asymmetry_(max+min)/ptp": r3(
                        (xy[:, 0].max() + xy[:, 0].min()) / np.ptp(xy[:, 0])
                    ),
                }
                orbits[(sv, key, m)] = xy
        out[f"orbits_{sv:g}"] = row
        log(
            f"coexisting orbits s = {sv:g}: "
            + ", ".join(f"{k}: {v['distinct_y']}" for k, v in row.items())
        )

    # Figure 4 on the period-2 branch: every RTS started from that state
    u25 = np.asarray(rj.simulate(P, 2.5, model="lateral", y0=u_p2).state[-1])
    y_lat2 = np.asarray(rj.simulate(P, 2.5, model="lateral", y0=u25).y)
    N = rj.fixed_step_count(P, 2.5)
    grid = np.r_[figure4_rts(reduced=True), 20.0]
    ys = np.array(
        [
            np.asarray(
                rj.simulate(
                    P.replace(rts=r),
                    2.5,
                    model="torsional",
                    y0=np.r_[u25, 0, 0],
                    steps_per_rev=N,
                ).y
            )
            for r in grid
        ]
    )
    n = counts(ys)
    out["figure4_period2_branch"] = {
        "rts": [float(grid[0]), 5.0, 0.1, "and 20"],
        "counts": sorted(set(n.tolist())),
        "y_values_m": r3([ys.min(), ys.max()]),
        "lateral_y_values_m": r3(np.unique(np.round(y_lat2, 9))),
        "max_rel_diff_to_lateral": r3(
            (np.abs(ys - y_lat2[None]).max(axis=1) / amplitude(y_lat2)).max()
        ),
    }
    log(f"period-2 branch over RTS: counts {sorted(set(n.tolist()))}")
    return out, orbits


# ---------------------------------------------------------------------------
# check f: transient length


def transients(f3, speeds):
    s = f3["s"]
    idx = sorted({nearest(s, v) for v in speeds})
    grid = s[idx]
    out = {"s": r3(grid, 4)}
    for model in ("lateral", "torsional"):
        y500 = f3[f"y_{model}"][idx]
        row = {"500": counts(y500).tolist()}
        for n_rev in (1000, 2000):
            r = rj.sweep(
                P, {"s": grid}, model=model, n_rev=n_rev, n_keep=125, progress=False
            )
            row[str(n_rev)] = counts(r.y).tolist()
            row[f"ptp_ratio_{n_rev}_over_500"] = r3(
                np.ptp(r.y, axis=1) / np.maximum(np.ptp(y500, axis=1), 1e-300)
            )
            log(f"transient {model} n_rev={n_rev}: {row[str(n_rev)]}")
        out[model] = row
    return out


# ---------------------------------------------------------------------------
# check g: the consistent sign variant


def consistent(f3, nl_p, nt_p):
    s = f3["s"]
    r = {
        m: rj.sweep(P, {"s": s}, model=m, equations="consistent", progress=True).y
        for m in ("lateral", "torsional")
    }
    nl, nt = counts(r["lateral"]), counts(r["torsional"])
    per = (nl <= PERIODIC_MAX) & (nt <= PERIODIC_MAX)
    amp = np.array([amplitude(y) for y in r["lateral"]])
    d = np.abs(r["lateral"] - r["torsional"]).max(axis=1) / amp
    dls = np.array(
        [rel_set_diff(a, b) for a, b in zip(r["lateral"], r["torsional"], strict=True)]
    )
    dl = np.array(
        [rel_set_diff(a, b) for a, b in zip(f3["y_lateral"], r["lateral"], strict=True)]
    )
    per_p = (nl_p <= PERIODIC_MAX) & (nl <= PERIODIC_MAX)
    out = {
        "periodic_both": int(per.sum()),
        "same_count_lat_tor": int(np.sum(nl == nt)),
        "max_rel_diff_lat_tor_periodic": r3(d[per].max()),
        "median_rel_diff_lat_tor_periodic": r3(np.median(d[per])),
        "max_rel_setdiff_lat_tor_periodic": r3(dls[per].max()),
        "periodic_setdiff_lat_tor_above_1e-3": [
            {
                "s": r3(s[i], 4),
                "lateral": int(nl[i]),
                "torsional": int(nt[i]),
                "rel_setdiff": r3(dls[i]),
            }
            for i in np.where(per & (dls > 1e-3))[0]
        ],
        "nonperiodic_either": int((~per).sum()),
        "scattered_below_1": {
            "lateral": int(np.sum((s < 1) & (nl > PERIODIC_MAX))),
            "torsional": int(np.sum((s < 1) & (nt > PERIODIC_MAX))),
        },
        "counts_near_1": {
            f"{s[i]:.4f}": [int(nl[i]), int(nt[i])]
            for i in np.where(np.abs(s - 1.0) < 0.03)[0]
        },
        "lateral_consistent_vs_printed_periodic": {
            "max_rel_setdiff": r3(dl[per_p].max()),
            "median_rel_setdiff": r3(np.median(dl[per_p])),
        },
        "same_count_as_printed_lateral": int(np.sum(nl == nl_p)),
        "same_count_as_printed_torsional": int(np.sum(nt == nt_p)),
        "scattered_total": {
            "lateral": int(np.sum(nl > PERIODIC_MAX)),
            "torsional": int(np.sum(nt > PERIODIC_MAX)),
        },
    }
    return out, r, d, per


# ---------------------------------------------------------------------------
# figures


def make_figures(f3, d3, per3, rts_grid, d4, att_orbits):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = f3["s"]
    fig, ax = plt.subplots(figsize=(7.0, 3.2), layout="constrained")
    d3 = np.maximum(d3, 1e-9)  # identical sets would vanish from a log plot
    ax.semilogy(s[per3], d3[per3], ".", ms=3, label="periodic in both models")
    ax.semilogy(s[~per3], d3[~per3], "x", ms=3, label="non-periodic in either")
    ax.set_xlabel("speed ratio $s$")
    ax.set_ylabel("set distance / amplitude")
    ax.set_title(
        "Figure 3 grid: distance between the lateral and torsional Poincaré sets",
        fontsize=10,
    )
    ax.legend(fontsize="small")
    fig.savefig(FIGS / "fig3_difference.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7.0, 3.2), layout="constrained")
    ax.loglog(rts_grid, d4, "-", lw=0.8, label="RTS grid 0.02..20")
    ax.set_xlabel("RTS")
    ax.set_ylabel(r"max $|y_{tor}-y_{lat}|$ / amplitude")
    om = float(P.drive_speed(2.5))
    wt1 = float(P.omega_t)
    for k in range(1, 6):
        r = (k * om / 5 / wt1) ** 2
        ax.axvline(r, color="r", lw=0.6, ls="--")
        ax.text(
            r,
            ax.get_ylim()[1],
            f"{k}Ω/5",
            color="r",
            fontsize=7,
            ha="center",
            va="bottom",
        )
    ax.set_title("s = 2.5: torsional vs lateral; dashed: √(Kt/J) = kΩ/5", fontsize=9)
    fig.savefig(FIGS / "fig4_difference.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 4, figsize=(11.0, 2.9), layout="constrained")
    panels = [
        ((1.4, "rest"), "s = 1.4 from rest"),
        ((1.4, "other"), "s = 1.4 from a displaced start"),
        ((2.5, "rest"), "s = 2.5 from rest"),
        ((2.5, "other"), "s = 2.5 after a run-up"),
    ]
    for ax, ((sv, key), title) in zip(axes, panels, strict=True):
        xy = att_orbits[(sv, key, "torsional")]
        ax.plot(xy[:, 0] * 1e6, xy[:, 1] * 1e6, "k-", lw=0.5)
        ax.set_title(f"torsional, {title}", fontsize=8)
        ax.set_xlabel("x (µm)")
    axes[0].set_ylabel("y (µm)")
    fig.savefig(FIGS / "coexisting_orbits.png", dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------


def main() -> None:
    log(f"rubjax {rj.__version__}, {len(jax.devices())} JAX devices")
    f3, f4 = load_outputs()
    NUMBERS["protocol"] = {
        "merge_tolerance_rel_amplitude": REL,
        "periodic_max_distinct": PERIODIC_MAX,
        "figure3_meta": json.loads(str(f3["meta"])).get("protocol"),
        "figure4_meta": json.loads(str(f4["meta"])).get("protocol"),
    }
    fig3, nl, nt, d3, per3 = figure3_statements(f3)
    NUMBERS["figure3"] = fig3
    save()
    log("figure 3 statements done")

    orb, _ = orbit_stats()
    NUMBERS["orbits"] = orb
    save()

    y_lat_25 = np.asarray(rj.simulate(P, 2.5, model="lateral").y)
    fig4, _ = figure4_statements(f4, y_lat_25)
    NUMBERS["figure4"] = fig4
    save()
    log("figure 4 statements done")

    scan, rts_grid, d4, _, _, _ = rts_scan()
    NUMBERS["check_b_torsional_stiffness"] = scan
    save()

    # check a: the whole-grid torsion effect, with omega from a rerun of the
    # torsional sweep (the figure file keeps theta but not omega)
    rt = rj.sweep(P, {"s": f3["s"]}, model="torsional", progress=True)
    amp_t = np.array([amplitude(y) for y in f3["y_torsional"]])
    d_rerun = np.abs(rt.y - f3["y_torsional"]).max(axis=1) / amp_t
    per_t = nt <= PERIODIC_MAX
    NUMBERS["check_a_coupling"] = {
        "rerun_matches_file_bitwise": bool(np.array_equal(rt.y, f3["y_torsional"])),
        "rerun_vs_file_max_rel_diff_periodic": r3(d_rerun[per_t].max()),
        "rerun_vs_file_median_rel_diff_periodic": r3(np.median(d_rerun[per_t])),
        "rerun_vs_file_s_periodic_above_1e-9": r3(f3["s"][per_t & (d_rerun > 1e-9)], 4),
        "rerun_vs_file_min_rel_diff_nonperiodic": r3(d_rerun[~per_t].min()),
        "max_abs_theta_rad": r3(np.abs(rt.theta).max()),
        "max_abs_omega_rad_s": r3(np.abs(rt.component("omega")).max()),
        "max_omega_over_Omega": r3(
            (
                np.abs(rt.component("omega")).max(axis=1)
                / np.asarray(P.drive_speed(f3["s"]))
            ).max()
        ),
        "Kt_N_m_rad": r3(float(P.Kt), 5),
        "J_kg_m2": r3(float(P.J), 5),
        "K2_minus_K1_N_m": r3(float(P.K2 - P.K1), 5),
    }
    save()
    log("check a done")

    att, att_orbits = attractors()
    NUMBERS["attractors"] = att
    save()

    NUMBERS["check_c_sampling_phase"] = sampling_phase(
        [0.5849, 1.0, 1.4, 2.5, 2.6, 2.85, 3.85]
    )
    save()
    NUMBERS["check_d_solver"] = solver_accuracy([0.5849, 1.0, 1.4, 2.5, 2.6, 3.85])
    save()
    NUMBERS["check_e_continuation"] = continuation(
        f3, [(0.9, 1.1), (1.3, 1.8), (2.4, 2.7)], model="lateral"
    )
    save()
    sub1 = f3["s"][(f3["s"] < 1) & ((nl > PERIODIC_MAX) | (nt > PERIODIC_MAX))]
    NUMBERS["check_f_transient"] = transients(
        f3, [*sub1[:: max(1, len(sub1) // 6)], 1.0, 1.4524, 2.5, 2.6027]
    )
    save()
    cons, _, _, _ = consistent(f3, nl, nt)
    NUMBERS["check_g_consistent"] = cons
    save()
    log("check g done")

    make_figures(f3, d3, per3, rts_grid, d4, att_orbits)
    NUMBERS["figures"] = {p.name: p.stat().st_size for p in sorted(FIGS.glob("*.png"))}
    save()
    log(f"wrote {JSON_PATH.relative_to(ROOT)} and {len(NUMBERS['figures'])} figures")


if __name__ == "__main__":
    main()
