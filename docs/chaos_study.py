"""The chaos and spectra study: the figures and numbers of docs/chaos.md.

Run from the repository root:

    .venv/bin/python docs/chaos_study.py

It writes docs/figures/chaos_*.png and prints every number that
docs/chaos.md quotes (also written to out/chaos/numbers.json). Each stage
caches its arrays in out/chaos/ (delete that folder to recompute). On a quiet
two-core machine the stages take a few minutes in all.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

import rubjax
from rubjax import plot
from rubjax._attractors.shooting import periodic_orbit
from rubjax._chaos.classify import classify, distinct_values
from rubjax._chaos.lyapunov import lyapunov, lyapunov_points
from rubjax._chaos.runup import runup
from rubjax._chaos.spectra import WaterfallResult, waterfall
from rubjax._contact import Smooth
from rubjax._step_policy import fixed_step_counts
from rubjax._sweep import point_coefficients
from rubjax.examples import Lorenz, LorenzParams

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / "out" / "chaos"
FIGS = ROOT / "docs" / "figures"
P = rubjax.Params()
NUMBERS: dict = {}


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def cached(name: str, compute):
    """Arrays of a stage: from out/chaos/NAME.npz, or computed and stored there."""
    path = CACHE / f"{name}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    t0 = time.perf_counter()
    log(f"{name}: computing")
    out = compute()
    out["seconds"] = np.float64(time.perf_counter() - t0)
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez(path, **out)
    log(f"{name}: {float(out['seconds']):.1f} s")
    return out


def save(fig: Figure, name: str) -> None:
    fig.savefig(FIGS / name, dpi=130)


# ---------------------------------------------------------------------------
# the grid: Figure 3's 1 Hz speeds, thinned to every 2 Hz except in the
# chaotic window 2.55-2.70, where every 1 Hz speed is kept


def grid() -> np.ndarray:
    s = rubjax.figures.figure3_speeds(P)
    keep = (np.arange(s.size) % 2 == 0) | ((s > 2.55) & (s < 2.70))
    return s[keep]


def figure3_classified(model: str):
    def compute():
        s = grid()
        mdl = rubjax.make_model(model)
        coeffs = point_coefficients(mdl, P, s)
        n = fixed_step_counts(mdl, P, s)
        c0 = time.process_time()
        res = lyapunov_points(mdl, coeffs, n, n_rev=500, n_keep=125)
        cpu = time.process_time() - c0
        return dict(
            s=s,
            lam=res.exponents,
            samples=res.samples,
            status=res.status,
            cpu=np.float64(cpu),
        )

    return cached(f"fig3_{model}", compute)


def cost():
    """Plain sweep against the exponent run on one grid (lateral, 1 device)."""

    def compute():
        s = grid()
        mdl = rubjax.make_model("lateral")
        coeffs = point_coefficients(mdl, P, s)
        n = fixed_step_counts(mdl, P, s)
        out = {}
        for rep in range(2):  # the second run is warm (compiled)
            t0, c0 = time.perf_counter(), time.process_time()
            rubjax.sweep(P, over={"s": s}, model="lateral", progress=False, devices=1)
            out[f"sweep_wall_{rep}"] = time.perf_counter() - t0
            out[f"sweep_cpu_{rep}"] = time.process_time() - c0
            t0, c0 = time.perf_counter(), time.process_time()
            lyapunov_points(mdl, coeffs, n, n_rev=500, n_keep=125)
            out[f"lyap_wall_{rep}"] = time.perf_counter() - t0
            out[f"lyap_cpu_{rep}"] = time.process_time() - c0
        return {k: np.float64(v) for k, v in out.items()}

    return cached("cost", compute)


def convergence():
    """The exponent at s = 2.6, 2.603 against run length and smooth width."""

    def compute():
        lengths = np.array([125, 250, 500, 1000, 2000])
        speeds = np.array([2.6, 2.603, 1.4])
        ss = np.repeat(speeds, lengths.size)
        keep = np.tile(lengths, speeds.size)
        lam_len = lyapunov(
            P, ss, model="lateral", n_rev=375 + keep, n_keep=keep
        ).reshape(speeds.size, lengths.size)
        widths = np.array([1e-7, 3e-8, 1e-8, 3e-9, 1e-9, 1e-10])
        lam_w = np.empty((widths.size + 1, speeds.size))
        for i, w in enumerate(widths):
            lam_w[i] = lyapunov(
                P,
                speeds,
                model=rubjax.Lateral(contact=Smooth(width=w)),
                n_keep=250,
                n_rev=625,
            )
        lam_w[-1] = lyapunov(P, speeds, model="lateral", n_keep=250, n_rev=625)
        return dict(
            lengths=lengths, speeds=speeds, lam_len=lam_len, widths=widths, lam_w=lam_w
        )

    return cached("convergence", compute)


def lorenz():
    def compute():
        rng = np.random.default_rng(1)
        y0 = np.array([1.0, 1.0, 20.0]) + 5 * rng.normal(size=(16, 3))
        out = {}
        for T in (1000, 2000):
            out[f"T{T}"] = lyapunov(
                LorenzParams(),
                np.ones(16),
                model=Lorenz(),
                n_rev=T + 20,
                n_keep=T,
                y0=y0,
                steps_per_rev=100,
            )
        out["spectrum"] = lyapunov(
            LorenzParams(),
            model=Lorenz(),
            n_rev=1020,
            n_keep=1000,
            y0=[1.0, 1.0, 20.0],
            spectrum=True,
            steps_per_rev=100,
        )
        return out

    return cached("lorenz", compute)


def floquet():
    """Shooting (smooth law) against the exponent at periodic points."""

    def compute():
        speeds = np.array([1.4, 2.85])
        lam = lyapunov(P, speeds, model="lateral", contact="smooth", n_rev=500)
        fl = []
        for s in speeds:
            po = periodic_orbit(P, float(s), model="lateral", contact="smooth")
            m = po.multipliers(P, float(s), model="lateral", contact="smooth")
            fl.append(np.log(np.max(np.abs(m))) / (po.period * float(P.period(s))))
        return dict(speeds=speeds, lam=lam, floquet=np.array(fl))

    return cached("floquet", compute)


def the_waterfall():
    def compute():
        s = np.linspace(0.04, 4.0, 100)
        wf = waterfall(P, s, model="lateral", f_max_hz=1000.0, n_freq=1000)
        wf.save(CACHE / "waterfall.npz")
        return dict(s=s)

    cached("waterfall_done", compute)
    return WaterfallResult.load(CACHE / "waterfall.npz")


def ramps():
    def compute():
        out = {}
        for model in ("lateral", "torsional"):
            for name, (a, b) in (("up", (2.3, 2.7)), ("down", (2.7, 2.3))):
                r = runup(P, a, b, 5.0, model=model, n_settle=300)
                r.save(CACHE / f"ramp_{model}_{name}.npz")
                out[f"{model}_{name}_status"] = np.int32(r.status)
        return out

    cached("ramps_done", compute)
    from rubjax._chaos.runup import RunupResult

    return {
        (m, d): RunupResult.load(CACHE / f"ramp_{m}_{d}.npz")
        for m in ("lateral", "torsional")
        for d in ("up", "down")
    }


def stepped():
    """Continuation sweeps up and down 2.3-2.7 (lateral) to set beside the ramps."""

    def compute():
        s = np.linspace(2.3, 2.7, 41)
        up = rubjax.sweep(
            P, over={"s": s}, model="lateral", mode="continuation", progress=False
        )
        down = rubjax.sweep(
            P,
            over={"s": s},
            model="lateral",
            mode="continuation",
            direction="down",
            progress=False,
        )
        return dict(s=s, up=up.y, down=down.y)

    return cached("stepped", compute)


# ---------------------------------------------------------------------------


def counts_by_class(cl) -> dict:
    names = np.asarray(cl.names)
    return {str(n): int(np.sum(names == n)) for n in sorted(set(names))}


def main() -> None:
    FIGS.mkdir(parents=True, exist_ok=True)
    fig3 = {m: figure3_classified(m) for m in ("lateral", "torsional")}
    classes = {}
    fig = Figure(figsize=(8, 7), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True, sharey=True)
    for ax, (m, d) in zip(axes, fig3.items(), strict=True):
        T = np.asarray(P.period(d["s"]))
        cl = classify(d["samples"], d["lam"], period=T, status=d["status"])
        classes[m] = cl
        plot.bifurcation(
            d["s"],
            d["samples"][..., 1],
            d["status"],
            ax=ax,
            classes=cl,
            title=f"{m} model, coloured by class",
        )
        NUMBERS[f"fig3_{m}"] = dict(
            n_points=int(d["s"].size),
            seconds=float(d["seconds"]),
            classes=counts_by_class(cl),
            chaotic_s=[round(float(v), 4) for v in d["s"][cl.labels == 2]],
            quasi_s=[round(float(v), 4) for v in d["s"][cl.labels == 1]],
            unresolved_s=[round(float(v), 4) for v in d["s"][cl.labels == 3]],
            max_lam=float(np.nanmax(d["lam"])),
            periodic_lam_range=[
                float(np.nanmin(d["lam"][cl.labels == 0])),
                float(np.nanmax(d["lam"][cl.labels == 0])),
            ],
            distinct_gt10_not_chaotic=int(
                np.sum((distinct_values(d["samples"][..., 1]) > 10) & (cl.labels != 2))
            ),
        )
    save(fig, "chaos_fig3_classes.png")
    agree = np.mean(classes["lateral"].labels == classes["torsional"].labels)
    NUMBERS["fig3_class_agreement"] = float(agree)

    fig = Figure(figsize=(8, 6), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True, sharey=True)
    for ax, (m, d) in zip(axes, fig3.items(), strict=True):
        plot.lyapunov(
            d["s"],
            d["lam"],
            d["status"],
            ax=ax,
            classes=classes[m],
            title=f"{m} model",
            size=6,
        )
    save(fig, "chaos_lyapunov.png")

    c = cost()
    NUMBERS["cost"] = {k: float(v) for k, v in c.items()}
    conv = convergence()
    NUMBERS["convergence"] = {k: np.asarray(v).tolist() for k, v in conv.items()}
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    a0, a1 = fig.subplots(1, 2)
    for i, s in enumerate(conv["speeds"]):
        a0.plot(conv["lengths"], conv["lam_len"][i], "o-", label=f"s = {s:g}")
        a1.semilogx(conv["widths"], conv["lam_w"][:-1, i], "o-", label=f"s = {s:g}")
        a1.axhline(conv["lam_w"][-1, i], ls=":", color=f"C{i}")
    a0.set_xscale("log")
    a0.set_xlabel("kept revolutions")
    a0.set_ylabel(r"$\lambda_1$ (1/s)")
    a0.legend(fontsize="small")
    a1.set_xlabel("smooth-law width (m); dotted: switched law")
    a1.set_ylabel(r"$\lambda_1$ (1/s)")
    save(fig, "chaos_convergence.png")

    lz = lorenz()
    NUMBERS["lorenz"] = {
        "T1000_mean": float(lz["T1000"].mean()),
        "T1000_std": float(lz["T1000"].std()),
        "T2000_mean": float(lz["T2000"].mean()),
        "T2000_std": float(lz["T2000"].std()),
        "T2000_max_rel_err": float(np.max(np.abs(lz["T2000"] / 0.9056 - 1))),
        "spectrum": lz["spectrum"].tolist(),
    }
    fq = floquet()
    NUMBERS["floquet"] = {k: np.asarray(v).tolist() for k, v in fq.items()}

    wf = the_waterfall()
    fig = Figure(figsize=(8, 5), layout="constrained")
    plot.waterfall(
        wf, ax=fig.add_subplot(), title="lateral model, y, 100 speeds from rest"
    )
    save(fig, "chaos_waterfall.png")

    rp = ramps()
    st = stepped()
    fig = Figure(figsize=(9, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True, height_ratios=(2, 1))
    for j, m in enumerate(("lateral", "torsional")):
        plot.runup(
            [rp[(m, "up")], rp[(m, "down")]],
            axes=(axes[0, j], axes[1, j]),
            title=f"{m} model, 5 Hz/s",
        )
        if m == "lateral":
            for key, col in (("up", "k"), ("down", "0.5")):
                y = st[key] * 1e6
                axes[0, j].plot(
                    np.repeat(st["s"], y.shape[1]),
                    y.ravel(),
                    "+",
                    color=col,
                    ms=3,
                    label=f"stepped continuation {key}",
                )
            axes[0, j].legend(fontsize="x-small")
    save(fig, "chaos_runup.png")
    ramp_numbers = {}
    for (m, d), r in rp.items():
        win = (r.speeds_s > 2.45) & (r.speeds_s < 2.55)
        ramp_numbers[f"{m}_{d}"] = dict(
            status=int(r.status),
            revolutions=int(r.speeds_s.size),
            ptp_y_2p45_2p55_um=float(np.ptp(r.y[win]) * 1e6),
            max_y_um=float(np.max(r.y_max) * 1e6),
            distinct_y_2p48_2p52=int(
                distinct_values(r.y[(r.speeds_s > 2.48) & (r.speeds_s < 2.52)])
            ),
        )
    NUMBERS["ramps"] = ramp_numbers
    NUMBERS["stepped"] = {
        "distinct_up": distinct_values(st["up"]).tolist(),
        "distinct_down": distinct_values(st["down"]).tolist(),
        "s": st["s"].tolist(),
    }
    (CACHE / "numbers.json").write_text(json.dumps(NUMBERS, indent=1))
    log("numbers in out/chaos/numbers.json")
    print(json.dumps(NUMBERS, indent=1))


if __name__ == "__main__":
    main()
