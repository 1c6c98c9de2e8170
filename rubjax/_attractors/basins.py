"""Basins of attraction: which attractor each start on a grid of displacements reaches.

`basins(params, s, x0=(lo, hi), y0=(lo, hi), grid=N)` starts the model from
every (x0[j], y0[i]) on an N x N grid, the rest of the state at rest and
t = 0, runs `n_rev` periods and keeps the last `n_keep` Poincaré samples (the
paper's protocol: 500 and 125). The starts run on the lane engine
(`rubjax._lanes`, fixed RK4 steps as in `simulate`), in chunks of
`CHUNK_STARTS`, and keep only what identification needs (the
`rubjax._recorder.Periods` recorder: the largest differences between samples
k = 1 .. max_period revolutions apart, the last max_period samples and the
largest |x|, |y|), so memory does not grow with the run's length and a map of
any size runs in bounded memory.

Identification. A start's period is the smallest k <= `max_period` for which
its samples repeat after k periods to `tol` of the grid's response amplitude
(the largest |x|, |y| over all samples: the same absolute tolerance for every
start), in x and y (as `detect_period`). Its point set is its last k samples.
Two starts reach the same attractor when their periods agree and their point
sets are within `tol` of each other (Hausdorff distance in (x, y), again to
`tol` of the amplitude). Starts with no period are grouped into one class
("not periodic", period 0), failed runs into another (label -1).

Labels are canonical: periodic attractors ordered by period, then by the
coordinates (x, then y) of their lexicographically smallest Poincaré point;
then the non-periodic class. The same set of attractors therefore gets the
same labels on any grid; pass `reference=` (an earlier `BasinResult`) to
keep its labels for the attractors it knows even when the set differs (an
attractor of the reference that this grid does not reach keeps its row, with
fraction 0).

Each periodic attractor's Floquet multipliers come from Newton shooting
(`rubjax._attractors.shooting.newton_shoot`) started on its last sample, with
the same model, contact law and step count as the runs, in the compact
shooting program (`lane_newton.COMPACT_STEPPER`: a quarter of the default
program, so that a basin map's memory stays bounded; its multipliers differ
from `periodic_orbit`'s in the last bits, ~1e-15).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import _io
from .._checks import check_int, check_real
from .._methods import FixedStep, run_method
from .._recorder.periods import Periods
from .._results import check_shapes, load_result, save_result
from .._runtime import release_all_programs, release_programs, trim_heap
from .._status import Status
from .._step_policy import DEFAULT_STEPS_PER_PERIOD, resolve_steps
from .._sweep import SEGMENT_TRIES, Progress
from .._vector_field import make_model, model_params, point_coefficients
from .lane_newton import COMPACT_STEPPER, shoot_lanes
from .shooting import STABILITY_CODES, newton_shoot, sorted_eigvals, stability_code

__all__ = ["BasinResult", "basins"]

#: starts per lane-engine call: progress between chunks, and buffers of a few
#: megabytes whatever the grid
CHUNK_STARTS = 8192

#: the stability code of an attractor whose multipliers were not computed
NOT_COMPUTED = -2

#: what `_run_starts` keeps of each start
_KEPT = ("lag_diff", "last", "amplitude", "status", "final")


def _run_starts(
    model, c, U, n_steps: int, n_rev: int, n_keep: int, max_period, progress
):
    """Every start of `U` (B, n_state) on the lane engine, chunk by chunk.

    Returns the `Periods` recorder's outputs and each start's `status` and
    `final` state, in start order (NumPy). `progress` (a `rubjax._sweep.
    Progress` over B starts) is updated between the engine's segments.
    """
    B = U.shape[0]
    method = FixedStep()
    recorder = Periods(max_period=max_period)
    # Filled chunk by chunk: a list of chunks and its concatenation would
    # hold every start's outputs twice (`last` alone is B K n floats).
    out: dict[str, np.ndarray] = {}
    for lo in range(0, B, CHUNK_STARTS):
        hi = min(B, lo + CHUNK_STARTS)
        coeffs = jax.tree_util.tree_map(
            lambda a, n=hi - lo: np.broadcast_to(np.asarray(a, float), (n,)), c
        )

        def on_segment(done, n, iterations, expected, lo=lo):
            progress.update(lo + done, lo + n * min(iterations / expected, 1.0))

        r = run_method(
            model,
            method,
            coeffs,
            n_steps=n_steps,
            n_rev=n_rev,
            n_keep=n_keep,
            recorders=(recorder,),
            y0=U[lo:hi],
            segment_tries=SEGMENT_TRIES,
            on_segment=on_segment,
        )
        for k in _KEPT:
            a = np.asarray(r[k])
            if k not in out:
                out[k] = np.empty((B, *a.shape[1:]), a.dtype)
            out[k][lo:hi] = a
        del r
    progress.update(B, B, final=True)
    return out


@dataclasses.dataclass(frozen=True)
class BasinResult:
    """Basins on a grid of starting displacements (NumPy arrays, SI units).

    Attributes:
        x0, y0: (N,) the starting displacements, m; start (i, j) is
            (x0[j], y0[i]).
        labels: (N, N) int, the attractor reached from start (i, j): an index
            into the table below, or -1 for a failed run.
        periods: (L,) int, each attractor's period (0: not periodic within
            `max_period`).
        fractions: (L,) float, the share of the grid's starts reaching it.
        points: (L, k_max, n_state) each attractor's Poincaré points (its
            last k samples from its first start, rotated to begin at its
            smallest (x, y) point), NaN padded; NaN for the non-periodic class.
        max_modulus: (L,) the largest Floquet multiplier modulus (NaN where not
            periodic or where shooting failed).
        stable: (L,) int: 1 stable, 0 neutral, -1 unstable, -2 not computed.
        final: (N, N, n_state) each start's last sample, SI units (m, m/s,
            rad, rad/s).
        s: the speed ratio (dimensionless).
        state_names: names of the state components, in order.
        meta: parameters, protocol, method, versions (JSON-ready dict).
    """

    x0: np.ndarray
    y0: np.ndarray
    labels: np.ndarray
    periods: np.ndarray
    fractions: np.ndarray
    points: np.ndarray
    max_modulus: np.ndarray
    stable: np.ndarray
    final: np.ndarray
    s: float
    state_names: tuple[str, ...]
    meta: dict

    @property
    def n_attractors(self) -> int:
        """L, the number of rows in the attractor table."""
        return int(self.periods.shape[0])

    def table(self) -> list[dict]:
        """The attractors as JSON-ready dicts (period, fraction, points, stability).

        Returns:
            One dict per attractor (L in all) with keys `label`, `period`,
            `class` ("period-k" or "not periodic"), `fraction`, `points_xy_m`
            (k [x, y] pairs, m), `max_modulus` (None if not computed) and
            `stability` ("stable", "neutral", "unstable" or None).
        """
        names = {code: name for name, code in STABILITY_CODES.items()}
        out = []
        for i in range(self.n_attractors):
            k = int(self.periods[i])
            pts = self.points[i, :k, :2] if k else np.zeros((0, 2))
            stab = names.get(int(self.stable[i]))
            mod = float(self.max_modulus[i])
            out.append(
                {
                    "label": i,
                    "period": k,
                    "class": f"period-{k}" if k else "not periodic",
                    "fraction": float(self.fractions[i]),
                    "points_xy_m": pts.tolist(),
                    "max_modulus": mod if np.isfinite(mod) else None,
                    "stability": stab,
                }
            )
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays written by `save`, by attribute name (shapes as above)."""
        return {
            "x0": self.x0,
            "y0": self.y0,
            "labels": self.labels.astype(np.int64),
            "periods": self.periods.astype(np.int64),
            "fractions": self.fractions,
            "points": self.points,
            "max_modulus": self.max_modulus,
            "stable": self.stable.astype(np.int64),
            "final": self.final,
        }

    def save(self, path) -> Path:
        """Write an `.npz` with JSON `meta`, atomically (never pickles).

        Args:
            path: the file to write; it must end in `.npz`.

        Returns:
            The path written.
        """
        meta = {**self.meta, "s": float(self.s), "state_names": list(self.state_names)}
        return save_result(path, meta, self.arrays(), kind="basins")

    @classmethod
    def load(cls, path) -> BasinResult:
        """Read a file written by `save` (checks the shapes; never unpickles).

        Args:
            path: an `.npz` written by `BasinResult.save`; anything else raises
                `ValueError`.
        """
        arrays, meta = load_result(path, _FILE_ARRAYS, kind="basins")
        where = str(path)
        nx, ny = arrays["x0"].shape[0], arrays["y0"].shape[0]
        if (
            arrays["labels"].shape != (ny, nx)
            or arrays["labels"].dtype.kind not in "iu"
        ):
            raise ValueError(
                f"{where!r}: 'labels' has shape {arrays['labels'].shape}, "
                f"expected {(ny, nx)} integers"
            )
        n_lab = arrays["periods"].shape[0]
        check_shapes(where, arrays, dict.fromkeys(("fractions", "stable"), (n_lab,)))
        names = tuple(meta.get("state_names", ()))
        return cls(
            **{k: arrays[k] for k in _FILE_ARRAYS},
            max_modulus=arrays.get("max_modulus", np.full(n_lab, np.nan)),
            final=arrays.get("final", np.zeros((ny, nx, len(names)))),
            s=float(meta.get("s", np.nan)),
            state_names=names,
            meta=meta,
        )


