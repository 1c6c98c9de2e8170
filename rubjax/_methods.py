"""Integration methods: what a user picks, and what each is made of.

A method is a small final class with its settings. It says which stepper and
which controller the lane engine (`rubjax._lanes`) runs for it
(`lane_parts`), what the engine records for it (`recorders`), its steps per
revolution (`steps_per_period`, `steps_per_rev`) and step budget
(`check_budget`), whether it settles or records dense orbits, how costly a
point is expected to be (for the queue's order), and how it integrates one
point for `simulate` (`run_point`). `run_method` is the one door into the
lane engine: every batched run (sweeps, Lyapunov exponents, basins,
waterfalls, ode45 batches, `simulate` on lanes) goes through it, and gets a
`rubjax._record.Record` back.

* `FixedStep`: a diffrax solver (RK4) under `ConstantSteps`; one point in
  `lax.scan` (jit, vmap, grad);
* `AdaptiveStep`: Tsit5 or Dopri5 stages under `PIController`; one point on
  the lane engine (2 lanes);
* `Classic` (`rubjax._classic`): ode45's Dormand-Prince under `Ode45`; one
  point on the lane engine (2 lanes);
* `Reference` (`rubjax._reference`): not on lanes; one point by
  `diffrax.diffeqsolve` (reference solutions).

`simulate(..., method=AdaptiveStep())` runs the same program as a sweep, on
two lanes (the fewest that compile like any other packing), so it gives each
point's samples bit for bit as a sweep does.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar, NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._checks import check_int, check_real, check_step_budget
from ._controller.base import AbstractController
from ._controller.constant import ConstantSteps
from ._controller.pi import PIController
from ._fixed_run import run_fixed_steps
from ._lanes import run_lanes
from ._record import Record
from ._recorder.base import AbstractRecorder
from ._recorder.dense import Dense
from ._recorder.samples import Samples, StepCounts
from ._schedule import MIN_LANES_PER_DEVICE
from ._settle import Settle, make_settle
from ._status import first_failure
from ._step_policy import DEFAULT_STEPS_PER_PERIOD, adaptive_cost, policy_steps
from ._stepper.base import AbstractStepper
from ._stepper.pair import TABLEAUX, EmbeddedPair
from ._stepper.rk4 import RK4
from ._stepper.solver import SolverStepper
from ._stepper.stop_at_switch import StopAtSwitch
from ._stepper.switching import Switching

__all__ = [
    "DENSE_POINTS_PER_REV",
    "LANE_RECORDERS",
    "AbstractMethod",
    "AbstractPolicyStepMethod",
    "AbstractStepControlMethod",
    "AbstractTracedMethod",
    "AdaptiveStep",
    "FixedStep",
    "LaneParts",
    "PointRun",
    "revolution_status",
    "run_method",
    "run_point_on_lanes",
]

#: orbit points per revolution of `dense` runs on lanes (sweeps, `simulate`)
DENSE_POINTS_PER_REV = 64

#: what the lane engine records for a plain method: the Poincaré samples and
#: the tries per point
LANE_RECORDERS: tuple[AbstractRecorder, ...] = (Samples(), StepCounts())


class PointRun(NamedTuple):
    """One point's run: sample times (n_keep,), states (n_keep, n), status,
    and the orbit's times and states (None unless asked for)."""

    t: Any
    state: Any
    status: Any
    orbit_t: Any = None
    orbit: Any = None


class LaneParts(eqx.Module):
    """What the lane engine runs for a method (`run_method` runs it).

    Attributes:
        model: the vector field the lanes integrate (the model itself, or a
            form of it, such as ode45's absolute angle).
        stepper, controller: the plug-ins.
        form: converts states to the lanes' form and back (`to_lanes(y,
            coeffs)`, `from_lanes(y, t, coeffs)`), or None.
        continuation: whether a point may start from the previous one's end.
        settle: the settling rule (`rubjax._settle.Settle`), or None.
    """

    model: eqx.Module
    stepper: AbstractStepper
    controller: AbstractController
    form: Any = None
    continuation: bool = eqx.field(default=True, static=True)
    settle: Settle | None = None

    def to_lanes(self, y, coeffs):
        return y if self.form is None else self.form.to_lanes(y, coeffs)

    def from_lanes(self, y, t, coeffs):
        return y if self.form is None else self.form.from_lanes(y, t, coeffs)


