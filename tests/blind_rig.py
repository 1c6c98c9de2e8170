"""A blind rig recording: the torsional rotor integrated without rubjax.

The identification tests' own rig (tests/rig_recording.py) is made by
rubjax, with the smooth contact law the fit once used, so a fit to it never
meets a contact law or an integrator other than its own. This recording is
made the way an independent rig (or another group's code) would make it:
the torsional model of Edwards, Lees & Friswell written out again from
/work/shared/spec.md ("Equations", as printed) in plain Python and NumPy,
integrated by SciPy's DOP853 under tight step-size control, with the exact
switched contact law: each piece of the motion on one side of the contact
surface r = R0 is integrated on its own, its end located by the integrator's
event finder (a root of r - R0 on its dense output), and the next piece
starts there on the other side. Nothing of rubjax's vector field, contact
law or integrators is used; rubjax only writes the file
(`rubjax._identify.Recording`, `save_recording`).

The truth differs from Table 1 in five parameters (mu, beta, zeta_l, me and
alpha; `TRUTH`); six dwells at 78-212 Hz are of periods 1, 1, 1, 1, 4 and
2 revolutions, every one in contact; probes at 45 and 135 degrees, a
keyphasor mark at 100 degrees, 20 003.7 Hz sampling (incommensurate with
every speed) and 2 % noise (of each probe's RMS in its dwell, independent
per sample). Each dwell starts from rest and is recorded after
`WARMUP_REVOLUTIONS`.

Making it takes about 13 s of CPU (some 4 000 contact events, each
piece a call of `solve_ivp`), so tests/test_identify_blind.py makes it
afresh, once per module. Run as a script to write it:

    .venv/bin/python tests/blind_rig.py rig.npz      # or rig.csv
"""

from __future__ import annotations

import math
import sys

import numpy as np
from scipy.integrate import solve_ivp

#: Table 1 (spec.md): E, G, L, R0, d, a, h, rho, delta, zeta_t, rts; Kt on the
#: whole shaft's length (Lt = L, the default of rubjax's `kt_length`)
TABLE1 = dict(
    E=210e9,
    G=79.6e9,
    L=0.8,
    R0=1e-3,
    d=0.04,
    a=0.15,
    h=0.03,
    rho=7800.0,
    delta=1e-3,
    zeta_t=0.01,
    rts=1.0,
    me=25e-6,
    alpha=0.0,
    beta=0.04,
    mu=0.5,
    zeta_l=0.01,
)

#: the truth: Table 1 but for these five (alpha in degrees from x)
TRUTH = dict(TABLE1, mu=0.35, beta=0.045, zeta_l=0.015, me=30e-6, alpha=40.0)

#: the dwells' speeds, Hz; periods 1, 1, 1, 1, 4, 2 at the truth
SPEEDS_HZ = (78.0, 93.0, 108.0, 123.0, 169.0, 212.0)
PERIODS = (1, 1, 1, 1, 4, 2)

MARK_DEG = 100.0
PROBE_ANGLES_DEG = (45.0, 135.0)
SAMPLE_RATE_HZ = 20_003.7
NOISE = 0.02
REVOLUTIONS = 24
WARMUP_REVOLUTIONS = 300
SEED = 11
#: the integrator's relative tolerance (atol: this times each state's scale)
RTOL = 1e-11
#: the recorder's pause between dwells, s
DWELL_GAP_S = 0.5

#: what the fit should find: alpha is measured from the keyphasor mark
EXPECTED = {
    "mu": TRUTH["mu"],
    "beta": TRUTH["beta"],
    "zeta_l": TRUTH["zeta_l"],
    "me": TRUTH["me"],
    "alpha": TRUTH["alpha"] - MARK_DEG,
}


# ---------------------------------------------------------------------------
# the model, from spec.md


def constants(p: dict, hz: float) -> dict:
    """The equations' constants (spec.md, "Derived quantities"), SI units."""
    M = p["rho"] * math.pi * p["a"] ** 2 * p["h"]
    K1 = 48.0 * p["E"] * (math.pi * p["d"] ** 4 / 64.0) / p["L"] ** 3
    K2 = K1 / p["beta"]
    J = 0.5 * M * p["a"] ** 2
    Kt = p["rts"] * p["G"] * (math.pi * p["d"] ** 4 / 32.0) / p["L"]
    return dict(
        M=M,
        J=J,
        K1=K1,
        K2=K2,
        Kt=Kt,
        Cl=2.0 * p["zeta_l"] * math.sqrt(K2 * M),
        Ct=2.0 * p["zeta_t"] * math.sqrt(Kt * J),
        me=p["me"],
        alpha=math.radians(p["alpha"]),
        R0=p["R0"],
        delta=p["delta"],
        a=p["a"],
        mu=p["mu"],
        Omega=2.0 * math.pi * hz,
    )


