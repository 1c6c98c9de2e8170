"""The equations of motion (eqs 1-10 of Edwards, Lees & Friswell 1999).

Two models, each a pure vector field `f(t, u, c) -> du/dt` in the form diffrax
expects (`diffrax.ODETerm(model)`), with `c` a `Coefficients`:

* `Lateral`: eqs 1-2 with the disk spinning at exactly the drive speed,
  phi = Omega t. State `u = (x, y, vx, vy)`.
* `Torsional`: eqs 1-3. State `u = (x, y, vx, vy, theta, omega)` with the twist
  `theta = phi - Omega t` and its rate `omega = phi_dot - Omega`. Using the twist
  rather than phi keeps the state small (phi itself grows to thousands of
  radians over a run) and makes the field T-periodic in t.

Units: metres, m/s, radians, rad/s, seconds. The time `t` only enters through
the unbalance phase `Omega t`, so any t congruent modulo T = 2 pi/Omega gives
the same field; the solvers in `_solve.py` pass the time since the start of
the current revolution to keep that phase exact.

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
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._checks import check_choice
from ._contact import AbstractContact, Switched
from ._params import Coefficients

__all__ = ["EQUATIONS", "AbstractModel", "Lateral", "Torsional", "contact_forces"]

EQUATIONS = ("printed", "consistent")

#: slip speed (m/s) over which the consistent variant's friction sign turns over;
#: the disk surface moves at a*Omega ~ 10-600 m/s, so this only matters if the
#: disk nearly stops.
SLIP_SCALE = 1e-3


def _safe_norm(x, y):
    """sqrt(x^2 + y^2) whose gradient stays finite at the origin (0 there)."""
    r2 = x * x + y * y
    positive = r2 > 0.0
    r = jnp.sqrt(jnp.where(positive, r2, 1.0))
    return jnp.where(positive, r, 0.0), positive


def contact_forces(contact: AbstractContact, x, y, c: Coefficients):
    """Stator and shaft forces on the disk, eqs 4-10.

    Args:
        contact: the contact law giving Fc(r - R0).
        x, y: disk displacement from its rest position, m.
        c: the model's coefficients.

    Returns:
        `(Fx, Fy, Fc, nx, ny)`: the force terms Fx, Fy of eqs 8-10 without the
        friction part (N), the contact normal force Fc = Fr - K1 r (N), and the
        outward unit normal (nx, ny) = (x, y - delta)/r (zero at r = 0).
    """
    ry = y - c.delta
    r, positive = _safe_norm(x, ry)
    safe_r = jnp.where(positive, r, 1.0)
    nx = jnp.where(positive, x / safe_r, 0.0)
    ny = jnp.where(positive, ry / safe_r, 0.0)
    Fc = contact.normal_force(r - c.R0, c.K1, c.K2)
    # Fr (x, y - delta)/r = K1 (x, y - delta) + Fc n; eqs 9-10's constant term
    # cancels the static part, which leaves K1 y plus the contact force at rest
    # (zero for delta <= R0, (K2 - K1)(delta - R0) for the switched law).
    rest = contact.normal_force(c.delta - c.R0, c.K1, c.K2)
    Fx = c.K1 * x + Fc * nx
    Fy = c.K1 * y + Fc * ny + rest
    return Fx, Fy, Fc, nx, ny


class AbstractModel(eqx.Module):
    """A rotor model: a vector field `model(t, u, c)` with a contact law."""

    contact: AbstractContact = Switched()
    equations: str = eqx.field(default="printed", static=True)

    state_names: ClassVar[tuple[str, ...]]
    name: ClassVar[str]

    def __check_init__(self):
        check_choice("equations", self.equations, EQUATIONS)
        if not isinstance(self.contact, AbstractContact):
            raise TypeError(
                f"'contact' must be a rubjax contact law, got {self.contact!r}"
            )

    @property
    def n_state(self) -> int:
        return len(self.state_names)

    @abc.abstractmethod
    def __call__(self, t, u, c: Coefficients):
        """du/dt at time t (s since the start of the revolution) and state u."""

    def _lateral(self, t, u, c, theta, omega, phi_dd, Ft_sign, Fx, Fy, Fc, nx, ny):
        """Accelerations of eqs 1-2 for a given spin (theta, omega, phi_dd)."""
        _x, _y, vx, vy = u[0], u[1], u[2], u[3]
        psi = c.Omega * t + theta - c.alpha
        phi_d = c.Omega + omega
        cos_psi, sin_psi = jnp.cos(psi), jnp.sin(psi)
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


class Lateral(AbstractModel):
    """Lateral-only model: eqs 1-2 with phi = Omega t exactly."""

    state_names: ClassVar[tuple[str, ...]] = ("x", "y", "vx", "vy")
    name: ClassVar[str] = "lateral"

    def __call__(
        self, t: Float[Array, ""], u: Float[Array, "4"], c: Coefficients
    ) -> Float[Array, "4"]:
        Fx, Fy, Fc, nx, ny = contact_forces(self.contact, u[0], u[1], c)
        # Python zeros, not arrays: the spin terms then vanish at trace time.
        sign = self._friction_sign(u, c, 0.0, nx, ny)
        ax, ay = self._lateral(t, u, c, 0.0, 0.0, 0.0, sign, Fx, Fy, Fc, nx, ny)
        return jnp.stack([u[2], u[3], ax, ay])


class Torsional(AbstractModel):
    """Lateral and torsional model: eqs 1-3, state (x, y, vx, vy, theta, omega)."""

    state_names: ClassVar[tuple[str, ...]] = ("x", "y", "vx", "vy", "theta", "omega")
    name: ClassVar[str] = "torsional"

    def __call__(
        self, t: Float[Array, ""], u: Float[Array, "6"], c: Coefficients
    ) -> Float[Array, "6"]:
        theta, omega = u[4], u[5]
        Fx, Fy, Fc, nx, ny = contact_forces(self.contact, u[0], u[1], c)
        sign = self._friction_sign(u, c, omega, nx, ny)
        # Eq. 3 has no lateral accelerations in it, so phi_dd is explicit and
        # can be substituted into eqs 1-2.
        phi_dd = (-c.a * c.mu * Fc * sign - c.Ct * omega - c.Kt * theta) / c.J
        ax, ay = self._lateral(t, u, c, theta, omega, phi_dd, sign, Fx, Fy, Fc, nx, ny)
        return jnp.stack([u[2], u[3], ax, ay, omega, phi_dd])


MODELS: dict[str, type[AbstractModel]] = {"lateral": Lateral, "torsional": Torsional}
