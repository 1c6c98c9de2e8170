"""The reduction of a finite-element rotor to a few coordinates, on the host.

A rotor of n degrees of freedom, M q'' + (C + Omega G) q' + K q = f, is
reduced to q = T z by modal truncation with residual flexibility, written in
the rub node's own displacements. The basis spans

* the lowest m undamped, non-rotating natural modes of the rotor (its
  bearings included, no contact),
* the static responses K^-1 B^T to a force at the rub node (B picks its two
  lateral dofs): with them the truncated modes' residual flexibility at the
  rub node is kept, so the contact force is represented exactly in the
  static limit,
* optionally the static responses K^-1 F to other load shapes: the
  unbalance's (static correction of the forcing) and unit forces at the
  bearings (so that the truncated modes' share of a damped bearing's force
  is kept),

and is written as T = [T_c, T_i]: the two constraint modes
T_c = K^-1 B^T (B K^-1 B^T)^-1 (unit rub displacement in x, in y; no force
anywhere else), then an M- and K-orthogonal (Ritz) basis of the rest of the
span with the rub node at rest, ascending in frequency. So z = (x_rub,
y_rub, eta_1, ...): T's rows at the rub dofs are [I 0], and the contact law
and the clearance circle act on z[0], z[1] directly. A mode that the
constraint modes already hold (a one-node rotor's lateral modes, a load at
the rub node) adds no coordinate. Each column past the first two is scaled
to a largest component of +1, so each coordinate is its shape's largest
displacement (m) or rotation (rad).

With all n modes the basis spans every state and the reduction is exact;
`tests/test_fe_rotor.py` shows the responses and Floquet multipliers
converging as modes are added. Everything here is NumPy float64, once per
model (not traced).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

__all__ = ["Reduction", "reduce_on_rub"]

#: a shape whose part outside the constraint modes is below this fraction of
#: its size adds no coordinate
RANK_TOL = 1e-9

#: directions of the rest whose Gram eigenvalue (M-norm squared, columns of
#: unit M-norm) is below this fraction of the largest are dependent on the
#: others (round-off is ~1e-16 of it; a real direction dropped there would
#: change the response by ~sqrt of it)
GRAM_TOL = 1e-12


@dataclasses.dataclass(frozen=True)
class Reduction:
    """A reduced rotor: q = T z, z = (x_rub, y_rub, eta_1, ...).

    Attributes:
        T: the basis, (n, nz), dimensionless (each column a shape in the
            full coordinates).
        M, K, C, G: the reduced matrices T^T X T, (nz, nz): kg, N/m, N s/m,
            and kg (multiplied by Omega, rad/s, G gives N s/m).
        frequencies: the natural frequencies of the kept free modes, rad/s,
            (m,), ascending.
    """

    T: np.ndarray
    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    G: np.ndarray
    frequencies: np.ndarray


def _square(name, a, n):
    a = np.asarray(a, dtype=float)
    if a.shape != (n, n):
        raise ValueError(f"{name!r} must have shape ({n}, {n}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name!r} has non-finite entries")
    return a


def reduce_on_rub(
    M, K, C, G, rub_dofs: tuple[int, int], n_modes: int, loads=None
) -> Reduction:
    """Reduce a rotor on its rub node's two lateral dofs (see the module doc).

    Args:
        M, K, C, G: the full mass (kg), stiffness (N/m), damping (N s/m) and
            gyroscopic (kg; the term is Omega G q') matrices, (n, n). M and K
            must be symmetric and positive definite (the rotor held by its
            bearings: a free-free rotor has no static shapes).
        rub_dofs: the indices of the rub node's x and y dofs.
        n_modes: free modes kept, 0 <= n_modes <= n.
        loads: None, or load shapes (n, k) whose static responses the basis
            must hold exactly (the unbalance's).

    Returns:
        The `Reduction`.
    """
    M = np.asarray(M, dtype=float)
    n = M.shape[0] if M.ndim == 2 else -1
    M = _square("M", M, n)
    K, C, G = (_square(k, a, n) for k, a in (("K", K), ("C", C), ("G", G)))
    for name, a in (("M", M), ("K", K)):
        if not np.allclose(a, a.T, rtol=1e-10, atol=0.0):
            raise ValueError(f"{name!r} must be symmetric")
    b = [int(i) for i in rub_dofs]
    if len(b) != 2 or len(set(b)) != 2 or not all(0 <= i < n for i in b):
        raise ValueError(
            f"'rub_dofs' must be two distinct dofs in [0, {n}), got {rub_dofs!r}"
        )
    if not 0 <= n_modes <= n:
        raise ValueError(f"'n_modes' must be in [0, {n}], got {n_modes!r}")
    try:
        chol = scipy.linalg.cho_factor(K)
        scipy.linalg.cho_factor(M)
    except np.linalg.LinAlgError as err:
        raise ValueError(
            "M and K must be positive definite (is the rotor held by its bearings?)"
        ) from err
    # Constraint modes: K^-1 B^T scaled so that their rub rows are the identity.
    BT = np.zeros((n, 2))
    BT[b, [0, 1]] = 1.0
    flex = scipy.linalg.cho_solve(chol, BT)
    Tc = flex @ np.linalg.inv(flex[b])
    Tc[b] = np.eye(2)  # exactly
    lam, modes = scipy.linalg.eigh(K, M, subset_by_index=[0, max(n_modes, 1) - 1])
    lam, modes = lam[:n_modes], modes[:, :n_modes]
    shapes = [modes]
    if loads is not None:
        F = np.asarray(loads, dtype=float)
        if F.ndim != 2 or F.shape[0] != n:
            raise ValueError(f"'loads' must have shape ({n}, k), got {F.shape}")
        shapes.append(scipy.linalg.cho_solve(chol, F))
    Ti = _ritz(M, K, Tc, b, np.concatenate(shapes, axis=1))
    T = np.concatenate([Tc, Ti], axis=1)

    def project(a):
        return T.T @ a @ T

    Mr, Kr = project(M), project(K)
    return Reduction(
        T=T,
        M=0.5 * (Mr + Mr.T),
        K=0.5 * (Kr + Kr.T),
        C=project(C),
        G=project(G),
        frequencies=np.sqrt(np.maximum(lam, 0.0)),
    )


def _ritz(M, K, Tc, b, V):
    """An M- and K-orthogonal basis of span(Tc, V) with the rub dofs at rest,
    ascending in frequency, each column scaled to a largest component of +1;
    the directions of V already in span(Tc) (or in the others) are dropped."""
    size = np.sqrt(np.einsum("ij,ij->j", V, M @ V))
    V = V - Tc @ V[b]  # rub displacement removed: Tc's rows at b are I
    kept = np.sqrt(np.einsum("ij,ij->j", V, M @ V)) > RANK_TOL * size
    V = V[:, kept]
    if V.shape[1] == 0:
        return np.zeros((M.shape[0], 0))
    V = V / np.sqrt(np.einsum("ij,ij->j", V, M @ V))
    w, U = np.linalg.eigh(V.T @ M @ V)
    keep = w > GRAM_TOL * w.max()
    V = V @ (U[:, keep] / np.sqrt(w[keep]))
    _, Y = np.linalg.eigh(V.T @ K @ V)
    V = V @ Y
    # The sign fixed too, so that the basis does not depend on the solver's.
    peak = V[np.argmax(np.abs(V), axis=0), np.arange(V.shape[1])]
    return V / peak
