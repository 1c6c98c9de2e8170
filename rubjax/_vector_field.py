"""The model contract, and the rotor's equations of motion (eqs 1-10 of the paper).

Every model is an `equinox.Module` that provides what the solvers ask of it
(`AbstractModel`): its coefficients for a parameter set and speed, the vector
field, the forcing period that sets the sampling instants, its fastest
natural frequency (which sets the fixed step), the natural scales of its
state (error control and Newton scaling), its failure test, its state names
and a `to_dict()` for files and checkpoints. Solvers, sweeps, shooting and
files touch a model only through these, so a new model (a Mathieu
oscillator, the Lorenz system, a rotor with another drive) is one final
class: see docs/architecture.md.

State layout: `u` has the state components on its *leading* axis,
`(n_state, *lanes)`. One run passes `(n_state,)`; the batched engine passes
`(n_state, B)`, component-major, and the vector field broadcasts over the
lanes (XLA:CPU fuses that far better than a vmapped `(B, n_state)` layout).

The rotor models:

* `Lateral`: eqs 1-2 with the disk spinning at exactly the drive speed,
  phi = Omega t. State `(x, y, vx, vy)`.
* `Torsional`: eqs 1-3. State `(x, y, vx, vy, theta, theta_dot)` with the
  twist `theta = phi - Omega t` and its rate. Using the twist rather than phi
  keeps the state small (phi itself grows to thousands of radians over a run)
  and makes the field T-periodic in t.

Units: metres, m/s, radians, rad/s, seconds. The time `t` only enters through
the unbalance phase `Omega t`, so any t congruent modulo T = 2 pi/Omega gives
the same field; the solvers pass the time since the start of the current
revolution to keep that phase exact.

Sign conventions (spec, open point 2). `equations="printed"` (default)
implements the equations exactly as printed:

* the unbalance term in the x equation is `- me phi_dd sin(phi - alpha)`,
  although the kinematics of a mass at angle phi gives `+`;
* the friction force on the rotor is `(-Ft (y-delta)/r, +Ft x/r)`, i.e. along
  the counter-clockwise tangent, the direction the disk surface moves, while
  the friction torque `-a Ft` opposes the rotation; the two are not an
  action-reaction pair;
* `Ft = mu Fc >= 0` never changes direction (open point 3).

`equations="consistent"` is the physically consistent variant: `+ me phi_dd
sin(phi - alpha)` in the x equation, and the friction force and torque both
oppose the slip of the disk surface over the stator, with the slip speed
`a phi_dot + v_tangential` entering through a regularised sign
`tanh(v_slip / slip_scale)`. In this variant friction never adds energy to the
rotor (see the tests).
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, PyTree

from ._checks import check_choice
from ._contact import AbstractContact, AbstractKinkedContact, Switched, make_contact
from ._names import EQUATIONS, MODEL_NAMES
from ._params import Coefficients, Params
from ._sincos import sincos
from ._status import Status, first_of

__all__ = [
    "EQUATIONS",
    "MODELS",
    "AbstractModel",
    "AbstractRotorModel",
    "AbstractSwitchedModel",
    "Lateral",
    "OnSide",
    "Torsional",
    "contact_forces",
    "make_model",
    "model_params",
    "point_coefficients",
]


#: slip speed (m/s) over which the consistent variant's friction sign turns over;
#: the disk surface moves at a*Omega ~ 10-600 m/s, so this only matters if the
#: disk nearly stops.
SLIP_SCALE = 1e-3

#: a displacement this many clearances from the stator centre is a blow-up:
#: the stator stiffness makes anything beyond a few clearances unphysical.
DIVERGENCE_RADII = 100.0

#: the length scale of the rotor's error control and Newton scaling, m: the
#: responses of Table 1 are micrometres (unbalance eccentricity ~1.5 µm).
LENGTH_SCALE = 1e-6

#: the smallest per-lane response scale, as a fraction of LENGTH_SCALE (1e-12
#: m): a lane at rest (s -> 0) keeps a finite absolute tolerance.
RESPONSE_FLOOR = 1e-6


class AbstractModel(eqx.Module):
    """What every model provides to the solvers (abstract; models are final classes).

    Attributes:
        name: the model's name in files and on the command line.
        state_names: names of the state components, in order.
        params_type: the parameter class the model's `coefficients` accepts.
    """

    name: eqx.AbstractClassVar[str]
    state_names: eqx.AbstractClassVar[tuple[str, ...]]
    params_type: eqx.AbstractClassVar[type]

    @property
    def n_state(self) -> int:
        """Number of state components."""
        return len(self.state_names)

    @abc.abstractmethod
    def coefficients(self, params: Any, s) -> PyTree[Float[Array, "..."]]:
        """The constants of the vector field for `params` at speed ratio `s`.

        Traceable; returns a pytree whose leaves broadcast against `s`
        (`s` is dimensionless; for the rotor models, a `Coefficients`).
        """

    @abc.abstractmethod
    def __call__(
        self, t: Float[Array, "..."], u: Float[Array, "n_state ..."], c
    ) -> Float[Array, "n_state ..."]:
        """du/dt at time `t` (s since the start of the current period) and state u."""

    @abc.abstractmethod
    def period(self, c) -> Float[Array, "..."]:
        """The forcing period T, s: samples are taken at t = m T."""

    @abc.abstractmethod
    def fastest_rate(self, c) -> Float[Array, "..."]:
        """The fastest natural frequency, rad/s (sets the fixed step size)."""

    @abc.abstractmethod
    def scales(self, c) -> Float[Array, "n_state ..."]:
        """Natural magnitude of each state component (error control, Newton).

        In the state's units, shape (n_state, *lanes); for the rotor models
        1e-6 m for x, y, 1e-6 m * sqrt(K2/M) for the velocities, and for
        theta, theta_dot those divided by the disk radius a.
        """

    def error_scales(self, c) -> Float[Array, "n_state ..."]:
        """The magnitude of each state component of the response at `c`: what
        the adaptive engine's absolute tolerance is relative to.

        Shape (n_state, *lanes), in the state's units. Unlike `scales`, which
        is one natural unit for the whole grid (Newton scaling, Lyapunov
        norms), this follows each lane's own response, so that `atol` means
        the same relative accuracy at every point of a sweep. By default the
        same as `scales`.
        """
        return self.scales(c)

    @abc.abstractmethod
    def failure(self, u: Float[Array, "n_state ..."], c) -> Int[Array, "..."]:
        """A `Status` code per lane: OK, or why the state is a failed run."""

    @abc.abstractmethod
    def to_dict(self) -> dict[str, object]:
        """The model's name and settings as JSON-ready values (files, checkpoints)."""


