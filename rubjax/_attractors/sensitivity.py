"""What moves a bifurcation: its location's derivative in every parameter at once.

A bifurcation of a period-k orbit is a root of the augmented system

    H(z, p; theta) = (Phi_k(z; p, theta) - z, g(z, p; theta)) = 0

in the unknowns (z, p): z the state on the Poincaré section scaled by the
model's `scales` (as in `rubjax._attractors.arclength`), p the branch's
parameter, theta every other parameter. The test function g is

* fold / period doubling: Re(lambda) - 1 / Re(lambda) + 1, lambda the
  multiplier of the scaled monodromy M = dPhi_k/dz nearest +1 / -1;
* Neimark-Sacker: |lambda| - 1 of the complex pair nearest the unit circle;
* grazing: the switching function at the orbit's extremum nearest zero,
  parabola-refined (`rubjax._attractors.grazing.surface_extrema`), the same
  test function the continuation locates; over the unit length scale.

By the implicit function theorem the location's derivative in all the
parameters is one linear solve,

    A [dz; dp] = -[Phi_theta; g_theta],   A = [[M - I, Phi_p], [g_z, g_p]],

A being the Newton matrix of the augmented system, nonsingular at a generic
bifurcation of its type. Phi's derivatives in (z, p, theta) are one forward-AD
pass (n + 1 + P tangents, `jax.jacfwd`) through the same fixed RK4 steps, cut
at the contact switch, that the continuation integrates. The multiplier's
derivatives come from its eigenvectors, d lambda = u^T (dM) v / (u^T v)
(u the left, v the right eigenvector): dM v in every direction is the
directional second derivative D^2 Phi[v, .], a Jacobian of a Jacobian-vector
product (n + 1 + P second-order tangents, two for a complex v), not a full
Hessian. For a grazing g's gradient comes with Phi's: the extremum's index
(an argmin) is piecewise constant, and the refined value's derivative there is
the envelope theorem's.

Each parameter theta_i is differentiated in the form theta_i = theta0_i +
sigma_i eps_i, sigma_i = |theta0_i| (1 where theta0_i = 0: alpha = 0 deg), so
that the columns of the solve are O(1) whatever the parameter's unit. The
answers are in SI (the location's unit per the parameter's `Params` unit) and
relative, theta0 / value * d value / d theta.

`locate_bifurcation` re-locates the same bifurcation at other parameters (a
batch of them in one compiled program per Newton iteration, with the
sensitivities' first-order prediction as the start), by Newton on the
augmented system; a lane that does not converge, or whose critical
multiplier leaves +1, -1 or the unit circle, says so in `ok`. Its step count
is traced for the smooth types (`rubjax._attractors.convergence`), so the step
check at twice the steps reuses the compiled program.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._contact import make_contact
from .._fixed_run import run_fixed_steps
from .._io import versions
from .._sweep import Progress
from .._vector_field import AbstractModel, make_model, model_params
from .bifurcations import BIFURCATION_TYPES, CRITICAL_TOL
from .branch_result import BranchResult
from .grazing import surface_extrema
from .lane_newton import COMPACT_STEPPER
from .shooting import check_param_name, with_param

__all__ = [
    "BifurcationSensitivity",
    "bifurcation_sensitivity",
    "locate_bifurcation",
    "sensitivity_at",
]

#: the steps: the shooting's, cut at the contact switch, with the cut's parts
#: in a loop, whose second-order program compiles in a fraction of the time
#: of the written-out steps' (the results differ from the continuation's in
#: the last bits only)
STEPPER = COMPACT_STEPPER

#: Newton's step tolerance on the scaled unknowns (the continuation's `tol`)
NEWTON_TOL = 1e-10

#: the largest residual of a converged point: |Phi_k(z) - z| (scaled state)
#: and |g| (the multiplier's, or the graze over the length scale)
RESIDUAL_TOL = 1e-8

#: Newton iterations before a lane counts as not converged
MAX_ITER = 16


@dataclasses.dataclass(frozen=True)
class BifurcationSensitivity:
    """A bifurcation's location and its derivative in every parameter.

    Attributes:
        type: "fold", "period-doubling", "neimark-sacker" or "grazing".
        param: the branch's parameter ("s", or a `Params` field).
        value: the bifurcation's location in `param` (its unit), as Newton on
            the augmented system puts it at `steps_per_rev`.
        period: the period of the bifurcating orbit, in forcing periods.
        state: (n_state,) SI, the orbit's state on the section there.
        names: the parameters differentiated (all but `param`; "s" among
            them when `param` is not "s").
        sensitivity: name -> d value / d theta, SI (value's unit per the
            parameter's `Params` unit: per degree for alpha).
        relative: name -> theta / value * d value / d theta (dimensionless).
        step_change: the largest change of `relative` when everything is
            recomputed at twice the steps per revolution (NaN if not run).
        steps_per_rev: fixed RK4 steps per forcing period.
        model: the model instance; params: its parameters at the point
            (`param` set to `value` when it is a field); s: the speed ratio
            there (`value` when `param` is "s").
        meta: JSON-ready: params, model, protocol (how it was computed).
        multiplier: the critical multiplier at the point (complex; NaN for
            a grazing's, which is not a multiplier crossing).
        step_shift: the location's change at twice the steps (NaN if not run).
        state_sensitivity: (n_state, len(names)) d state / d theta, SI (the
            state's units per the parameter's): with `sensitivity`, the first-
            order prediction `locate_bifurcation` starts Newton from.
    """

    type: str
    param: str
    value: float
    period: int
    state: np.ndarray
    names: tuple[str, ...]
    sensitivity: dict[str, float]
    relative: dict[str, float]
    step_change: float
    steps_per_rev: int
    model: AbstractModel
    params: object
    s: float
    meta: dict
    multiplier: complex = complex(math.nan, math.nan)
    step_shift: float = math.nan
    state_sensitivity: np.ndarray | None = None

    def to_dict(self) -> dict:
        """JSON-ready: type, param, value, sensitivity, relative, step_change,
        step_shift, period, steps_per_rev, state, names, multiplier ([re, im];
        None for a grazing) and meta (NaN as None)."""
        m = self.multiplier
        return {
            "type": self.type,
            "param": self.param,
            "value": float(self.value),
            "sensitivity": {k: _json(v) for k, v in self.sensitivity.items()},
            "relative": {k: _json(v) for k, v in self.relative.items()},
            "step_change": _json(self.step_change),
            "step_shift": _json(self.step_shift),
            "period": int(self.period),
            "steps_per_rev": int(self.steps_per_rev),
            "state": [float(x) for x in np.asarray(self.state)],
            "names": list(self.names),
            "multiplier": None if np.isnan(m) else [float(m.real), float(m.imag)],
            "meta": self.meta,
        }


def _json(x):
    x = float(x)
    return x if math.isfinite(x) else None


# -- the compiled derivatives --------------------------------------------------


class _Static(NamedTuple):
    """What the compiled programs are specialised on (all static)."""

    param: str
    names: tuple[str, ...]
    grazing: bool
    k: int
    #: steps per period when static (a grazing records every step); None
    #: when the step count is passed traced (one program for every count)
    n_steps: int | None


def _set_values(params, s, names, values):
    """`(params, s)` with each of `names` ("s" or a field) set to `values`."""
    fields = [(n, v) for n, v in zip(names, values, strict=True) if n != "s"]
    for n, v in zip(names, values, strict=True):
        if n == "s":
            s = v
    if fields:
        params = eqx.tree_at(
            lambda q: tuple(getattr(q, n) for n, _ in fields),
            params,
            tuple(v for _, v in fields),
        )
    return params, s


def _theta0(params, s, names):
    """The parameters' values (P,) and their scales sigma (P,)."""
    t0 = jnp.stack(
        [jnp.asarray(s if n == "s" else getattr(params, n), float) for n in names]
    ) if names else jnp.zeros((0,))  # fmt: skip
    return t0, jnp.where(t0 != 0.0, jnp.abs(t0), 1.0)


def _lane_map(model, params, s, scale, ps, n_steps, st: _Static):
    """The lane's map x = (z, p / ps, eps) -> Phi_k / scale (and g for a grazing)."""
    t0, sig = _theta0(params, s, st.names)
    n = scale.shape[0]

    def F(x):
        z, p, eps = x[:n], x[n] * ps, x[n + 1 :]
        prm, sv = _set_values(params, s, st.names, list(t0 + sig * eps))
        prm, sv = with_param(prm, sv, st.param, p)
        c = model.coefficients(prm, jnp.asarray(sv, float))
        steps = n_steps if st.n_steps is None else st.n_steps
        y, _, _, every = run_fixed_steps(
            model, STEPPER, c, z * scale, steps, st.k, st.grazing
        )
        if not st.grazing:
            return y / scale
        g = surface_extrema(model.surface(every[0].T, c)) / scale[0]
        return jnp.append(y / scale, g)

    return F, t0, sig


def _x0(z, p, ps, n_names):
    return jnp.concatenate([z, jnp.reshape(p / ps, (1,)), jnp.zeros(n_names)])


@eqx.filter_jit
def _lanes(model, params, s, z, p, V, scale, ps, n_steps, st: _Static):
    """Per lane (leading axis B of params' leaves, s, z, p, V): the map's value
    (n, and g for a grazing), its Jacobian in x = (z, p/ps, eps), (n [+ 1],
    n + 1 + P), the scales sigma (P,) and, per vector v of V (B, m, n), the
    directional second derivatives D^2 Phi[v, e_j] in every direction e_j of
    x, (m, n, n + 1 + P): dM v in every direction (m = 0 for a grazing).

    One program for both orders: V are the eigenvectors of the previous
    evaluation's monodromy (`_solve` iterates until they are the point's)."""

    def one(prm, sv, zz, pp, vs):
        F, _, sig = _lane_map(model, prm, sv, scale, ps, n_steps, st)
        x = _x0(zz, pp, ps, len(st.names))

        def both(y):
            def dm_v(v):
                vx = jnp.zeros_like(y).at[: v.shape[0]].set(v)
                return jax.jvp(F, (y,), (vx,))[1][: v.shape[0]]

            f = F(y)
            d = jax.vmap(dm_v)(vs) if vs.shape[0] else jnp.zeros((0, zz.shape[0]))
            return (f, d), f

        (J, D2), f = jax.jacfwd(both, has_aux=True)(x)
        return f, J, D2, sig

    return jax.vmap(one)(params, s, z, p, V)


# -- the augmented system, lane by lane ------------------------------------------


def _critical_index(kind, lam):
    """Per lane, the index of the critical multiplier of `lam` (B, n)."""
    if kind == "fold":
        return np.argmin(np.abs(lam - 1.0), axis=1)
    if kind == "period-doubling":
        return np.argmin(np.abs(lam + 1.0), axis=1)
    cplx = np.abs(lam.imag) > 1e-9 * np.maximum(1.0, np.abs(lam))
    far = np.where(cplx & (lam.imag > 0), np.abs(np.abs(lam) - 1.0), np.inf)
    return np.argmin(far, axis=1)


def _eigen(kind, M):
    """Per lane: the critical multiplier (B,), its right and left eigenvectors
    v, u (B, n), normalised so that u^T v = 1."""
    lam, vr = np.linalg.eig(M)
    i = _critical_index(kind, lam)
    rows = np.arange(M.shape[0])
    lc = lam[rows, i]
    v = vr[rows, :, i]
    laml, vl = np.linalg.eig(np.swapaxes(M, 1, 2))
    j = np.argmin(np.abs(laml - lc[:, None]), axis=1)
    u = vl[rows, :, j]
    if kind != "neimark-sacker":
        # a real multiplier of a real matrix: real eigenvectors
        lc, v, u = lc.real + 0j, v.real + 0j, u.real + 0j
    norm = np.einsum("bi,bi->b", u, v)
    return lam, lc, v, u / norm[:, None]


@dataclasses.dataclass
class _Eval:
    """The augmented system at the lanes' points (scaled unknowns)."""

    H: np.ndarray  # (B, n + 1) residual
    A: np.ndarray  # (B, n + 1, n + 1) Newton matrix
    rhs: np.ndarray  # (B, n + 1, P): -[Phi_eps; g_eps]
    sig: np.ndarray  # (B, P)
    mult: np.ndarray  # (B,) complex critical multiplier (NaN for a grazing)
    ok: np.ndarray  # (B,) bool: the critical multiplier is where it belongs
    V: object  # the eigenvectors of this point's monodromy, for the next one


def _evaluate(model, kind, params, s, z, p, V, scale, ps, n_steps, st) -> _Eval:
    """The augmented system at the lanes' points, its multiplier's derivative
    from the eigenvectors V (B, m, n) (those of the point's monodromy once
    `_solve` has iterated), and the eigenvectors of this point's monodromy."""
    out, J, D2, sig = _lanes(
        model, params, s, z, p, jnp.asarray(V.arr), scale, ps, n_steps, st
    )
    out, J, D2, sig = (np.asarray(a) for a in (out, J, D2, sig))
    B, n = z.shape
    phi, Jphi = out[:, :n], J[:, :n]
    if st.grazing:
        g, grad = out[:, n], J[:, n]
        mult = np.full(B, complex(math.nan, math.nan))
        ok = np.isfinite(g)
        V_new = V
    else:
        cplx = kind == "neimark-sacker"
        # the multiplier and its derivative by the eigenvectors of V's point
        dMv = D2[:, 0] + 1j * D2[:, 1] if cplx else D2[:, 0] + 0j
        dlam = np.einsum("bi,bij->bj", V.u, dMv)
        _, mult, v_new, u_new = _eigen(kind, Jphi[:, :, :n])
        parts = [v_new.real, v_new.imag] if cplx else [v_new.real]
        V_new = _Vectors(np.stack(parts, axis=1), u_new)
        if kind == "neimark-sacker":
            g = np.abs(mult) - 1.0
            grad = np.real(np.conj(mult)[:, None] * dlam) / np.abs(mult)[:, None]
            ok = (np.abs(mult.imag) > 1e-9) & (np.abs(g) < CRITICAL_TOL)
        else:
            target = 1.0 if kind == "fold" else -1.0
            g = mult.real - target
            grad = dlam.real
            ok = np.abs(mult - target) < CRITICAL_TOL
    H = np.concatenate([phi - z, g[:, None]], axis=1)
    top = Jphi[:, :, : n + 1].copy()
    top[:, :, :n] -= np.eye(n)
    A = np.concatenate([top, grad[:, None, : n + 1]], axis=1)
    rhs = -np.concatenate([Jphi[:, :, n + 1 :], grad[:, None, n + 1 :]], axis=1)
    ok = ok & np.all(np.isfinite(H), axis=1)
    return _Eval(H, A, rhs, sig, mult, ok, V_new)


@dataclasses.dataclass
class _Vectors:
    """The eigenvectors one evaluation carries to the next: the right ones as
    the program takes them (real and imaginary parts, (B, 1 or 2, n)), the
    left ones, normalised to u^T v = 1, in NumPy (B, n)."""

    arr: np.ndarray
    u: np.ndarray


def _placeholder(kind, B, n) -> _Vectors:
    """Eigenvectors for the first evaluation, which only computes them."""
    m = 0 if kind == "grazing" else 2 if kind == "neimark-sacker" else 1
    return _Vectors(np.zeros((B, m, n)), np.zeros((B, n), complex))


@dataclasses.dataclass
class _Solved:
    """Newton's answer per lane."""

    z: np.ndarray  # (B, n) scaled state
    p: np.ndarray  # (B,) the parameter
    ok: np.ndarray  # (B,) bool
    dX: np.ndarray  # (B, n + 1, P) d(z, p/ps)/d eps at the root
    sig: np.ndarray  # (B, P)
    mult: np.ndarray  # (B,) complex
    iterations: int


def _solve(model, kind, params, s, z, p, scale, ps, n_steps, st) -> _Solved:
    """Newton on the augmented system from (z, p), every lane at once.

    The first evaluation only gives the monodromy's eigenvectors (the
    multiplier's derivative needs them); each later one uses the previous
    one's. A lane stops moving once its step meets `NEWTON_TOL`; one more
    evaluation at the root, with the root's own eigenvectors, gives the
    sensitivities and the residual check. A lane that meets a singular or
    non-finite system, or runs past `MAX_ITER`, is reported not ok.
    """
    B, n = z.shape
    z, p = np.array(z, float), np.array(p, float)
    done = np.zeros(B, bool)
    failed = np.zeros(B, bool)
    ps_ = jnp.asarray(ps, float)

    def evaluate(V):
        return _evaluate(
            model, kind, params, s, jnp.asarray(z), jnp.asarray(p), V, scale, ps_,
            n_steps, st,
        )  # fmt: skip

    ev = evaluate(_placeholder(kind, B, n))
    if kind != "grazing":  # a grazing's gradient needs no eigenvectors
        ev = evaluate(ev.V)
    iterations = 0
    while iterations < MAX_ITER and not np.all(done | failed):
        iterations += 1
        for b in np.flatnonzero(~done & ~failed):
            step = _newton_step(ev.A[b], ev.H[b])
            if step is None:
                failed[b] = True
                continue
            X = np.append(z[b], p[b] / ps)
            z[b] = z[b] + step[:n]
            p[b] = p[b] + step[n] * ps
            done[b] = np.max(np.abs(step)) < NEWTON_TOL * (1.0 + np.max(np.abs(X)))
        ev = evaluate(ev.V)
    P = len(st.names)
    dX = np.full((B, n + 1, P), np.nan)
    for b in np.flatnonzero(done & ~failed):
        try:
            dX[b] = np.linalg.solve(ev.A[b], ev.rhs[b])
        except np.linalg.LinAlgError:
            failed[b] = True
    good = ev.ok & (np.max(np.abs(ev.H), axis=1) < RESIDUAL_TOL)
    return _Solved(z, p, done & good & ~failed, dX, ev.sig, ev.mult, iterations)


def _newton_step(A, H):
    """The Newton step -A^-1 H, or None for a singular or non-finite system."""
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(H))):
        return None
    try:
        step = np.linalg.solve(A, -H)
    except np.linalg.LinAlgError:
        return None
    return step if np.all(np.isfinite(step)) else None