def with_events(stepper: AbstractStepper, events: bool) -> AbstractStepper:
    """`stepper`, with its steps cut at a switching surface when `events`."""
    return Switching(stepper) if events else stepper


def unit_steps(coeffs) -> np.ndarray:
    """One "step" per revolution at every point: the fixed-step count of a
    method that takes no fixed steps (a placeholder the controllers ignore)."""
    return np.ones(jax.tree_util.tree_leaves(coeffs)[0].shape[:1], np.int64)


def revolution_status(model, ends, c):
    """Status of a run from its once-per-revolution states `ends` (n_rev, n_state).

    The code of the first failing revolution, as the lane engine ends a point
    at it, so that `simulate` and `sweep` report the same status for a run.
    """
    return first_failure(model.failure(jnp.moveaxis(ends, 0, -1), c))


class AbstractMethod(eqx.Module):
    """An integration method (abstract; methods are final classes).

    Attributes (class variables):
        traceable: `run_point` can run inside `jit`/`vmap`/`grad`.
        runs_on_lanes: the lane engine runs it (`lane_parts`, `run_method`).
        records_dense: a sweep can record whole orbits of flagged points
            with it (`sweep(..., dense=...)`).

    Attributes:
        steps_per_period: the fixed-step policy's steps per period of the
            fastest natural mode: a fixed-step method's own, the default
            policy's for the others (a sweep's unit of work and `n_steps`).
    """

    traceable: eqx.AbstractClassVar[bool]
    runs_on_lanes: eqx.AbstractClassVar[bool]
    records_dense: eqx.AbstractClassVar[bool]
    steps_per_period: eqx.AbstractVar[int]

    @abc.abstractmethod
    def to_dict(self) -> dict[str, object]:
        """The method's settings as JSON-ready values (file metadata)."""

    @abc.abstractmethod
    def lane_parts(self, model) -> LaneParts | None:
        """The lane engine's plug-ins for `model`; None if it does not run there."""

    @property
    @abc.abstractmethod
    def settles(self) -> bool:
        """Whether its runs on lanes end a point early on a detected cycle
        (`lane_parts(...).settle`; a sweep then keeps `revolutions`)."""

    @property
    @abc.abstractmethod
    def tangent_solver(self) -> diffrax.AbstractSolver:
        """The fixed-step solver whose tangent map gives a sweep's Lyapunov
        exponents (its own solver for `FixedStep`, else RK4)."""

    @abc.abstractmethod
    def recorders(
        self, extra: tuple[AbstractRecorder, ...] = ()
    ) -> tuple[AbstractRecorder, ...]:
        """What the lane engine records for it, with a caller's `extra`
        recorders after its own (`run_method`'s default)."""

    @abc.abstractmethod
    def check_budget(self, s, n_steps, n_rev: int, *, explicit: bool = False):
        """Refuse a protocol beyond its step budget (concrete values; see
        `rubjax._checks.check_step_budget`), or accept anything."""

    @abc.abstractmethod
    def steps_per_rev(self, model, coeffs) -> np.ndarray:
        """The fixed steps per revolution it takes at each point (P,); ones
        for a method whose steps are not fixed (host side)."""

    @abc.abstractmethod
    def estimate_cost(self, model, coeffs, n_steps, n_rev) -> np.ndarray:
        """Expected cost of each point (P,), in any unit: the queue's order."""

    @abc.abstractmethod
    def run_point(self, model, c, y0, *, n_rev, n_keep, n_steps, dense) -> PointRun:
        """One point from `y0` (`simulate`'s run); `n_steps` the policy's count."""


def _times(model, coeffs, n_rev: int, n_keep: int, n_sub: int | None = None):
    """Sample times (P, n_keep) of the kept revolutions, or with `n_sub` the
    orbit's instants (P, n_keep n_sub), s."""
    T = np.asarray(model.period(coeffs), dtype=float).reshape(-1, 1)
    if n_sub is None:
        return np.arange(n_rev - n_keep + 1, n_rev + 1)[None] * T
    k = np.arange(1, n_keep * n_sub + 1)[None]
    return (n_rev - n_keep) * T + k * (T / n_sub)


