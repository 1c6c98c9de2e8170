"""Independent NumPy/SciPy/Numba baselines for the Edwards-Lees-Friswell rub model.

This module re-implements the rub model of S. Edwards, A. W. Lees and
M. I. Friswell (J. Sound Vib. 225(4), 1999, eqs 1-10) straight from the
project's model spec, without importing ``rubjax`` or JAX. It has two jobs:

* a cross-check for ``rubjax`` in the test suite (same equations, different
  code, different integrators), and
* the "what a user would otherwise write" contenders in the benchmarks:
  :func:`poincare_solve_ivp` (SciPy's adaptive DOP853 with a pure-Python
  right-hand side) and :func:`poincare_numba_rk4` (a fixed-step classic RK4
  loop compiled with Numba).

Conventions
-----------
* SI units throughout; ``alpha`` is given in degrees, as in Table 1.
* Lateral model state ``u = (x, y, vx, vy)`` [m, m, m/s, m/s]; torsional model
  state ``u = (x, y, vx, vy, theta, omega)`` with the twist
  ``theta = phi - Omega t`` [rad] and ``omega = dtheta/dt`` [rad/s], so that
  ``phi_dot = Omega + omega``. Both start from rest (all zeros).
* Contact is the paper's switched (exactly piecewise) bilinear law.
* Poincaré samples are the state at ``t = m T``, ``T = 2 pi / Omega``, for
  ``m = n_rev - n_keep + 1, ..., n_rev``.
* ``Kt = rts G Ip / L``: the torsional length is taken as the whole shaft.

Run ``python -m benchmarks.baselines`` for a side-by-side check and timings.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
from scipy.integrate import solve_ivp

TABLE1 = dict(
    E=210e9,  # Young's modulus [Pa]
    G=79.6e9,  # shear modulus [Pa]
    L=0.8,  # shaft length [m]
    R0=1e-3,  # radial clearance [m]
    d=0.04,  # shaft diameter [m]
    a=0.15,  # disk radius [m]
    h=0.03,  # disk thickness [m]
    me=25e-6,  # unbalance [kg m]
    alpha=0.0,  # unbalance phase [degrees]
    beta=0.04,  # stiffness ratio K1/K2 [-]
    delta=1e-3,  # initial vertical offset [m]
    rho=7800.0,  # density [kg/m^3]
    mu=0.5,  # friction coefficient [-]
    zeta_t=0.01,  # torsional damping ratio [-]
    zeta_l=0.01,  # lateral damping ratio [-]
    rts=1.0,  # relative torsional stiffness [-]
)
"""Table 1 of the paper in SI units (``alpha`` in degrees), plus ``rts``."""

STEPS_PER_FAST_PERIOD = 48
"""Default RK4 steps per period of the fastest linear mode.

