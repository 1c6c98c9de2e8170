"""A finite-element rotor with a rub at one node, written to rubjax's model contract.

The rotor is given by its matrices (SI units), in the usual layout of four
degrees of freedom per node, node k holding dofs 4k..4k+3 =
(x, y, theta_x, theta_y): the two lateral displacements (m) and the
rotations about the x and y axes (rad), the shaft along z:

    M q'' + (C + Omega G) q' + K q = f_unbalance(t) + f_rub

with M the mass (kg, rotations: kg m^2), K the stiffness (N/m), C the
damping (N s/m) and G the gyroscopic matrix (kg, kg m^2; skew-symmetric),
multiplied by the drive speed Omega (rad/s). The bearings are whatever
springs and dampers K and C hold; speed-dependent bearing coefficients are
not modelled in this version (K and C are constants).

The drive speed is Omega = s * omega_ref, with s the speed ratio every
rubjax instrument takes and omega_ref (rad/s) chosen when the model is built:
by default the rotor's first critical speed, its lowest undamped natural
frequency at rest without contact, so that s = 1 is the first critical;
omega_ref = 1.0 makes s the speed in rad/s.

Unbalance: a mass m e (kg m) at node k at phase p (rad) gives the force
m e Omega^2 (cos(Omega t + p), sin(Omega t + p)) on the node's (x, y); the
rotor turns counter-clockwise (from x towards y) at constant speed.

The rub: a stator ring around one node, its centre at (0, delta) from the
node's rest position, with radial clearance R0. With r = |(x, y - delta)| the
node's distance from it and n = (x, y - delta)/r, the stator pushes with a
normal force Fn = contact law(r - R0) (`rubjax.Switched`: k_c max(0, r - R0),
or `rubjax.Smooth`), plus contact damping c_c dr/dt while in contact (the
total never below zero), along -n, and a Coulomb friction force mu Fn along
the tangent t = (-ny, nx):

* friction="consistent" (default): opposing the slip of the contact point
  over the stator, the slip speed a Omega + (v . t) (a the rotor's radius at
  the node) through the regularised sign tanh(v / 1 mm/s) of the rotor
  models' consistent variant;
* friction="printed": along +t always, as the paper's equations print it
  (`rubjax.Lateral(equations="printed")`).

The friction torque on the drive is not modelled (the drive speed is held).
As in the rotor models, coordinates are measured from rest: when the stator
is preloaded (delta > R0) the normal force at rest is subtracted, so rest is
an equilibrium without friction.

The state is reduced (`reduce_on_rub`: the lowest `n_modes` natural modes
with the residual flexibility at the rub node, by default the static
response to the unbalance, and the static responses at `bearing_nodes`):
z = (x_rub, y_rub, eta_1, ...), the rub node's displacement and the
amplitudes of the other shapes, and the model's state is u = (z, z') of
2 nz components. So u[0], u[1] are the rub node's x, y
(what `Solution.x`, `.y` and the sweeps' samples show), and the switching
surface is the clearance circle g = r - R0 there: the cut steps, Floquet
multipliers and grazing detection of the rotor models work unchanged.
`FERotor.displacements` maps a state back to all n dofs.

Cost. The fixed-step policy takes 48 steps per period of the fastest shape
kept (`fastest_rate`, a bound with the contact stiffness), and the static
shapes are stiff: on the test rotor 6 modes with the bearings' shapes give
about 3000 RK4 steps per revolution at s = 0.8. Their share of the response
is small, so `steps_per_period=16` is often enough (the test's periodic
orbit passes its step check there at 2e-8).

With the switched law both sides' fields agree on the surface (the contact
force vanishes there), so the steps cut there carry the flow's derivative.
Contact damping breaks that (its force jumps on entry at a nonzero radial
speed): with contact_damping > 0 the multipliers lack the saltation term.
"""

from __future__ import annotations

import hashlib
import math
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import scipy.linalg
from jaxtyping import Array, Float

from .._checks import check_choice, check_real
from .._contact import AbstractContact, AbstractKinkedContact, Switched
from .._sincos import sincos
from .._vector_field import (
    DIVERGENCE_RADII,
    LENGTH_SCALE,
    RESPONSE_FLOOR,
    SLIP_SCALE,
    AbstractSwitchedModel,
    failure_code,
)
from .reduction import reduce_on_rub

