"""Lyapunov exponents from the tangent dynamics of the fixed-step RK4 map.

The exponents are those of the map that the solvers actually iterate: the
fixed-step RK4 step of `fixed_step_revs` (the same step count per revolution,
the same time since the start of the revolution), differentiated in forward
mode (`jax.jvp`, or `jax.linearize` for several tangents). The tangent
vectors ride along with the state through every step and are renormalised
once per revolution (period `model.period(c)`), in the scaled norm of
`model.scales(c)` (1 µm, 1 µm * Omega2, ... for the rotor), so that metres and
metres per second are weighed alike:

* largest exponent: one tangent vector, lambda_1 = sum(log |v_m|) / (n_keep T)
  over the kept revolutions (the tangent runs over the transient too, which
  aligns it with the most unstable direction before the average starts), or
  by default the least-squares slope of the accumulated log growth (see
  `growth_rate`: it damps the bounded oscillation of |v| that a complex pair
  of multipliers causes at periodic points);
* spectrum: n_state tangents, re-orthonormalised by QR once a revolution
  (Benettin et al. 1980; Shimada & Nagashima 1979), lambda_i =
  sum(log |R_ii|) / (n_keep T), sorted in decreasing order.

Exponents are in 1/s for the rotor models (per unit of the model's time for
others, e.g. the Lorenz system's own time).

The switched contact law has a kink (a jump in stiffness at r = R0). Forward
AD through a fixed step takes the derivative of the branch that each RK4
stage evaluates: a stage with r < R0 contributes the stiffness K1, one with
r >= R0 the stiffness K2, and the jump of the contact force across the
surface (zero here: the force is continuous) contributes no saltation term.
Because the force is continuous, the saltation matrix of the flow is the
identity, so this stage-wise derivative is the derivative of the fixed-step
map almost everywhere, and it is the limit of the smooth law's tangent as the
width -> 0 (docs/chaos.md measures both).

Batched form. `lyapunov_points` runs many points in one compiled program in
the component-major lane layout of the sweep engine, `(n_state, lanes)`.
Points are packed onto the lanes longest-first (as the sweep engine packs
them): each lane works through its queue of points, with each point's own
step count per revolution (the policy's, as in `simulate` and `sweep`), and
starts its next point as soon as one is done, so lanes never wait for the
slowest point of the grid.
"""

from __future__ import annotations

import dataclasses
import heapq

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_choice, check_int, check_real
from .._stepper.rk4 import RK4
from .._steps import DEFAULT_STEPS_PER_PERIOD, fixed_steps_array
from .._vector_field import make_model, model_params

__all__ = ["LyapunovResult", "lyapunov", "lyapunov_points"]

#: lanes per chunk of `lyapunov_points` (the sweep engine's per-device optimum)
DEFAULT_LANES = 32


@dataclasses.dataclass(frozen=True)
class LyapunovResult:
    """Exponents and Poincaré samples of a batch of points (NumPy, SI units).

    Attributes:
        exponents: (P,) largest exponent, or (P, n_state) the spectrum in
            decreasing order; 1/s for the rotor (model time units otherwise).
            NaN where the run failed.
        samples: (P, n_keep, n_state) states at t = m T over the kept
            revolutions (SI units for the rotor: m, m/s, rad, rad/s).
        status: (P,) `Status` codes (0 ok).
        final: (P, n_state) state at the end of each run.
        n_steps: (P,) fixed steps per revolution used.
    """

    exponents: np.ndarray
    samples: np.ndarray
    status: np.ndarray
    final: np.ndarray
    n_steps: np.ndarray


def _step_fn(model, solver, c, h):
    """One fixed step from t0 = k h (time since the start of the revolution)."""
    term = diffrax.ODETerm(model)

    def step(k, y):
        t0 = k * h
        y1, _, _, _, _ = solver.step(term, t0, t0 + h, y, c, None, made_jump=False)
        return y1

    return step