The fastest mode is ``max(Omega2, sqrt(Kt/J))``; with Table 1 that is the
in-contact lateral frequency ``Omega2``. Measured against DOP853 at
``rtol=1e-11`` after 500 revolutions (max ``|dy|`` over the last 125 samples,
relative to the spread of ``y``, or ``max |y|`` for period-1), both models:
24 -> 2.4e-4 to 1.2e-3, 48 -> 1.1e-4 to 3.6e-4, 96 -> 1.5e-6 to 6.4e-5 at
s = 1.4, 2.85, 3.85. The kink in the contact force makes RK4 converge
irregularly (about second order, depending on where crossings fall on the
step grid), so these are error levels, not a clean rate.
"""

# Absolute tolerance for solve_ivp, per component. The default atol=1e-6
# exceeds every state component here, and a pure relative test is
# meaningless at the start from rest and at zero crossings. Using
# atol = rtol * scale makes the test "rtol relative to the component's
# typical size". The scales sit at or below the peaks measured over
# s = 1.4-3.85 with Table 1 (|x|, |y| <= 1.6e-5 m, |v| <= 7e-3 m/s,
# |theta| <= 1.2e-4 rad, |omega| <= 4e-2 rad/s), so no component is held to
# a looser standard than the displacements.
STATE_SCALES = np.array([1e-6, 1e-6, 1e-3, 1e-3, 1e-5, 1e-2])
"""Typical magnitude of each state component [m, m, m/s, m/s, rad, rad/s]."""

_MODELS = ("lateral", "torsional")

# Order in which the scalar constants are passed to the field function.
_CONST_NAMES = (
    "M",
    "J",
    "Cl",
    "Ct",
    "Kt",
    "K1",
    "K2",
    "R0",
    "delta",
    "mu",
    "a",
    "me",
    "alpha_rad",
    "Omega",
)


def derived(p: dict) -> dict:
    """Derived physical constants from Table 1-style parameters.

    Parameters
    ----------
    p : dict
        Parameters with the keys of :data:`TABLE1`, SI units.

    Returns
    -------
    dict
        ``M`` disk mass [kg], ``I`` shaft second moment [m^4], ``K1`` rotor
        stiffness [N/m], ``K2`` combined stiffness [N/m], ``J`` disk polar
        inertia [kg m^2], ``Ip`` shaft polar moment [m^4], ``Kt`` torsional
        stiffness [N m/rad], ``Cl`` lateral damping [N s/m], ``Ct`` torsional
        damping [N m s/rad], ``Omega2`` in-contact natural frequency [rad/s],
        ``Omega_y`` frequency ratio of eq 15 [-].
    """
    M = p["rho"] * math.pi * p["a"] ** 2 * p["h"]
    I = math.pi * p["d"] ** 4 / 64
    K1 = 48 * p["E"] * I / p["L"] ** 3  # simply supported, central disk
    K2 = K1 / p["beta"]
    J = M * p["a"] ** 2 / 2
    Ip = math.pi * p["d"] ** 4 / 32
    Kt = p["rts"] * p["G"] * Ip / p["L"]  # torsional length = whole shaft
    return dict(
        M=M,
        I=I,
        K1=K1,
        K2=K2,
        J=J,
        Ip=Ip,
        Kt=Kt,
        Cl=2 * p["zeta_l"] * math.sqrt(K2 * M),  # eq 13: uses K2
        Ct=2 * p["zeta_t"] * math.sqrt(Kt * J),  # eq 12
        Omega2=math.sqrt(K2 / M),  # eq 14
        Omega_y=2 / (1 + p["beta"] ** -0.5),  # eq 15
    )


def omega(p: dict, s: float) -> float:
    """Running speed of eq 16, ``Omega = s Omega2 Omega_y`` [rad/s].

    Parameters
    ----------
    p : dict
        Parameters with the keys of :data:`TABLE1`.
    s : float
        Speed ratio [-].

    Returns
    -------
    float
        Shaft speed [rad/s].
    """
    dv = derived(p)
    return s * dv["Omega2"] * dv["Omega_y"]


def constants(s: float, params: dict | None = None) -> dict:
    """All constants the right-hand side needs at speed ratio ``s``.

    Parameters
    ----------
    s : float
        Speed ratio [-].
    params : dict, optional
        Overrides of :data:`TABLE1` (only the keys that differ are needed).

    Returns
    -------
    dict
        The parameters, :func:`derived` quantities, ``alpha_rad`` [rad],
        ``Omega`` [rad/s] and the forcing period ``T`` [s].
    """
    p = {**TABLE1, **(params or {})}
    c = {**p, **derived(p)}
    c["alpha_rad"] = math.radians(p["alpha"])
    c["Omega"] = omega(p, s)
    c["T"] = 2 * math.pi / c["Omega"]
    return c


def _field(
    tau, x, y, vx, vy, theta, om, torsional,
    M, J, Cl, Ct, Kt, K1, K2, R0, delta, mu, a, me, alpha, Omega,
):  # fmt: skip
    """Time derivative of the torsional-form state, on plain floats.

    Written on scalars so that the very same source runs as Python (for
    :func:`rhs`) and is compiled by Numba (for the RK4 kernel). ``tau`` may be
    the absolute time or the time within the current revolution: the field
    is ``T``-periodic. With ``torsional`` false, ``phi = Omega tau`` exactly
    and the last two derivatives are zero.

    Returns
    -------
    tuple of 6 floats
        ``(dx, dy, dvx, dvy, dtheta, domega)`` in SI units.
    """
    # Contact, eqs 4-10, in the paper's switched form.
    dy_ = y - delta
    r = math.sqrt(dy_ * dy_ + x * x)
    if r < R0:
        Fr = K1 * r
    else:
        Fr = K1 * R0 + K2 * (r - R0)
    Ft = mu * (Fr - K1 * r)
    if r > 0.0:
        cx = x / r
        cy = dy_ / r
    else:
        # r = 0 only inside the clearance (R0 > 0), where Fr = K1 r and
        # Ft = 0, so the direction terms vanish in the limit.
        cx = 0.0
        cy = 0.0
    Fx = Fr * cx + Ft * cy
    if delta <= R0:
        Fy = Fr * cy + delta * K1 - Ft * cx
    else:
        Fy = Fr * cy + R0 * K1 + (delta - R0) * K2 - Ft * cx

    # Shaft rotation: eq 3 gives phi_dd without any lateral acceleration, so
    # it is computed first and substituted into eqs 1-2.
    if torsional:
        phi = Omega * tau + theta
        phid = Omega + om
        phidd = (-Ct * om - Kt * theta - a * Ft) / J
    else:
        phi = Omega * tau
        phid = Omega
        phidd = 0.0
    cp = math.cos(phi - alpha)
    sp = math.sin(phi - alpha)
    ax = (me * phid * phid * cp - me * phidd * sp - Fx - Cl * vx) / M
    ay = (me * phid * phid * sp - me * phidd * cp - Fy - Cl * vy) / M
    if torsional:
        return vx, vy, ax, ay, om, phidd
    return vx, vy, ax, ay, 0.0, 0.0


_field_nb = numba.njit(fastmath=False, cache=False)(_field)


def _check_model(model: str) -> bool:
    """Validate ``model`` and return whether it is the torsional one."""
    if model not in _MODELS:
        raise ValueError(f"model must be one of {_MODELS}, got {model!r}")
    return model == "torsional"


def _sample_revs(n_rev: int, n_keep: int) -> np.ndarray:
    """Revolution numbers ``m`` whose end states are kept, shape (n_keep,)."""
    if not 1 <= n_keep <= n_rev:
        raise ValueError(f"need 1 <= n_keep <= n_rev, got {n_keep=}, {n_rev=}")
    return np.arange(n_rev - n_keep + 1, n_rev + 1)


def rhs(t: float, u, c: dict, model: str = "torsional") -> np.ndarray:
    """Right-hand side ``du/dt`` of the lateral or torsional model.

    Parameters
    ----------
    t : float
        Time [s].
    u : array_like, shape (4,) or (6,)
        State ``(x, y, vx, vy)`` for ``model="lateral"``, or
        ``(x, y, vx, vy, theta, omega)`` for ``model="torsional"`` [SI].
    c : dict
        Constants from :func:`constants`.
    model : {"torsional", "lateral"}
        Which model to evaluate.

    Returns
    -------
    numpy.ndarray, shape (4,) or (6,)
        Time derivative of ``u`` [SI].
    """
    torsional = _check_model(model)
    x, y, vx, vy = float(u[0]), float(u[1]), float(u[2]), float(u[3])
    theta, om = (float(u[4]), float(u[5])) if torsional else (0.0, 0.0)
    du = _field(t, x, y, vx, vy, theta, om, torsional, *(c[k] for k in _CONST_NAMES))
    return np.array(du if torsional else du[:4])


def poincare_solve_ivp(
    s: float,
    model: str = "torsional",
    params: dict | None = None,
    n_rev: int = 500,
    n_keep: int = 125,
    rtol: float = 1e-10,
    atol=None,
    method: str = "DOP853",
) -> np.ndarray:
    """Once-per-revolution samples from SciPy's adaptive ``solve_ivp``.

    Integrates from rest over ``n_rev`` revolutions in one call and reads the
    samples from the method's dense output via ``t_eval``.

    Parameters
    ----------
    s : float
        Speed ratio [-].
    model : {"torsional", "lateral"}
        Which model to integrate.
    params : dict, optional
        Overrides of :data:`TABLE1`.
    n_rev : int
        Revolutions integrated.
    n_keep : int
        Trailing revolutions sampled.
    rtol : float
        Relative tolerance.
    atol : float or array_like, optional
        Absolute tolerance; default ``rtol * STATE_SCALES`` (per component).
    method : str
        ``solve_ivp`` method.

    Returns
    -------
    numpy.ndarray, shape (n_keep, 4) or (n_keep, 6)
        State at ``t = m T`` for ``m = n_rev - n_keep + 1, ..., n_rev`` [SI].
    """
    torsional = _check_model(model)
    n_state = 6 if torsional else 4
    c = constants(s, params)
    t_eval = _sample_revs(n_rev, n_keep) * c["T"]
    if atol is None:
        atol = rtol * STATE_SCALES[:n_state]
    sol = solve_ivp(
        rhs,
        (0.0, t_eval[-1]),
        np.zeros(n_state),
        method=method,
        t_eval=t_eval,
        args=(c, model),
        rtol=rtol,
        atol=atol,
    )
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed at s={s}: {sol.message}")
    return sol.y.T


def default_steps_per_rev(s: float, params: dict | None = None) -> int:
    """RK4 steps per revolution: ``ceil(STEPS_PER_FAST_PERIOD T / T_fast)``.

    Parameters
    ----------
    s : float
        Speed ratio [-].
    params : dict, optional
        Overrides of :data:`TABLE1`.

    Returns
    -------
    int
        Steps per revolution, with ``T_fast = 2 pi / max(Omega2, sqrt(Kt/J))``.
    """
    c = constants(s, params)
    w_fast = max(c["Omega2"], math.sqrt(c["Kt"] / c["J"]))
    return math.ceil(STEPS_PER_FAST_PERIOD * c["T"] * w_fast / (2 * math.pi))


@numba.njit(fastmath=False, cache=False)
def _rk4_kernel(cst, torsional, n_rev, n_keep, steps_per_rev, out):
    """Fixed-step RK4 from rest, writing end-of-revolution states to ``out``.

    ``cst`` is the tuple of constants in ``_CONST_NAMES`` order; ``out`` has
    shape (n_keep, 6). The state is kept in scalars so the loop allocates
    nothing; for the lateral model ``theta`` and ``omega`` stay exactly 0.
    Time restarts at 0 every revolution (``tau = k h``): the field is
    T-periodic, and this keeps the phase exact instead of accumulating
    rounding in ``t``.
    """
    T = 2.0 * math.pi / cst[13]
    h = T / steps_per_rev
    h2 = 0.5 * h
    x = y = vx = vy = th = om = 0.0
    first_kept = n_rev - n_keep
    for rev in range(n_rev):
        for k in range(steps_per_rev):
            tau = k * h
            k1 = _field_nb(tau, x, y, vx, vy, th, om, torsional, *cst)
            k2 = _field_nb(
                tau + h2,
                x + h2 * k1[0],
                y + h2 * k1[1],
                vx + h2 * k1[2],
                vy + h2 * k1[3],
                th + h2 * k1[4],
                om + h2 * k1[5],
                torsional,
                *cst,
            )
            k3 = _field_nb(
                tau + h2,
                x + h2 * k2[0],
                y + h2 * k2[1],
                vx + h2 * k2[2],
                vy + h2 * k2[3],
                th + h2 * k2[4],
                om + h2 * k2[5],
                torsional,
                *cst,
            )
            k4 = _field_nb(
                tau + h,
                x + h * k3[0],
                y + h * k3[1],
                vx + h * k3[2],
                vy + h * k3[3],
                th + h * k3[4],
                om + h * k3[5],
                torsional,
                *cst,
            )
            w = h / 6.0
            x += w * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
            y += w * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
            vx += w * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
            vy += w * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
            th += w * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
            om += w * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
        if rev >= first_kept:
            i = rev - first_kept
            out[i, 0] = x
            out[i, 1] = y
            out[i, 2] = vx
            out[i, 3] = vy
            out[i, 4] = th
            out[i, 5] = om


def poincare_numba_rk4(
    s: float,
    model: str = "torsional",
    params: dict | None = None,
    n_rev: int = 500,
    n_keep: int = 125,
    steps_per_rev: int | None = None,
) -> np.ndarray:
    """Once-per-revolution samples from a Numba-compiled fixed-step RK4.

    An integer number of steps per revolution puts every sample exactly on a
    step boundary, so no interpolation is involved.

    Parameters
    ----------
    s : float
        Speed ratio [-].
    model : {"torsional", "lateral"}
        Which model to integrate.
    params : dict, optional
        Overrides of :data:`TABLE1`.
    n_rev : int
        Revolutions integrated.
    n_keep : int
        Trailing revolutions sampled.
    steps_per_rev : int, optional
        RK4 steps per revolution; default :func:`default_steps_per_rev`.

    Returns
    -------
    numpy.ndarray, shape (n_keep, 4) or (n_keep, 6)
        State at ``t = m T`` for ``m = n_rev - n_keep + 1, ..., n_rev`` [SI].
    """
    torsional = _check_model(model)
    _sample_revs(n_rev, n_keep)
    c = constants(s, params)
    if steps_per_rev is None:
        steps_per_rev = default_steps_per_rev(s, params)
    cst = tuple(float(c[k]) for k in _CONST_NAMES)
    out = np.empty((n_keep, 6))
    _rk4_kernel(cst, torsional, n_rev, n_keep, int(steps_per_rev), out)
    return out if torsional else out[:, :4]


def poincare_numba_rk4_grid(
    s_values,
    model: str = "torsional",
    params: dict | None = None,
    n_rev: int = 500,
    n_keep: int = 125,
    steps_per_rev: int | None = None,
    n_steps=None,
) -> np.ndarray:
    """:func:`poincare_numba_rk4` over many speeds, serially, each from rest.

    One thread, one speed after the other: the plain loop a user would write
    around a compiled single-run kernel.

    Parameters
    ----------
    s_values : array_like, shape (n,)
        Speed ratios [-].
    model, params, n_rev, n_keep
        As in :func:`poincare_numba_rk4`.
    steps_per_rev : int, optional
        Fixed steps per revolution for every speed; default picks
        :func:`default_steps_per_rev` per speed (so the step stays a fixed
        fraction of the fast period, and low speeds take more steps).
    n_steps : array_like of int, shape (n,), optional
        Steps per revolution for each speed, e.g. another implementation's
        step counts so that both do exactly the same arithmetic work.
        Exclusive with ``steps_per_rev``.

    Returns
    -------
    numpy.ndarray, shape (n, n_keep, 4) or (n, n_keep, 6)
        Poincaré samples per speed [SI].
    """
    s_arr = np.asarray(s_values, dtype=float).reshape(-1)
    if n_steps is None:
        counts = [steps_per_rev] * len(s_arr)
    else:
        if steps_per_rev is not None:
            raise ValueError("give steps_per_rev or n_steps, not both")
        counts = [int(n) for n in np.asarray(n_steps).reshape(-1)]
        if len(counts) != len(s_arr):
            raise ValueError(
                f"n_steps has {len(counts)} entries for {len(s_arr)} speeds"
            )
        if min(counts, default=1) < 1:
            raise ValueError("every entry of n_steps must be at least 1")
    return np.stack(
        [
            poincare_numba_rk4(s, model, params, n_rev, n_keep, n)
            for s, n in zip(s_arr, counts, strict=True)
        ]
    )


def _distinct(values: np.ndarray, rel: float = 1e-3) -> np.ndarray:
    """Sorted values, merging neighbours closer than ``rel`` times the scale.

    The scale is ``max(ptp(values), max|values|)``, as in the error measure.
    """
    v = np.sort(values)
    tol = rel * max(np.ptp(v), np.max(np.abs(v)))
    keep = np.concatenate([[True], np.diff(v) > tol])
    return v[keep]


def _main() -> None:
    """Compare the two contenders at s = 2.85 and 1.4 and time them."""
    t0 = time.perf_counter()
    poincare_numba_rk4(1.0, "torsional", n_rev=1, n_keep=1, steps_per_rev=1)
    print(f"numba compile (first call): {time.perf_counter() - t0:.2f} s")
    for s in (2.85, 1.4):
        for model in _MODELS:
            t0 = time.perf_counter()
            ref = poincare_solve_ivp(s, model)
            t_ivp = time.perf_counter() - t0
            t0 = time.perf_counter()
            rk = poincare_numba_rk4(s, model)
            t_rk = time.perf_counter() - t0
            y_ref, y_rk = ref[:, 1], rk[:, 1]
            scale = max(np.ptp(y_ref), np.max(np.abs(y_ref)))
            err = np.max(np.abs(y_rk - y_ref)) / scale
            print(f"\ns = {s}, {model}:")
            print(f"  solve_ivp DOP853 y distinct [m]: {_distinct(y_ref)}")
            print(f"  numba RK4        y distinct [m]: {_distinct(y_rk)}")
            print(f"  max |dy| / scale = {err:.2e}   (scale {scale:.3e} m)")
            print(
                f"  wall: solve_ivp {t_ivp:.2f} s, numba RK4 {t_rk * 1e3:.2f} ms"
                f" ({default_steps_per_rev(s)} steps/rev)"
            )


if __name__ == "__main__":
    _main()