class AbstractSwitchedModel(AbstractModel):
    """A model whose field is smooth on each side of a switching surface
    g(u, c) = 0 and continuous across it (abstract).

    The solvers can then cut a step where it crosses the surface and take
    each part on one side (`rubjax._stepper.Switching`), so that the steps,
    and the derivatives through them, keep their order.
    """

    @abc.abstractmethod
    def switches(self) -> bool:
        """Whether the field has a switch at all (e.g. not with a smooth law)."""

    @abc.abstractmethod
    def surface(self, u: Float[Array, "n_state ..."], c) -> Float[Array, "..."]:
        """The switching function g per lane: positive on the touching side."""

    @abc.abstractmethod
    def field(self, t, u, c, side) -> Float[Array, "n_state ..."]:
        """du/dt; `side` None (as the model is), or per lane the side whose
        smooth field is used, extended across the surface."""

    def on_side(self, side: Bool[Array, "..."]) -> OnSide:
        """The field of one side per lane (a callable `(t, u, c)`)."""
        return OnSide(self, side)


class OnSide(eqx.Module):
    """The field of a switched model with each lane held on one side.

    Attributes:
        model: an `AbstractSwitchedModel`.
        side: per lane, whether the touching side's field is used.
    """

    model: AbstractSwitchedModel
    side: Bool[Array, "..."]

    def __call__(self, t, u, c):
        return self.model.field(t, u, c, self.side)


def nonfinite_code(u: Float[Array, "n_state ..."]) -> Int[Array, "..."]:
    """`Status.NONFINITE` where any component is NaN/inf, else `Status.OK`."""
    finite = jnp.all(jnp.isfinite(u), axis=0)
    return jnp.where(finite, Status.OK, Status.NONFINITE).astype(jnp.int32)


def failure_code(
    u: Float[Array, "n_state ..."], blown_up: Bool[Array, "..."]
) -> Int[Array, "..."]:
    """A model's `failure`: `Status.NONFINITE` where any component is NaN/inf,
    else `Status.DIVERGED` where the model's divergence test `blown_up` fired,
    else `Status.OK` (per lane)."""
    return first_of(nonfinite_code(u), jnp.where(blown_up, Status.DIVERGED, Status.OK))


