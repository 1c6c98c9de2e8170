"""Basins of attraction: which attractor each start on a grid of displacements reaches.

`basins(params, s, x0=(lo, hi), y0=(lo, hi), grid=N)` starts the model from
every (x0[j], y0[i]) on an N x N grid, the rest of the state at rest and
t = 0, runs `n_rev` periods and keeps the last `n_keep` Poincaré samples (the
paper's protocol: 500 and 125). All N^2 runs are one compiled program
(`_run_starts`, `jax.vmap` over `fixed_step_revs`), kept behind that one
function so that it can move onto the lane engine later.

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
(`rubjax._attractors.shooting.newton_shoot`) started on its last sample, with the same
model, contact law and step count as the runs.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _io
from .._checks import check_int, check_real
from .._solve import FixedStep, fixed_step_revs, resolve_steps
from .._stepper.rk4 import RK4
from .._steps import DEFAULT_STEPS_PER_PERIOD
from .._vector_field import make_model, model_params
from .shooting import classify_multipliers, newton_shoot, sorted_eigvals

__all__ = ["BasinResult", "basins"]

_SOLVER = RK4()


@eqx.filter_jit
def _run_starts(model, c, U, n_steps: int, n_trans: int, n_keep: int):
    """Every start of `U` (B, n_state) for n_trans + n_keep periods, batched.

    Returns the kept period-end states (B, n_keep, n_state) and a `Status` per
    start (B,). The one place where the batch runs (vmap today; the lane
    engine later).
    """
    T = model.period(c)

    def one(u0):
        y, ends0, _ = fixed_step_revs(model, _SOLVER, c, u0, T, n_steps, n_trans, False)
        _, ends, _ = fixed_step_revs(model, _SOLVER, c, y, T, n_steps, n_keep, False)
        return ends, jnp.concatenate([ends0, ends])

    ends, every = jax.vmap(one)(U)
    status = jax.vmap(lambda e: _first_failure(model, e, c))(every)
    return ends, status


def _first_failure(model, ends, c):
    from .._status import first_failure

    return first_failure(model.failure(ends.T, c))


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
        out = []
        for i in range(self.n_attractors):
            k = int(self.periods[i])
            pts = self.points[i, :k, :2] if k else np.zeros((0, 2))
            stab = {1: "stable", 0: "neutral", -1: "unstable"}.get(
                int(self.stable[i]), None
            )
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
        meta = {
            **self.meta,
            "kind": "basins",
            "s": float(self.s),
            "state_names": list(self.state_names),
        }
        return _io.save_npz(Path(path), meta, **self.arrays())

    @classmethod
    def load(cls, path) -> BasinResult:
        """Read a file written by `save` (checks the shapes; never unpickles).

        Args:
            path: an `.npz` written by `BasinResult.save`; anything else raises
                `ValueError`.
        """
        need = ("x0", "y0", "labels", "periods", "fractions", "points", "stable")
        arrays, meta = _io.load_npz(path, required=need)
        where = str(path)
        if meta.get("kind") != "basins":
            raise ValueError(f"{where!r} is not a rubjax basins file")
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
        for key in ("fractions", "stable"):
            if arrays[key].shape != (n_lab,):
                raise ValueError(f"{where!r}: {key!r} has shape {arrays[key].shape}")
        names = tuple(meta.get("state_names", ()))
        return cls(
            x0=arrays["x0"],
            y0=arrays["y0"],
            labels=arrays["labels"],
            periods=arrays["periods"],
            fractions=arrays["fractions"],
            points=arrays["points"],
            max_modulus=arrays.get("max_modulus", np.full(n_lab, np.nan)),
            stable=arrays["stable"],
            final=arrays.get("final", np.zeros((ny, nx, len(names)))),
            s=float(meta.get("s", np.nan)),
            state_names=names,
            meta=meta,
        )


# ---------------------------------------------------------------------------
# identification


def _period(xy, atol: float, max_period: int) -> int:
    for k in range(1, max_period + 1):
        if xy.shape[0] <= k:
            break
        if np.max(np.abs(xy[k:] - xy[:-k])) < atol:
            return k
    return 0


def _canonical(pts):
    """Rotate a cycle of k points to begin at its smallest (x, then y) point."""
    i = int(np.lexsort((pts[:, 1], pts[:, 0]))[0])
    return np.roll(pts, -i, axis=0)


def _hausdorff(a, b) -> float:
    d = np.max(np.abs(a[:, None, :] - b[None, :, :]), axis=-1)
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def _classify(ends, status, tol, max_period, reference=None):
    """Labels per start and the attractor table (period, points), canonical."""
    B = ends.shape[0]
    ok = status == 0
    xy = ends[..., :2]
    good = xy[ok]
    amp = float(np.max(np.abs(good))) if good.size else 1.0
    atol = tol * max(amp, 1e-300)
    found: list[tuple[int, np.ndarray]] = []  # (period, canonical points (k, n))
    which = np.full(B, -1)
    for b in np.flatnonzero(ok):
        k = _period(xy[b], atol, max_period)
        if k == 0:
            which[b] = -2
            continue
        pts = _canonical(ends[b, -k:])
        for i, (kk, q) in enumerate(found):
            if kk == k and _hausdorff(q[:, :2], pts[:, :2]) < atol:
                which[b] = i
                break
        else:
            found.append((k, pts))
            which[b] = len(found) - 1
    keys = [(k, float(p[0, 0]), float(p[0, 1])) for k, p in found]
    order = sorted(range(len(found)), key=lambda i: keys[i])
    table: list[tuple[int, np.ndarray | None]] = []
    new_index: dict[int, int] = {}
    if reference is not None:
        # the reference's periodic attractors keep their labels (fraction 0 here
        # if this grid does not reach them); new ones follow in canonical order
        for j, kr in enumerate(reference.periods):
            if kr <= 0:
                continue
            q = reference.points[j, : int(kr)]
            for i in order:
                k, p = found[i]
                if i not in new_index and k == kr:
                    if _hausdorff(q[:, :2], p[:, :2]) < atol:
                        new_index[i] = len(table)
                        break
            table.append((int(kr), q))
    for i in order:
        if i not in new_index:
            new_index[i] = len(table)
            table.append(found[i])
    labels = np.array([new_index.get(w, -1) if w >= 0 else w for w in which])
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
    model="lateral",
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
        model, contact, equations: as in `simulate`; defaults "lateral",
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

    Returns:
        A `BasinResult`: `labels` (N, N), the attractor table (`periods`,
        `fractions`, `points`, `stable`, `max_modulus`), `x0`, `y0`.
    """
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
    mdl = make_model(model, contact, equations)
    params = model_params(mdl, params)
    n_steps = resolve_steps(mdl, params, s, steps_per_rev, steps_per_period)
    xs = np.linspace(float(x0[0]), float(x0[1]), grid)
    ys = np.linspace(float(y0[0]), float(y0[1]), grid)
    X, Y = np.meshgrid(xs, ys)  # [i, j] = (xs[j], ys[i])
    U = np.zeros((grid * grid, mdl.n_state))
    U[:, 0], U[:, 1] = X.ravel(), Y.ravel()
    sv = jnp.asarray(float(s))
    c = mdl.coefficients(params, sv)
    ends, status = _run_starts(mdl, c, jnp.asarray(U), n_steps, n_rev - n_keep, n_keep)
    ends, status = np.asarray(ends), np.asarray(status)
    labels, table = _classify(ends, status, tol, max_period, reference)
    L = len(table)
    k_max = max([k for k, _ in table] + [1])
    points = np.full((L, k_max, mdl.n_state), np.nan)
    periods = np.zeros(L, dtype=np.int64)
    fractions = np.array([np.mean(labels == i) for i in range(L)], dtype=float)
    modulus = np.full(L, np.nan)
    stable = np.full(L, -2, dtype=np.int64)
    codes = {"stable": 1, "neutral": 0, "unstable": -1}
    for i, (k, pts) in enumerate(table):
        periods[i] = k
        if not k:
            continue
        points[i, :k] = pts
        if floquet:
            _, _, mono, _, _, ok = newton_shoot(mdl, params, sv, pts[-1], n_steps, k)
            if ok:
                mult = sorted_eigvals(mono)
                modulus[i] = float(np.abs(mult[0]))
                stable[i] = codes[classify_multipliers(mult)]
    meta = _io.metadata(
        params,
        model=mdl,
        method=FixedStep(steps_per_period=steps_per_period),
        protocol={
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
        },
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
        final=ends[:, -1].reshape(grid, grid, mdl.n_state),
        s=float(s),
        state_names=tuple(mdl.state_names),
        meta=meta,
    )


def _table_meta(periods, fractions):
    return [
        {"label": i, "period": int(k), "fraction": float(f)}
        for i, (k, f) in enumerate(zip(periods, fractions, strict=True))
    ]