#: the arrays every basins file holds (`max_modulus` and `final` are optional)
_FILE_ARRAYS = ("x0", "y0", "labels", "periods", "fractions", "points", "stable")


# ---------------------------------------------------------------------------
# identification


def _periods(lag_diff, atol: float, n_keep: int) -> np.ndarray:
    """Each start's period: the smallest lag k (k < n_keep) whose samples k
    revolutions apart all agree to `atol`; 0 if none (B,)."""
    K = lag_diff.shape[1]
    lags = np.arange(1, K + 1)
    ok = (lag_diff < atol) & (lags < n_keep)[None]
    return np.where(ok.any(axis=1), lags[np.argmax(ok, axis=1)], 0)


def _canonical(pts):
    """Rotate a cycle of k points to begin at its smallest (x, then y) point."""
    i = int(np.lexsort((pts[:, 1], pts[:, 0]))[0])
    return np.roll(pts, -i, axis=0)


def _hausdorff(a, b) -> np.ndarray:
    """Hausdorff distances in the max norm between point set `a` (k, 2) and
    each of `b` (N, k, 2): (N,)."""
    d = np.max(np.abs(a[None, :, None, :] - b[:, None, :, :]), axis=-1)
    return np.maximum(d.min(axis=2).max(axis=1), d.min(axis=1).max(axis=1))


