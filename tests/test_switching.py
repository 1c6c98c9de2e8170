"""Steps cut at the contact switch: derivatives that converge at RK4's order.

Three checks, each against something independent of the code under test:

- a piecewise-linear oscillator (stiffness w1^2 for x < 0, w2^2 for x > 0,
  the same damping coefficient on both sides so that the field is
  continuous across x = 0, as the rotor's is), whose one-cycle monodromy has
  eigenvalues in closed form: rho = exp(-pi (z1 w1 / wd1 + z2 w2 / wd2)), the
  factor by which a free oscillation shrinks per cycle (every point of the
  orbit comes back scaled by it), and det / rho with det = exp(-c (t1 + t2))
  (Liouville: the trace of A is -c on both sides);
- the torsional model's period-2 orbit at s = 2.60 (Table 1), which crosses
  r = R0 four times per period: its multipliers at 28-224 steps per
  revolution against 1792;
- the saltation matrix: both sides' fields, friction included, agree at
  points on the surface r = R0, so the flow's derivative needs no jump there;
- a touch shorter than a step: the same oscillator with its stiffer side
  beyond x = a > 0, on a trajectory that grazes it for less than a step,
  whose flow's derivative is again a product of the sides' matrix
  exponentials over the times spent on each (closed form but for the two
  crossing times, solved to rounding from the exact solution).
"""

from __future__ import annotations

import functools
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sl
import scipy.optimize as so

import rubjax as rj
from rubjax._attractors.convergence import (
    STEP_TOL,
    StepConvergenceWarning,
    refined_monodromy,
)
from rubjax._attractors.shooting import periodic_orbit, sorted_eigvals
from rubjax._fixed_run import run_fixed_steps
from rubjax._stepper import RK4, SolverStepper, Switching
from rubjax._vector_field import AbstractSwitchedModel

PLAIN = SolverStepper(RK4())
EVENTS = Switching(SolverStepper(RK4()))
TOUCHES = Switching(SolverStepper(RK4()), touches=True)


class Bilinear(AbstractSwitchedModel):
    """x'' + c x' + w^2 x = 0 with w = w2 for x > 0 and w1 for x < 0."""

    name: ClassVar[str] = "bilinear"
    state_names: ClassVar[tuple] = ("x", "v")
    params_type: ClassVar[type] = dict

    def coefficients(self, params, s):
        return {k: jnp.asarray(v, float) for k, v in params.items()}

    def switches(self):
        return True

    def surface(self, u, c):
        return u[0]

    def field(self, t, u, c, side):
        side = u[0] > 0 if side is None else side
        w = jnp.where(side, c["w2"], c["w1"])
        return jnp.stack([u[1], -w * w * u[0] - c["c"] * u[1]])

    def __call__(self, t, u, c):
        return self.field(t, u, c, None)

    def period(self, c):
        return c["T"]

    def fastest_rate(self, c):
        return jnp.maximum(c["w1"], c["w2"])

    def scales(self, c):
        return jnp.ones((2, *jnp.shape(c["T"])))

    def failure(self, u, c):
        return jnp.where(jnp.all(jnp.isfinite(u), 0), 0, 1)

    def to_dict(self):
        return {"name": "bilinear"}


W1, W2, DAMP = 1.0, 3.0, 0.1


def _bilinear():
    wd1 = np.sqrt(W1**2 - DAMP**2 / 4)
    wd2 = np.sqrt(W2**2 - DAMP**2 / 4)
    t1, t2 = np.pi / wd1, np.pi / wd2
    T = t1 + t2
    rho = np.exp(-DAMP / 2 * T)  # z w = c / 2 on each side
    det = np.exp(-DAMP * T)
    model = Bilinear()
    c = model.coefficients(dict(w1=W1, w2=W2, c=DAMP, T=T), None)

    def A(w):
        return np.array([[0.0, 1.0], [-(w**2), -DAMP]])

    # A start in the middle of the x > 0 lobe (the orbit from (0, 1) a
    # quarter of the way round), so that no step begins on the surface; the
    # cycle then spends t2 / 2, t1, t2 / 2 on the sides, and with saltation
    # I its monodromy is the product of the sides' matrix exponentials.
    u0 = jnp.asarray(sl.expm(A(W2) * t2 / 2) @ np.array([0.0, 1.0]))
    mono = sl.expm(A(W2) * t2 / 2) @ sl.expm(A(W1) * t1) @ sl.expm(A(W2) * t2 / 2)
    return model, c, u0, mono, np.array([rho, det / rho])


STEPS = (24, 48, 96, 192)


def _monodromies(stepper):
    model, c, u0, _, _ = _bilinear()

    def mono(n):
        return np.asarray(
            jax.jacfwd(lambda u: run_fixed_steps(model, stepper, c, u, n, 1)[0])(u0)
        )

    return [mono(n) for n in STEPS]