# -- batches of parameters ---------------------------------------------------------


def _batch_size(params, s) -> int:
    sizes = {
        int(np.shape(a)[0]) for a in jax.tree_util.tree_leaves(params) if np.ndim(a)
    }
    if np.ndim(s):
        sizes.add(int(np.shape(s)[0]))
    sizes.discard(1)
    if len(sizes) > 1:
        raise ValueError(f"the parameters' batch axes disagree: sizes {sorted(sizes)}")
    for a in [*jax.tree_util.tree_leaves(params), s]:
        if np.ndim(a) > 1:
            raise ValueError(
                "a parameter carries more than one batch axis: give each field "
                "a scalar or a (B,) array"
            )
    return sizes.pop() if sizes else 1


def _broadcast(params, s, B):
    """params with every leaf (B,), and s (B,)."""
    params = jax.tree_util.tree_map(
        lambda a: jnp.broadcast_to(jnp.asarray(a, float), (B,)), params
    )
    return params, jnp.broadcast_to(jnp.asarray(s, float), (B,))


def _lane(params, i):
    return jax.tree_util.tree_map(lambda a: a[i], params)


# -- the public functions ----------------------------------------------------------


def _numeric_names(params) -> tuple[str, ...]:
    """Every numeric field of `params` that holds a value (not None)."""
    names = getattr(type(params), "NUMERIC", None)
    if names is None:
        names = [
            f.name
            for f in dataclasses.fields(params)
            if not f.metadata.get("static", False)
        ]
    return tuple(
        n
        for n in names
        if getattr(params, n, None) is not None
        and isinstance(getattr(params, n), jax.Array | np.ndarray | float)
    )