def run_method(
    model,
    method: AbstractMethod,
    coeffs,
    *,
    n_rev,
    n_keep,
    n_steps=None,
    y0=None,
    chains=None,
    recorders: tuple[AbstractRecorder, ...] | None = None,
    dense_points=(),
    n_sub=DENSE_POINTS_PER_REV,
    n_lanes: int | None = None,
    n_devices: int | None = None,
    max_lanes: int | None = None,
    segment_tries: int | None = None,
    on_segment=None,
) -> Record:
    """Every point of `coeffs` under `method` on the lane engine: the one door.

    Every batched run in rubjax enters the lane loop here, so the method
    decides the plug-ins (`lane_parts`), the recorders (`recorders`), the
    step counts (`steps_per_rev`), the cost estimate and settling; the
    devices and lanes are chosen by `rubjax._schedule.devices_and_lanes`.

    Args:
        model, method: the model and a method that runs on lanes.
        coeffs: the coefficients with a leading point axis (P,), NumPy leaves.
        n_rev, n_keep: the protocol, ints (or (P,) arrays for a method
            without a state form).
        n_steps: fixed steps per revolution (P,); default
            `method.steps_per_rev` (only fixed-step methods take fixed steps).
        y0: initial states (P, n_state), rest by default.
        chains: continuation chains (see `rubjax._lanes.run_lanes`).
        recorders: what to record; None (default) `method.recorders()`. A
            `Dense` recorder is added for `dense_points` unless one is given.
        dense_points: points whose orbits are recorded at `n_sub` instants
            per kept revolution (an int, or one per point (P,)).
        n_lanes, n_devices, max_lanes: the lanes and devices
            (`rubjax._schedule.devices_and_lanes`).
        segment_tries, on_segment: as for `run_lanes`.

    Returns:
        A `rubjax._record.Record` of the declared fields: `status (P,)`,
        `final (P, n)`, `revolutions (P,)`, then the recorders' (by default
        `samples (P, n_keep, n)`, `accepted (P,)`, `rejected (P,)`, and
        `dense {point: (n_keep n_sub, n)}` with `dense_points`); states in
        the model's own form.
    """
    if not isinstance(method, AbstractMethod) or not method.runs_on_lanes:
        raise TypeError(
            f"'method' must run on the lane engine (AdaptiveStep, FixedStep, "
            f"Classic), got {method!r}"
        )
    parts = method.lane_parts(model)
    if chains is not None and not parts.continuation:
        raise ValueError(
            f"method={type(method).__name__}(...) runs every point from rest: "
            "use mode='independent'"
        )
    n_points = int(jax.tree_util.tree_leaves(coeffs)[0].shape[0])
    if n_steps is None:
        n_steps = method.steps_per_rev(model, coeffs)
    y0 = np.zeros((n_points, model.n_state)) if y0 is None else np.asarray(y0, float)
    if y0.shape != (n_points, model.n_state):
        raise ValueError(
            f"'y0' must have shape ({n_points}, {model.n_state}), got {y0.shape}"
        )
    recorders = method.recorders() if recorders is None else tuple(recorders)
    n_sub = np.broadcast_to(np.asarray(n_sub, dtype=np.int64), (n_points,))
    dense = {int(p): int(n_sub[p]) for p in dense_points}
    if dense and not any(isinstance(r, Dense) for r in recorders):
        recorders = (*recorders, Dense())
    out = run_lanes(
        parts.model,
        parts.stepper,
        parts.controller,
        coeffs,
        n_steps=n_steps,
        n_rev=n_rev,
        n_keep=n_keep,
        recorders=recorders,
        y0=parts.to_lanes(y0, coeffs),
        chains=chains,
        cost=method.estimate_cost(model, coeffs, np.asarray(n_steps), n_rev),
        n_lanes=n_lanes,
        n_devices=n_devices,
        max_lanes=max_lanes,
        dense=dense,
        segment_tries=segment_tries,
        on_segment=on_segment,
        settle=parts.settle,
    )
    if parts.form is None:
        return out
    return _from_lanes(out, parts, model, coeffs, int(n_rev), int(n_keep), n_sub)