def speed_ratio(p: dict, hz: float) -> float:
    """s = Omega / (Omega2 Omega_y) (spec.md, eqs 14-16)."""
    c = constants(p, hz)
    omega2 = math.sqrt(c["K2"] / c["M"])
    omega_y = 2.0 / (1.0 + p["beta"] ** -0.5)
    return c["Omega"] / (omega2 * omega_y)


def field(c: dict, touching: bool):
    """du/dt of eqs 1-10 as printed, on one side of r = R0 (the state
    (x, y, vx, vy, theta, theta_dot), theta = phi - Omega t; x, y from the
    rest position, the stator centre at (0, delta)).

    `touching` picks the radial force law, used on both sides of the surface
    (the integrator never sees the kink): Fr = K1 R0 + K2 (r - R0) if
    touching, else K1 r.
    """
    if c["delta"] > c["R0"]:
        raise ValueError("delta > R0 takes eq 10's constant, not written out here")
    M, J, K1, K2, Kt = c["M"], c["J"], c["K1"], c["K2"], c["Kt"]
    Cl, Ct, me, alpha = c["Cl"], c["Ct"], c["me"], c["alpha"]
    R0, delta, a, mu, Omega = c["R0"], c["delta"], c["a"], c["mu"], c["Omega"]
    sin, cos, hypot = math.sin, math.cos, math.hypot

    def rhs(t, u):
        x, y, vx, vy, th, thd = u.tolist()
        r = hypot(x, y - delta)
        Fr = K1 * R0 + K2 * (r - R0) if touching else K1 * r
        Ft = mu * (Fr - K1 * r)
        # delta = R0: eq 9's constant is delta K1
        Fx = Fr * x / r + Ft * (y - delta) / r
        Fy = Fr * (y - delta) / r + delta * K1 - Ft * x / r
        phi_dd = (-Ct * thd - Kt * th - a * Ft) / J
        phi_d = Omega + thd
        psi = Omega * t + th - alpha
        ax = (me * phi_d**2 * cos(psi) - me * phi_dd * sin(psi) - Fx - Cl * vx) / M
        ay = (me * phi_d**2 * sin(psi) - me * phi_dd * cos(psi) - Fy - Cl * vy) / M
        return np.array((vx, vy, ax, ay, thd, phi_dd))

    return rhs


def gap(c: dict):
    """r - R0, the switching function (m)."""
    delta, R0 = c["delta"], c["R0"]

    def g(t, u):
        return math.hypot(u[0], u[1] - delta) - R0

    return g


def integrate(c: dict, t_end: float, ts=None, y0=None, rtol: float = RTOL):
    """The state from `y0` (rest) at t = 0 to `t_end`, exact switched law.

    Args:
        c: `constants`.
        t_end: the end, s.
        ts: times at which to return the state, increasing, in (0, t_end];
            None for none.
        y0: the state at t = 0 (default rest).
        rtol: DOP853's relative tolerance; atol is rtol times each
            component's scale (1 um, its velocity at Omega2, the twist over
            the disk radius).

    Returns:
        `(final state (6,), states at ts (len(ts), 6), number of switches)`.
    """
    w2 = math.sqrt(c["K2"] / c["M"])
    scale = 1e-6 * np.array([1.0, 1.0, w2, w2, 1.0 / c["a"], w2 / c["a"]])
    g = gap(c)
    u = np.zeros(6) if y0 is None else np.asarray(y0, dtype=float)
    ts = np.zeros(0) if ts is None else np.asarray(ts, dtype=float)
    out = np.empty((ts.size, 6))
    t, done, switches = 0.0, 0, 0
    touching = g(0.0, u) > 0.0
    fields = {side: field(c, side) for side in (False, True)}
    dt0 = 2 * math.pi / c["Omega"] / 200
    while t < t_end:
        # Leave the touching side downwards, the free side upwards; a piece
        # starting on the surface is not stopped by its own start.
        g.terminal, g.direction = True, (-1.0 if touching else 1.0)
        wanted = ts[done:]
        sol = solve_ivp(
            fields[touching],
            (t, t_end),
            u,
            method="DOP853",
            rtol=rtol,
            atol=rtol * scale,
            events=g,
            dense_output=True,
            first_step=dt0,
        )
        if sol.status < 0:
            raise RuntimeError(sol.message)
        t_stop = sol.t_events[0][0] if sol.status == 1 else t_end
        n = int(np.searchsorted(wanted, t_stop, side="right"))
        if n:
            out[done : done + n] = sol.sol(wanted[:n]).T
            done += n
        if sol.status == 1:
            u = sol.y_events[0][0]
            touching = not touching
            switches += 1
        else:
            u = sol.y[:, -1]
        t = t_stop
    return u, out, switches