def _renormalise(V, scale, spectrum: bool):
    """(V normalised, log growth) in the scaled norm; QR when `spectrum`."""
    if not spectrum:
        W = V / scale
        nrm = jnp.sqrt(jnp.sum(W * W, axis=0))
        return V / nrm, jnp.log(nrm)
    W = V / scale[:, None]  # (n, m, *lanes)
    Wl = jnp.moveaxis(jnp.moveaxis(W, 0, -1), 0, -1)  # (*lanes, n, m)
    Q, R = jnp.linalg.qr(Wl)
    logs = jnp.log(jnp.abs(jnp.diagonal(R, axis1=-2, axis2=-1)))  # (*lanes, m)
    Q = jnp.moveaxis(jnp.moveaxis(Q, -1, 0), -1, 0)  # (n, m, *lanes)
    return Q * scale[:, None], jnp.moveaxis(logs, -1, 0)


def growth_rate(logs, estimator: str = "fit"):
    """Mean log growth per revolution from per-revolution logs (n, ...).

    "endpoint": the plain average, i.e. log(|v_n| / |v_0|) / n. "fit": the
    least-squares slope of the accumulated log growth against the revolution
    count (with an intercept). Both converge to the exponent; the fit
    is far less sensitive to the bounded oscillation of |v| that a
    complex or nearly degenerate pair of multipliers causes (see the module
    docstring), which dominates the end-point estimate at a periodic point.
    """
    n = logs.shape[0]
    if estimator == "endpoint" or n < 2:
        return jnp.mean(logs, axis=0)
    cum = jnp.concatenate([jnp.zeros_like(logs[:1]), jnp.cumsum(logs, axis=0)])
    x = jnp.arange(n + 1.0) - n / 2.0
    x = x.reshape(-1, *([1] * (logs.ndim - 1)))
    return jnp.sum(x * cum, axis=0) / jnp.sum(x * x)


def _initial_tangents(model, c, n_state: int, lanes: tuple, spectrum: bool):
    scale = model.scales(c)
    if spectrum:
        eye = jnp.eye(n_state).reshape(n_state, n_state, *([1] * len(lanes)))
        return eye * scale[:, None]
    # A fixed, generic direction (not aligned with any coordinate axis).
    w = jax.random.normal(jax.random.PRNGKey(0), (n_state,))
    w = (w / jnp.linalg.norm(w)).reshape(n_state, *([1] * len(lanes)))
    return jnp.broadcast_to(w * scale, (n_state, *lanes))


def _lpt_queues(work: np.ndarray, n_lanes: int) -> tuple[np.ndarray, np.ndarray]:
    """Longest-processing-time-first packing of points onto lanes.

    Returns `(queue (n_lanes, Q) point indices, -1 padded; qlen (n_lanes,))`.
    """
    heap = [(0, lane) for lane in range(n_lanes)]
    lanes: list[list[int]] = [[] for _ in range(n_lanes)]
    for p in np.argsort(-work, kind="stable"):
        load, lane = heapq.heappop(heap)
        lanes[lane].append(int(p))
        heapq.heappush(heap, (load + int(work[p]), lane))
    q = max(len(lane) for lane in lanes)
    queue = np.full((n_lanes, q), -1, dtype=np.int64)
    for i, lane in enumerate(lanes):
        queue[i, : len(lane)] = lane
    return queue, np.array([len(lane) for lane in lanes], dtype=np.int64)


def _fit_slope(cum, S_c, S_xc, n, estimator: str):
    """Slope per revolution from running sums of the accumulated log growth.

    The points are (j, cum_j), j = 0..n, cum_0 = 0 (see `growth_rate`); `n`
    may be traced (one count per lane).
    """
    n = jnp.asarray(n, dtype=float)
    if estimator == "endpoint":
        return cum / n
    m = n + 1.0
    sx = n * (n + 1) / 2.0
    sxx = n * (n + 1) * (2 * n + 1) / 6.0
    fit = (m * S_xc - sx * S_c) / (m * sxx - sx * sx)
    return jnp.where(n >= 2, fit, cum / n)