def _found(last, periods, ok, atol):
    """The attractors in order of their first start, and each start's index
    into them (-1 failed, -2 not periodic).

    A start reaches the first found attractor of its period within `atol`;
    one that matches none founds the next: the starts are taken in order.
    """
    which = np.where(ok, np.where(periods > 0, -3, -2), -1)
    found: list[tuple[int, np.ndarray]] = []
    for k in np.unique(periods[ok & (periods > 0)]):
        cands = np.flatnonzero(ok & (periods == k))
        pts = last[cands, -int(k) :]
        todo = np.ones(cands.size, bool)
        while todo.any():
            first = int(np.flatnonzero(todo)[0])
            q = _canonical(pts[first])
            near = todo & (_hausdorff(q[:, :2], pts[:, :, :2]) < atol)
            which[cands[near]] = len(found)
            found.append((int(k), q))
            todo &= ~near
    # the table's first-start order, as a start-by-start pass would build it
    if not found:
        return found, which
    firsts = [int(np.flatnonzero(which == i)[0]) for i in range(len(found))]
    order = np.argsort(firsts, kind="stable")
    renumber = np.empty(len(found), np.int64)
    renumber[order] = np.arange(len(found))
    which = np.where(which >= 0, renumber[np.maximum(which, 0)], which)
    return [found[i] for i in order], which


def _with_reference(found, reference, atol):
    """The table: the reference's periodic attractors first (their labels
    kept, fraction 0 here if this grid does not reach them), then the new
    ones in canonical order; and each found attractor's row."""
    keys = [(k, float(p[0, 0]), float(p[0, 1])) for k, p in found]
    order = sorted(range(len(found)), key=lambda i: keys[i])
    table: list[tuple[int, np.ndarray | None]] = []
    row: dict[int, int] = {}
    for j, kr in enumerate([] if reference is None else reference.periods):
        if kr <= 0:
            continue
        q = reference.points[j, : int(kr)]
        for i in order:
            k, p = found[i]
            if (
                i not in row
                and k == kr
                and _hausdorff(q[:, :2], p[None, :, :2])[0] < atol
            ):
                row[i] = len(table)
                break
        table.append((int(kr), q))
    for i in order:
        if i not in row:
            row[i] = len(table)
            table.append(found[i])
    return table, row


def _classify(runs, n_keep, tol, reference=None):
    """Labels per start and the attractor table (period, points), canonical."""
    ok = runs["status"] == Status.OK
    amp = float(np.max(runs["amplitude"][ok])) if ok.any() else 1.0
    atol = tol * max(amp, 1e-300)
    periods = _periods(runs["lag_diff"], atol, n_keep)
    found, which = _found(runs["last"], periods, ok, atol)
    table, row = _with_reference(found, reference, atol)
    labels = np.array([row.get(w, -1) if w >= 0 else w for w in which])
    if np.any(labels == -2):
        table.append((0, None))
        labels[labels == -2] = len(table) - 1
    return labels, table


