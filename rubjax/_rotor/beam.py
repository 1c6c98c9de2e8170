"""A small beam rotor's matrices: Euler-Bernoulli shaft elements, discs, bearings.

Enough to build test and example rotors without a rotordynamics package:
a uniform shaft of `n_elements` equal Euler-Bernoulli elements (consistent
mass, no shear, no rotary inertia of the shaft), rigid discs at nodes, and
bearings as linear springs and dampers (the same in x and y unless given
apart). The layout is four dofs per node, (x, y, theta_x, theta_y), the shaft
along z: bending in the xz-plane moves (x, theta_y) with theta_y = dx/dz, in
the yz-plane (y, theta_x) with theta_x = -dy/dz (rotations right-handed about
the axes).

Gyroscopic terms are the discs' only: a disc of polar inertia Ip spinning at
Omega about +z has angular momentum Ip Omega (theta_y, -theta_x, 1) to first
order, so its moment equations carry +Ip Omega theta_y' (about x) and
-Ip Omega theta_x' (about y): G[theta_x, theta_y] = Ip, G[theta_y, theta_x]
= -Ip, multiplied by Omega in M q'' + (C + Omega G) q' + K q = f.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["RotorMatrices", "beam_rotor"]


class RotorMatrices(NamedTuple):
    """A rotor's matrices (SI), (n, n) with n = 4 * nodes, and its nodes.

    Attributes:
        M: mass, kg (kg m^2 on rotations).
        K: stiffness, N/m (N m/rad on rotations).
        C: damping, N s/m.
        G: gyroscopic matrix, kg m^2 (the term is Omega G q').
        z: the nodes' axial positions, m, (nodes,).
    """

    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    G: np.ndarray
    z: np.ndarray


def _element(EI, rhoA, le):
    """One plane's element stiffness and mass in (w1, w1', w2, w2')."""
    k = (
        EI
        / le**3
        * np.array(
            [
                [12, 6 * le, -12, 6 * le],
                [6 * le, 4 * le**2, -6 * le, 2 * le**2],
                [-12, -6 * le, 12, -6 * le],
                [6 * le, 2 * le**2, -6 * le, 4 * le**2],
            ]
        )
    )
    m = (
        rhoA
        * le
        / 420.0
        * np.array(
            [
                [156, 22 * le, 54, -13 * le],
                [22 * le, 4 * le**2, 13 * le, -3 * le**2],
                [54, 13 * le, 156, -22 * le],
                [-13 * le, -3 * le**2, -22 * le, 4 * le**2],
            ]
        )
    )
    return k, m


def beam_rotor(
    n_elements: int,
    length: float,
    diameter: float,
    *,
    E: float = 211e9,
    rho: float = 7810.0,
    discs=(),
    bearings=(),
    rayleigh: tuple[float, float] = (0.0, 0.0),
) -> RotorMatrices:
    """The matrices of a uniform beam rotor with discs and bearings.

    Args:
        n_elements: shaft elements (nodes 0..n_elements, equally spaced).
        length: shaft length, m.
        diameter: shaft diameter, m.
        E: Young's modulus, Pa (default 211e9).
        rho: density, kg/m^3 (default 7810).
        discs: a sequence of (node, mass kg, diametral inertia Id kg m^2,
            polar inertia Ip kg m^2).
        bearings: a sequence of (node, k N/m, c N s/m) or
            (node, kxx, kyy, cxx, cyy).
        rayleigh: (a, b) adds the proportional damping a M + b K of the
            shaft and discs (1/s, s); default none.

    Returns:
        The `RotorMatrices`.
    """
    if n_elements < 1:
        raise ValueError(f"'n_elements' must be >= 1, got {n_elements}")
    nodes = n_elements + 1
    n = 4 * nodes
    M, K, C, G = (np.zeros((n, n)) for _ in range(4))
    le = length / n_elements
    area = math.pi * diameter**2 / 4.0
    EI = E * math.pi * diameter**4 / 64.0
    k, m = _element(EI, rho * area, le)
    flip = np.diag([1.0, -1.0, 1.0, -1.0])  # slope dy/dz = -theta_x
    for e in range(n_elements):
        i, j = 4 * e, 4 * (e + 1)
        for dofs, t in (
            ([i, i + 3, j, j + 3], np.eye(4)),
            ([i + 1, i + 2, j + 1, j + 2], flip),
        ):
            ix = np.ix_(dofs, dofs)
            K[ix] += t @ k @ t
            M[ix] += t @ m @ t
    for node, mass, Id, Ip in discs:
        i = 4 * int(node)
        M[i, i] += mass
        M[i + 1, i + 1] += mass
        M[i + 2, i + 2] += Id
        M[i + 3, i + 3] += Id
        G[i + 2, i + 3] += Ip
        G[i + 3, i + 2] -= Ip
    a, b = rayleigh
    C += a * M + b * K
    for entry in bearings:
        node, *coef = entry
        if len(coef) == 2:
            kxx = kyy = coef[0]
            cxx = cyy = coef[1]
        elif len(coef) == 4:
            kxx, kyy, cxx, cyy = coef
        else:
            raise ValueError(
                "a bearing is (node, k, c) or (node, kxx, kyy, cxx, cyy), "
                f"got {entry!r}"
            )
        i = 4 * int(node)
        K[i, i] += kxx
        K[i + 1, i + 1] += kyy
        C[i, i] += cxx
        C[i + 1, i + 1] += cyy
    return RotorMatrices(M, K, C, G, np.linspace(0.0, length, nodes))