@eqx.filter_jit
def _lyapunov_queue(
    model,
    solver,
    coeffs,
    n_steps,
    y0s,
    queue,
    qlen,
    n_revs,
    n_keeps,
    max_keep,
    spectrum,
    estimator,
    block,
):
    """All points on `queue`'s lanes; each lane moves on when its point is done.

    Every lane steps with its own point's step size; at its own revolution
    ends it renormalises its tangents, records the kept samples and latches
    its status; after `n_rev` revolutions it writes its point's results and
    starts the next point of its queue (from that point's y0), so the lanes
    stay busy until the queues run dry (the sweep engine's packing).
    """
    P = n_steps.shape[0]
    n = model.n_state
    L = queue.shape[0]
    lane = jnp.arange(L)

    def gather(p):
        ps = jnp.clip(p, 0, P - 1)
        return ps, jax.tree_util.tree_map(lambda a: a[ps], coeffs)

    def fresh(p):
        ps, c = gather(p)
        return y0s[ps].T, _initial_tangents(model, c, n, (L,), spectrum)

    p0 = jnp.where(qlen > 0, queue[:, 0], -1)
    y, V = fresh(p0)
    acc0 = jnp.zeros(V.shape[1:])
    zi = jnp.zeros(L, dtype=jnp.int64)
    carry = dict(
        j=zi,
        p=p0,
        k=zi,
        r=zi,
        y=y,
        V=V,
        cum=acc0,
        S_c=acc0,
        S_xc=acc0,
        st=zi.astype(jnp.int32),
        lam=jnp.full((P, n) if spectrum else (P,), jnp.nan),
        samples=jnp.full((P, max_keep, n), jnp.nan),
        status=jnp.zeros(P, dtype=jnp.int32),
        final=jnp.zeros((P, n)),
    )

    def body(ca):
        ps, c = gather(ca["p"])
        n_l = n_steps[ps]
        n_rev, n_keep = n_revs[ps], n_keeps[ps]
        n_trans = n_rev - n_keep
        T = model.period(c)
        step = _step_fn(model, solver, c, T / n_l)
        active = ca["p"] >= 0

        def one_step(_, inner):
            y, V, k = inner
            if spectrum:
                y1, lin = jax.linearize(lambda u: step(k, u), y)
                V1 = jax.vmap(lin, in_axes=1, out_axes=1)(V)
            else:
                y1, V1 = jax.jvp(lambda u: step(k, u), (y,), (V,))
            return jnp.where(active, y1, y), jnp.where(active, V1, V), k + 1

        # `block` divides every step count, so revolution ends fall on block
        # ends and the bookkeeping below runs once per block, not per step.
        y, V, k = jax.lax.fori_loop(0, block, one_step, (ca["y"], ca["V"], ca["k"]))
        bnd = active & (k >= n_l)
        scale = jax.lax.stop_gradient(model.scales(c))
        if spectrum:
            Vn, logs = jax.lax.cond(
                jnp.any(bnd),
                lambda V: _renormalise(V, scale, True),
                lambda V: (V, jnp.zeros(V.shape[1:])),
                V,
            )
        else:
            Vn, logs = _renormalise(V, scale, False)
        V = jnp.where(bnd, Vn, V)
        r = jnp.where(bnd, ca["r"] + 1, ca["r"])
        k = jnp.where(bnd, 0, k)
        code = model.failure(y, c)
        st = jnp.where(bnd & (ca["st"] == 0), code, ca["st"])
        kept = bnd & (r > n_trans)
        jj = r - n_trans  # 1 .. n_keep on kept revolution ends
        cum = jnp.where(kept, ca["cum"] + logs, ca["cum"])
        S_c = ca["S_c"] + jnp.where(kept, cum, 0.0)
        S_xc = ca["S_xc"] + jnp.where(kept, jj * cum, 0.0)
        drop = jnp.where(kept, ps, P)  # out of bounds: dropped
        samples = (
            ca["samples"]
            .at[drop, jnp.clip(jj - 1, 0, max_keep - 1)]
            .set(y.T, mode="drop")
        )
        done = bnd & (r >= n_rev)
        lam_v = _fit_slope(cum, S_c, S_xc, n_keep, estimator) / T
        lam_v = jnp.where(st == 0, lam_v, jnp.nan)
        out = jnp.where(done, ps, P)
        lam = ca["lam"].at[out].set(lam_v.T if spectrum else lam_v, mode="drop")
        status = ca["status"].at[out].set(st, mode="drop")
        final = ca["final"].at[out].set(y.T, mode="drop")
        # Lanes that finished move on to the next point of their queue.
        j = jnp.where(done, ca["j"] + 1, ca["j"])
        nxt = jnp.where(j < qlen, queue[lane, jnp.clip(j, 0, queue.shape[1] - 1)], -1)
        p = jnp.where(done, nxt, ca["p"])
        y_new, V_new = fresh(p)
        zero = jnp.zeros_like(cum)
        return dict(
            j=j,
            p=p,
            k=jnp.where(done, 0, k),
            r=jnp.where(done, 0, r),
            y=jnp.where(done, y_new, y),
            V=jnp.where(done, V_new, V),
            cum=jnp.where(done, zero, cum),
            S_c=jnp.where(done, zero, S_c),
            S_xc=jnp.where(done, zero, S_xc),
            st=jnp.where(done, 0, st).astype(jnp.int32),
            lam=lam,
            samples=samples,
            status=status,
            final=final,
        )

    carry = jax.lax.while_loop(lambda ca: jnp.any(ca["p"] >= 0), body, carry)
    return carry["lam"], carry["samples"], carry["status"], carry["final"]