__all__ = [
    "DEFAULT_MODES",
    "DOFS_PER_NODE",
    "FRICTION_LAWS",
    "FERotor",
    "RubCoefficients",
    "RubParams",
    "fe_rotor",
]

#: degrees of freedom per node: x, y, theta_x, theta_y
DOFS_PER_NODE = 4

#: natural modes kept by default. On the test beam rotor (8 elements, a disc,
#: two damped bearings given as `bearing_nodes`, a seal rub) the linear
#: response at the rub and disc nodes is then within 1e-5 of the full
#: system's up to three times the first critical speed, and a rubbing
#: orbit's Floquet multipliers within 5e-5 of those with 8 or 10 modes (2
#: modes: 1.3e-3); tests/test_fe_rotor.py. A rotor with more modes below its
#: speed range needs more.
DEFAULT_MODES = 6

#: the friction directions (see the module doc)
FRICTION_LAWS = ("consistent", "printed")


def _field(default: float):
    return eqx.field(default=default, converter=jnp.asarray)


class RubParams(eqx.Module):
    """The rub's parameters and the unbalance's scale (SI units): what
    `sweep` can sweep besides `s`.

    The defaults are Table 1's contact (clearance 1 mm, contact stiffness
    K2 - K1 = 5.9376e7 N/m, mu = 0.5) around a centred stator.

    Attributes:
        clearance: radial clearance R0, m (> 0; default 1e-3).
        contact_stiffness: the contact law's stiffness k_c, N/m (>= 0;
            default 5.9376e7).
        contact_damping: c_c, N s/m (>= 0; default 0).
        mu: Coulomb friction coefficient (>= 0; default 0.5).
        delta: vertical offset of the stator centre from the rub node's rest
            position, m (default 0).
        unbalance: a factor on every unbalance of the model (default 1).
    """

    clearance: Float[Array, "..."] = _field(1e-3)
    contact_stiffness: Float[Array, "..."] = _field(
        61850105.36754904 - 2474004.2147019617
    )
    contact_damping: Float[Array, "..."] = _field(0.0)
    mu: Float[Array, "..."] = _field(0.5)
    delta: Float[Array, "..."] = _field(0.0)
    unbalance: Float[Array, "..."] = _field(1.0)

    #: the fields, in the order of `RubCoefficients` (after the drive speed)
    NUMERIC: ClassVar[tuple[str, ...]] = (
        "clearance",
        "contact_stiffness",
        "contact_damping",
        "mu",
        "delta",
        "unbalance",
    )

    def __check_init__(self):
        check_real("clearance", self.clearance, lo=0.0, unit="m")
        check_real(
            "contact_stiffness",
            self.contact_stiffness,
            lo=0.0,
            lo_inclusive=True,
            unit="N/m",
        )
        check_real(
            "contact_damping",
            self.contact_damping,
            lo=0.0,
            lo_inclusive=True,
            unit="N s/m",
        )
        check_real("mu", self.mu, lo=0.0, lo_inclusive=True)
        check_real("delta", self.delta, unit="m")
        check_real("unbalance", self.unbalance)

    def to_dict(self) -> dict[str, object]:
        """The fields as floats (for metadata; scalar fields only)."""
        return {k: float(getattr(self, k)) for k in self.NUMERIC}


class RubCoefficients(eqx.Module):
    """The per-point constants of `FERotor`'s field (SI units; leaves shaped
    like the speed ratio `s` and the `RubParams` fields, broadcast together).

    Attributes:
        Omega: drive speed, rad/s.
        R0: clearance, m.
        kc: contact stiffness, N/m.
        cc: contact damping, N s/m.
        mu: friction coefficient.
        delta: stator offset, m.
        unbalance: the unbalance factor.
    """

    Omega: Float[Array, "..."]
    R0: Float[Array, "..."]
    kc: Float[Array, "..."]
    cc: Float[Array, "..."]
    mu: Float[Array, "..."]
    delta: Float[Array, "..."]
    unbalance: Float[Array, "..."]


def _lanes(a, like):
    """A per-coordinate array (k,) shaped to multiply a (k, *lanes) array."""
    return a.reshape(a.shape + (1,) * (jnp.ndim(like)))


