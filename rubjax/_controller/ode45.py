"""MATLAB's and Octave's `ode45` step-size rules, emulated (the classic method).

The pair is Dormand-Prince 5(4), seven stages, first same as last, the
fifth-order solution propagated: the controller's stepper, which must be
`ODE45_PAIR` (`EmbeddedPair("ode45", keep_stages=True)`: the rules weigh the
stages themselves, for their error estimates and continuous extensions, so
the controller names it as its `required_stepper` and the lane engine
refuses any other).
Time is global, t from 0 to tf = n_rev T, and enters the field through the
drive angle Omega t, as in a 1999 script. Steps do not stop at output times:
outputs (t = m T, and the orbit's instants) come from the flavour's
continuous extension, and an output that coincides with a step's end takes
the step's solution itself.

**MATLAB** (Shampine & Reichelt 1997, "The MATLAB ODE Suite", SIAM J. Sci.
Comput. 18(1), 1-22, section 5, and `ode45.m`):

* error `err = |h| max_i |(K E)_i| / max(|y_i|, |ynew_i|, AbsTol/RelTol)`,
  `E = b5 - b4` over the seven stages; accepted when `err <= RelTol` (a NaN
  error is accepted, as in MATLAB; the run then stops with status 1 here);
* initial step `min(hmax, htspan)`, reduced to `1 / rh` with
  `rh = max_i |f0_i| / max(|y0_i|, AbsTol/RelTol) / (0.8 RelTol^(1/5))` when
  `h rh > 1`, at least `hmin = 16 eps(t0)`; `htspan` is one revolution T;
* after a failure `h <- max(hmin, h max(0.1, 0.8 (RelTol/err)^(1/5)))` on the
  step's first failure and `h <- max(hmin, h/2)` on later ones, with no
  growth right after a failure; after a success without failure
  `h <- h / (1.25 (err/RelTol)^(1/5))`, by at most a factor 5;
  `hmax = 0.1 |tf - t0|`, `hmin = 16 eps(t)`; a failure at `|h| <= hmin`
  stops the run (status 3); `RelTol` is raised to at least `100 eps`;
* a step with `1.1 |h| >= |tf - t|` is stretched to end at tf;
* output by `ntrp45`, MATLAB's fourth-order continuous extension.

**Octave** (7.3's `ode45.m`, `integrate_adaptive.m`,
`runge_kutta_45_dorpri.m`, `starting_stepsize.m`, `AbsRel_norm.m`,
`runge_kutta_interpolate.m`, `kahan.m`), which differs in every rule but the
pair and the norm:

* error `max_i |ynew_i - yest_i| / max(AbsTol, RelTol max(|y_i|, |ynew_i|))`,
  accepted when `<= 1`;
* initial step by Hairer's algorithm (`starting_stepsize`);
* after every attempt `h <- h min(1.5, max(0.8, 0.38^(1/6) err^(-1/6)))`,
  then `h <- min(h, MaxStep, tf - t)`;
* time advanced by Kahan-compensated summation (the compensation is updated
  on rejected attempts too, as in Octave);
* output by Hermite quartic interpolation through the step's ends and the
  Shampine midpoint;
* no `hmin`: a run stops (status 3) after 5000 consecutive rejections or when
  the step falls to `eps` of the last output time.

Not emulated: events, `NonNegative`, `OutputFcn`, `NormControl = 'on'`,
vector `AbsTol`, mass matrices, and the exact order of floating-point
operations (the results agree with MATLAB's and Octave's to round-off, not
bit for bit). A non-finite state stops the run (status 1) where MATLAB would
carry NaN on and Octave would keep rejecting.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._names import FLAVORS
from .._shapes import LaneFloat, LaneInt, LaneState, where_lanes
from .._status import Status
from .._stepper.pair import EmbeddedPair, PairState, _combo
from .base import AbstractTryController, tried

__all__ = [
    "FLAVORS",
    "ODE45_PAIR",
    "Ode45",
    "Ode45State",
    "hermite_quartic",
    "matlab_initial_step",
    "matlab_try",
    "ntrp45",
    "octave_initial_step",
    "octave_try",
]

#: 4th-order weights over the 7 stages (Octave's c_prime)
_B4 = (5179 / 57600, 0.0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40)
#: MATLAB ntrp45: y(t + s h) = y + h K @ (BI @ [s, s^2, s^3, s^4])
_BI = np.array(
    [
        [1, -183 / 64, 37 / 12, -145 / 128],
        [0, 0, 0, 0],
        [0, 1500 / 371, -1000 / 159, 1000 / 371],
        [0, -125 / 32, 125 / 12, -375 / 64],
        [0, 9477 / 3392, -729 / 106, 25515 / 6784],
        [0, -11 / 7, 11 / 3, -55 / 28],
        [0, 3 / 2, -4, 5 / 2],
    ]
)
#: Octave's Hermite quartic: u(t + h/2) = y + h/2 K @ _U_HALF
_U_HALF = np.array(
    [
        6025192743 / 30085553152,
        0,
        51252292925 / 65400821598,
        -2691868925 / 45128329728,
        187940372067 / 1594534317056,
        -1776094331 / 19743644256,
        11237099 / 235043384,
    ]
)
#: Octave's step factor constant 0.38^(1/6)
_FAC = 0.38 ** (1 / 6)

#: the stepper of the ode45 rules: Dormand-Prince's stages with ode45's error
#: weights, the stages of each step kept (the rules' error estimates and
#: continuous extensions weigh them)
ODE45_PAIR = EmbeddedPair("ode45", keep_stages=True)


def _eps(t):
    """MATLAB/Octave eps(t): the spacing of doubles at |t|."""
    a = jnp.abs(t)
    return jnp.nextafter(a, jnp.inf) - a


def _weigh(w, K):
    """sum_j w_j K_j over the stages, `K` (7, n, *lanes), `w` seven numbers or
    (7, *lanes) arrays.

    Summed term by term in stage order, never as a reduction: XLA orders a
    reduction by the array's shape, and the error estimate is a difference of
    nearly equal stages, so a batch and a single run would differ far above
    round-off (and take different steps).
    """
    if isinstance(w, tuple | np.ndarray):
        return _combo(tuple(float(v) for v in np.asarray(w)), list(K))
    acc = None
    for j in range(K.shape[0]):
        term = jnp.asarray(w[j])[None] * K[j]
        acc = term if acc is None else acc + term
    return acc


def ntrp45(s, y, K, h):
    """MATLAB's continuous extension at t + s h (4th order): `(n, *lanes)`."""
    s = jnp.asarray(s, dtype=K.dtype)
    powers = (s, s * s, s * s * s, s * s * s * s)
    w = [_combo(tuple(float(v) for v in row), powers) for row in _BI]
    w = [jnp.zeros_like(s) if wj is None else wj for wj in w]
    return y + h * _weigh(w, K)