def _default_names(params, param) -> tuple[str, ...]:
    names = tuple(n for n in _numeric_names(params) if n != param)
    return names if param == "s" else (*names, "s")


def _check_names(params, param, names) -> tuple[str, ...]:
    if names is None:
        return _default_names(params, param)
    if isinstance(names, str):
        names = tuple(n.strip() for n in names.split(",") if n.strip())
    names = tuple(names)
    allowed = _default_names(params, param)
    for n in names:
        if n == param:
            raise ValueError(
                f"cannot differentiate in {n!r}: it is the branch's parameter"
            )
        if n not in allowed:
            raise ValueError(
                f"cannot differentiate in {n!r}: not one of {', '.join(allowed)}"
            )
    if len(set(names)) != len(names):
        raise ValueError(f"a parameter is named twice in {names}")
    return names


def _model_from_meta(meta: dict, where: str) -> AbstractModel:
    """The model a branches file was computed with, rebuilt exactly, or
    `ValueError` saying why it cannot be."""
    settings = meta.get("model_settings")
    name = meta.get("model")
    if not isinstance(settings, dict) or not isinstance(name, str):
        raise ValueError(
            f"{where}: the file's meta does not describe its model; pass model="
        )
    contact = settings.get("contact")
    try:
        if not isinstance(contact, dict):
            raise ValueError("no contact law")
        law = make_contact(contact.get("name"), contact.get("width"))
        mdl = make_model(name, law, settings.get("equations", "printed"))
    except (ValueError, TypeError, KeyError) as err:
        raise ValueError(
            f"{where}: cannot rebuild the model {name!r} from the file's meta "
            f"({err}); pass model= (the model instance the branches were "
            "computed with)"
        ) from None
    if _jsonable(mdl.to_dict()) != _jsonable(settings):
        raise ValueError(
            f"{where}: the model rebuilt from the file's meta ({mdl.to_dict()}) "
            f"is not the file's ({settings}); pass model="
        )
    return mdl