def lyapunov_points(
    model,
    coeffs,
    n_steps,
    *,
    n_rev: int = 500,
    n_keep: int = 125,
    spectrum: bool = False,
    y0=None,
    solver=None,
    lanes: int = DEFAULT_LANES,
    estimator: str = "fit",
) -> LyapunovResult:
    """Lyapunov exponents of many points in one compiled program (the sweep's form).

    Args:
        model: a model instance.
        coeffs: the points' coefficients, a pytree whose leaves are (P,) arrays
            (what `rubjax._sweep.point_coefficients` returns).
        n_steps: (P,) fixed steps per revolution of each point.
        n_rev, n_keep: revolutions integrated, and kept for the average and the
            samples (the tangent runs over all of them): ints, or (P,) arrays
            (one run length per point, still one program; `samples` then has
            max(n_keep) rows, NaN beyond a point's own n_keep).
        spectrum: the whole spectrum (QR) instead of the largest exponent.
        y0: (P, n_state) initial states (default rest; a continuation sweep
            passes each point's predecessor's final state).
        solver: a stateless fixed-step diffrax solver (default `RK4()`).
        lanes: most lanes (points side by side); fewer are used when the
            longest point bounds the run time anyway.
        estimator: "fit" (least-squares slope of the accumulated log growth,
            the default) or "endpoint" (its plain average); see `growth_rate`.

    Returns:
        A `LyapunovResult` in the order of the points.
    """
    lanes = check_int("lanes", lanes, minimum=1)
    check_choice("estimator", estimator, ("fit", "endpoint"))
    solver = RK4() if solver is None else solver
    n_steps = np.asarray(n_steps, dtype=np.int64).ravel()
    P = n_steps.size
    n_revs = np.broadcast_to(np.asarray(n_rev, dtype=np.int64), (P,))
    n_keeps = np.broadcast_to(np.asarray(n_keep, dtype=np.int64), (P,))
    if np.any(n_keeps < 1) or np.any(n_keeps > n_revs):
        raise ValueError(
            "'n_keep' must be at least 1 and at most 'n_rev' at every point, got "
            f"n_rev={n_rev!r}, n_keep={n_keep!r}"
        )
    n = model.n_state
    coeffs = jax.tree_util.tree_map(
        lambda a: np.broadcast_to(np.asarray(a, dtype=float), (P,)), coeffs
    )
    y0 = np.zeros((P, n)) if y0 is None else np.asarray(y0, dtype=float)
    if y0.shape != (P, n):
        raise ValueError(f"'y0' must have shape {(P, n)}, got {y0.shape}")
    work = n_revs * n_steps
    # Enough lanes that the queues are no longer than the longest point
    # (which bounds the run time anyway), and no more: every lane makes each
    # iteration slower (the sweep's rule, `_sweep._lane_count`).
    balanced = int(np.ceil(np.sum(work) / max(int(np.max(work)), 1)))
    lanes = max(1, min(lanes, P, balanced))
    queue, qlen = _lpt_queues(work, lanes)
    c = jax.tree_util.tree_map(jnp.asarray, coeffs)
    out = _lyapunov_queue(
        model,
        solver,
        c,
        jnp.asarray(n_steps),
        jnp.asarray(y0),
        jnp.asarray(queue),
        jnp.asarray(qlen),
        jnp.asarray(n_revs),
        jnp.asarray(n_keeps),
        int(np.max(n_keeps)),
        bool(spectrum),
        estimator,
        int(np.gcd.reduce(n_steps)),
    )
    lam, samples, status, final = (np.asarray(a) for a in out)
    if spectrum:
        lam = -np.sort(-lam, axis=-1)
    return LyapunovResult(lam, samples, status, final, n_steps.copy())