def _from_lanes(out: Record, parts: LaneParts, model, coeffs, n_rev, n_keep, n_sub):
    """A record's states (samples, final states, orbits) from the lanes' form
    into the model's (ode45's absolute angle back to the twist)."""
    new = {}
    if "samples" in out:
        t = _times(model, coeffs, n_rev, n_keep)
        new["samples"] = parts.from_lanes(out["samples"], t, coeffs)
    T = np.asarray(model.period(coeffs), dtype=float)
    new["final"] = parts.from_lanes(out["final"], n_rev * T, coeffs)
    if "dense" in out:
        orbits = {}
        for p, orbit in out["dense"].items():
            c_p = jax.tree_util.tree_map(
                lambda a, p=p: np.asarray(a)[p : p + 1], coeffs
            )
            t = _times(model, c_p, n_rev, n_keep, int(n_sub[p]))
            orbits[p] = parts.from_lanes(orbit[None], t, c_p)[0]
        new["dense"] = orbits
    return out.replace(**new)


def run_point_on_lanes(
    method, model, c, y0=None, *, n_rev, n_keep, dense=False, n_sub=DENSE_POINTS_PER_REV
):
    """One point on the lane engine, for `simulate`: the same bits as in a sweep.

    Runs on 2 lanes (the second idle): a 1-lane XLA program can differ from
    the vectorised one in the last bits (measured: up to 6e-3 of the
    amplitude after 500 revolutions at s = 0.497, a point near a
    bifurcation), while 2 lanes reproduce a many-lane, many-device sweep
    sample for sample.

    Returns:
        dict with `samples (n_keep, n)`, `status`, `final (n,)`, `accepted`,
        `rejected` and, if `dense`, `orbit (n_keep * n_sub, n)`.
    """
    coeffs = jax.tree_util.tree_map(lambda a: np.reshape(np.asarray(a, float), (1,)), c)
    y = None if y0 is None else np.reshape(np.asarray(y0, float), (1, model.n_state))
    r = run_method(
        model,
        method,
        coeffs,
        n_rev=n_rev,
        n_keep=n_keep,
        y0=y,
        n_lanes=MIN_LANES_PER_DEVICE,
        n_devices=1,
        dense_points=(0,) if dense else (),
        n_sub=n_sub,
    )
    out = {k: r[k][0] for k in ("samples", "status", "final", "accepted", "rejected")}
    if dense:
        out["orbit"] = r["dense"][0]
    return out


def _lane_point_run(method, model, c, y0, n_rev, n_keep, dense) -> PointRun:
    """`run_point` of the methods that run on lanes."""
    r = run_point_on_lanes(
        method, model, c, y0, n_rev=n_rev, n_keep=n_keep, dense=dense
    )
    coeffs = jax.tree_util.tree_map(lambda a: np.reshape(np.asarray(a, float), (1,)), c)
    t = _times(model, coeffs, n_rev, n_keep)[0]
    if not dense:
        return PointRun(t, r["samples"], r["status"])
    orbit_t = _times(model, coeffs, n_rev, n_keep, DENSE_POINTS_PER_REV)[0]
    return PointRun(t, r["samples"], r["status"], orbit_t, r["orbit"])


class AbstractStepControlMethod(AbstractMethod):
    """A method with error-controlled steps (abstract): it takes no fixed
    steps, its cost follows the fast periods per revolution, and one point
    runs on the lane engine (`AdaptiveStep`, `Classic`)."""

    traceable: ClassVar[bool] = False
    runs_on_lanes: ClassVar[bool] = True
    #: the policy's count: a sweep's unit of work, not steps taken
    steps_per_period: ClassVar[int] = DEFAULT_STEPS_PER_PERIOD

    @property
    def tangent_solver(self):
        return RK4()

    def recorders(self, extra=()):
        return (*LANE_RECORDERS, *extra)

    def check_budget(self, s, n_steps, n_rev, *, explicit=False):
        del s, n_steps, n_rev, explicit  # error control: no fixed step count

    def steps_per_rev(self, model, coeffs):
        return unit_steps(coeffs)

    def estimate_cost(self, model, coeffs, n_steps, n_rev):
        del n_steps
        return adaptive_cost(model, coeffs, n_rev)

    def run_point(self, model, c, y0, *, n_rev, n_keep, n_steps, dense):
        del n_steps
        return _lane_point_run(self, model, c, y0, n_rev, n_keep, dense)