def hermite_quartic(s, y, ynew, K, dt):
    """Octave's Hermite quartic interpolant at t + s dt (4th order)."""
    u_half = y + 0.5 * dt * _weigh(_U_HALF, K)
    s2, s3, s4 = s * s, s * s * s, s * s * s * s
    return (
        (1 - 11 * s2 + 18 * s3 - 8 * s4) * y
        + (s - 4 * s2 + 5 * s3 - 2 * s4) * (dt * K[0])
        + (16 * s2 - 32 * s3 + 16 * s4) * u_half
        + (-5 * s2 + 14 * s3 - 8 * s4) * ynew
        + (s2 - 3 * s3 + 2 * s4) * (dt * K[6])
    )


class Try(NamedTuple):
    """One attempted step of either flavour (lanes last, or scalars)."""

    accepted: jnp.ndarray
    t_new: jnp.ndarray  # the step's end
    h: jnp.ndarray  # its length t_new - t (MATLAB's "purified" h)
    y1: jnp.ndarray
    state: PairState  # f at the end and the step's stages
    h_next: jnp.ndarray  # the next attempt's |h| (MATLAB) or dt (Octave)
    count: jnp.ndarray  # failures in this step (MATLAB), consecutive rejections
    comp: jnp.ndarray  # Kahan compensation (Octave; zero for MATLAB)
    t_last: jnp.ndarray  # the last output time after this step (Octave)
    err: jnp.ndarray
    code: jnp.ndarray  # MAX_STEPS on a step-size underflow, NONFINITE on a NaN error


