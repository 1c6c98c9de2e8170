"""A 1999-style "Runge-Kutta integration": MATLAB's (or Octave's) ode45, emulated.

The paper (Edwards, Lees & Friswell 1999) says only that "Runge-Kutta
integration" was used. In 1999 that most likely meant MATLAB's `ode45` at its
defaults. `Classic` emulates that integrator step for step, so that the
paper's results can be re-run with the error control they probably had. The
rules (MATLAB's and Octave's, pair, error test, step-size control, output by
the continuous extension) are in `rubjax._controller.ode45`; the pair's stages
are the adaptive engine's (`rubjax._stepper.pair`, Dormand-Prince with
ode45's error weights). Batches and sweeps run on the lane engine; a single
run on an arbitrary ODE is `dopri_solve`, built on the same rules.

**State forms** of the torsional model. `state_form="twist"` integrates
rubjax's state `(x, y, vx, vy, theta, theta_dot)`, theta = phi - Omega t;
`state_form="phi"` integrates the paper's absolute angle,
`(x, y, vx, vy, phi, phi_dot)`, which is what a 1999 script of eqs 1-3 would
have done. The two are the same ODE, but not the same for the error test:
phi grows to thousands of radians and phi_dot stays near Omega, so their
relative error weights are loose, while theta (1e-4 rad) and theta_dot
(1e-2 rad/s) sit near or below the `AbsTol/RelTol` floor and tighten the
step control. The lateral model has one form (x, y, vx, vy). Whatever the
form, results are returned in twist coordinates so that they compare with
rubjax's other methods.

With the defaults `RelTol = 1e-3`, `AbsTol = 1e-6` (one scalar for all
components, in SI units), the floor `AbsTol/RelTol = 1e-3` means that a
displacement of a few micrometres is controlled only to about 1e-6 m.

Entry points: `Classic` as the `method` of `simulate` and `sweep`;
`classic_run` (one run, jittable); `classic_batch` (many runs from rest on
the lane engine); `dopri_solve`, the integrator on an arbitrary ODE `f(t, y)`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._checks import check_choice, check_int, check_real
from ._controller.ode45 import (  # _B4: Octave's 4th-order weights, for the tests
    _B4,  # noqa: F401
    FLAVORS,
    ODE45_PAIR,
    Ode45,
    _interpolate,
    hermite_quartic,
    matlab_initial_step,
    matlab_try,
    ntrp45,
    octave_initial_step,
    octave_try,
)
from ._methods import (
    AbstractStepControlMethod,
    LaneParts,
    run_method,
    run_point_on_lanes,
)
from ._names import STATE_FORMS
from ._params import Coefficients, Params
from ._shapes import Scalar, ScalarInt, where_lanes
from ._status import Status
from ._stepper.pair import TABLEAUX, PairState, stages
from ._vector_field import AbstractModel, Torsional

__all__ = [
    "Classic",
    "ClassicSolution",
    "DopriResult",
    "PhiForm",
    "classic_batch",
    "classic_field",
    "classic_run",
    "dopri_solve",
    "dopri_step",
    "hermite_quartic",
    "ntrp45",
]

_TAB = TABLEAUX["ode45"]
#: the pair in ode45.m's layout (derived from the tableau; for cross-checks):
#: nodes, rows of A, 5th-order weights, b5 - b4, 4th-order weights
_C = (0.0, *_TAB.c[:-1])
_A = ((), *_TAB.a[:-1])
_B5 = _TAB.b
_E = _TAB.e


def _as_float(v):
    if isinstance(v, jax.core.Tracer):
        return v
    return jnp.asarray(v, dtype=float)


class PhiForm(AbstractModel):
    """The torsional model in the absolute angle: state (x, y, vx, vy, phi, phi_dot).

    `f_phi(t, u) = f_twist(t, (x, y, vx, vy, phi - Omega t, phi_dot -
    Omega))` with the last two derivatives mapped back (d phi/dt = phi_dot,
    d phi_dot/dt = theta_ddot); `t` is global time, s. Everything else
    (coefficients, period, failure test) is the torsional model's.
    """

    model: Torsional

    name: ClassVar[str] = "torsional (phi form)"
    state_names: ClassVar[tuple[str, ...]] = ("x", "y", "vx", "vy", "phi", "phi_dot")
    params_type: ClassVar[type] = Params

    def coefficients(self, params, s):
        return self.model.coefficients(params, s)

    def __call__(self, t, u, c: Coefficients):
        theta = u[4] - c.Omega * t
        omega = u[5] - c.Omega
        du = self.model(t, jnp.concatenate([u[:4], jnp.stack([theta, omega])]), c)
        return jnp.concatenate([du[:4], jnp.stack([u[5], du[5]])])

    def period(self, c):
        return self.model.period(c)

    def fastest_rate(self, c):
        return self.model.fastest_rate(c)

    def scales(self, c):
        return self.model.scales(c)

    def failure(self, u, c):
        return self.model.failure(u, c)  # x, y and finiteness: the same test

    def to_dict(self):
        return {**self.model.to_dict(), "state_form": "phi"}

    @staticmethod
    def to_lanes(y, coeffs):
        """Twist states at t = 0, `(P, n)`, in the phi form (NumPy)."""
        y = np.array(y, dtype=float)
        y[:, 5] += np.asarray(coeffs.Omega)
        return y

    @staticmethod
    def from_lanes(y, t, coeffs):
        """Phi-form states at times `t` (the leading axes of `y`) as twist."""
        y = np.array(y, dtype=float)
        t = np.asarray(t, dtype=float)
        om = np.asarray(coeffs.Omega, dtype=float)
        om = om.reshape(om.shape + (1,) * (t.ndim - om.ndim))
        y[..., 4] -= om * t
        y[..., 5] -= om
        return y


def classic_field(model: AbstractModel, method: Classic) -> AbstractModel:
    """The vector field `(t, u, c) -> du/dt` the method integrates."""
    if isinstance(model, Torsional) and method.state_form == "phi":
        return PhiForm(model)
    return model


class Classic(AbstractStepControlMethod):
    """MATLAB's (or Octave's) `ode45` at given tolerances, emulated in JAX.

    Attributes:
        rtol: `RelTol`, dimensionless (MATLAB default 1e-3).
        atol: `AbsTol`, one scalar in SI units of every state component (m,
            m/s, rad, rad/s; MATLAB default 1e-6).
        state_form: "twist" (x, y, vx, vy, theta, theta_dot), rubjax's form,
            or "phi" (x, y, vx, vy, phi, phi_dot), the paper's absolute
            angle. Only matters for the torsional model. Default "twist".
        flavor: "matlab" (default; Shampine & Reichelt 1997, `ode45.m`) or
            "octave" (GNU Octave 7's `ode45`); see `rubjax._controller.ode45`.
        max_steps: cap on the attempted steps (accepted + rejected) of one
            run (default 20 000 000); reaching it gives status 3.
        max_step: `MaxStep`, s; None (default) is `0.1 |tf - t0|`.

    `rtol` and `atol` are pytree leaves (arrays), so a batch of tolerances
    can be vmapped through `classic_run`; the other fields are static.
    """

    rtol: Float[Array, "..."] = eqx.field(default=1e-3, converter=_as_float)
    atol: Float[Array, "..."] = eqx.field(default=1e-6, converter=_as_float)
    state_form: str = eqx.field(default="twist", static=True)
    flavor: str = eqx.field(default="matlab", static=True)
    max_steps: int = eqx.field(default=20_000_000, static=True)
    max_step: float | None = eqx.field(default=None, static=True)

    #: sweeps record no ode45 orbits (`classic_run` interpolates its own)
    records_dense: ClassVar[bool] = False

    @property
    def settles(self):
        return False

    def __check_init__(self):
        check_choice("state_form", self.state_form, STATE_FORMS)
        check_choice("flavor", self.flavor, FLAVORS)
        check_int("max_steps", self.max_steps, minimum=1)
        check_real("rtol", self.rtol, lo=0.0)
        check_real("atol", self.atol, lo=0.0)
        if self.max_step is not None:
            check_real("max_step", self.max_step, lo=0.0, unit="s")

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": "classic",
            "solver": f"ode45 ({self.flavor})",
            "rtol": np.asarray(self.rtol).tolist(),
            "atol": np.asarray(self.atol).tolist(),
            "state_form": self.state_form,
            "max_steps": self.max_steps,
            "max_step": self.max_step,
        }

    def controller(self) -> Ode45:
        """The ode45 rules with this method's settings."""
        return Ode45(
            rtol=jnp.asarray(self.rtol, float),
            atol=jnp.asarray(self.atol, float),
            max_steps=jnp.asarray(self.max_steps, jnp.int32),
            max_step=jnp.asarray(np.nan if self.max_step is None else self.max_step),
            flavor=self.flavor,
        )

    def lane_parts(self, model) -> LaneParts:
        field = classic_field(model, self)
        return LaneParts(
            field,
            ODE45_PAIR,
            self.controller(),
            form=field if isinstance(field, PhiForm) else None,
            # a phi-form state at the end of a run is not a start at t = 0
            continuation=False,
        )


# ---------------------------------------------------------------------------
# one run of an arbitrary ODE


def dopri_step(fun: Callable, t, y, k1, h, t_new=None):
    """One Dormand-Prince 5(4) step from (t, y) with f(t, y) = k1 already known.

    Args:
        fun: the vector field `fun(t, y) -> dy/dt`.
        t: step start; y: state there, shape (n,); k1: fun(t, y).
        h: step size (signed).
        t_new: time of the FSAL stage (default t + h; MATLAB passes tfinal on
            the stretched last step, Octave its Kahan-summed time).

    Returns:
        `(ynew, K)`: the 5th-order solution at t + h, shape (n,), and the seven
        stages K, shape (7, n) (K[6] = fun(t_new, ynew), the next step's k1).
    """
    ynew, ks = stages(lambda ti, yi, _: fun(ti, yi), _TAB, None, t, h, y, k1, t_new)
    return ynew, jnp.stack(ks)


class DopriResult(eqx.Module):
    """What `dopri_solve` returns.

    Attributes:
        y_out: states at the requested output times, shape (n_out, n); rows
            never reached (a failed run) are NaN.
        status: `Status` code (0 ok, 1 non-finite, 2 from `check`, 3 out of
            steps / step size underflow / too many rejections).
        n_accepted, n_rejected: step counts (int scalars).
        t_final: time reached, s.
        steps_t, steps_h: end time and size of the first `n_record` accepted
            steps (NaN beyond the last), shape (n_record,).
    """

    y_out: Float[Array, "n_out n"]
    status: ScalarInt
    n_accepted: ScalarInt
    n_rejected: ScalarInt
    t_final: Scalar
    steps_t: Float[Array, " n_record"]
    steps_h: Float[Array, " n_record"]


class _Run(eqx.Module):
    """dopri_solve's carry."""

    t: Array
    y: Array
    state: PairState
    h: Array  # MATLAB |h|, Octave dt
    count: Array  # failures in this step (MATLAB), consecutive rejections (Octave)
    comp: Array  # Kahan compensation (Octave)
    t_last: Array  # last output time (Octave)
    done: Array
    i_out: Array
    y_out: Array
    n_acc: Array
    n_rej: Array
    status: Array
    rec_t: Array
    rec_h: Array


def _write_outputs(flavor, t_out, accepted, run: _Run, tr):
    """Fill the output rows whose times fall in this accepted step."""
    n_out = t_out.shape[0]

    def inside(st):
        i, _ = st
        ti = t_out[jnp.minimum(i, n_out - 1)]
        within = (
            ti <= tr.t_new if flavor == "matlab" else (ti > run.t) & (ti <= tr.t_new)
        )
        return accepted & (i < n_out) & within

    def write(st):
        i, yo = st
        yi = _interpolate(
            flavor, t_out[i], run.t, run.y, tr.t_new, tr.y1, tr.h, tr.state.ks
        )
        return i + 1, yo.at[i].set(yi)

    return jax.lax.while_loop(inside, write, (run.i_out, run.y_out))


def _record(run: _Run, accepted, t_new, h):
    n = run.rec_t.shape[0]
    if n == 0:
        return run.rec_t, run.rec_h
    idx = jnp.where(accepted & (run.n_acc < n), run.n_acc, n)
    return run.rec_t.at[idx].set(t_new, mode="drop"), run.rec_h.at[idx].set(
        h, mode="drop"
    )


def _solve_step(method, fun, check, t_out, tf, hmax, run: _Run) -> _Run:
    """One attempt of `dopri_solve`: the flavour's rules, outputs, status."""
    model = lambda ti, yi, _: fun(ti, yi)  # noqa: E731
    rtol, atol = jnp.asarray(method.rtol, float), jnp.asarray(method.atol, float)
    if method.flavor == "matlab":
        rtol = jnp.maximum(rtol, 100 * np.finfo(float).eps)
        tr = matlab_try(
            model, None, run.t, run.y, run.state, run.h, run.count, tf, hmax, rtol,
            atol / rtol,
        )  # fmt: skip
    else:

        def last_output(t_new, accepted):
            i = jnp.searchsorted(t_out, t_new, side="right") - 1
            written = accepted & (i >= run.i_out)
            return jnp.where(written, t_out[jnp.maximum(i, 0)], run.t_last)

        tr = octave_try(
            model, None, run.t, run.y, run.state, run.h, run.count, run.comp,
            last_output, tf, hmax, rtol, atol,
        )  # fmt: skip
    acc = tr.accepted
    i_out, y_out = _write_outputs(method.flavor, t_out, acc, run, tr)
    finite = jnp.all(jnp.isfinite(tr.y1)) & jnp.isfinite(tr.err)
    code = jnp.where(finite, check(tr.y1), Status.NONFINITE)
    code = jnp.where(acc, code, Status.OK)
    status = jnp.where(code != Status.OK, code, tr.code).astype(jnp.int32)
    rec_t, rec_h = _record(run, acc, tr.t_new, tr.h)
    ended = acc & (tr.t_new >= tf)
    return _Run(
        t=jnp.where(acc, tr.t_new, run.t),
        y=jnp.where(acc, tr.y1, run.y),
        state=where_lanes(acc, tr.state, run.state),
        h=tr.h_next,
        count=tr.count,
        comp=tr.comp,
        t_last=tr.t_last if method.flavor == "octave" else run.t_last,
        done=ended,
        i_out=i_out,
        y_out=y_out,
        n_acc=run.n_acc + acc.astype(jnp.int32),
        n_rej=run.n_rej + (~acc).astype(jnp.int32),
        status=status,
        rec_t=rec_t,
        rec_h=rec_h,
    )


def dopri_solve(
    fun: Callable,
    y0,
    t0,
    tf,
    t_out,
    method: Classic | None = None,
    *,
    htspan=None,
    check: Callable | None = None,
    n_record: int = 0,
) -> DopriResult:
    """Integrate `dy/dt = fun(t, y)` from t0 to tf as `ode45` would.

    Args:
        fun: vector field `fun(t, y) -> (n,)`.
        y0: initial state, shape (n,).
        t0, tf: start and end times (tf > t0), s.
        t_out: increasing output times in (t0, tf], shape (n_out,). Unlike
            MATLAB's `tspan` it need not contain every requested time: the
            step sequence depends on `tspan` only through t0, tf and
            `htspan` (and, for Octave, the step floor at eps of the last
            output time, which only matters at an underflow).
        method: a `Classic` (its `state_form` is ignored here).
        htspan: MATLAB's `tspan(2) - tspan(1)`, which caps the initial step
            (default `t_out[0] - t0`); unused by the Octave flavour.
        check: optional `check(y) -> int code` run on each accepted state; a
            nonzero code stops the run with that status.
        n_record: record the first `n_record` accepted steps (static).

    Jittable and vmappable (one `lax.while_loop` over attempted steps).
    """
    method = Classic() if method is None else method
    y0 = jnp.asarray(y0, dtype=float)
    t0 = jnp.asarray(t0, dtype=float)
    tf = jnp.asarray(tf, dtype=float)
    t_out = jnp.asarray(t_out, dtype=float)
    htspan = t_out[0] - t0 if htspan is None else jnp.asarray(htspan, dtype=float)
    hmax = (
        0.1 * jnp.abs(tf - t0)
        if method.max_step is None
        else jnp.minimum(jnp.asarray(method.max_step, float), jnp.abs(tf - t0))
    )
    rtol, atol = jnp.asarray(method.rtol, float), jnp.asarray(method.atol, float)
    check = (lambda y: jnp.int32(Status.OK)) if check is None else check
    f0 = fun(t0, y0)
    if method.flavor == "matlab":
        rtol = jnp.maximum(rtol, 100 * np.finfo(float).eps)
        h0 = matlab_initial_step(f0, y0, htspan, hmax, rtol, atol / rtol)
    else:
        model = lambda ti, yi, _: fun(ti, yi)  # noqa: E731
        h0 = jnp.minimum(octave_initial_step(model, None, t0, y0, f0, atol, rtol), hmax)
    i32 = jnp.int32
    rec = jnp.full((n_record,), jnp.nan)
    run0 = _Run(
        t=t0,
        y=y0,
        state=PairState(f0, jnp.zeros((7, *y0.shape))),
        h=h0,
        count=i32(0),
        comp=jnp.zeros_like(t0),
        t_last=t0,
        done=jnp.array(False),
        i_out=i32(0),
        y_out=jnp.full((t_out.shape[0], y0.shape[0]), jnp.nan),
        n_acc=i32(0),
        n_rej=i32(0),
        status=i32(Status.OK),
        rec_t=rec,
        rec_h=rec,
    )

    def cond(run):
        tries = run.n_acc + run.n_rej
        return (~run.done) & (run.status == Status.OK) & (tries < method.max_steps)

    def body(run):
        return _solve_step(method, fun, check, t_out, tf, hmax, run)

    out = jax.lax.while_loop(cond, body, run0)
    status = jnp.where(
        (out.status == Status.OK) & ~out.done, Status.MAX_STEPS, out.status
    )
    return DopriResult(
        out.y_out, status.astype(i32), out.n_acc, out.n_rej, out.t, out.rec_t, out.rec_h
    )


# ---------------------------------------------------------------------------
# the rotor


class ClassicSolution(eqx.Module):
    """Result of `classic_run` or `classic_batch` (SI units; a leading batch
    axis from `classic_batch`).

    Attributes:
        t: sample times m T of the kept revolutions, s, shape (n_keep,).
        state: states there in twist coordinates (x, y, vx, vy[, theta,
            omega]), shape (n_keep, n_state), whatever `state_form` was
            integrated; NaN rows if the run stopped early.
        status: `rubjax.Status` code: 0 ok, 1 non-finite, 2 diverged beyond
            100 clearances, 3 out of steps (or, MATLAB flavour, step size
            below hmin; Octave flavour, 5000 consecutive rejections).
        n_accepted, n_rejected: step counts of the whole run.
    """

    t: Float[Array, " n_keep"]
    state: Float[Array, "n_keep n_state"]
    status: Int[Array, ""]
    n_accepted: Int[Array, ""]
    n_rejected: Int[Array, ""]


def classic_run(
    model: AbstractModel,
    c: Coefficients,
    y0,
    n_rev: int,
    n_keep: int,
    method: Classic | None = None,
    points_per_rev: int = 1,
) -> ClassicSolution | tuple[ClassicSolution, np.ndarray, np.ndarray]:
    """One run under the emulated `ode45`: integrate 0..n_rev T, sample at t = m T.

    The sweep's program on two lanes (`rubjax._methods.run_point_on_lanes`),
    so a run gives the bits a batch or a sweep gives its point.

    Args:
        model: `rubjax.Lateral(...)` or `rubjax.Torsional(...)` (any contact
            law and equations variant).
        c: `params.coefficients(s)` (scalar leaves).
        y0: initial state in *twist* coordinates, shape (n_state,) (zeros =
            rest). Converted to phi form (phi = theta, phi_dot = Omega +
            omega at t = 0) when `method.state_form == "phi"`.
        n_rev: revolutions integrated; tf = n_rev T.
        n_keep: Poincaré samples kept, at m = n_rev - n_keep + 1 .. n_rev.
        method: a `Classic`.
        points_per_rev: with more than 1, the kept revolutions are also output
            at that many equally spaced times each (MATLAB's interpolated
            output at a finer `tspan`; the steps do not change), and
            `(solution, orbit_t, orbit)` is returned.

    The output grid is MATLAB's `tspan = 0:T:n_rev*T`, so the initial step is
    capped by T (`htspan`) and `hmax = 0.1 n_rev T`. Concrete inputs only
    (batches: `classic_batch`; one ODE inside `jit`: `dopri_solve`).
    """
    method = Classic() if method is None else method
    ppr = int(points_per_rev)
    r = run_point_on_lanes(
        method, model, c, y0, n_rev=n_rev, n_keep=n_keep, dense=ppr > 1, n_sub=ppr
    )
    T = float(np.asarray(model.period(c)))
    t_m = np.arange(n_rev - n_keep + 1, n_rev + 1) * T
    sol = ClassicSolution(t_m, r["samples"], r["status"], r["accepted"], r["rejected"])
    if ppr == 1:
        return sol
    k = np.arange(1, n_keep * ppr + 1)
    return sol, (n_rev - n_keep) * T + k * (T / ppr), r["orbit"]


def classic_batch(
    model: AbstractModel,
    coeffs_batched: Coefficients,
    n_rev: int = 500,
    n_keep: int = 125,
    method: Classic | None = None,
    y0=None,
) -> ClassicSolution:
    """Many runs on the lane engine (the sweep's program), from rest or `y0`.

    Args:
        model: the model (as for `classic_run`).
        coeffs_batched: `Coefficients` whose leaves all have one leading batch
            axis of size B, e.g. `params.coefficients(s_values)`.
        n_rev, n_keep: as for `classic_run`.
        method: one `Classic` for the whole batch.
        y0: initial states in twist coordinates (B, n_state); rest by default.

    Returns:
        A `ClassicSolution` with a leading axis B on every field: state
        (B, n_keep, n_state), status (B,), step counts (B,).
    """
    method = Classic() if method is None else method
    leaves = jax.tree_util.tree_leaves(coeffs_batched)
    B = max(np.shape(v)[0] if np.ndim(v) else 1 for v in leaves)
    coeffs = jax.tree_util.tree_map(
        lambda v: np.broadcast_to(np.asarray(v, dtype=float), (B,)), coeffs_batched
    )
    out = run_method(model, method, coeffs, n_rev=int(n_rev), n_keep=int(n_keep), y0=y0)
    T = np.asarray(model.period(coeffs))
    t = np.arange(n_rev - n_keep + 1, n_rev + 1)[None] * T[:, None]
    return ClassicSolution(
        t, out["samples"], out["status"], out["accepted"], out["rejected"]
    )