def _order(errs, steps=STEPS) -> float:
    """The slope of log(error) against log(steps), fitted: the error's
    constant depends on where in its step each crossing falls, so single
    doublings scatter; the fit over several does not."""
    return float(-np.polyfit(np.log(steps), np.log(errs), 1)[0])


def test_bilinear_monodromy_converges_at_rk4_order():
    """With the cut the monodromy's error falls at order 4 (fitted 3.97 over
    24-192 steps a cycle); without it at order 1 or worse (fitted 0.65), as
    the rotor's did. Its eigenvalues match the closed form to 1e-7 at 192
    steps. (The eigenvalues alone would not show the uncut map's error: the
    field is positively homogeneous and the surface passes through the
    origin, so the discrete map scales the orbit nearly exactly whatever
    the step.)"""
    _, _, _, exact, multipliers = _bilinear()
    cut, plain = _monodromies(EVENTS), _monodromies(PLAIN)
    cut_err = np.array([np.abs(m - exact).max() for m in cut])
    plain_err = np.array([np.abs(m - exact).max() for m in plain])
    assert _order(cut_err) > 3.5, cut_err
    assert _order(plain_err) < 1.5, plain_err
    assert cut_err[-1] < 1e-3 * plain_err[-1]
    got = np.sort(np.linalg.eigvals(cut[-1]).real)
    assert np.abs(got - np.sort(multipliers)).max() < 1e-7


def test_bilinear_trajectory_keeps_its_grid():
    """A cut step still ends at t + h: the state after one cycle is the
    closed-form rho * u0, to RK4's global error (C h^4 with h = T / 256)."""
    model, c, u0, _, multipliers = _bilinear()
    y = run_fixed_steps(model, EVENTS, c, u0, 256, 1)[0]
    assert np.allclose(np.asarray(y), multipliers.max() * np.asarray(u0), atol=1e-8)


@pytest.fixture(scope="module")
def torsional_orbit():
    p = rj.Params()
    po = periodic_orbit(
        p, 2.60, model="torsional", period=2, record=False, check_steps=False
    )
    return po, p.coefficients(2.60)


@pytest.mark.slow
def test_torsional_multipliers_converge_at_rk4_order(torsional_orbit):
    """The period-2 orbit at s = 2.60 crosses the switch four times a period.
    The largest multiplier's error against 1792 steps a revolution falls at
    RK4's order (fitted 3.97 over 28-224 steps; 5.6e-6 at the default 56).
    Without the cut the fit is 0.82, with errors of 0.006-0.2 and the 1792-
    step value itself off by 0.004."""
    po, c = torsional_orbit
    model = rj.Torsional()
    u = jnp.asarray(po.state)

    def largest(n):
        _, mono, res = refined_monodromy(model, c, u, jnp.asarray(n, jnp.int32), 2)
        assert float(res) < 1e-8
        return sorted_eigvals(mono)[0]

    ref = largest(1792)
    assert abs(ref.real + 1.1507) < 1e-3 and abs(ref.imag) < 1e-9
    steps = (28, 56, 112, 224)
    errs = np.array([abs(largest(n) - ref) for n in steps])
    assert _order(errs, steps) > 3.0, errs
    assert errs[1] < 0.01


@pytest.mark.slow
def test_step_check_reports_and_warns(torsional_orbit):
    """The orbit carries its step check (converged with the cut); the same
    orbit on the uncut map (`events=False`) moves its multipliers by ~0.2 on
    doubling the steps and says so."""
    po, _ = torsional_orbit
    kw = dict(model="torsional", period=2, y0=po.state, record=False)
    cut = periodic_orbit(rj.Params(), 2.60, **kw)
    assert cut.step_check.converged and cut.step_check.change < STEP_TOL
    with pytest.warns(StepConvergenceWarning, match="doubled"):
        plain = periodic_orbit(rj.Params(), 2.60, events=False, **kw)
    assert plain.step_check.change > 0.05 and not plain.step_check.converged


@pytest.mark.parametrize("model", [rj.Lateral(), rj.Torsional()])
def test_fields_agree_on_the_surface(model):
    """Saltation = I: at points with r = R0 exactly (any drive angle, any
    velocities, friction on) both sides' fields are the same to rounding, so
    the flow's derivative is continuous across the surface."""
    p = rj.Params(mu=0.3, beta=0.05)
    c = p.coefficients(2.3)
    rng = np.random.default_rng(0)
    n_state = len(model.state_names)
    n = 64
    u = rng.normal(size=(n_state, n)) * 1e-4
    angle = rng.uniform(0, 2 * np.pi, n)
    u[0] = float(c.R0) * np.cos(angle)
    u[1] = float(c.delta) + float(c.R0) * np.sin(angle)
    u = jnp.asarray(u)
    t = jnp.asarray(rng.uniform(0, 10, n))
    assert np.allclose(np.asarray(model.surface(u, c)), 0.0, atol=1e-18)
    inside = model.field(t, u, c, jnp.zeros(n, bool))
    touching = model.field(t, u, c, jnp.ones(n, bool))
    scale = np.abs(np.asarray(inside)).max(axis=1, keepdims=True)
    assert np.all(np.abs(np.asarray(inside - touching)) <= 1e-12 * scale)