def lyapunov(
    params=None,
    s=1.0,
    *,
    model="torsional",
    contact="switched",
    equations: str = "printed",
    n_rev: int = 500,
    n_keep: int = 125,
    spectrum: bool = False,
    y0=None,
    steps_per_rev: int | None = None,
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD,
    solver=None,
    estimator: str = "fit",
    full_output: bool = False,
):
    """Lyapunov exponents at one speed (or a 1-D array of speeds), in 1/s.

    Args:
        params: parameters of the model; None (default) is the model's default
            (Table 1 `Params()` for the rotor).
        s: speed ratio (dimensionless, >= 0; default 1.0), a scalar or a 1-D
            array of P speeds (one compiled program for all).
        model, contact, equations: as in `simulate` (or a model instance, e.g.
            `rubjax.examples.Lorenz()`); defaults "torsional", "switched",
            "printed".
        n_rev: revolutions (periods) integrated from `y0` (or one per speed);
            default 500.
        n_keep: the last revolutions, over which the exponents are averaged
            (or one per speed; still one compiled program); default 125.
        spectrum: return all n_state exponents (QR), largest first (default
            False: the largest only).
        y0: initial state (n_state,) or (P, n_state), SI units; None (default)
            is rest.
        steps_per_rev: override the fixed-step count per revolution; None
            (default) uses the policy.
        steps_per_period: steps per fastest natural period (the policy);
            default 48.
        solver: fixed-step solver; None (default) is `RK4()`, as `simulate`.
        estimator: "fit" (default) or "endpoint" (see `growth_rate`).
        full_output: return the whole `LyapunovResult` (samples, status);
            default False.

    Returns:
        The largest exponent (a float; (P,) for an array of speeds), or the
        spectrum (n_state,) / (P, n_state); NaN where the run failed.
    """
    mdl = make_model(model, contact, equations)
    params = model_params(mdl, params)
    scalar = np.ndim(s) == 0
    s_arr = np.atleast_1d(np.asarray(check_real("s", s, lo=0.0), dtype=float))
    if s_arr.ndim != 1:
        raise ValueError(f"'s' must be a scalar or 1-D, got shape {s_arr.shape}")
    if steps_per_rev is not None:
        n_steps = np.full(
            s_arr.shape, check_int("steps_per_rev", steps_per_rev, minimum=1)
        )
    else:
        n_steps = np.broadcast_to(
            fixed_steps_array(mdl, params, s_arr, steps_per_period), s_arr.shape
        )
    coeffs = _point_coefficients(mdl, params, s_arr)
    if y0 is not None:
        y0 = np.broadcast_to(np.asarray(y0, dtype=float), (s_arr.size, mdl.n_state))
    res = lyapunov_points(
        mdl,
        coeffs,
        n_steps,
        n_rev=n_rev,
        n_keep=n_keep,
        spectrum=spectrum,
        y0=y0,
        solver=solver,
        lanes=min(DEFAULT_LANES, s_arr.size),
        estimator=estimator,
    )
    if full_output:
        return res
    out = res.exponents
    return (float(out[0]) if not spectrum else out[0]) if scalar else out


@eqx.filter_jit
def _coefficients_jit(model, params, s):
    c = model.coefficients(params, s)
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, s.shape), c)


def _point_coefficients(model, params, s):
    """Coefficients of each speed, (P,) leaves (one compiled program)."""
    return jax.device_get(_coefficients_jit(model, params, jnp.asarray(s)))