class AbstractPolicyStepMethod(AbstractMethod):
    """A method that takes the fixed-step policy's steps per revolution of a
    fixed-step diffrax `solver` (abstract; `FixedStep`, and the tangents'
    `TangentStep`): its cost is the steps it takes, and a sweep's tangents
    take the same solver's steps."""

    solver: eqx.AbstractVar[diffrax.AbstractSolver]

    @property
    def tangent_solver(self):
        return self.solver

    def steps_per_rev(self, model, coeffs):
        return policy_steps(model, coeffs, self.steps_per_period)

    def estimate_cost(self, model, coeffs, n_steps, n_rev):
        del model, coeffs
        return np.asarray(n_rev) * np.asarray(n_steps)


class AbstractTracedMethod(AbstractMethod):
    """A method whose `run_point` is one traced program (jit, vmap, grad:
    `FixedStep`, `Reference`) from the fixed-step policy's `n_steps` (its
    steps, or the reference's first step), which the step budget bounds; it
    records the plain `LANE_RECORDERS` (abstract)."""

    traceable: ClassVar[bool] = True

    def recorders(self, extra=()):
        return (*LANE_RECORDERS, *extra)

    def check_budget(self, s, n_steps, n_rev, *, explicit=False):
        check_step_budget(s, n_steps, n_rev, explicit=explicit)


# `AbstractTracedMethod` first: in the other order the dataclass fields take
# `traceable` from `AbstractPolicyStepMethod` (abstract there) and make it a
# constructor argument instead of the class variable set here.
class FixedStep(AbstractTracedMethod, AbstractPolicyStepMethod):
    """A diffrax solver with a fixed whole number of steps per revolution.

    The step count per revolution is `ceil(steps_per_period * T / T_fast)`,
    rounded up to a multiple of `STEP_MULTIPLE`, with T the revolution period
    and T_fast = 2 pi / max(Omega2, sqrt(Kt/J)) the period of the fastest
    natural mode (contact, or torsion for very stiff shafts). The default,
    classic RK4 at 48 steps per fast period, keeps the Poincaré samples within
    1e-3 of the response amplitude of a converged reference in periodic
    regimes (measured at most 3e-4 at s = 1.4, 2.85, 3.85; docs/model.md,
    tests/test_convergence.py). The stiffness jump of the switched law limits
    the convergence order, so finer steps help irregularly.

    Attributes:
        solver: the diffrax solver (default `RK4()`), its state threaded.
        steps_per_period: steps per period of the fastest natural mode.
        events: cut steps at the contact switch (`rubjax._stepper.switching`).
        settle: in sweeps, end a point once its revolution-end states repeat
            with a period k <= 12 to this relative tolerance, and fill its
            remaining samples from the cycle (`rubjax._settle`; the result's
            `revolutions` says where each point ended); in (0, 1e-4], or
            None (default) to integrate every revolution. With fixed steps a
            stable cycle repeats to rounding, so 1e-9 is met early; `simulate`
            always integrates every revolution.
    """

    solver: diffrax.AbstractSolver = RK4()
    steps_per_period: int = eqx.field(default=DEFAULT_STEPS_PER_PERIOD, static=True)
    events: bool = eqx.field(default=False, static=True)
    settle: float | None = eqx.field(default=None, static=True)

    runs_on_lanes: ClassVar[bool] = True
    records_dense: ClassVar[bool] = False

    def __check_init__(self):
        check_int("steps_per_period", self.steps_per_period, minimum=4)
        make_settle(self.settle)

    @property
    def settles(self):
        return self.settle is not None

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": "fixed_step",
            "solver": type(self.solver).__name__,
            "steps_per_period": self.steps_per_period,
            "events": self.events,
            "settle": self.settle,
        }

    def stepper(self) -> AbstractStepper:
        """The solver's steps, cut at the switching surface with `events`."""
        return with_events(SolverStepper(self.solver), self.events)

    def lane_parts(self, model) -> LaneParts:
        return LaneParts(
            model, self.stepper(), ConstantSteps(), settle=make_settle(self.settle)
        )

    def run_point(self, model, c, y0, *, n_rev, n_keep, n_steps, dense):
        stepper = self.stepper()
        n_trans = n_rev - n_keep
        y, st, ends0, _ = run_fixed_steps(model, stepper, c, y0, n_steps, n_trans)
        _, _, ends1, every = run_fixed_steps(
            model, stepper, c, y, n_steps, n_keep, record=dense, state=st
        )
        T = model.period(c)
        m = jnp.arange(n_rev - n_keep + 1, n_rev + 1)
        status = revolution_status(model, jnp.concatenate([ends0, ends1]), c)
        if not dense:
            return PointRun(m * T, ends1, status)
        k = jnp.arange(1, n_keep * n_steps + 1)
        orbit_t = (n_trans * n_steps + k) * (T / n_steps)
        return PointRun(m * T, ends1, status, orbit_t, every[0])