def matlab_initial_step(f0, y0, htspan, hmax, rtol, threshold):
    """MATLAB's first step size from f0 = f(t0, y0), t0 = 0."""
    absh = jnp.minimum(hmax, htspan)
    rh = jnp.max(jnp.abs(f0) / jnp.maximum(jnp.abs(y0), threshold), axis=0) / (
        0.8 * rtol**0.2
    )
    absh = jnp.where(absh * rh > 1, 1 / rh, absh)
    return jnp.maximum(absh, 16 * _eps(jnp.zeros_like(absh)))


def matlab_try(
    model, c, t, y, state, absh, nfail, tf, hmax, rtol, threshold, pair=ODE45_PAIR
):
    """One attempt of MATLAB's ode45 from (t, y); `nfail` failures so far.

    `pair` takes the step (`ODE45_PAIR`; its own error estimate, h E K, is
    not MATLAB's, which weighs the stages after scaling: it goes unused).
    """
    hmin = 16 * _eps(t)
    first = nfail == 0
    absh = jnp.where(first, jnp.minimum(hmax, jnp.maximum(hmin, absh)), absh)
    stretch = first & (1.1 * absh >= jnp.abs(tf - t))
    h = jnp.where(stretch, tf - t, absh)
    absh = jnp.abs(h)
    t_new = jnp.where(stretch, tf, t + h)
    step = pair.step(model, c, t, h, y, state, t_end=t_new)
    y1, K = step.y1, step.state.ks
    errwt = jnp.maximum(jnp.maximum(jnp.abs(y), jnp.abs(y1)), threshold)
    err = absh * jnp.max(jnp.abs(_weigh(pair.tableau.e, K)) / errwt, axis=0)
    failed = err > rtol  # NaN compares False: accepted, as in MATLAB
    too_small = failed & (absh <= hmin)
    absh_fail = jnp.where(
        first,
        jnp.maximum(hmin, absh * jnp.maximum(0.1, 0.8 * (rtol / err) ** 0.2)),
        jnp.maximum(hmin, 0.5 * absh),
    )
    temp = 1.25 * (err / rtol) ** 0.2
    absh_ok = jnp.where(first, jnp.where(temp > 0.2, absh / temp, 5.0 * absh), absh)
    code = jnp.where(too_small, Status.MAX_STEPS, Status.OK)
    code = jnp.where(~failed & ~jnp.isfinite(err), Status.NONFINITE, code)
    return Try(
        accepted=~failed,
        t_new=t_new,
        h=t_new - t,
        y1=y1,
        state=step.state,
        h_next=jnp.where(failed, absh_fail, absh_ok),
        count=jnp.where(failed, nfail + 1, 0).astype(jnp.int32),
        comp=jnp.zeros_like(t),
        t_last=jnp.zeros_like(t),
        err=err,
        code=code.astype(jnp.int32),
    )


def octave_initial_step(model, c, t0, y0, f0, atol, rtol, order=5):
    """Octave's `starting_stepsize` (Hairer, Norsett & Wanner, II.4)."""

    def norm(x):
        return jnp.max(jnp.abs(x) / jnp.maximum(atol, rtol * jnp.abs(x)), axis=0)

    d0 = norm(y0)
    d1 = norm(f0)
    h0 = jnp.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * (d0 / d1))
    yh = model(t0 + h0, y0 + h0 * f0, c)
    d2 = (1 / h0) * norm(yh - f0)
    dm = jnp.maximum(d1, d2)
    h1 = jnp.where(
        dm <= 1e-15,
        jnp.maximum(1e-6, h0 * 1e-3),
        (1e-2 / jnp.where(dm <= 1e-15, 1.0, dm)) ** (1 / (order + 1)),
    )
    return jnp.minimum(100 * h0, h1)