class Offset(Bilinear):
    """x'' + c x' + w1^2 x + (w2^2 - w1^2) max(x - a, 0) = 0: the stiffer side
    beyond x = a, the force and so the field continuous across it."""

    name: ClassVar[str] = "offset"

    def surface(self, u, c):
        return u[0] - c["a"]

    def field(self, t, u, c, side):
        side = u[0] > c["a"] if side is None else side
        k = jnp.where(side, c["w2"] ** 2 - c["w1"] ** 2, 0.0)
        return jnp.stack(
            [u[1], -(c["w1"] ** 2) * u[0] - k * (u[0] - c["a"]) - c["c"] * u[1]]
        )


#: from (0, V0) the free oscillation (w1) passes x = a = 1 at t1 = 1.482 and
#: comes back after 0.081, inside one step of 2 pi / n for every n here
V0, GAP = 1.08, 1.0
TOUCH_STEPS = (12, 16, 24, 32)


def _touching():
    """(model, coefficients, start, exact derivative of the flow over 2 pi,
    the touch's (t1, t2))."""

    def A(w):
        return np.array([[0.0, 1.0], [-(w**2), -DAMP]])

    u0 = np.array([0.0, V0])
    x = lambda t: (sl.expm(A(W1) * t) @ u0)[0] - GAP  # noqa: E731
    t1 = so.brentq(x, 0.5, 1.5, xtol=1e-15)
    uc = sl.expm(A(W1) * t1) @ u0
    rest = np.array([(W2**2 - W1**2) * GAP / W2**2, 0.0])  # the stiff side's
    x2 = lambda s: (rest + sl.expm(A(W2) * s) @ (uc - rest))[0] - GAP  # noqa: E731
    d = so.brentq(x2, 1e-6, 0.5, xtol=1e-15)
    T = 2 * np.pi
    mono = sl.expm(A(W1) * (T - t1 - d)) @ sl.expm(A(W2) * d) @ sl.expm(A(W1) * t1)
    model = Offset()
    c = model.coefficients(dict(w1=W1, w2=W2, c=DAMP, a=GAP, T=T), None)
    return model, c, jnp.asarray(u0), mono, (t1, t1 + d)


@functools.cache
def _touch_monodromy(stepper):
    """The derivative of the flow over 2 pi by `stepper`, a function of the
    step count (traced: one program per stepper for every count)."""
    model, c, u0, _, _ = _touching()

    @jax.jit
    def mono(n):
        run = lambda u: run_fixed_steps(model, stepper, c, u, n, 1)[0]  # noqa: E731
        return jax.jacfwd(run)(u0)

    return lambda n: np.asarray(mono(jnp.int32(n)))


def _touch_errors(stepper, steps):
    _, c, _, exact, (t1, t2) = _touching()
    T = float(c["T"])
    for n in steps:  # the whole touch inside one step at each
        assert np.floor(t1 / (T / n)) == np.floor(t2 / (T / n))
    return np.array([np.abs(_touch_monodromy(stepper)(n) - exact).max() for n in steps])


def test_touch_within_a_step_is_cut():
    """A contact that begins and ends inside one step (0.081 s long, the step
    0.39 s) is found on g's cubic and the step cut at both ends: the flow's
    derivative is then off by 0.015, where the uncut step misses the
    contact's effect, 0.27."""
    (cut,), (plain,) = _touch_errors(TOUCHES, (16,)), _touch_errors(PLAIN, (16,))
    assert cut < 0.02 and plain > 0.2, (cut, plain)


@pytest.mark.slow
def test_touch_within_a_step_converges_at_rk4_order():
    """The same over 12-32 steps (0.52-0.20 s): the error converges at order 4
    or better (0.073, 0.015, 1.8e-3, 4.4e-4, fitted 5.3), until the part
    inside the contact, one step of its own length whatever the step,
    dominates (2e-4 at 48 and 64 steps). Uncut, as before, the contact's
    whole effect on the derivative is missed: errors of 0.05-0.5 that do not
    fall (0.27 at 16 steps, 0.09 at 32, 0.28 at 64)."""
    cut = _touch_errors(TOUCHES, TOUCH_STEPS)
    plain = _touch_errors(PLAIN, TOUCH_STEPS[1::2])
    assert _order(cut, TOUCH_STEPS) > 3.5, cut
    assert cut[-1] < 1e-3, cut
    assert plain.min() > 0.05 and np.all(cut[1::2] < 0.06 * plain), plain