def _safe_norm(x, y):
    """sqrt(x^2 + y^2) whose gradient stays finite at the origin (0 there)."""
    r2 = x * x + y * y
    positive = r2 > 0.0
    r = jnp.sqrt(jnp.where(positive, r2, 1.0))
    return jnp.where(positive, r, 0.0), positive


def contact_forces(contact: AbstractContact, u, c: Coefficients, side=None):
    """Stator and shaft forces on the disk, eqs 4-10.

    Args:
        contact: the contact law giving Fc(r - R0, dr/dt).
        u: the state, `(n_state, *lanes)`; x, y, vx, vy are its first four rows.
        c: the model's coefficients.
        side: None (the law as it is), or per lane whether the disk is on the
            touching side of r = R0: each side's force extended across the
            surface (`AbstractKinkedContact.piece_force`).

    Returns:
        `(Fx, Fy, Fc, nx, ny)`: the force terms Fx, Fy of eqs 8-10 without the
        friction part (N), the contact normal force Fc = Fr - K1 r (N), and the
        outward unit normal (nx, ny) = (x, y - delta)/r (zero at r = 0).
    """
    x, y, vx, vy = u[0], u[1], u[2], u[3]
    ry = y - c.delta
    r, positive = _safe_norm(x, ry)
    # One reciprocal instead of two divisions.
    inv_r = jnp.where(positive, 1.0 / jnp.where(positive, r, 1.0), 0.0)
    nx = x * inv_r
    ny = ry * inv_r
    depth, rate = r - c.R0, nx * vx + ny * vy
    if side is None:
        Fc = contact.normal_force(depth, rate, c.K1, c.K2)
    else:
        Fc = contact.piece_force(depth, rate, c.K1, c.K2, side)
    # Fr (x, y - delta)/r = K1 (x, y - delta) + Fc n; eqs 9-10's constant term
    # cancels the static part, which leaves K1 y plus the contact force at rest
    # (zero for delta <= R0, (K2 - K1)(delta - R0) for the switched law).
    rest = contact.normal_force(c.delta - c.R0, 0.0, c.K1, c.K2)
    Fx = c.K1 * x + Fc * nx
    Fy = c.K1 * y + Fc * ny + rest
    return Fx, Fy, Fc, nx, ny