# ---------------------------------------------------------------------------
# the public function


def basins(
    params=None,
    s: float = 2.5,
    *,
    x0=(-1e-5, 1e-5),
    y0=(-1e-5, 1e-5),
    grid: int = 5,
    model="torsional",
    contact="switched",
    equations: str = "printed",
    n_rev: int = 500,
    n_keep: int = 125,
    steps_per_rev: int | None = None,
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD,
    tol: float = 1e-3,
    max_period: int = 12,
    floquet: bool = True,
    reference: BasinResult | None = None,
    progress: bool = False,
) -> BasinResult:
    """Which attractor each start on an N x N grid of displacements reaches.

    Args:
        params: the model's parameters; None (default) is the model's default
            (`Params()`, Table 1).
        s: speed ratio (dimensionless, > 0); default 2.5.
        x0, y0: (min, max) of the starting displacements, m (default
            (-1e-5, 1e-5) each); the grid is `linspace(min, max, grid)` in
            each, the rest of the state at rest.
        grid: N, points per axis (default 5, so 25 starts).
        model, contact, equations: as in `simulate`; defaults "torsional",
            "switched", "printed".
        n_rev, n_keep: periods run from each start, and kept at the end
            (defaults 500 and 125; 2 <= n_keep <= n_rev).
        steps_per_rev: fixed RK4 steps per period; None (default) uses the
            policy's count, from `steps_per_period`.
        steps_per_period: the policy's steps per period of the fastest
            natural mode (default 48); used only when `steps_per_rev` is None.
        tol: the identification tolerance, relative to the grid's largest
            |x|, |y| sample (default 1e-3; see the module docstring).
        max_period: the largest period identified (default 12).
        floquet: compute each periodic attractor's Floquet multipliers by
            Newton shooting (default True).
        reference: an earlier result whose labels to keep (same s and model);
            None (default) for canonical labels.
        progress: show the starts done, the time elapsed and an estimate of
            the time left on stderr (default False).

    Returns:
        A `BasinResult`: `labels` (N, N), the attractor table (`periods`,
        `fractions`, `points`, `stable`, `max_modulus`), `x0`, `y0`.
    """
    grid, n_rev, n_keep, max_period = _checked(
        s, x0, y0, grid, n_rev, n_keep, max_period
    )
    mdl = make_model(model, contact, equations)
    params = model_params(mdl, params)
    n_steps = resolve_steps(mdl, params, s, steps_per_rev, steps_per_period)
    xs, ys, U = _starts(mdl.n_state, x0, y0, grid)
    c = point_coefficients(mdl, params, np.asarray([float(s)]))
    c = jax.tree_util.tree_map(lambda a: a[0], c)

    shown = Progress(U.shape[0], label="basins", enabled=progress, unit="starts")
    shown.total_work = U.shape[0]
    runs = _run_starts(mdl, c, U, n_steps, n_rev, n_keep, max_period, shown)
    shown.note(f"identifying the attractors of the {U.shape[0]} starts")
    labels, table = _classify(runs, n_keep, tol, reference)
    final = runs.pop("final")
    del runs, U  # the table holds the points it needs
    trim_heap()  # the shooting programs load on the heap the runs left free
    release_all_programs()  # none of the runs' programs is run again
    fractions = np.array([np.mean(labels == i) for i in range(len(table))], float)
    periods, points, modulus, stable = _attractors(
        mdl, params, s, table, n_steps, floquet, shown
    )
    protocol = {
        "kind": "basins",
        "s": float(s),
        "grid": grid,
        "x0": [float(x0[0]), float(x0[1])],
        "y0": [float(y0[0]), float(y0[1])],
        "n_rev": n_rev,
        "n_keep": n_keep,
        "steps_per_rev": int(n_steps),
        "tol": float(tol),
        "max_period": max_period,
        "labels": "labels[i, j] is the start (x0[j], y0[i])",
    }
    meta = _io.metadata(
        params,
        model=mdl,
        method=FixedStep(steps_per_period=steps_per_period),
        protocol=protocol,
        table=json.loads(json.dumps(_table_meta(periods, fractions))),
    )
    return BasinResult(
        x0=xs,
        y0=ys,
        labels=labels.reshape(grid, grid),
        periods=periods,
        fractions=fractions,
        points=points,
        max_modulus=modulus,
        stable=stable,
        final=final.reshape(grid, grid, mdl.n_state),
        s=float(s),
        state_names=tuple(mdl.state_names),
        meta=meta,
    )