def _jsonable(d):
    import json

    return json.loads(json.dumps(d))


def _params_from_meta(mdl, meta: dict, where: str):
    values = meta.get("params")
    if not isinstance(values, dict):
        raise ValueError(f"{where}: the file's meta has no parameters; pass params=")
    try:
        return mdl.params_type(**values)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"{where}: cannot rebuild the parameters from the file's meta ({err}); "
            "pass params="
        ) from None


def _pick(res: BranchResult, kind: str, near: float, where: str) -> int:
    if kind not in BIFURCATION_TYPES:
        raise ValueError(
            f"'type' must be one of {', '.join(BIFURCATION_TYPES)}, got {kind!r}"
        )
    types = [str(t) for t in res.bif_type]
    idx = [i for i, t in enumerate(types) if t == kind]
    if not idx:
        present = sorted(set(types))
        listed = (
            ", ".join(
                f"{t} at {res.param} = "
                + ", ".join(
                    f"{v:.8g}"
                    for v, u in zip(res.bif_param, types, strict=True)
                    if u == t
                )
                for t in present
            )
            or "none"
        )
        raise ValueError(f"{where} has no located {kind}; it has: {listed}")
    return min(idx, key=lambda i: abs(float(res.bif_param[i]) - float(near)))


def bifurcation_sensitivity(
    branches,
    *,
    type: str,
    near: float,
    names=None,
    params=None,
    model=None,
    step_check: bool = True,
    progress: bool = False,
) -> BifurcationSensitivity:
    """The derivative of a located bifurcation's place in every parameter.

    Args:
        branches: a `BranchResult`, or the path of a branches file
            (`BranchResult.save`, `rubjax branches`).
        type: "fold", "period-doubling", "neimark-sacker" or "grazing".
        near: the located bifurcation of that type nearest this value of the
            branch's parameter is taken.
        names: the parameters to differentiate in (a sequence, or one
            comma-separated string); None (default) is every numeric field of
            the parameters but the branch's own, and "s" when the branch is
            not in s.
        params: the branch's parameters; None (default) rebuilds them from
            the file's meta.
        model: the model instance; None (default) rebuilds it from the
            file's meta (`ValueError` if the meta cannot give it back
            exactly, as for a model that is not a rotor model).
        step_check: also relocate it and recompute everything at twice the
            steps per revolution (`step_change`, `step_shift`); default True.
        progress: print what runs to stderr (default False).

    Returns:
        A `BifurcationSensitivity`.

    Raises:
        ValueError: for an unknown type, a branch with no bifurcation of that
            type (naming those it has), or a point Newton does not converge to.
    """
    t_start = time.perf_counter()
    where = (
        "the branches" if isinstance(branches, BranchResult) else repr(str(branches))
    )
    res = (
        branches if isinstance(branches, BranchResult) else BranchResult.load(branches)
    )
    i = _pick(res, type, near, where)
    meta = res.meta
    mdl = _model_from_meta(meta, where) if model is None else make_model(model)
    base = _params_from_meta(mdl, meta, where) if params is None else params
    base = model_params(mdl, base)
    param = res.param
    check_param_name(base, param)
    protocol = meta.get("protocol", {})
    n_steps = protocol.get("steps_per_rev")
    if n_steps is None:
        raise ValueError(f"{where}: the file's protocol has no steps_per_rev")
    n_steps = int(n_steps)
    s0 = float(protocol.get("s", 1.0))
    bid = int(res.bif_branch[i])
    on_branch = res.period[res.branch == bid]
    k = int(on_branch[0]) if on_branch.size else int(protocol.get("period", 1))
    value0 = float(res.bif_param[i])
    names = _check_names(base, param, names)
    shown = _printer(progress)
    shown(
        f"{type} at {param} = {value0:.8g} (branch {bid}, period {k}): Newton on "
        f"the augmented system, {len(names)} parameters, {n_steps} steps a period"
    )
    setup = _Setup(mdl, type, param, names, k, s0)
    at = _at_point(setup, base, value0, np.asarray(res.bif_state[i]), n_steps, where)
    doubled = None
    if step_check:
        shown(f"the step check: the same at {2 * n_steps} steps a period")
        doubled = _at_point(setup, base, at.value, at.state, 2 * n_steps, where)
    elapsed = time.perf_counter() - t_start
    shown(f"done in {elapsed:.1f} s: {type} at {param} = {at.value:.10g}")
    protocol_out = {
        "kind": "bifurcation sensitivity (implicit function theorem)",
        "type": type,
        "near": float(near),
        "branch": bid,
        "period": k,
        "param": param,
        "located_in_file": value0,
        "value": at.value,
        "steps_per_rev": n_steps,
        "newton_iterations": at.iterations,
        "newton_tol": NEWTON_TOL,
        "residual_tol": RESIDUAL_TOL,
        "step_check_steps_per_rev": 2 * n_steps if step_check else None,
        "value_at_twice_steps": None if doubled is None else doubled.value,
        "relative_at_twice_steps": None
        if doubled is None
        else {n: _json(v) for n, v in doubled.relative.items()},
        "branches_protocol": protocol,
        "seconds": elapsed,
    }
    meta_out = {
        "params": base.to_dict(),
        "model": mdl.name,
        "model_settings": mdl.to_dict(),
        "protocol": protocol_out,
        "versions": versions(),
    }
    return _result(setup, base, at, doubled, n_steps, meta_out)


