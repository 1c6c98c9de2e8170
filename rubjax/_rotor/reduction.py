"""The reduction of a finite-element rotor to a few coordinates, on the host.

A rotor of n degrees of freedom, M q'' + (C + Omega G) q' + K q = f, is
reduced to q = T z with z = (x_rub, y_rub, eta_1, ..., eta_m): Craig-Bampton
on the rub node's two lateral degrees of freedom.

* The first two columns of T are the *constraint modes*: the static shapes
  with a unit displacement of the rub node in x (in y) and no force anywhere
  else, T_c = K^-1 B^T (B K^-1 B^T)^-1 (B picks the two rub dofs). Every
  static response to a force at the rub node is a combination of them, so
  the contact force is represented exactly in the static limit (it is the
  residual flexibility of the truncated modes, or attachment modes, written
  in the rub node's own displacements).
* The other m columns are the lowest m undamped, non-rotating natural modes
  of the rotor with the rub node held fixed (zero rub displacement), each
  scaled to a largest component of 1 (with a positive sign), so that each
  coordinate is the mode's largest displacement (m) or rotation (rad).

The two rub coordinates are then the rub node's physical displacements
(T's rows at the rub dofs are [I 0]), which is where the contact law and the
switching surface |(x, y)| = clearance act. With m = n - 2 the basis spans
every state and the reduction is exact; `tests/test_fe_rotor.py` shows the
responses and Floquet multipliers converging as modes are added.

Everything here is NumPy float64, once per model (not traced).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

__all__ = ["Reduction", "craig_bampton"]


@dataclasses.dataclass(frozen=True)
class Reduction:
    """A reduced rotor: q = T z, z = (x_rub, y_rub, eta_1..eta_m).

    Attributes:
        T: the basis, (n, 2 + m), dimensionless (each column a shape in the
            full coordinates).
        M, K, C, G: the reduced matrices T^T X T, (2 + m, 2 + m): kg, N/m,
            N s/m, and kg (multiplied by Omega, rad/s, G gives N s/m).
        fixed_frequencies: the natural frequencies of the kept rub-fixed
            modes, rad/s, (m,), ascending.
    """

    T: np.ndarray
    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    G: np.ndarray
    fixed_frequencies: np.ndarray


def _square(name, a, n):
    a = np.asarray(a, dtype=float)
    if a.shape != (n, n):
        raise ValueError(f"{name!r} must have shape ({n}, {n}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name!r} has non-finite entries")
    return a


def craig_bampton(M, K, C, G, rub_dofs: tuple[int, int], n_modes: int) -> Reduction:
    """Reduce a rotor on its rub node's two lateral dofs (see the module doc).

    Args:
        M, K, C, G: the full mass (kg), stiffness (N/m), damping (N s/m) and
            gyroscopic (kg; the term is Omega G q') matrices, (n, n). M and K
            must be symmetric and positive definite (the rotor held by its
            bearings: a free-free rotor has no static shapes).
        rub_dofs: the indices of the rub node's x and y dofs.
        n_modes: rub-fixed modes kept, 0 <= n_modes <= n - 2.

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
    if not 0 <= n_modes <= n - 2:
        raise ValueError(f"'n_modes' must be in [0, {n - 2}], got {n_modes!r}")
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
    # Rub-fixed modes: the eigenproblem without the two rub dofs.
    inner = np.setdiff1d(np.arange(n), b)
    lam, vec = scipy.linalg.eigh(K[np.ix_(inner, inner)], M[np.ix_(inner, inner)])
    lam, vec = lam[:n_modes], vec[:, :n_modes]
    Tm = np.zeros((n, n_modes))
    Tm[inner] = vec
    # Each mode scaled to a largest component of +1 (the sign fixed too, so
    # that the basis does not depend on the eigensolver's choice).
    for j in range(n_modes):
        k = np.argmax(np.abs(Tm[:, j]))
        Tm[:, j] /= Tm[k, j]
    T = np.concatenate([Tc, Tm], axis=1)

    def project(a):
        return T.T @ a @ T

    Mr, Kr = project(M), project(K)
    return Reduction(
        T=T,
        M=0.5 * (Mr + Mr.T),
        K=0.5 * (Kr + Kr.T),
        C=project(C),
        G=project(G),
        fixed_frequencies=np.sqrt(np.maximum(lam, 0.0)),
    )
