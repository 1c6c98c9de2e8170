"""Run-up and coast-down: the rotor driven through a speed ramp.

The drive speed rises (or falls) at a constant angular acceleration,
Omega(t) = Omega_0 + A t with A = 2 pi R for a rate R in Hz/s. The ramped
drive is a model of its own (`RampLateral`, `RampTorsional`, final classes of
the model contract) whose state carries the drive angle and speed,
(phi_d, Omega_d) with phi_d' = Omega_d and Omega_d' = A. That makes the field
autonomous: it needs no global time, the drive angle is the integral of
Omega dt (RK4 integrates the quadratic phi_d(t) exactly), and any solver of
the contract (`simulate` included) integrates it. In the equations:

* lateral model: phi = phi_d, phi_dot = Omega_d and phi_dd = A (eqs 1-2);
* torsional model: the twist theta = phi - phi_d, so phi_dot = Omega_d +
  theta_dot, and eq. 3 with its drive term Kt (phi - phi_d) + Ct (phi_dot -
  Omega_d) gives phi_dd = (-a Ft - Ct theta_dot - Kt theta) / J and
  theta_dd = phi_dd - A.

`runup` first settles the rotor at the start speed (`n_settle` revolutions
at constant speed, from rest, with the fixed-step engine), then integrates
the ramp with fixed RK4 steps of the policy's size (`steps_per_period` per
fastest natural period) in global time, recording the state every
`record_every` steps. From that record it computes, per revolution of the
drive angle:

* the Poincaré samples x, y at phi_d = 2 pi m (cubic Hermite interpolation
  between steps, with the velocities as slopes): the ramp's analogue of the
  stepped sweep's samples at t = m T;
* the envelope: the smallest and largest x and y over the revolution;
* the 1x amplitude and phase of x and y: a tracking filter at the
  instantaneous speed, X1 = (1/pi) * integral over the revolution of
  x e^(-i phi_d) dphi_d, so that x ~ |X1| cos(phi_d + arg X1).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _io
from .._checks import check_int, check_real
from .._fixed_run import run_fixed_steps
from .._methods import FixedStep
from .._params import Coefficients, Params
from .._results import SavedInFolder, load_result
from .._status import Status
from .._step_policy import DEFAULT_STEPS_PER_PERIOD, fixed_step_counts
from .._stepper.rk4 import RK4
from .._stepper.solver import SolverStepper
from .._vector_field import (
    AbstractModel,
    AbstractRotorModel,
    Lateral,
    Torsional,
    contact_forces,
    make_model,
)

__all__ = [
    "RampCoefficients",
    "RampLateral",
    "RampTorsional",
    "RunupResult",
    "make_ramp",
    "runup",
]


class RampCoefficients(eqx.Module):
    """Coefficients of a ramped drive (SI units).

    Attributes:
        rotor: the rotor's coefficients at the start speed (`rotor.Omega` is
            the start speed Omega_0, rad/s).
        accel: the drive's angular acceleration A, rad/s^2 (negative: coast-down).
    """

    rotor: Coefficients
    accel: Float[Array, "..."]


class AbstractRamp(AbstractModel):
    """A rotor model driven at a constant angular acceleration (abstract).

    Attributes:
        base: the constant-speed rotor model (its contact law and equations).
        rate: the ramp rate dOmega/dt / (2 pi), Hz/s (negative: coast-down).
    """

    base: eqx.AbstractVar[AbstractRotorModel]
    rate: eqx.AbstractVar[Float[Array, ""]]
    params_type: ClassVar[type] = Params

    def coefficients(self, params: Params, s) -> RampCoefficients:
        """The rotor at start speed ratio `s`, and the acceleration 2 pi rate."""
        rotor = params.coefficients(s)
        accel = jnp.broadcast_to(2.0 * jnp.pi * self.rate, jnp.shape(rotor.Omega))
        return RampCoefficients(rotor, accel)

    def period(self, c: RampCoefficients):
        """A revolution at the start speed (the sampling interval of `simulate`)."""
        return 2.0 * jnp.pi / c.rotor.Omega

    def fastest_rate(self, c: RampCoefficients):
        return self.base.fastest_rate(c.rotor)

    def scales(self, c: RampCoefficients):
        s = self.base.scales(c.rotor)
        one = jnp.ones_like(s[0])
        return jnp.concatenate(
            [s, jnp.stack([2.0 * jnp.pi * one, c.rotor.Omega * one])], axis=0
        )

    def failure(self, u, c: RampCoefficients):
        return self.base.failure(u, c.rotor)

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "base": self.base.to_dict(),
            "rate_hz_per_s": float(self.rate),
        }

    def _accelerations(self, u, c: RampCoefficients, theta, theta_dot):
        """(ax, ay, phi_dd) at drive angle u[-2], drive speed u[-1]."""
        rc = c.rotor
        phi_d, omega_d = u[-2], u[-1]
        Fx, Fy, Fc, nx, ny = contact_forces(self.base.contact, u, rc)
        # The base model's lateral equations take the phase as rc.Omega t +
        # theta and the spin as rc.Omega + omega; at t = 0 these become the
        # drive angle plus twist and the drive speed plus twist rate.
        omega_eff = (omega_d - rc.Omega) + theta_dot
        sign = self.base._friction_sign(u, rc, omega_eff, nx, ny)
        if theta is None:
            phi_dd = c.accel
            theta_eff = phi_d
        else:
            phi_dd = (
                -rc.a * rc.mu * Fc * sign - rc.Ct * theta_dot - rc.Kt * theta
            ) / rc.J
            theta_eff = phi_d + theta
        ax, ay = self.base._lateral(
            0.0, u, rc, theta_eff, omega_eff, phi_dd, sign, Fx, Fy, Fc, nx, ny
        )
        return ax, ay, phi_dd


#: the drive's components, last in a ramped model's state
_DRIVE = ("phi_d", "Omega_d")


def _rate_field(default: float = 0.0):
    return eqx.field(default=default, converter=lambda v: jnp.asarray(v, float))


class RampLateral(AbstractRamp):
    """The lateral model with a ramped drive; state (x, y, vx, vy, phi_d, Omega_d).

    State units: x, y in m; vx, vy in m/s; the drive angle phi_d in rad and
    the drive speed Omega_d in rad/s. `coefficients(params, s)` sets the start
    speed from the speed ratio `s` (dimensionless).

    Args:
        base: the constant-speed lateral model whose contact law and
            equations are used; default `Lateral()` (switched contact,
            printed equations).
        rate: the ramp rate dOmega/dt / (2 pi), Hz/s; negative for a
            coast-down; default 0.0 (constant speed). Stored as a 0-d float
            array.

    Attributes:
        name: "ramp-lateral" (class variable).
        state_names: ("x", "y", "vx", "vy", "phi_d", "Omega_d").
    """

    base: Lateral = Lateral()
    rate: Float[Array, ""] = _rate_field()

    name: ClassVar[str] = "ramp-lateral"
    state_names: ClassVar[tuple[str, ...]] = (*Lateral.state_names, *_DRIVE)

    def __call__(self, t, u, c: RampCoefficients):
        del t  # autonomous: the drive angle is in the state
        ax, ay, _ = self._accelerations(u, c, None, 0.0)
        acc = jnp.broadcast_to(c.accel, jnp.shape(u[0]))
        return jnp.stack([u[2], u[3], ax, ay, u[5], acc])


class RampTorsional(AbstractRamp):
    """The torsional model with a ramped drive.

    State (x, y, vx, vy, theta, theta_dot, phi_d, Omega_d), theta = phi - phi_d.
    Units: x, y in m; vx, vy in m/s; the twist theta and drive angle phi_d in
    rad; theta_dot and the drive speed Omega_d in rad/s. `coefficients(params,
    s)` sets the start speed from the speed ratio `s` (dimensionless).

    Args:
        base: the constant-speed torsional model whose contact law and
            equations are used; default `Torsional()`.
        rate: the ramp rate, Hz/s, as in `RampLateral`.

    Attributes:
        name: "ramp-torsional" (class variable).
        state_names: ("x", "y", "vx", "vy", "theta", "theta_dot", "phi_d",
            "Omega_d").
    """

    base: Torsional = Torsional()
    rate: Float[Array, ""] = _rate_field()

    name: ClassVar[str] = "ramp-torsional"
    state_names: ClassVar[tuple[str, ...]] = (*Torsional.state_names, *_DRIVE)

    def __call__(self, t, u, c: RampCoefficients):
        del t
        theta, theta_dot = u[4], u[5]
        ax, ay, phi_dd = self._accelerations(u, c, theta, theta_dot)
        acc = jnp.broadcast_to(c.accel, jnp.shape(u[0]))
        return jnp.stack([u[2], u[3], ax, ay, theta_dot, phi_dd - acc, u[7], acc])


def make_ramp(model="torsional", rate=0.0, contact="switched", equations="printed"):
    """The ramped-drive model of a rotor model (name or instance), rate in Hz/s.

    Args:
        model: "torsional" (default), "lateral", or a `Lateral`/`Torsional`
            instance.
        rate: ramp rate dOmega/dt / (2 pi), Hz/s, signed (negative: coast-down);
            default 0.0.
        contact, equations: as in `make_model` (ignored for an instance).

    Returns:
        A `RampLateral` or `RampTorsional`.
    """
    base = make_model(model, contact, equations)
    if isinstance(base, Lateral):
        return RampLateral(base=base, rate=rate)
    if isinstance(base, Torsional):
        return RampTorsional(base=base, rate=rate)
    raise TypeError(f"no ramped drive for the model {base.name!r}")


@dataclasses.dataclass(frozen=True)
class RunupResult(SavedInFolder):
    """A run-up or coast-down, per revolution of the drive (NumPy, SI units).

    Attributes:
        speeds_s: (M,) speed ratio (dimensionless) at the middle of each
            revolution; M is the number of complete drive revolutions.
        rotation_hz: (M,) drive speed there, Hz.
        x, y: (M,) Poincaré samples at the start of each revolution (phi_d = 2 pi m), m.
        x_min, x_max, y_min, y_max: (M,) envelope over each revolution, m.
        amp_1x_x, amp_1x_y: (M,) 1x amplitudes, m; phase_1x_x, phase_1x_y:
            (M,) 1x phases, degrees (x ~ amp cos(phi_d + phase)).
        status: `Status` code of the run (an int; `Status.OK` is 0). A
            failed run keeps the revolutions before the failure.
        rate_hz_per_s: the signed ramp rate, Hz/s (negative: coast-down).
        meta: parameters, model, protocol (JSON-ready dict).
    """

    speeds_s: np.ndarray
    rotation_hz: np.ndarray
    x: np.ndarray
    y: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    y_min: np.ndarray
    y_max: np.ndarray
    amp_1x_x: np.ndarray
    amp_1x_y: np.ndarray
    phase_1x_x: np.ndarray
    phase_1x_y: np.ndarray
    status: int
    rate_hz_per_s: float
    meta: dict

    kind: ClassVar[str] = "runup"
    _ARRAYS: ClassVar[tuple[str, ...]] = (
        "speeds_s",
        "rotation_hz",
        "x",
        "y",
        "x_min",
        "x_max",
        "y_min",
        "y_max",
        "amp_1x_x",
        "amp_1x_y",
        "phase_1x_x",
        "phase_1x_y",
    )

    def file_meta(self) -> dict:
        """The file's metadata: the run's, and the ramp rate."""
        return {**self.meta, "rate_hz_per_s": self.rate_hz_per_s}

    def file_arrays(self) -> dict[str, np.ndarray]:
        """The arrays the file stores, by name."""
        arrays = {k: getattr(self, k) for k in self._ARRAYS}
        return {"status": np.int32(self.status), **arrays}

    @classmethod
    def load(cls, path) -> RunupResult:
        """Read a file written by `save`.

        Args:
            path: the `.npz` file (e.g. `<folder>/runup.npz`).
        """
        arrays, meta = load_result(path, (*cls._ARRAYS, "status"))
        return cls(
            **{k: arrays[k] for k in cls._ARRAYS},
            status=int(arrays["status"]),
            rate_hz_per_s=float(meta.get("rate_hz_per_s", math.nan)),
            meta=meta,
        )


def _hermite(t0, t1, y0, y1, v0, v1, t):
    """Cubic Hermite interpolation on [t0, t1] with slopes v0, v1."""
    h = t1 - t0
    u = (t - t0) / h
    h00 = (1 + 2 * u) * (1 - u) ** 2
    h10 = u * (1 - u) ** 2
    h01 = u * u * (3 - 2 * u)
    h11 = u * u * (u - 1)
    return h00 * y0 + h10 * h * v0 + h01 * y1 + h11 * h * v1


def per_revolution(t, states):
    """Per-revolution quantities of a ramp record (see the module docstring).

    Args:
        t: (K,) record times, s; states: (K, n_state) with x, y, vx, vy first
            and phi_d, Omega_d last.

    Returns a dict of (M,) arrays: t_mid, omega, x, y, envelopes and the 1x
    components (complex) of x and y.
    """
    x, y, vx, vy = (states[:, i] for i in range(4))
    phi, om = states[:, -2], states[:, -1]
    rev = np.floor(phi / (2 * np.pi) + 1e-12)
    # crossings of phi = 2 pi m: record steps where rev increases
    steps = np.nonzero(np.diff(rev) != 0)[0]  # crossing in (t[i], t[i+1]]
    if steps.size < 2:
        raise ValueError("the ramp is shorter than two revolutions of the drive")
    m = rev[steps + 1]
    target = 2 * np.pi * m
    i0, i1 = steps, steps + 1
    # The crossing time, linear in phi: phi is quadratic in t, and the
    # quadratic term over one step is A h^2 / 2 ~ 1e-7 rad at 10 Hz/s.
    tc = t[i0] + (target - phi[i0]) / np.maximum(om[i0], 1e-300)
    tc = np.clip(tc, t[i0], t[i1])

    def at(a, v):
        return _hermite(t[i0], t[i1], a[i0], a[i1], v[i0], v[i1], tc)

    xs, ys = at(x, vx), at(y, vy)
    # 1x tracking filter: cumulative integral of x e^{-i phi} Omega dt
    w = om * np.exp(-1j * phi)
    dt = np.diff(t)

    def cumulative(a):
        f = a * w
        c = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * dt)])
        return np.interp(tc, t, c.real) + 1j * np.interp(tc, t, c.imag)

    X1 = np.diff(cumulative(x)) / np.pi
    Y1 = np.diff(cumulative(y)) / np.pi
    # envelope over each revolution's record points
    seg = i1[:-1]
    xmin = np.minimum.reduceat(x, seg)
    xmax = np.maximum.reduceat(x, seg)
    ymin = np.minimum.reduceat(y, seg)
    ymax = np.maximum.reduceat(y, seg)
    # reduceat's last segment runs to the end of the record: recompute it
    last = slice(i1[-2], i1[-1])
    xmin[-1], xmax[-1] = x[last].min(), x[last].max()
    ymin[-1], ymax[-1] = y[last].min(), y[last].max()
    t_mid = 0.5 * (tc[1:] + tc[:-1])
    return dict(
        t_mid=t_mid,
        omega=np.interp(t_mid, t, om),
        x=xs[:-1],
        y=ys[:-1],
        x_min=xmin,
        x_max=xmax,
        y_min=ymin,
        y_max=ymax,
        X1=X1,
        Y1=Y1,
    )


@eqx.filter_jit
def _settle(model, c, y0, n_steps: int, n_rev: int):
    return run_fixed_steps(model, SolverStepper(RK4()), c, y0, n_steps, n_rev)[0]


@eqx.filter_jit
def _ramp(model, c, y0, h, every: int, n_blocks: int):
    # Blocks of `every` steps of size h; the field is autonomous, so the
    # block-relative time of the steps is irrelevant.
    stepper = SolverStepper(RK4())
    return run_fixed_steps(model, stepper, c, y0, every, n_blocks, period=h * every)[2]


def runup(
    params: Params | None = None,
    start: float = 2.3,
    stop: float = 2.7,
    rate: float = 10.0,
    *,
    model="torsional",
    contact="switched",
    equations: str = "printed",
    n_settle: int = 300,
    record_every: int = 1,
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD,
    y0=None,
) -> RunupResult:
    """Run up (start < stop) or coast down (start > stop) at `rate` Hz/s.

    Args:
        params: parameters; None (default) is `Params()` (Table 1).
        start, stop: speed ratios (dimensionless, > 0) at the ends of the ramp;
            defaults 2.3 and 2.7. They must differ.
        rate: |dOmega/dt| / (2 pi), Hz/s (> 0, default 10.0); the sign follows
            start -> stop.
        model, contact, equations: as in `simulate`: model "torsional" (default)
            or "lateral", contact "switched" (default), equations "printed"
            (default).
        n_settle: revolutions at the start speed, from rest (or `y0`), before
            the ramp begins (default 300; 0 skips the settling).
        record_every: record the state every this many fixed steps (default 1).
        steps_per_period: fixed RK4 steps per fastest natural period
            (default 48).
        y0: initial state of the constant-speed base model, shape (4,) or (6,)
            in SI units (m, m/s, rad, rad/s); None (default) is rest.

    Returns:
        A `RunupResult`, one entry per revolution of the drive.
    """
    params = Params() if params is None else params
    n_settle, record_every = _checked(start, stop, rate, n_settle, record_every)
    signed = float(rate) if stop > start else -float(rate)
    ramp = make_ramp(model, signed, contact, equations)
    y = _settled(ramp.base, params, start, steps_per_period, n_settle, y0)
    c = ramp.coefficients(params, jnp.asarray(float(start)))
    omega1 = float(params.drive_speed(float(stop)))
    h, n_blocks = _ramp_steps(ramp, c, omega1, rate, steps_per_period, record_every)
    t, states, status = _run_ramp(ramp, c, y, h, record_every, n_blocks)
    meta = _io.metadata(
        params,
        model=ramp,
        method=FixedStep(steps_per_period=steps_per_period),
        protocol=dict(
            start_s=float(start),
            stop_s=float(stop),
            rate_hz_per_s=signed,
            n_settle=n_settle,
            settle_from="rest" if y0 is None else "y0",
            step_s=h,
            record_every=record_every,
            samples="phi_d = 2 pi m (cubic Hermite)",
            tracking="1x: (1/pi) integral of x exp(-i phi_d) dphi_d per revolution",
        ),
    )
    return _result(per_revolution(t, states), params, status, signed, meta)


def _checked(start, stop, rate, n_settle, record_every) -> tuple[int, int]:
    """Check `runup`'s inputs; returns `(n_settle, record_every)` as ints."""
    check_real("start", start, lo=0.0)
    check_real("stop", stop, lo=0.0)
    check_real("rate", rate, lo=0.0)
    if start == stop:
        raise ValueError("'start' and 'stop' must differ")
    n_settle = check_int("n_settle", n_settle, minimum=0)
    return n_settle, check_int("record_every", record_every, minimum=1)