class AbstractRotorModel(AbstractSwitchedModel):
    """The rotor of Edwards, Lees & Friswell: what both rotor models share.

    Attributes:
        contact: the contact law (`Switched()` by default).
        equations: "printed" (as in the paper) or "consistent" (sign-corrected).
    """

    contact: eqx.AbstractVar[AbstractContact]
    equations: eqx.AbstractVar[str]
    params_type: ClassVar[type] = Params

    def __check_init__(self):
        check_choice("equations", self.equations, EQUATIONS)
        if not isinstance(self.contact, AbstractContact):
            raise TypeError(
                f"'contact' must be a rubjax contact law, got {self.contact!r}"
            )

    def coefficients(self, params: Params, s) -> Coefficients:
        return params.coefficients(s)

    def __call__(self, t, u, c: Coefficients):
        return self.field(t, u, c, None)

    def switches(self) -> bool:
        return isinstance(self.contact, AbstractKinkedContact)

    def surface(self, u, c: Coefficients):
        # The contact surface r = R0 around the stator's centre (0, delta).
        return _safe_norm(u[0], u[1] - c.delta)[0] - c.R0

    def period(self, c: Coefficients):
        return 2.0 * jnp.pi / c.Omega

    def fastest_rate(self, c: Coefficients):
        # Contact, or torsion for very stiff shafts.
        return jnp.maximum(jnp.sqrt(c.K2 / c.M), jnp.sqrt(c.Kt / c.J))

    def scales(self, c: Coefficients):
        return self._scales(c, LENGTH_SCALE)

    def _scales(self, c: Coefficients, length):
        """Scales of every component from a length, m: velocities at Omega2,
        the twist over the disk radius."""
        w = jnp.sqrt(c.K2 / c.M)
        s = [length, length, length * w, length * w]
        if self.n_state == 6:
            s += [length / c.a, length / c.a * w]
        return jnp.stack(jnp.broadcast_arrays(*s))

    def error_scales(self, c: Coefficients):
        # Each lane's forced response: the unbalance through the Jeffcott
        # receptance on the free-rotor stiffness K1, the larger of the two
        # (contact stiffens, so the actual orbit is no larger than this until
        # nonlinear motion takes over, which grows it to micrometres: hence
        # the cap at the grid-wide unit). The rest position is the origin for
        # every delta (the constant terms of Fy cancel there), so there is no
        # static offset to add. The floor keeps s -> 0 finite.
        w = c.Omega
        receptance = jnp.hypot(c.K1 - c.M * w**2, c.Cl * w)
        amplitude = c.me * w**2 / receptance
        ratio = jnp.clip(amplitude / LENGTH_SCALE, RESPONSE_FLOOR, 1.0)
        return self._scales(c, LENGTH_SCALE * ratio)

    def failure(self, u, c: Coefficients):
        r = jnp.sqrt(u[0] ** 2 + (u[1] - c.delta) ** 2)
        return failure_code(u, r > DIVERGENCE_RADII * c.R0)

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "equations": self.equations,
            "contact": self.contact.to_dict(),
        }

    def _lateral(self, t, u, c, theta, omega, phi_dd, Ft_sign, Fx, Fy, Fc, nx, ny):
        """Accelerations of eqs 1-2 for a given spin (theta, omega, phi_dd)."""
        vx, vy = u[2], u[3]
        psi = c.Omega * t + theta - c.alpha
        phi_d = c.Omega + omega
        # One vectorised reduction for both (XLA's own sin/cos are scalar calls).
        sin_psi, cos_psi = sincos(psi)
        Ft = c.mu * Fc * Ft_sign
        if self.equations == "printed":
            # Friction on the rotor along +tangent (-ny, nx): the printed
            # "+Ft (y-delta)/r" in Fx and "-Ft x/r" in Fy, moved to the RHS.
            fx = c.me * (phi_d**2 * cos_psi - phi_dd * sin_psi) - Fx - Ft * ny
            fy = c.me * (phi_d**2 * sin_psi - phi_dd * cos_psi) - Fy + Ft * nx
        else:
            fx = c.me * (phi_d**2 * cos_psi + phi_dd * sin_psi) - Fx + Ft * ny
            fy = c.me * (phi_d**2 * sin_psi - phi_dd * cos_psi) - Fy - Ft * nx
        ax = (fx - c.Cl * vx) / c.M
        ay = (fy - c.Cl * vy) / c.M
        return ax, ay

    def _friction_sign(self, u, c, omega, nx, ny):
        if self.equations == "printed":
            return 1.0
        # Speed of the disk's contact point along the tangent (-ny, nx),
        # relative to the stator: spin plus the whirl's tangential velocity.
        v_slip = c.a * (c.Omega + omega) + (-u[2] * ny + u[3] * nx)
        return jnp.tanh(v_slip / SLIP_SCALE)


class Lateral(AbstractRotorModel):
    """Lateral-only model: eqs 1-2 with phi = Omega t exactly; state (x, y, vx, vy).

    State units: x, y (the disk centre, measured from its position at rest;
    the stator centre is at (0, delta)) in m, vx, vy in m/s.
    Calling the model, `model(t, u, c)`, gives du/dt for `t` in s since the
    start of the current revolution, `u` of shape (4, *lanes) and
    `c = model.coefficients(params, s)`.

    Args:
        contact: the contact law, an `AbstractContact` instance; default
            `Switched()` (use `make_model` to build one from a name).
        equations: "printed" (default, as in the paper) or "consistent"
            (sign-corrected; see the module docstring).

    Attributes:
        name: "lateral" (class variable).
        state_names: ("x", "y", "vx", "vy").
    """

    contact: AbstractContact = Switched()
    equations: str = eqx.field(default="printed", static=True)

    name: ClassVar[str] = "lateral"
    state_names: ClassVar[tuple[str, ...]] = ("x", "y", "vx", "vy")

    def field(
        self, t: Float[Array, "..."], u: Float[Array, "4 ..."], c: Coefficients, side
    ) -> Float[Array, "4 ..."]:
        Fx, Fy, Fc, nx, ny = contact_forces(self.contact, u, c, side)
        # Python zeros, not arrays: the spin terms then vanish at trace time.
        sign = self._friction_sign(u, c, 0.0, nx, ny)
        ax, ay = self._lateral(t, u, c, 0.0, 0.0, 0.0, sign, Fx, Fy, Fc, nx, ny)
        return jnp.stack([u[2], u[3], ax, ay])