@dataclasses.dataclass(frozen=True)
class _Setup:
    """What a bifurcation's re-solves share: the model, the type, the branch's
    parameter, the parameters differentiated, the period, the branch's s."""

    model: AbstractModel
    kind: str
    param: str
    names: tuple[str, ...]
    k: int
    s: float

    def static(self, n_steps: int, names=None) -> _Static:
        grazing = self.kind == "grazing"
        names = self.names if names is None else names
        return _Static(self.param, names, grazing, self.k, n_steps if grazing else None)

    def point(self, params, value):
        """(params, s) at the parameter's value `value` (traced or not)."""
        return with_param(params, self.s, self.param, jnp.asarray(value, float))


@dataclasses.dataclass(frozen=True)
class _At:
    """One located bifurcation and its derivatives (one lane)."""

    value: float
    state: np.ndarray  # (n,) SI
    sensitivity: dict[str, float]
    relative: dict[str, float]
    dstate: np.ndarray  # (n, P) SI per parameter unit
    mult: complex
    iterations: int


def _scale(model, params, s):
    return jnp.asarray(model.scales(model.coefficients(params, jnp.asarray(s, float))))


def _p_scale(value: float) -> float:
    return abs(value) if value != 0.0 else 1.0


def _steps_arg(st: _Static, n_steps: int):
    return None if st.n_steps is not None else jnp.asarray(n_steps, jnp.int32)