def _positive(name, value, hi, *, lo_inclusive=False):
    check_real(name, value, lo=0.0, hi=hi, lo_inclusive=lo_inclusive, hi_inclusive=True)


class AdaptiveStep(AbstractStepControlMethod):
    """Per-lane error-controlled steps of an embedded 5(4) pair (sweeps and runs).

    The defaults (Tsit5, rtol 5e-7, atol 1e-8, PI 0.4/0.3): rtol 5e-7 is the
    cheapest measured setting that meets the 1e-3 accuracy gate at all six
    periodic points of Figure 3 for both models with a margin (worst 4.4e-4).
    atol is relative to each lane's own response (`model.error_scales(c)`:
    for the rotor the linear forced-response amplitude, capped at 1 µm), so
    it means the same at every speed: at the slowest Figure 3 speed (a 6 nm
    orbit) 6e-17 m, on micrometre orbits 1e-14 m. The slowest speeds' Poincaré
    samples are picometres, and the step sequence, which differs from one
    revolution to the next, blurs them into spurious scatter when atol is
    loose: against a converged reference (Figure 3, 407 speeds, both models)
    1e-8 leaves 4 and 3 speeds whose regime differs, as many as a 1-ulp change
    in sin/cos moves (1e-7: 11 and 11; 5e-7: 18 and 16), with the tries, to
    1 %, of an atol of 5e-10 on a fixed 1 µm scale (docs/model.md,
    `benchmarks/results/scales.md`).

    Steps are clipped to end exactly on t = m T (and on the orbit's instants
    of a recorded point), so the samples carry no interpolation error.

    Attributes:
        pair: "tsit5" (Tsitouras 5(4)) or "dopri5" (Dormand-Prince 5(4)).
        rtol: relative tolerance, in (0, 0.1].
        atol: absolute tolerance, dimensionless: it multiplies each lane's
            response scale (`model.error_scales(c)`); in (0, 0.1].
        max_steps: most tries (accepted + rejected) per point; beyond it the
            point ends with `Status.MAX_STEPS`.
        pcoeff, icoeff: PI coefficients of diffrax's `PIDController` rule:
            `factor = safety * e^-(p+i)/k * e_prev^(p/k)` with k = 5 the error
            order, e the RMS scaled error; accepted if e < 1.
        safety, factormin, factormax: diffrax's clip of the step factor
            (accepted: [1, factormax], rejected: [factormin, safety]).
        h0_fraction: first trial step as a fraction of the fastest natural
            period `2 pi / model.fastest_rate(c)`.
        events: end tries at the contact switch: a try that crosses r = R0
            stops at the located crossing (`Switching(stop=True)`'s tries,
            located cheaply: `rubjax._stepper.stop_at_switch`), and the
            next starts there on the other side, so that error control sees
            one smooth piece per try (`benchmarks/results/events.md`: orbits
            repeat to ~1e-10 instead of ~5e-5, at about a third of the
            rejected tries).
        settle: end a point early once its samples repeat, as for
            `FixedStep`. Without `events` the step sequence differs from
            revolution to revolution, so samples repeat only to about the
            integrator's error (5e-5 of the amplitude, median over Figure 3)
            and a tolerance far below it rarely ends a point; with `events`
            they repeat to ~1e-10 (lateral), and 1e-8 ends 74 of 82 lateral
            Figure 3 speeds after 252 of 500 revolutions on average, every
            kept sample within 4.3e-8 of the amplitude of the full run (the
            lightly damped torsional twist: 18 of 82, within 4.8e-8).
            Default None.
    """

    pair: str = eqx.field(default="tsit5", static=True)
    rtol: float = eqx.field(default=5e-7, static=True)
    atol: float = eqx.field(default=1e-8, static=True)
    max_steps: int = eqx.field(default=10_000_000, static=True)
    pcoeff: float = eqx.field(default=0.4, static=True)
    icoeff: float = eqx.field(default=0.3, static=True)
    safety: float = eqx.field(default=0.9, static=True)
    factormin: float = eqx.field(default=0.2, static=True)
    factormax: float = eqx.field(default=10.0, static=True)
    h0_fraction: float = eqx.field(default=1 / 64, static=True)
    events: bool = eqx.field(default=False, static=True)
    settle: float | None = eqx.field(default=None, static=True)

    #: the embedded pairs this method offers
    PAIRS: ClassVar[tuple[str, ...]] = ("tsit5", "dopri5")

    #: its steps end on the orbit's instants too
    records_dense: ClassVar[bool] = True

    @property
    def settles(self):
        return self.settle is not None

    def __check_init__(self):
        if self.pair not in self.PAIRS:
            raise ValueError(f"'pair' must be one of {self.PAIRS}, got {self.pair!r}")
        _positive("rtol", self.rtol, 0.1)
        _positive("atol", self.atol, 0.1)
        check_int("max_steps", self.max_steps, minimum=1, maximum=2**31 - 1)
        _positive("pcoeff", self.pcoeff, 1.0, lo_inclusive=True)
        _positive("icoeff", self.icoeff, 1.0)
        _positive("safety", self.safety, 1.0)
        _positive("factormin", self.factormin, 1.0)
        check_real(
            "factormax", self.factormax, lo=1.0, hi=100.0, lo_inclusive=True,
            hi_inclusive=True,
        )  # fmt: skip
        _positive("h0_fraction", self.h0_fraction, 1.0)
        make_settle(self.settle)

    def to_dict(self) -> dict[str, object]:
        return dict(
            kind="adaptive_step",
            pair=self.pair,
            rtol=self.rtol,
            atol=self.atol,
            max_steps=self.max_steps,
            controller=dict(
                rule="diffrax PIDController (PI)",
                pcoeff=self.pcoeff,
                icoeff=self.icoeff,
                error_order=5,
                safety=self.safety,
                factormin=self.factormin,
                factormax=self.factormax,
            ),
            h0_fraction=self.h0_fraction,
            norm="rms(err / (atol * error_scales + rtol * max(|y0|, |y1|)))",
            sampling="steps clipped to end exactly on t = m T",
            events=self.events,
            settle=self.settle,
        )

    def lane_parts(self, model) -> LaneParts:
        controller = PIController.from_settings(
            rtol=self.rtol,
            atol=self.atol,
            pcoeff=self.pcoeff,
            icoeff=self.icoeff,
            safety=self.safety,
            factormin=self.factormin,
            factormax=self.factormax,
            h0_fraction=self.h0_fraction,
            max_steps=self.max_steps,
        )
        return LaneParts(
            model,
            StopAtSwitch(EmbeddedPair(self.pair))
            if self.events
            else EmbeddedPair(self.pair),
            controller,
            settle=make_settle(self.settle),
        )


assert set(AdaptiveStep.PAIRS) <= set(TABLEAUX)