class FERotor(AbstractSwitchedModel):
    """A finite-element rotor with a rub at one node (see the module doc).

    Build it with `fe_rotor(M, K, C, G, rub_node=..., radius=...)`, which
    reduces the matrices; the fields are the reduced system, in the state
    coordinates z = (x_rub, y_rub, eta_1, ...), nz of them.

    Attributes:
        name: "fe_rotor" (class variable).
        params_type: `RubParams`.
        contact: the contact law (`Switched()` by default).
        friction: "consistent" or "printed" (static).
        A_K, A_C, A_G: M_r^-1 K_r (1/s^2), M_r^-1 C_r (1/s), M_r^-1 G_r
            (dimensionless), (nz, nz).
        B: M_r^-1's first two columns, (nz, 2), 1/kg: a force (N) at the rub
            node to accelerations.
        U_cos, U_sin: M_r^-1 T^T u_c, M_r^-1 T^T u_s, (nz,), m: the unbalance
            force is Omega^2 (u_c cos Omega t + u_s sin Omega t).
        T: the reduction basis, (n_dof, nz): full dofs q = T z.
        omega_ref: the speed of s = 1, rad/s (static).
        radius: the rotor's radius at the rub node, m (static; the friction's
            slip speed).
        rub_node: the rub node's index (static).
        n_modes: natural modes kept (static).
        rate_K, rate_P: largest eigenvalue of M_r^-1 K_r, 1/s^2, and of the
            rub block of M_r^-1, 1/kg (static; the fastest rate's bound).
        rub_mass, rub_stiffness: M_r, K_r at (x_rub, x_rub), kg and N/m
            (static; the velocity scale).
        fingerprint: a hash of the matrices, unbalance and settings (static;
            file metadata and checkpoints).
        state_names: ("x", "y", "eta1", ..., "vx", "vy", "deta1", ...): the
            rub node's displacement, the modal amplitudes, and their rates
            (static).
    """

    A_K: Float[Array, "nz nz"]
    A_C: Float[Array, "nz nz"]
    A_G: Float[Array, "nz nz"]
    B: Float[Array, "nz 2"]
    U_cos: Float[Array, " nz"]
    U_sin: Float[Array, " nz"]
    T: Float[Array, "n_dof nz"]
    contact: AbstractContact
    friction: str = eqx.field(static=True)
    omega_ref: float = eqx.field(static=True)
    radius: float = eqx.field(static=True)
    rub_node: int = eqx.field(static=True)
    n_modes: int = eqx.field(static=True)
    rate_K: float = eqx.field(static=True)
    rate_P: float = eqx.field(static=True)
    rub_mass: float = eqx.field(static=True)
    rub_stiffness: float = eqx.field(static=True)
    fingerprint: str = eqx.field(static=True)
    state_names: tuple[str, ...] = eqx.field(static=True)

    name: ClassVar[str] = "fe_rotor"
    params_type: ClassVar[type] = RubParams

    def __check_init__(self):
        check_choice("friction", self.friction, FRICTION_LAWS)
        if not isinstance(self.contact, AbstractContact):
            raise TypeError(
                f"'contact' must be a rubjax contact law, got {self.contact!r}"
            )

    @property
    def n_coord(self) -> int:
        """Reduced coordinates nz = 2 + n_modes + the static-correction shapes."""
        return self.A_K.shape[0]

    def coefficients(self, params: RubParams, s) -> RubCoefficients:
        leaves = jnp.broadcast_arrays(
            jnp.asarray(s, float) * self.omega_ref,
            *(jnp.asarray(getattr(params, k), float) for k in RubParams.NUMERIC),
        )
        return RubCoefficients(*leaves)

    def __call__(self, t, u, c: RubCoefficients):
        return self.field(t, u, c, None)

    def switches(self) -> bool:
        return isinstance(self.contact, AbstractKinkedContact)

    def _geometry(self, u, c):
        """(r, nx, ny) at the rub node: the distance from the stator centre
        and the outward unit normal (zero at r = 0, with finite gradients)."""
        x, ry = u[0], u[1] - c.delta
        r2 = x * x + ry * ry
        positive = r2 > 0.0
        r = jnp.where(positive, jnp.sqrt(jnp.where(positive, r2, 1.0)), 0.0)
        inv_r = jnp.where(positive, 1.0 / jnp.where(positive, r, 1.0), 0.0)
        return r, x * inv_r, ry * inv_r

    def surface(self, u, c: RubCoefficients):
        return self._geometry(u, c)[0] - c.R0

    def rub_force(self, u, c: RubCoefficients, side=None):
        """The stator's force on the rub node, (fx, fy), N, each (*lanes).

        `side`: None (the law as it is) or per lane whether the touching
        side's force is used, extended across the surface.
        """
        nz = self.n_coord
        vx, vy = u[nz], u[nz + 1]
        r, nx, ny = self._geometry(u, c)
        depth, rate = r - c.R0, nx * vx + ny * vy
        # The laws take (K1, K2) and give (K2 - K1) times the penetration.
        if side is None:
            Fn = self.contact.normal_force(depth, rate, 0.0, c.kc)
            touching = depth > 0.0
        else:
            Fn = self.contact.piece_force(depth, rate, 0.0, c.kc, side)
            touching = side
        Fn = jnp.where(touching, jnp.maximum(Fn + c.cc * rate, 0.0), Fn)
        rest = self.contact.normal_force(c.delta - c.R0, 0.0, 0.0, c.kc)
        Ft = c.mu * Fn
        if self.friction == "consistent":
            v_slip = self.radius * c.Omega + (-vx * ny + vy * nx)
            Ft = -Ft * jnp.tanh(v_slip / SLIP_SCALE)
        # Normal along -n, friction Ft along the tangent (-ny, nx).
        return -Fn * nx - Ft * ny, -Fn * ny + Ft * nx - rest

    def field(self, t, u, c: RubCoefficients, side):
        nz = self.n_coord
        z, v = u[:nz], u[nz:]
        fx, fy = self.rub_force(u, c, side)
        sin_t, cos_t = sincos(c.Omega * t)
        drive = c.unbalance * c.Omega**2
        acc = (
            _lanes(self.B[:, 0], fx) * fx
            + _lanes(self.B[:, 1], fy) * fy
            + drive
            * (_lanes(self.U_cos, cos_t) * cos_t + _lanes(self.U_sin, sin_t) * sin_t)
            - jnp.tensordot(self.A_K, z, axes=1)
            - jnp.tensordot(self.A_C, v, axes=1)
            - c.Omega * jnp.tensordot(self.A_G, v, axes=1)
        )
        return jnp.concatenate([v, acc])

    def period(self, c: RubCoefficients):
        return 2.0 * jnp.pi / c.Omega

    def fastest_rate(self, c: RubCoefficients):
        # Weyl's bound on the largest natural frequency in contact: the free
        # system's plus the contact stiffness on the rub node's mass.
        return jnp.sqrt(self.rate_K + c.kc * self.rate_P)

    def scales(self, c: RubCoefficients):
        # Micrometres for every coordinate, velocities at the rub node's
        # contact frequency (sqrt(K2 / M) for a Jeffcott rotor).
        w = jnp.sqrt((self.rub_stiffness + c.kc) / self.rub_mass)
        nz = self.n_coord
        length = jnp.full((nz, *jnp.shape(w)), LENGTH_SCALE)
        return jnp.concatenate([length, length * w])

    def failure(self, u, c: RubCoefficients):
        r = self._geometry(u, c)[0]
        return failure_code(u, r > DIVERGENCE_RADII * c.R0)

    def displacements(
        self, u: Float[Array, "n_state ..."]
    ) -> Float[Array, "n_dof ..."]:
        """Every dof of the full rotor, q = T z (m, rad), from a state."""
        return jnp.tensordot(self.T, u[: self.n_coord], axes=1)

    def _linear_amplitudes(self, c: RubCoefficients):
        """Z, (*lanes, nz) complex: the steady unbalance response without the
        stator, z(t) = Re(Z e^{i Omega t}), from
        (A_K - Omega^2 + i Omega (A_C + Omega A_G)) Z
        = unbalance Omega^2 (U_cos - i U_sin)."""
        w = jnp.asarray(c.Omega)[..., None, None]
        A = self.A_K - w**2 * jnp.eye(self.n_coord) + 1j * w * (self.A_C + w * self.A_G)
        f = (c.unbalance * c.Omega**2)[..., None] * (self.U_cos - 1j * self.U_sin)
        return jnp.linalg.solve(A, f[..., None])[..., 0]

    def linear_state(self, params: RubParams, s) -> Float[Array, " n_state"]:
        """The steady state at t = 0 (the start of a revolution) of the rotor
        without the stator, at one speed ratio `s`: the reduced system's
        frequency-domain solution under the unbalance. A start near the
        forced orbit, and the linear response to check a run against.

        Returns:
            u0, (n_state,): z = Re Z and z' = Re(i Omega Z), with Z the
            complex amplitudes of the steady response.
        """
        c = self.coefficients(params, s)
        Z = self._linear_amplitudes(c)
        return jnp.concatenate([Z.real, -c.Omega * Z.imag])

    def error_scales(self, c: RubCoefficients):
        # As the rotor models': each lane's forced response, here the rub
        # node's linear unbalance response (the larger of x and y), capped
        # at the grid-wide unit (contact and nonlinear motion make it no
        # smaller until they grow it) and floored (s -> 0 stays finite).
        Z = self._linear_amplitudes(c)
        amplitude = jnp.maximum(jnp.abs(Z[..., 0]), jnp.abs(Z[..., 1]))
        ratio = jnp.clip(amplitude / LENGTH_SCALE, RESPONSE_FLOOR, 1.0)
        return self.scales(c) * ratio

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "n_dof": int(self.T.shape[0]),
            "rub_node": self.rub_node,
            "n_modes": self.n_modes,
            "n_coord": self.n_coord,
            "omega_ref": self.omega_ref,
            "radius": self.radius,
            "friction": self.friction,
            "contact": self.contact.to_dict(),
            "fingerprint": self.fingerprint,
        }