class Torsional(AbstractRotorModel):
    """Lateral and torsional model: eqs 1-3; state (x, y, vx, vy, theta, theta_dot).

    State units: x, y in m, vx, vy in m/s (as `Lateral`), the twist
    theta = phi - Omega t in rad and its rate theta_dot in rad/s. Calling the
    model, `model(t, u, c)`, gives du/dt for `t` in s since the start of the
    current revolution, `u` of shape (6, *lanes) and
    `c = model.coefficients(params, s)`.

    Args:
        contact, equations: as in `Lateral`.

    Attributes:
        name: "torsional" (class variable).
        state_names: ("x", "y", "vx", "vy", "theta", "theta_dot").
    """

    contact: AbstractContact = Switched()
    equations: str = eqx.field(default="printed", static=True)

    name: ClassVar[str] = "torsional"
    state_names: ClassVar[tuple[str, ...]] = (
        *Lateral.state_names,
        "theta",
        "theta_dot",
    )

    def field(
        self, t: Float[Array, "..."], u: Float[Array, "6 ..."], c: Coefficients, side
    ) -> Float[Array, "6 ..."]:
        theta, theta_dot = u[4], u[5]
        Fx, Fy, Fc, nx, ny = contact_forces(self.contact, u, c, side)
        sign = self._friction_sign(u, c, theta_dot, nx, ny)
        # Eq. 3 has no lateral accelerations in it, so phi_dd is explicit and
        # can be substituted into eqs 1-2.
        phi_dd = (-c.a * c.mu * Fc * sign - c.Ct * theta_dot - c.Kt * theta) / c.J
        ax, ay = self._lateral(
            t, u, c, theta, theta_dot, phi_dd, sign, Fx, Fy, Fc, nx, ny
        )
        return jnp.stack([u[2], u[3], ax, ay, theta_dot, phi_dd])


#: The rotor models by name: what `model="..."` (`make_model`, `simulate`,
#: `sweep`, ...) and the CLI's `--model` accept. Maps the name ("lateral",
#: "torsional") to the final `AbstractRotorModel` subclass (the class, not an
#: instance). The names are `_names.MODEL_NAMES` (the command line's, before
#: JAX is imported).
MODELS: dict[str, type[AbstractRotorModel]] = dict(
    zip(MODEL_NAMES, (Lateral, Torsional), strict=True)
)


def make_model(
    model="torsional", contact="switched", equations: str = "printed", *, width=None
) -> AbstractModel:
    """Build a rotor model from names, or pass a model instance through.

    Args:
        model: "lateral", "torsional" (default) or any `AbstractModel` instance
            (returned unchanged).
        contact: a name from `rubjax.CONTACTS` ("switched", the default, or
            "smooth") or a contact-law instance; ignored when `model` is an
            instance.
        equations: "printed" (default) or "consistent" (see the module
            docstring); ignored when `model` is an instance.
        width: the smooth law's width, m, when `contact="smooth"`; None
            (default) gives 5e-9.

    Returns:
        The model instance.
    """
    if isinstance(model, AbstractModel):
        return model
    if not isinstance(model, str):
        raise TypeError(
            f"'model' must be one of {tuple(MODELS)} or a model instance, got {model!r}"
        )
    check_choice("model", model, MODELS)
    return MODELS[model](contact=make_contact(contact, width), equations=equations)


def model_params(model: AbstractModel, params):
    """`params`, or the model's default parameters when None; type-checked."""
    if params is None:
        return model.params_type()
    if not isinstance(params, model.params_type):
        raise TypeError(
            f"'params' must be a {model.params_type.__module__.split('.')[0]}."
            f"{model.params_type.__name__} for the {model.name} model, "
            f"got {type(params).__name__}"
        )
    return params


@eqx.filter_jit
def _coefficients_jit(model, params, s):
    c = model.coefficients(params, s)
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, s.shape), c)


def point_coefficients(model: AbstractModel, params, s) -> PyTree[np.ndarray]:
    """The model's coefficients at every point, leaves shaped like `s` (NumPy).

    One compiled program for all of them: computed eagerly, each of the
    dozens of small operations would compile a program of its own.
    """
    return jax.device_get(_coefficients_jit(model, params, jnp.asarray(s, float)))