def _settled(base, params, start, steps_per_period: int, n_settle: int, y0):
    """The base model's state after `n_settle` revolutions at the start speed
    ratio `start`, from `y0` (None: rest), with the fixed-step policy's steps."""
    c_base = base.coefficients(params, jnp.asarray(float(start)))
    n_steps = int(fixed_step_counts(base, params, float(start), steps_per_period))
    y = jnp.zeros(base.n_state) if y0 is None else jnp.asarray(y0, dtype=float)
    if n_settle:
        y = _settle(base, c_base, y, n_steps, n_settle)
    return y


def _ramp_steps(ramp, c, omega1, rate, steps_per_period: int, every: int):
    """The ramp's step h, s, and its number of record blocks of `every` steps.

    The ramp runs from `c.rotor.Omega` to `omega1` (rad/s) at `rate` Hz/s in
    at least two blocks, with steps no longer than the policy's
    (`steps_per_period` per period of the fastest natural frequency).
    """
    duration = abs(omega1 - float(c.rotor.Omega)) / (2 * np.pi * float(rate))
    h_max = 2 * np.pi / float(ramp.fastest_rate(c)) / steps_per_period
    n_blocks = max(2, math.ceil(duration / (h_max * every)))
    return duration / (n_blocks * every), n_blocks