def _unbalance_vectors(unbalance, n):
    """u_c, u_s (n,), kg m: the unbalance force / Omega^2 is u_c cos + u_s sin."""
    u_c, u_s = np.zeros(n), np.zeros(n)
    for entry in unbalance:
        try:
            node, me, phase = entry
        except (TypeError, ValueError):
            raise ValueError(
                "each unbalance must be (node, magnitude kg m, phase rad), "
                f"got {entry!r}"
            ) from None
        node = int(node)
        if not 0 <= DOFS_PER_NODE * node < n:
            raise ValueError(f"unbalance node {node} is not a node of the rotor")
        me, phase = float(me), float(phase)
        ix, iy = DOFS_PER_NODE * node, DOFS_PER_NODE * node + 1
        # cos(Wt + p) = cos p cos Wt - sin p sin Wt,
        # sin(Wt + p) = sin p cos Wt + cos p sin Wt
        u_c[ix] += me * math.cos(phase)
        u_s[ix] -= me * math.sin(phase)
        u_c[iy] += me * math.sin(phase)
        u_s[iy] += me * math.cos(phase)
    return u_c, u_s


def fe_rotor(
    M,
    K,
    C=None,
    G=None,
    *,
    rub_node: int,
    radius: float,
    unbalance=(),
    n_modes: int | None = DEFAULT_MODES,
    omega_ref: float | None = None,
    contact: AbstractContact | None = None,
    friction: str = "consistent",
    static_correction: bool = True,
    bearing_nodes=(),
) -> FERotor:
    """A finite-element rotor model with a rub at `rub_node` (see the module doc).

    Args:
        M, K, C, G: mass, stiffness, damping and gyroscopic matrices,
            (n, n) with n = 4 * nodes in the (x, y, theta_x, theta_y) layout,
            SI units; C and G default to zero.
        rub_node: the node where the stator ring sits.
        radius: the rotor's radius at the rub node, m (the friction's lever).
        unbalance: a sequence of (node, m e in kg m, phase in rad).
        n_modes: natural modes kept (default `DEFAULT_MODES`, at most n;
            None keeps them all: the exact full system).
        omega_ref: the speed of s = 1, rad/s; None (default) is the first
            critical speed (the lowest natural frequency of M, K).
        contact: the contact law (`rubjax.Switched()` by default, or
            `rubjax.Smooth(width=...)`).
        friction: "consistent" (default: opposing the slip) or "printed".
        static_correction: also keep the static response to the unbalance
            (up to two shapes, `reduce_on_rub`'s `loads`; default True), so
            that the forced response converges faster in `n_modes`.
        bearing_nodes: nodes (the bearings, or any node with concentrated
            stiffness or damping) whose static responses to x and y forces
            join the basis: the truncated modes' share of a damped bearing's
            force is then kept, which makes the damped response converge
            much faster in `n_modes` (tests/test_fe_rotor.py; two more
            coordinates per node). Default none.

    Returns:
        The `FERotor`.
    """
    M = np.asarray(M, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or M.shape[0] % DOFS_PER_NODE:
        raise ValueError(
            f"'M' must be square with 4 dofs per node, got shape {M.shape}"
        )
    n = M.shape[0]
    C = np.zeros((n, n)) if C is None else np.asarray(C, dtype=float)
    G = np.zeros((n, n)) if G is None else np.asarray(G, dtype=float)
    rub_node = int(rub_node)
    if not 0 <= rub_node < n // DOFS_PER_NODE:
        raise ValueError(
            f"'rub_node' must be in [0, {n // DOFS_PER_NODE}), got {rub_node}"
        )
    n_modes = n if n_modes is None else int(n_modes)
    radius = float(check_real("radius", radius, lo=0.0, lo_inclusive=True, unit="m"))
    friction = check_choice("friction", friction, FRICTION_LAWS)
    dofs = (DOFS_PER_NODE * rub_node, DOFS_PER_NODE * rub_node + 1)
    u_c, u_s = _unbalance_vectors(unbalance, n)
    shapes = [np.stack([u_c, u_s], axis=1)] if static_correction else []
    for node in bearing_nodes:
        node = int(node)
        if not 0 <= node < n // DOFS_PER_NODE:
            raise ValueError(f"bearing node {node} is not a node of the rotor")
        unit = np.zeros((n, 2))
        unit[[DOFS_PER_NODE * node, DOFS_PER_NODE * node + 1], [0, 1]] = 1.0
        shapes.append(unit)
    loads = np.concatenate(shapes, axis=1) if shapes else None
    red = reduce_on_rub(M, K, C, G, dofs, n_modes, loads)
    if omega_ref is None:
        omega_ref = _first_critical(np.asarray(K, float), M)
    else:
        omega_ref = float(check_real("omega_ref", omega_ref, lo=0.0, unit="rad/s"))
    Minv = np.linalg.inv(red.M)
    Minv = 0.5 * (Minv + Minv.T)
    L = np.linalg.cholesky(red.M)
    Li = np.linalg.inv(L)
    rate_K = float(np.max(np.linalg.eigvalsh(Li @ red.K @ Li.T)))
    rate_P = float(np.max(np.linalg.eigvalsh(Minv[:2, :2])))
    contact = Switched() if contact is None else contact
    digest = hashlib.sha256()
    for a in (M, np.asarray(K, float), C, G, u_c, u_s):
        digest.update(np.ascontiguousarray(a).tobytes())
    settings = (rub_node, n_modes, static_correction, tuple(bearing_nodes))
    settings += (omega_ref, radius, friction)
    digest.update(repr(settings).encode())
    return FERotor(
        A_K=jnp.asarray(Minv @ red.K),
        A_C=jnp.asarray(Minv @ red.C),
        A_G=jnp.asarray(Minv @ red.G),
        B=jnp.asarray(Minv[:, :2]),
        U_cos=jnp.asarray(Minv @ red.T.T @ u_c),
        U_sin=jnp.asarray(Minv @ red.T.T @ u_s),
        T=jnp.asarray(red.T),
        contact=contact,
        friction=friction,
        omega_ref=omega_ref,
        radius=float(radius),
        rub_node=rub_node,
        n_modes=n_modes,
        rate_K=rate_K,
        rate_P=rate_P,
        rub_mass=float(red.M[0, 0]),
        rub_stiffness=float(red.K[0, 0]),
        fingerprint=digest.hexdigest()[:16],
        state_names=_state_names(red.T.shape[1] - 2),
    )


def _state_names(n_inner: int) -> tuple[str, ...]:
    eta = tuple(f"eta{j + 1}" for j in range(n_inner))
    return ("x", "y", *eta, "vx", "vy", *(f"d{e}" for e in eta))


def _first_critical(K, M) -> float:
    """The lowest natural frequency of K v = w^2 M v, rad/s."""
    lam = scipy.linalg.eigh(K, M, eigvals_only=True, subset_by_index=[0, 0])[0]
    return float(np.sqrt(lam))
