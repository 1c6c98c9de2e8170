"""A fit over groups of speeds: one `Problem`, hence one period k, per group.

Newton shooting finds period-k orbits for one k per compiled program
(`shoot_lanes` takes k as a static argument), but a recording's dwells may
settle to different periods. A `FitProblem` holds one `Problem` per period,
each compiled once, evaluates them one after the other at the same theta and
joins their residuals, Jacobians and orbit states. Lanes are in group order;
`dwells` maps each lane back to its dwell in the data, for reporting.
`Measurements` (one period for all speeds) give a single group.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._params import Params
from .residuals import Problem, residuals_and_jacobian, warm_start_lanes

__all__ = ["FitProblem", "Point"]


@dataclasses.dataclass(frozen=True)
class Point:
    """Residuals, Jacobian and periodic states at one point theta (host arrays).

    Attributes:
        theta: the unconstrained coordinates, (p,).
        residuals: weighted residuals, all lanes flattened, (m,), dimensionless.
        jacobian: d residuals / d theta, (m, p).
        states: each lane's periodic state at t = 0, (n_lanes, n_state), SI.
        ok: whether each lane's shooting solve converged, (n_lanes,).
        monodromy: each lane's scaled monodromy at its orbit, (n_lanes, n, n).
    """

    theta: Float[np.ndarray, " p"]
    residuals: Float[np.ndarray, " m"]
    jacobian: Float[np.ndarray, "m p"]
    states: Float[np.ndarray, "lanes n"]
    ok: Bool[np.ndarray, " lanes"]
    monodromy: Float[np.ndarray, "lanes n n"]

    @property
    def loss(self) -> float:
        """0.5 * sum of squared weighted residuals (dimensionless)."""
        return 0.5 * float(self.residuals @ self.residuals)

    def solver_args(self):
        """`(theta0, r0, J0)` for the solver's affine residual function."""
        return (self.theta, self.residuals, self.jacobian)

    def rejected(self) -> Point:
        """The point with infinite residuals: the solver rejects it."""
        return dataclasses.replace(
            self,
            residuals=np.full_like(self.residuals, np.inf),
            jacobian=np.zeros_like(self.jacobian),
        )


@dataclasses.dataclass(frozen=True)
class FitProblem:
    """The residual function of a fit: one `Problem` per period group.

    Attributes:
        groups: the problems, each with its own period and its lanes; all share
            the free parameters, their transforms and `params0`.
        dwells: for each group, the data's dwell (speed) index of each of its
            lanes, (n_lanes_g,) int.
    """

    groups: tuple[Problem, ...]
    dwells: tuple[Int[np.ndarray, " lanes_g"], ...]

    @property
    def free(self) -> tuple[str, ...]:
        return self.groups[0].free

    @property
    def transforms(self) -> tuple[str, ...]:
        return self.groups[0].transforms

    @property
    def params0(self) -> Params:
        return self.groups[0].params0

    @property
    def speeds_hz(self) -> Float[np.ndarray, " lanes"]:
        """Drive speed of each lane, Hz, in lane (group) order."""
        return np.concatenate([np.asarray(g.speeds_hz) for g in self.groups])

    @property
    def lane_dwells(self) -> Int[np.ndarray, " lanes"]:
        """The dwell index of each lane, in lane order."""
        return np.concatenate(self.dwells)

    @property
    def lane_periods(self) -> Int[np.ndarray, " lanes"]:
        """The period k of each lane, in lane order."""
        return np.concatenate(
            [
                np.full(len(d), g.period)
                for g, d in zip(self.groups, self.dwells, strict=True)
            ]
        )

    @property
    def size(self) -> int:
        """Measured numbers over all groups (the residual count m)."""
        return int(sum(np.size(v) for g in self.groups for v in g.data.values()))

    def with_params0(self, params0: Params) -> FitProblem:
        """The same problem held at other values of the non-free parameters."""
        groups = tuple(dataclasses.replace(g, params0=params0) for g in self.groups)
        return dataclasses.replace(self, groups=groups)

    def warm_start(self, n_warmup: int):
        """States after `n_warmup` revolutions from rest at `params0`, every lane.

        Returns the states (n_lanes, n_state) and the ends of the revolutions
        after them (n_lanes, N_TAIL, n_state), to read the periods from.
        """
        # One program for every lane: each group's step count keeps its
        # slowest lane at >= steps_per_period steps per fastest natural period,
        # so the largest keeps every lane there. A warm-up per group compiled
        # one program per step count (three of the six a blind-rig fit of
        # periods 1, 2 and 4 compiled, tests/blind_rig.py); the warm states
        # are only Newton's starts and the ends' periods.
        lanes = np.concatenate([g.speeds_hz for g in self.groups])
        steps = max(g.steps_per_rev for g in self.groups)
        return warm_start_lanes(
            self.groups[0].model, self.params0, lanes, steps, n_warmup
        )

    def evaluate(self, theta, u_guess) -> Point:
        """Residuals and Jacobian at `theta`, Newton warm-started from `u_guess`.

        Args:
            theta: unconstrained coordinates, (p,).
            u_guess: each lane's warm start, (n_lanes, n_state), SI.
        """
        theta = np.asarray(theta, dtype=float)
        parts, start = [], 0
        for group in self.groups:
            n = group.speeds_hz.shape[0]
            guess = u_guess[start : start + n]
            parts.append(residuals_and_jacobian(group, theta, guess))
            start += n
        p = theta.shape[0]
        r = np.concatenate([np.asarray(r).ravel() for r, _, _ in parts])
        jac = np.concatenate([np.asarray(j).reshape(-1, p) for _, j, _ in parts])
        return Point(
            theta=theta,
            residuals=r,
            jacobian=jac,
            states=_joined([s.states for _, _, s in parts]),
            ok=np.concatenate([np.asarray(s.ok) for _, _, s in parts]),
            monodromy=np.concatenate([np.asarray(s.monodromy) for _, _, s in parts]),
        )

    def lane_rows(self, rows) -> list[np.ndarray]:
        """Rows of a (m, ...) array (residuals, Jacobian) split by lane, in lane
        order: each lane's (m_lane, ...)."""
        out, start = [], 0
        for group in self.groups:
            n = group.speeds_hz.shape[0]
            size = sum(np.size(v) for v in group.data.values()) // n
            for _ in range(n):
                out.append(rows[start : start + size])
                start += size
        return out


def _joined(states: list[Array]) -> np.ndarray:
    """Concatenate the groups' states on the host (one device transfer each)."""
    return np.concatenate([np.asarray(jax.device_get(s)) for s in states])