def _run_ramp(ramp, c, y, h: float, every: int, n_blocks: int):
    """The ramp from the base state `y`, recorded every `every` steps of `h`.

    Returns:
        `(t, states, status)`: record times (K,), s, from 0; the states
        (K, n_state), the drive angle and speed last; the run's `Status`
        code, an int. A failed run ends before its first failing record (it
        keeps two records at least).
    """
    u0 = jnp.concatenate([y, jnp.array([0.0, float(c.rotor.Omega)])])
    ends = np.asarray(_ramp(ramp, c, u0, h, every, n_blocks))
    states = np.concatenate([np.asarray(u0)[None], ends])
    t = h * every * np.arange(n_blocks + 1)
    codes = np.asarray(ramp.failure(states.T, c))
    bad = np.nonzero(codes != Status.OK)[0]
    if not bad.size:
        return t, states, int(Status.OK)
    states = states[: max(bad[0], 2)]
    return t[: states.shape[0]], states, int(codes[bad[0]])


def _result(rev: dict, params, status: int, rate: float, meta: dict) -> RunupResult:
    """The `RunupResult` of the per-revolution quantities `rev` (`per_revolution`)."""
    omega_s1 = float(params.drive_speed(1.0))
    X1, Y1 = rev["X1"], rev["Y1"]
    return RunupResult(
        speeds_s=rev["omega"] / omega_s1,
        rotation_hz=rev["omega"] / (2 * np.pi),
        **{k: rev[k] for k in ("x", "y", "x_min", "x_max", "y_min", "y_max")},
        amp_1x_x=np.abs(X1),
        amp_1x_y=np.abs(Y1),
        phase_1x_x=np.degrees(np.angle(X1)),
        phase_1x_y=np.degrees(np.angle(Y1)),
        status=status,
        rate_hz_per_s=rate,
        meta=meta,
    )