def octave_try(
    model, c, t, y, state, dt, nrej, comp, last_output, tf, hmax, rtol, atol,
    pair=ODE45_PAIR,
):  # fmt: skip
    """One attempt of Octave's ode45 from (t, y): Kahan-summed time, the
    Hermite error estimate, the step factor after every attempt.

    `last_output(t_new, accepted)` is the time of the last output written up
    to this attempt's end (Octave's step-size floor is eps of it). `pair`
    takes the step (`ODE45_PAIR`; Octave's error estimate is its own, from
    the stages).
    """
    # [t_new, comp] = kahan(t, comp, dt)
    yk = dt - comp
    t_new = t + yk
    comp = (t_new - t) - yk
    step = pair.step(model, c, t, dt, y, state, t_end=t_new)
    y1, K = step.y1, step.state.ks
    yest = y + dt * _weigh(_B4, K)
    sc = jnp.maximum(atol, rtol * jnp.maximum(jnp.abs(y1), jnp.abs(y)))
    err = jnp.max(jnp.abs(y1 - yest) / sc, axis=0)
    accepted = err <= 1.0
    nrej = jnp.where(accepted, 0, nrej + 1).astype(jnp.int32)
    t_old = jnp.where(accepted, t_new, t)
    err_e = err + np.finfo(float).eps
    dt = dt * jnp.minimum(1.5, jnp.maximum(0.8, _FAC * (1 / err_e) ** (1 / 6)))
    dt = jnp.minimum(dt, hmax)
    t_last = last_output(t_new, accepted)
    underflow = ~(dt > _eps(t_last))
    dt = jnp.minimum(dt, tf - t_old)
    # Octave leaves the loop when dt underflows (a warning) or errors after
    # 5000 consecutive rejections; both are status 3 here.
    code = jnp.where((nrej >= 5000) | (underflow & (t_old < tf)), Status.MAX_STEPS, 0)
    code = jnp.where(jnp.isfinite(err), code, Status.NONFINITE)
    return Try(
        accepted=accepted,
        t_new=t_new,
        h=t_new - t,
        y1=y1,
        state=step.state,
        h_next=dt,
        count=nrej,
        comp=comp,
        t_last=t_last,
        err=err,
        code=code.astype(jnp.int32),
    )


def _interpolate(flavor, ti, t, y, t1, y1, h, K):
    """The state at `ti` inside the step (t, y) -> (t1, y1) of length h."""
    if flavor == "matlab":
        return jnp.where(ti == t1, y1, ntrp45((ti - t) / h, y, K, h))
    return hermite_quartic((ti - t) / h, y, y1, K, h)


class Ode45State(eqx.Module):
    """Per lane: global time, the next attempt's step, failures or rejections,
    Kahan compensation and last output time (Octave), and the last accepted
    step (for outputs that fall inside it)."""

    t: LaneFloat
    h: LaneFloat
    count: LaneInt
    comp: LaneFloat
    t_last: LaneFloat
    tf: LaneFloat
    hmax: LaneFloat
    t_prev: LaneFloat
    y_prev: LaneState