def _lanes_solve(setup, params_b, s_b, z, p, scale, ps, n_steps, names=None):
    st = setup.static(n_steps, names)
    return _solve(
        setup.model, setup.kind, params_b, s_b, z, p, scale, ps,
        _steps_arg(st, n_steps), st,
    )  # fmt: skip


def _derivatives(setup, solved: _Solved, b, scale, ps, names):
    """(sensitivity, relative, dstate) of lane b of a solve."""
    value = float(solved.p[b])
    dX = solved.dX[b] / solved.sig[b][None, :]  # per parameter unit
    dp = ps * dX[-1]
    dstate = np.asarray(scale)[:, None] * dX[:-1]
    sens = {n: float(dp[j]) for j, n in enumerate(names)}
    return sens, dstate, value


def _at_point(setup: _Setup, base, value, state, n_steps, where) -> _At:
    """Newton from (state, value) at `n_steps`, and the derivatives there."""
    prm, sv = setup.point(base, value)
    scale = _scale(setup.model, prm, sv)
    ps = _p_scale(value)
    prm_b, s_b = _broadcast(base, setup.s, 1)
    z = (np.asarray(state) / np.asarray(scale))[None]
    solved = _lanes_solve(setup, prm_b, s_b, z, np.array([value]), scale, ps, n_steps)
    if not solved.ok[0]:
        raise ValueError(
            f"{where}: Newton on the augmented system did not converge to the "
            f"{setup.kind} at {setup.param} = {value:.8g} with {n_steps} steps a "
            f"period ({solved.iterations} iterations)"
        )
    sens, dstate, v = _derivatives(setup, solved, 0, scale, ps, setup.names)
    theta = _theta_values(base, setup, v)
    rel = {n: float(theta[n] / v * sens[n]) if v != 0 else math.nan for n in sens}
    return _At(
        v, solved.z[0] * np.asarray(scale), sens, rel, dstate,
        complex(solved.mult[0]), solved.iterations,
    )  # fmt: skip


