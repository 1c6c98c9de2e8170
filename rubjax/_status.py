"""Per-run status codes, shared by every solver, engine and results file."""

from __future__ import annotations

import enum

import jax.numpy as jnp
from jaxtyping import Array, Int

__all__ = ["Status", "first_failure", "first_of"]


class Status(enum.IntEnum):
    """Outcome of one run (stored as an int in results and files).

    A batched run never raises for one bad member: each point carries its own
    code, and callers decide what to do with failed points. Results store the
    codes as int32 arrays shaped like the grid of runs.

    Attributes:
        OK: 0, the run finished and every sample is finite.
        NONFINITE: 1, NaN or inf appeared in the state.
        DIVERGED: 2, the model's divergence test fired (for the rotor models,
            a displacement over 100 clearances R0 from the stator centre).
        MAX_STEPS: 3, an adaptive solver ran out of steps before the end.
    """

    OK = 0
    NONFINITE = 1  # NaN or inf in the state
    DIVERGED = 2  # the model's divergence test fired (e.g. far beyond the stator)
    MAX_STEPS = 3  # an adaptive solver ran out of steps

    @property
    def label(self) -> str:
        """Lower-case name, as printed and written to metadata ("ok", ...)."""
        return self.name.lower()


def first_failure(codes: Int[Array, "n ..."]) -> Int[Array, "..."]:
    """The first non-OK code along the leading (time) axis, or OK.

    The engine latches the code of the first failing revolution; `simulate`
    reduces its per-revolution codes the same way, so both report alike.
    """
    failed = codes != Status.OK
    return jnp.take_along_axis(codes, jnp.argmax(failed, axis=0)[None], axis=0)[
        0
    ].astype(jnp.int32)


def first_of(*codes: Int[Array, "..."]) -> Int[Array, "..."]:
    """The first code that is not OK, elementwise, in the order given.

    When several tests fire on one step (the model's failure test, the
    controller's verdict, the step budget), the point ends with the first of
    them: the lane engine's order of precedence.
    """
    out = jnp.asarray(codes[-1])
    for c in reversed(codes[:-1]):
        out = jnp.where(c != Status.OK, c, out)
    return out.astype(jnp.int32)