class Ode45(AbstractTryController):
    """ode45's rules on lanes (global time; outputs interpolated).

    Attributes:
        rtol: `RelTol`; atol: `AbsTol`, one scalar in the state's SI units.
        max_steps: most attempts per point (status 3 beyond).
        max_step: `MaxStep`, s, or NaN for MATLAB's default `0.1 |tf - t0|`.
        flavor: "matlab" or "octave" (static).
    """

    rtol: Float[Array, ""]
    atol: Float[Array, ""]
    max_steps: Array
    max_step: Float[Array, ""]
    flavor: str = eqx.field(default="matlab", static=True)

    max_lanes_per_device: ClassVar[int] = 64
    #: the rules weigh the pair's stages (error estimates, interpolation)
    required_stepper: ClassVar[EmbeddedPair] = ODE45_PAIR

    def _rtol(self):
        if self.flavor == "matlab":
            return jnp.maximum(self.rtol, 100 * np.finfo(float).eps)
        return self.rtol

    def init(self, stepper, model, c, T, y, n_steps, n_rev):
        del n_steps
        t0 = jnp.zeros_like(T)
        tf = n_rev * T
        hmax = jnp.where(
            jnp.isnan(self.max_step), 0.1 * tf, jnp.minimum(self.max_step, tf)
        )
        st = stepper.init(model, c, t0, T, y)
        rtol = self._rtol()
        if self.flavor == "matlab":
            h = matlab_initial_step(st.k0, y, T, hmax, rtol, self.atol / rtol)
        else:
            h = octave_initial_step(model, c, t0, y, st.k0, self.atol, rtol)
            h = jnp.minimum(h, hmax)
        zero = jnp.zeros(T.shape, jnp.int32)
        state = Ode45State(t0, h, zero, t0, t0, tf, hmax, t0, y)
        return state, st

    def _try(self, pair, model, c, y, state, st, goal):
        rtol = self._rtol()
        if self.flavor == "matlab":
            return matlab_try(
                model, c, state.t, y, st, state.h, state.count, state.tf,
                state.hmax, rtol, self.atol / rtol, pair,
            )  # fmt: skip

        def last_output(t_new, accepted):
            return jnp.where(accepted & (goal <= t_new), goal, state.t_last)

        return octave_try(
            model, c, state.t, y, st, state.h, state.count, state.comp,
            last_output, state.tf, state.hmax, rtol, self.atol, pair,
        )  # fmt: skip

    def advance(self, stepper, model, c, T, y, state, step_state, target):
        goal = jnp.where(
            target.last,
            (target.rev + 1) * T,
            target.rev * T + (target.sub + 1) * (T / target.nsub),
        )
        # An output inside the last accepted step, not written yet: this lane
        # writes it now and does not try a step in this iteration.
        pending = goal <= state.t
        tr = self._try(stepper, model, c, y, state, step_state, goal)
        take = ~pending
        accepted = take & tr.accepted
        h_prev = state.t - state.t_prev
        at_old = _interpolate(
            self.flavor, goal, state.t_prev, state.y_prev, state.t, y, h_prev,
            step_state.ks,
        )  # fmt: skip
        at_new = _interpolate(
            self.flavor, goal, state.t, y, tr.t_new, tr.y1, tr.h, tr.state.ks
        )
        reached = pending | (accepted & (goal <= tr.t_new))
        moved = Ode45State(
            t=tr.t_new,
            h=tr.h_next,
            count=tr.count,
            comp=tr.comp,
            t_last=state.t_last,
            tf=state.tf,
            hmax=state.hmax,
            t_prev=state.t,
            y_prev=y,
        )
        moved_or_kept = where_lanes(accepted, moved, state)
        moved_or_kept = eqx.tree_at(
            lambda s: (s.h, s.count, s.comp),
            moved_or_kept,
            (
                jnp.where(take, tr.h_next, state.h),
                jnp.where(take, tr.count, state.count),
                jnp.where(take, tr.comp, state.comp),
            ),
        )
        moved_or_kept = eqx.tree_at(
            lambda s: s.t_last, moved_or_kept, jnp.where(reached, goal, state.t_last)
        )  # Octave's floor: eps of the last output time
        y_new = jnp.where(accepted[None], tr.y1, y)
        at = jnp.where(pending[None], at_old, at_new)
        code = jnp.where(take, tr.code, Status.OK).astype(jnp.int32)
        event = tried(reached, at, accepted, take & ~tr.accepted, tr.y1, code)
        return y_new, moved_or_kept, where_lanes(accepted, tr.state, step_state), event
