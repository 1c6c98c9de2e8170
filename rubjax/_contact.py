"""Contact laws: the radial force the stator adds beyond the rotor's own stiffness.

A contact law maps the radial depth `r - R0` (m) and its rate (m/s) to the
extra radial force `Fc >= 0` (N) that the stator exerts on the rotor, on top
of the shaft force `K1 r`. In the model's notation `Fr = K1 r + Fc` and the
friction force is `Ft = mu Fc` (eq. 7). The vector fields only ever call
`normal_force`, so a new law (Hertzian, with contact damping through the
depth rate, ...) is a new final subclass here, added to `CONTACTS`, and
nothing else changes: the solvers, sweeps, files and CLI pick it up.

Contact laws follow equinox's abstract-or-final pattern: `AbstractContact`
declares what a law must provide; the laws themselves are final classes that
hold their settings as fields.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._checks import check_choice
from ._names import CONTACT_NAMES, SMOOTH_WIDTH, check_width

__all__ = [
    "CONTACTS",
    "AbstractContact",
    "AbstractKinkedContact",
    "Smooth",
    "Switched",
    "make_contact",
]


class AbstractContact(eqx.Module):
    """What a contact law provides (subclass as a final class with its settings).

    Attributes:
        name: the law's name in files and on the command line (class variable).
    """

    name: eqx.AbstractClassVar[str]

    @abc.abstractmethod
    def normal_force(
        self,
        depth: Float[Array, "..."],
        depth_rate: Float[Array, "..."],
        K1: Float[Array, "..."],
        K2: Float[Array, "..."],
    ) -> Float[Array, "..."]:
        """Extra radial force Fc (N) at radial depth `r - R0` (m).

        Args:
            depth: radial depth r - R0, m (negative out of contact).
            depth_rate: its time derivative, m/s (for contact damping; the
                static laws ignore it). Zero at rest.
            K1: rotor stiffness, N/m.
            K2: combined rotor + stator stiffness, N/m.

        Returns:
            Fc, N, with the broadcast shape of the arguments.

        Must be zero for `depth <= 0` (no contact) so that the rotor at rest
        with `delta <= R0` is an equilibrium.
        """

    def to_dict(self) -> dict[str, object]:
        """The law's name and settings as JSON-ready values (files, checkpoints).

        Returns:
            `{"name": ..., <field>: <value as nested lists/floats>, ...}`.
        """
        out: dict[str, object] = {"name": self.name}
        for f in dataclasses.fields(self):
            out[f.name] = np.asarray(getattr(self, f.name)).tolist()
        return out


class AbstractKinkedContact(AbstractContact):
    """A law whose force is smooth on each side of depth 0 (abstract).

    The force is continuous at depth 0 but its stiffness jumps there, so an
    integrator that steps across the surface r = R0 loses order (and its
    derivatives converge at first order only). Such a law also gives each
    side's force extended smoothly across the surface (`piece_force`), which
    lets the solvers cut a step where it crosses and take each part on one
    smooth piece (`rubjax._stepper.Switching`).
    """

    @abc.abstractmethod
    def piece_force(self, depth, depth_rate, K1, K2, touching):
        """The force of one side, extended across depth 0, N.

        Args:
            depth, depth_rate, K1, K2: as for `normal_force`.
            touching: bool, broadcasting against `depth`: the side in contact
                (depth > 0) or the side out of it.

        Equals `normal_force` on its own side, and both sides agree at
        depth 0, where the force is continuous.
        """


class Switched(AbstractKinkedContact):
    """Ehrich's bilinear law as printed: Fc = (K2 - K1) max(0, r - R0).

    Exact, continuous in force, with a jump in stiffness at r = R0. Gradients
    through it exist almost everywhere but jump whenever the set of contact
    events changes; use `Smooth` for gradient-based fitting. It has no
    settings (construct it as `Switched()`).

    Attributes:
        name: "switched" (class variable).
    """

    name: ClassVar[str] = "switched"

    def normal_force(self, depth, depth_rate, K1, K2):
        del depth_rate
        return (K2 - K1) * jnp.maximum(depth, 0.0)

    def piece_force(self, depth, depth_rate, K1, K2, touching):
        del depth_rate
        return jnp.where(touching, (K2 - K1) * depth, 0.0)


def _as_array(value):
    """A number as a 0-d NumPy array; JAX arrays (and tracers) as they are.

    Not `jnp.asarray`: a law built at import (a default argument) would start
    JAX's backend before the command line can ask for one device per core.
    """
    return value if isinstance(value, jax.Array) else np.asarray(value, dtype=float)


class Smooth(AbstractContact):
    """Bilinear law with the kink rounded over a width `width` (m).

    The penetration `max(0, z)` is replaced by the C1 function
    `0` (z <= 0), `z^2 / (2 w)` (0 < z < w), `z - w/2` (z >= w): the stiffness
    ramps linearly from K1 to K2 over `w` instead of jumping. It is exactly
    zero out of contact (so rest stays an equilibrium, unlike a softplus), it
    never differs from the switched penetration by more than `w/2`, and it
    recovers `Switched` as `w -> 0`. The default 5 nm is small against the
    micrometre responses of Table 1 (see docs/model.md for the measured
    difference).

    Attributes:
        name: "smooth" (class variable).
        width: the rounding width w, m (default 5e-9); a 0-d array, >= 0.
    """

    name: ClassVar[str] = "smooth"
    width: Float[Array, ""] = eqx.field(default=SMOOTH_WIDTH, converter=_as_array)

    def __check_init__(self):
        check_width(self.width)

    def normal_force(self, depth, depth_rate, K1, K2):
        del depth_rate
        w = self.width
        z = jnp.maximum(depth, 0.0)
        ramp = 0.5 * jnp.minimum(z, w) ** 2 / w
        pen = ramp + jnp.maximum(z - w, 0.0)
        return (K2 - K1) * pen


#: The contact laws by name: what `contact="..."` (`make_contact`,
#: `make_model`, `simulate`, `sweep`, ...) and the CLI's `--contact` accept.
#: Maps the name ("switched", "smooth") to the final `AbstractContact`
#: subclass (the class, not an instance); add a new law here, and its name to
#: `_names.CONTACT_NAMES` (the names the command line offers before JAX is
#: imported).
CONTACTS: dict[str, type[AbstractContact]] = dict(
    zip(CONTACT_NAMES, (Switched, Smooth), strict=True)
)


def make_contact(contact="switched", width: float | None = None) -> AbstractContact:
    """A contact law from its name (and the smooth law's width), or pass one through.

    Args:
        contact: a name from `CONTACTS` ("switched", the default, or "smooth"),
            or an `AbstractContact` instance (returned unchanged).
        width: the smooth law's width, m (`None`, the default, gives 5e-9);
            only with `contact="smooth"`.

    Returns:
        The contact law instance.

    Raises:
        ValueError: for an unknown name, or `width` given with any other law
            or with an instance.
        TypeError: if `contact` is neither a string nor a contact law.
    """
    if isinstance(contact, AbstractContact):
        if width is not None:
            raise ValueError("'width' applies only when 'contact' is given by name")
        return contact
    if not isinstance(contact, str):
        raise TypeError(
            f"'contact' must be one of {tuple(CONTACTS)} or a contact law, "
            f"got {contact!r}"
        )
    check_choice("contact", contact, CONTACTS)
    if contact == "smooth":
        return Smooth() if width is None else Smooth(width=width)
    if width is not None:
        raise ValueError("'width' applies only to the smooth contact law")
    return CONTACTS[contact]()