def _checked(s, x0, y0, grid, n_rev, n_keep, max_period) -> tuple[int, ...]:
    """Check `basins`' inputs; returns `(grid, n_rev, n_keep, max_period)` as ints."""
    check_real("s", s, lo=0.0)
    grid = check_int("grid", grid, minimum=1)
    n_rev = check_int("n_rev", n_rev, minimum=2)
    n_keep = check_int("n_keep", n_keep, minimum=2, maximum=n_rev)
    max_period = check_int("max_period", max_period, minimum=1)
    for name, rng in (("x0", x0), ("y0", y0)):
        if len(rng) != 2:
            raise ValueError(f"'{name}' must be (min, max), got {rng!r}")
        check_real(f"{name} min", rng[0])
        check_real(f"{name} max", rng[1])
    return grid, n_rev, n_keep, max_period


def _starts(n_state: int, x0, y0, grid: int):
    """The grid's axes `xs`, `ys` (grid,), m, and its starts (grid * grid, n_state).

    Start `i * grid + j` is (xs[j], ys[i]), the rest of the state at rest.
    """
    xs = np.linspace(float(x0[0]), float(x0[1]), grid)
    ys = np.linspace(float(y0[0]), float(y0[1]), grid)
    X, Y = np.meshgrid(xs, ys)  # [i, j] = (xs[j], ys[i])
    U = np.zeros((grid * grid, n_state))
    U[:, 0], U[:, 1] = X.ravel(), Y.ravel()
    return xs, ys, U


def _attractors(mdl, params, s, table, n_steps: int, floquet: bool, shown: Progress):
    """The table's columns: periods (L,), points (L, k_max, n_state), the
    largest multiplier modulus (L,) and the stability code (L,) of each row.

    Each periodic row's multipliers come from Newton shooting, one compiled
    program per period: `shown`'s stream gets a line counting the rows done,
    with the period being shot (its first row includes the compilation).
    """
    L = len(table)
    k_max = max([k for k, _ in table] + [1])
    points = np.full((L, k_max, mdl.n_state), np.nan)
    periods = np.zeros(L, dtype=np.int64)
    modulus = np.full(L, np.nan)
    stable = np.full(L, NOT_COMPUTED, dtype=np.int64)
    sv = jnp.asarray(float(s))
    for i, (k, pts) in enumerate(table):
        periods[i] = k
        if k:
            points[i, :k] = pts
    if not floquet:
        return periods, points, modulus, stable
    # Period by period, each period's shooting program released before the
    # next one's is loaded (`release_programs`): one is held at a time. The
    # last is released too (a one-shot command's picture is drawn next).
    ks = sorted({int(k) for k in periods if k})
    n_periodic = int(np.count_nonzero(periods))
    prog = Progress(
        n_periodic,
        label="basins: Floquet multipliers",
        stream=shown.stream,
        enabled=shown.enabled and n_periodic > 0,
        unit="attractors",
    )
    prog.total_work = float(n_periodic)
    done = 0
    for j, k in enumerate(ks):
        if j:
            release_programs(shoot_lanes)
        for i in np.flatnonzero(periods == k):
            prog.update(done, done, detail=f"Newton shooting a period-{k} orbit")
            modulus[i], stable[i] = _stability(
                mdl, params, sv, table[i][1][-1], n_steps, k
            )
            done += 1
    prog.update(done, done, final=True)
    release_programs(shoot_lanes)
    return periods, points, modulus, stable


def _stability(mdl, params, sv, u, n_steps: int, k: int) -> tuple[float, int]:
    """(largest multiplier modulus, stability code) of the period-k orbit that
    Newton shooting finds from `u`; (NaN, `NOT_COMPUTED`) if it fails."""
    # The compact program: basins hold one shooting program at a time, and
    # its load is the peak of a basin map's memory.
    _, _, mono, _, _, ok = newton_shoot(
        mdl, params, sv, u, n_steps, k, stepper=COMPACT_STEPPER
    )
    if not ok:
        return np.nan, NOT_COMPUTED
    mult = sorted_eigvals(mono)
    return float(np.abs(mult[0])), stability_code(mult)


def _table_meta(periods, fractions):
    return [
        {"label": i, "period": int(k), "fraction": float(f)}
        for i, (k, f) in enumerate(zip(periods, fractions, strict=True))
    ]