def _theta_values(params, setup: _Setup, value) -> dict[str, float]:
    """Each differentiated parameter's value at the point."""
    prm, sv = setup.point(params, value)
    return {
        n: float(np.asarray(sv if n == "s" else getattr(prm, n))) for n in setup.names
    }


def _result(setup: _Setup, base, at: _At, doubled, n_steps, meta):
    prm, sv = setup.point(base, at.value)
    change = shift = math.nan
    if doubled is not None:
        change = max(
            (abs(doubled.relative[n] - at.relative[n]) for n in setup.names),
            default=0.0,
        )
        shift = doubled.value - at.value
    return BifurcationSensitivity(
        type=setup.kind,
        param=setup.param,
        value=at.value,
        period=setup.k,
        state=at.state,
        names=setup.names,
        sensitivity=at.sensitivity,
        relative=at.relative,
        step_change=float(change),
        steps_per_rev=int(n_steps),
        model=setup.model,
        params=prm,
        s=float(np.asarray(sv)),
        meta=meta,
        multiplier=at.mult,
        step_shift=float(shift),
        state_sensitivity=at.dstate,
    )


def _setup_of(sens: BifurcationSensitivity) -> _Setup:
    # for a branch in s, `sens.s` is the located value: the unknown replaces it
    return _Setup(sens.model, sens.type, sens.param, sens.names, sens.period, sens.s)


