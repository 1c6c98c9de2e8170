"""The beam rotor of docs/fe_rotor.md and tests/test_fe_rotor.py.

A 1 m shaft of 50 mm diameter in 8 Euler-Bernoulli elements (9 nodes, 36
dofs), a 16.6 kg disc at mid-span (node 4), bearings at the ends (springs
of 2e7 N/m with 1e4 N s/m), stiffness-proportional damping, a seal rub at
node 6 (radius 25 mm) and the unbalance on the disc. One definition, so the
tests and the study that prints the docs' tables use the same rotor.
"""

from __future__ import annotations

import numpy as np

from .beam import beam_rotor
from .model import DEFAULT_MODES, FERotor, _unbalance_vectors, fe_rotor

__all__ = ["BEARINGS", "DISC", "MATRICES", "RUB_NODE", "UNBALANCE", "example_rotor"]

#: the disc: (node, mass kg, diametral and polar inertia kg m^2)
DISC = (4, 16.6, 16.6 * (3 * 0.15**2 + 0.03**2) / 12, 16.6 * 0.15**2 / 2)
MATRICES = beam_rotor(
    8,
    1.0,
    0.05,
    discs=[DISC],
    bearings=[(0, 2e7, 1e4), (8, 2e7, 1e4)],
    rayleigh=(0.0, 2e-5),
)
#: (node, m e kg m, phase rad)
UNBALANCE = [(4, 2e-4, 0.3)]
RUB_NODE = 6
BEARINGS = (0, 8)


def example_rotor(
    n_modes: int | None = DEFAULT_MODES, bearing_nodes=BEARINGS, **kw
) -> FERotor:
    """The beam rotor reduced to `n_modes` (None: all), with the bearings'
    static shapes in the basis unless `bearing_nodes=()`; `kw` go to
    `fe_rotor`."""
    return fe_rotor(
        *MATRICES[:4],
        rub_node=RUB_NODE,
        radius=0.025,
        unbalance=UNBALANCE,
        n_modes=n_modes,
        bearing_nodes=bearing_nodes,
        **kw,
    )


def full_response(s: float, omega_ref: float) -> np.ndarray:
    """The full 36-dof rotor's steady unbalance response without contact:
    complex amplitudes (36,), m or rad, at Omega = s * omega_ref rad/s."""
    M, K, C, G = MATRICES[:4]
    w = s * omega_ref
    u_c, u_s = _unbalance_vectors(UNBALANCE, M.shape[0])
    A = K - w**2 * M + 1j * w * (C + w * G)
    return np.linalg.solve(A, w**2 * (u_c - 1j * u_s))
