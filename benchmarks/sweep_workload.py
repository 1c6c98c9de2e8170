"""The Figure 3 sweep benchmark's workload: grids, sizes, the accuracy bar.

Shared by the driver (`bench_sweep`), the contenders (`sweep_contenders`), the
analysis (`sweep_analysis`) and the report (`sweep_report`):

* `FULL`, `QUICK`: the two configurations (`python -m benchmarks.bench_sweep
  [--quick]`);
* `workload(cfg)`: the speed grid, rubjax's fixed step counts and the
  accuracy points, as the JSON-able "spec" every worker receives;
* `map_grid`, `map_steps_per_rev`, `choose_map_n_rev`: the 2-D map;
* `rubjax_method(spec)`: the integration method the rubjax contenders use.
"""

from __future__ import annotations

import numpy as np

from benchmarks import _common as common

#: accuracy bar: max |sample - reference| / response amplitude
ACCURACY_BAR = 1e-3
#: speeds whose nearest grid points are checked (periodic regimes expected)
ACCURACY_TARGETS = (0.5, 0.75, 0.9, 1.4, 2.85, 3.85)
#: tolerance ladder for the adaptive contenders (loosest first)
RTOL_LADDER = (1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
MODELS = ("lateral", "torsional")
#: the paper's protocol: revolutions from rest, and the trailing ones kept
PAPER_N_REV, PAPER_N_KEEP = 500, 125

#: the method of the rubjax.sweep contender (and the map): "fixed" is
#: `rubjax.FixedStep()`, "adaptive" the per-lane adaptive engine (see
#: `rubjax_method`). Switching the benchmark's default is this one line.
RUBJAX_METHOD = "adaptive"

FULL = dict(
    quick=False,
    hz_step=1,  # 407 speeds
    n_rev=PAPER_N_REV,
    n_keep=PAPER_N_KEEP,
    ivp_subset=12,
    ivp_check_reference=True,
    diffrax_subset_step=10,  # every 10th speed: 41
    diffrax_full_limit_s=600.0,
    scaling_steps=(8, 4, 2),  # grid subsets of 51, 102, 204 speeds (+ the full 407)
    scaling_n_rev=(100, 200),  # (+ the full 500)
    map_shape=(400, 100),
    map_protocol="full",  # "full": 500 revolutions, 125 kept; "reduced": below
    map_n_rev=(50, 40, 30, 20),  # reduced: the largest predicted to fit the budget
    map_budget_s=300.0,
    rubjax_method=RUBJAX_METHOD,
)

QUICK = dict(
    quick=True,
    hz_step=10,  # the `--reduced` grid: 41 speeds
    n_rev=20,
    n_keep=10,
    ivp_subset=4,
    ivp_check_reference=True,
    diffrax_subset_step=4,
    diffrax_full_limit_s=60.0,
    scaling_steps=(4,),
    scaling_n_rev=(10,),
    map_shape=(40, 10),
    map_protocol="reduced",
    map_n_rev=(10,),
    map_budget_s=30.0,
    rubjax_method=RUBJAX_METHOD,
)

#: config keys copied into the spec that every worker receives
SPEC_KEYS = (
    "ivp_subset",
    "ivp_check_reference",
    "diffrax_subset_step",
    "diffrax_full_limit_s",
    "scaling_steps",
    "scaling_n_rev",
    "rubjax_method",
)


def rubjax_method(spec: dict):
    """The `method=` the rubjax contenders pass to `rubjax.sweep`.

    `spec["rubjax_method"]`: "adaptive" (`rubjax.AdaptiveStep()`, the
    default of `rubjax.sweep` and the CLI: per-lane Tsit5 at rtol 5e-7, the
    loosest setting that meets the gate with a 2x margin, and atol 1e-8 of
    each lane's response) or
    "fixed" (`rubjax.FixedStep()`: RK4 at 48 steps per period of the fastest
    mode). A spec without the key (older results) means "fixed".
    """
    import rubjax as rj

    name = spec.get("rubjax_method", "fixed")
    if name == "fixed":
        return rj.FixedStep()
    if name == "adaptive":
        return rj.AdaptiveStep()
    raise ValueError(f"rubjax_method must be 'fixed' or 'adaptive', got {name!r}")


def workload(cfg: dict) -> dict:
    """The speed grid, rubjax's step counts and the accuracy points."""
    import rubjax as rj

    params = rj.Params()
    hz = np.arange(4, 411, cfg["hz_step"], dtype=float)
    s = np.asarray(params.speed_ratio(hz))
    steps = common.fixed_steps_per_rev(s)
    acc = sorted({int(np.argmin(np.abs(s - t))) for t in ACCURACY_TARGETS})
    return dict(
        hz=hz.tolist(),
        s=s.tolist(),
        steps=steps.tolist(),
        n_rev=cfg["n_rev"],
        n_keep=cfg["n_keep"],
        acc_idx=acc,
        acc_s=[float(s[i]) for i in acc],
    )


def total_steps(spec: dict, idx=None) -> int:
    """Steps of one model over (a subset of) the grid: sum of steps/rev x n_rev."""
    steps = np.asarray(spec["steps"])
    steps = steps if idx is None else steps[np.asarray(idx)]
    return int(steps.sum()) * spec["n_rev"]


def map_grid(shape) -> tuple[np.ndarray, np.ndarray]:
    """The 2-D map's axes: speeds over the Figure 3 range, RTS 0.05..5."""
    import rubjax as rj

    params = rj.Params()
    s = np.linspace(params.speed_ratio(4.0), params.speed_ratio(410.0), shape[0])
    return np.asarray(s), np.linspace(0.05, 5.0, shape[1])


def map_steps_per_rev(shape) -> int:
    """Steps per revolution summed over the 2-D map (rubjax's step counts)."""
    s, rts = map_grid(shape)
    S, R = np.meshgrid(s, rts, indexing="ij")
    return int(np.sum(common.fixed_steps_per_rev(S, R)))


def choose_map_n_rev(cfg: dict, spec: dict, sweep_result: dict) -> tuple[int, float]:
    """The largest of cfg["map_n_rev"] whose map run is predicted to fit the budget.

    The prediction uses the torsional sweep's measured run time per point-step.
    Returns (n_rev, predicted run seconds).
    """
    run_s = sweep_result["models"]["torsional"]["second"]["run_s"]
    per_step = run_s / total_steps(spec)
    per_rev = map_steps_per_rev(cfg["map_shape"])
    for nr in cfg["map_n_rev"]:
        if per_step * per_rev * nr <= cfg["map_budget_s"]:
            return nr, per_step * per_rev * nr
    nr = cfg["map_n_rev"][-1]
    return nr, per_step * per_rev * nr


def map_spec(cfg: dict, spec: dict | None, sweep_result: dict | None) -> dict:
    """The map worker's spec: the full protocol, or a reduced n_rev.

    With `cfg["map_protocol"] == "reduced"` the n_rev is the largest of
    `cfg["map_n_rev"]` predicted (from the sweep's measured rate) to fit
    `cfg["map_budget_s"]`, or the first of them without a sweep result.
    """
    out = dict(
        map_shape=list(cfg["map_shape"]),
        rubjax_method=cfg.get("rubjax_method", "fixed"),
        rubjax_rtol=cfg.get("rubjax_rtol", 1e-6),
    )
    if cfg.get("map_protocol", "reduced") == "full":
        return {**out, "map_n_rev": PAPER_N_REV, "map_n_keep": PAPER_N_KEEP}
    if spec is None or sweep_result is None:
        n_rev = cfg["map_n_rev"][0]
    else:
        n_rev, _ = choose_map_n_rev(cfg, spec, sweep_result)
    return {**out, "map_n_rev": n_rev, "map_n_keep": max(1, n_rev // 2)}