def _prediction(sens: BifurcationSensitivity, params_b, s_b, B):
    """The first-order prediction (state (B, n), value (B,)) at the lanes'
    parameters, from `sens`'s point and derivatives."""
    value = np.full(B, sens.value)
    state = np.tile(np.asarray(sens.state, float), (B, 1))
    if sens.state_sensitivity is None:
        return state, value
    for j, n in enumerate(sens.names):
        new = np.asarray(s_b if n == "s" else getattr(params_b, n), float)
        old = float(sens.s if n == "s" else np.asarray(getattr(sens.params, n)))
        d = new - old
        value = value + sens.sensitivity[n] * d
        state = state + d[:, None] * sens.state_sensitivity[:, j][None, :]
    return state, value


def locate_bifurcation(
    sens: BifurcationSensitivity, params, *, s=None, steps_per_rev=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same bifurcation re-located at other parameters, a batch at once.

    Newton on the augmented system from `sens`'s first-order prediction
    (its point moved by its sensitivities), every lane in one compiled
    program per iteration.

    Args:
        sens: a `BifurcationSensitivity` (its point, type, period, model).
        params: the parameters (the model's class); any field may carry a
            leading batch axis (B,), the others broadcast. The branch's own
            parameter's field, if it is one, is the unknown: its value is
            ignored.
        s: the speed ratio when the branch is not in s (None: `sens.s`); a
            scalar or (B,).
        steps_per_rev: steps per forcing period (None: `sens.steps_per_rev`).

    Returns:
        `(values, states, ok)`: (B,) the location in the branch's parameter,
        (B, n_state) SI the orbit there, and (B,) bool, False where Newton did
        not converge or the critical multiplier left its place (+1, -1 or the
        unit circle within `CRITICAL_TOL`); values and states are NaN there.
    """
    solved, scale, _, _ = _locate(sens, params, s, steps_per_rev, names=())
    values = np.where(solved.ok, solved.p, np.nan)
    states = np.where(solved.ok[:, None], solved.z * np.asarray(scale), np.nan)
    return values, states, solved.ok.copy()


def _locate(sens, params, s, steps_per_rev, names):
    setup = _setup_of(sens)
    mdl = setup.model
    params = model_params(mdl, params)
    s = setup.s if s is None else s
    n_steps = sens.steps_per_rev if steps_per_rev is None else int(steps_per_rev)
    B = _batch_size(params, s)
    params_b, s_b = _broadcast(params, s, B)
    state, value = _prediction(sens, params_b, s_b, B)
    prm, sv = setup.point(sens.params, sens.value)
    scale = _scale(mdl, prm, sv)
    ps = _p_scale(sens.value)
    z = state / np.asarray(scale)[None]
    solved = _lanes_solve(setup, params_b, s_b, z, value, scale, ps, n_steps, names)
    return solved, scale, setup, (params_b, s_b, n_steps)


def sensitivity_at(
    sens: BifurcationSensitivity, params, *, s=None, steps_per_rev=None
) -> BifurcationSensitivity:
    """`sens`'s bifurcation re-located at `params` (unbatched), with its
    sensitivities there (no step check: `step_change` NaN).

    Args: as `locate_bifurcation`, with `params` (and `s`) of one point.

    Raises:
        ValueError: where Newton does not converge from the prediction.
    """
    if _batch_size(params, sens.s if s is None else s) != 1:
        raise ValueError("sensitivity_at takes one point; use locate_bifurcation")
    solved, scale, setup, (params_b, s_b, n_steps) = _locate(
        sens, params, s, steps_per_rev, names=sens.names
    )
    if not solved.ok[0]:
        raise ValueError(
            f"Newton on the augmented system did not converge to the {sens.type} "
            f"near {sens.param} = {sens.value:.8g} at the new parameters"
        )
    ps = _p_scale(sens.value)
    base = _lane(params_b, 0)
    setup = dataclasses.replace(setup, s=float(np.asarray(s_b[0])))
    sens_d, dstate, v = _derivatives(setup, solved, 0, scale, ps, sens.names)
    theta = _theta_values(base, setup, v)
    rel = {n: float(theta[n] / v * sens_d[n]) if v != 0 else math.nan for n in sens_d}
    at = _At(
        v, solved.z[0] * np.asarray(scale), sens_d, rel, dstate,
        complex(solved.mult[0]), solved.iterations,
    )  # fmt: skip
    meta = {**sens.meta, "params": base.to_dict()}
    meta["protocol"] = {**sens.meta.get("protocol", {}), "value": v,
                        "newton_iterations": solved.iterations,
                        "step_check_steps_per_rev": None,
                        "value_at_twice_steps": None}  # fmt: skip
    return _result(setup, base, at, None, n_steps, meta)


def _printer(progress):
    """A function printing one progress line to stderr (nothing unless asked)."""
    shown = Progress(None, "sensitivity", enabled=bool(progress))
    return shown.note
