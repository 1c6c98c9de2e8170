"""The mode-count study of docs/fe_rotor.md: its two tables.

Run from the repository root:

    .venv/bin/python docs/fe_rotor_study.py

It prints (1) the linear unbalance response of the test beam rotor at its
rub and disc nodes against the full 36-dof frequency-domain solution, for
0 to 16 modes and all of them, with and without the bearings' static shapes,
and (2) a rubbing period-1 orbit's Poincaré point and dominant Floquet
multipliers for 2 to 10 modes. The beam rotor is the one of
tests/test_fe_rotor.py. Part (1) takes seconds, part (2) about five minutes
on a two-core machine.
"""

from __future__ import annotations

import time

import numpy as np

import rubjax as rj
from rubjax._rotor import DEFAULT_MODES, RubParams
from rubjax._rotor.example import BEARINGS, DISC, RUB_NODE, example_rotor, full_response

NODES = [4 * RUB_NODE, 4 * RUB_NODE + 1, 4 * DISC[0], 4 * DISC[0] + 1]


def model(n_modes, bearing_nodes=BEARINGS):
    return example_rotor(n_modes, bearing_nodes)


def linear_error(m, s):
    """Largest error of the reduced linear response at the rub and disc
    nodes, relative to the largest full response there."""
    w = s * m.omega_ref
    X = full_response(s, m.omega_ref)
    u = np.asarray(m.linear_state(RubParams(), s))
    T, nz = np.asarray(m.T), m.n_coord
    Q = T @ u[:nz] - 1j * (T @ u[nz:]) / w
    return np.max(np.abs(Q[NODES] - X[NODES])) / np.max(np.abs(X[NODES]))


def main():
    speeds = (0.8, 1.7, 3.0)
    print("(1) linear response at the rub and disc nodes vs the full system")
    print("modes  coords  " + "  ".join(f"s={s:<7}" for s in speeds) + "  (bearings)")
    for bearings in (BEARINGS, ()):
        for n_modes in (0, 2, 4, 6, 8, 12, 16, None):
            m = model(n_modes, bearings)
            errs = "  ".join(f"{linear_error(m, s):9.1e}" for s in speeds)
            label = "all" if n_modes is None else n_modes
            print(f"{label!s:>5}  {m.n_coord:6d}  {errs}  {bearings}")
    print("(2) rubbing period-1 orbit, s = 0.8, 16 steps per fastest period")
    params = RubParams(clearance=10e-6, contact_stiffness=1e7, mu=0.05, delta=4e-6)
    s = 0.8
    for n_modes in (2, 4, DEFAULT_MODES, 8, 10):
        m = model(n_modes)
        t0 = time.perf_counter()
        orbit = rj.periodic_orbit(
            params,
            s,
            model=m,
            y0=m.linear_state(params, s),
            period=1,
            steps_per_period=16,
            record=False,
            check_steps=n_modes == DEFAULT_MODES,
        )
        mult = np.asarray(orbit.multipliers())
        mult = mult[np.argsort(-np.abs(mult), kind="stable")][:4:2]
        check = orbit.step_check.change if orbit.step_check else float("nan")
        print(
            f"modes {n_modes:2d}  coords {m.n_coord:2d}  steps/rev "
            f"{orbit.steps_per_rev:5d}  rub (x, y) "
            f"{np.asarray(orbit.state[:2]) * 1e6} um  multipliers {mult}  "
            f"step check {check:.1e}  ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