# ---------------------------------------------------------------------------
# the rig


def _pulses(omega: float, t0: float, t1: float, mark: float) -> np.ndarray:
    """Times in [t0, t1] at which the drive angle omega t passes `mark` (rad)."""
    first = math.ceil((omega * t0 - mark) / (2 * math.pi))
    last = math.floor((omega * t1 - mark) / (2 * math.pi))
    return (mark + 2 * math.pi * np.arange(first, last + 1)) / omega


def dwell(p: dict, hz: float, start: float, revolutions: int, warmup: int):
    """One dwell's sample times (from t = 0 at rest) and (x, y) at them, m.

    The recording starts at `warmup` + `start` revolutions (`start` in [0, 1))
    and lasts `revolutions` + 1 revolutions.
    """
    t0 = (warmup + start) / hz
    n = math.ceil((revolutions + 1) * SAMPLE_RATE_HZ / hz)
    ts = t0 + np.arange(n) / SAMPLE_RATE_HZ
    _, states, _ = integrate(constants(p, hz), ts[-1], ts)
    return ts, states[:, :2]


def blind_recording(
    p: dict = TRUTH,
    speeds_hz=SPEEDS_HZ,
    *,
    revolutions: int = REVOLUTIONS,
    warmup: int = WARMUP_REVOLUTIONS,
    noise: float = NOISE,
    seed: int = SEED,
    log=None,
):
    """The recording of `p` at `speeds_hz` under the rig settings above.

    Returns a `rubjax._identify.Recording` (dwell d is segment d; the clock
    pauses `DWELL_GAP_S` between dwells).
    """
    from rubjax._identify import Recording

    rng = np.random.default_rng(seed)
    starts = rng.uniform(0.0, 1.0, len(speeds_hz))
    a = np.deg2rad(np.asarray(PROBE_ANGLES_DEG))
    axes = np.stack([np.cos(a), np.sin(a)])
    columns, offset = [], 0.0
    for d, hz in enumerate(speeds_hz):
        t, xy = dwell(p, hz, starts[d], revolutions, warmup)
        probes = xy @ axes  # probe i reads x cos a_i + y sin a_i
        rms = np.sqrt(np.mean(probes**2, axis=0))
        probes = probes + noise * rms * rng.standard_normal(probes.shape)
        pulses = _pulses(2 * math.pi * hz, t[0], t[-1], math.radians(MARK_DEG))
        shift = offset - t[0]
        columns.append((t + shift, probes, pulses + shift, np.full(t.size, d)))
        offset = t[-1] + shift + DWELL_GAP_S
        if log:
            log(f"dwell {d}: {hz} Hz, {t.size} samples")
    time_s, probes, pulses, segment = (
        np.concatenate([col[i] for col in columns]) for i in range(4)
    )
    return Recording(
        time_s=time_s,
        probe_a_m=probes[:, 0],
        probe_b_m=probes[:, 1],
        probe_angles_deg=np.asarray(PROBE_ANGLES_DEG, dtype=float),
        keyphasor_s=pulses,
        segment=segment,
    )


def truth_params():
    """`TRUTH` as rubjax `Params` (for the fit's comparisons only)."""
    import rubjax as rj

    names = ("mu", "beta", "zeta_l", "me", "alpha")
    return rj.Params(**{n: TRUTH[n] for n in names})


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not argv[0].endswith((".npz", ".csv")):
        print("usage: python tests/blind_rig.py OUT.npz|OUT.csv", file=sys.stderr)
        return 2
    from rubjax._identify import save_recording

    def log(line):
        print(line, file=sys.stderr, flush=True)

    save_recording(argv[0], blind_recording(log=log))
    log(f"wrote {argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
