"""Periodic orbits and their Floquet multipliers (`rubjax.periodic_orbit`).

Known answers: the linear Jeffcott rotor (beta = 1, mu = 0), whose monodromy
is exp(A T) with A's eigenvalues in closed form; the Mathieu equation
(conservative: multipliers on the unit circle in its stable bands, real and
negative in the tongue of b1 < a < a1); the Lorenz system's origin, an
equilibrium with eigenvalues in closed form. Then the switched contact law
against the smooth law as the width shrinks.

Each orbit is solved from a given guess and period, so no warm-up runs are
compiled; one compiled Jacobian serves each model's tests.
"""

from __future__ import annotations

import numpy as np
import pytest

import rubjax as rj
from rubjax._attractors.shooting import (
    ShootingError,
    classify_multipliers,
    periodic_orbit,
)
from rubjax.examples import Lorenz, LorenzParams, Mathieu, MathieuParams

#: RK4 at 400 steps per revolution: the multiplier error is about
#: 4.5^5 / (120 * 400^4) ~ 5e-10 at s = 1.4 (measured 4.7e-10), inside 1e-8
LINEAR_STEPS = 400
S_LIN = 1.4


def _match(got, want) -> float:
    """Largest distance from a multiplier to the nearest expected one, both ways."""
    got, want = np.asarray(got), np.asarray(want)
    d = np.abs(got[:, None] - want[None, :])
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def _jeffcott(c, K, I, zeta_c, T):
    w = float(np.sqrt(K / I))
    zeta = float(zeta_c / (2.0 * I * w))
    lam = -zeta * w + 1j * w * np.sqrt(1.0 - zeta**2)
    return [np.exp(lam * T), np.exp(np.conj(lam) * T)]


@pytest.fixture(scope="module")
def linear():
    p = rj.Params(beta=1.0, mu=0.0, zeta_l=0.05)
    c = p.coefficients(S_LIN)
    T = 2 * np.pi / float(c.Omega)
    out = {}
    for model in ("lateral", "torsional"):
        n = 4 if model == "lateral" else 6
        po = periodic_orbit(
            p,
            S_LIN,
            model=model,
            contact="switched",
            period=1,
            y0=np.zeros(n),
            steps_per_rev=LINEAR_STEPS,
            record=False,
        )
        want = 2 * _jeffcott(c, c.K1, c.M, c.Cl, T)
        if model == "torsional":
            want += _jeffcott(c, c.Kt, c.J, c.Ct, T)
        out[model] = (po, want)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("model", ["lateral", "torsional"])
def test_linear_rotor_multipliers_are_exp_lambda_T(linear, model):
    po, want = linear[model]
    assert bool(po.converged)
    assert _match(po.multipliers(), want) < 1e-8
    assert po.stable and po.stability == "stable"
    # largest modulus first; moduli equal exp(-zeta w T) for the lateral pair
    assert np.all(np.diff(po.moduli) <= 1e-15)


def test_mathieu_multipliers():
    model = Mathieu()
    # a stable band (between a1 and b2 at q = 0.3): conservative, |m| = 1
    po = periodic_orbit(
        MathieuParams(a=2.0, q=0.3),
        model=model,
        period=1,
        y0=np.zeros(2),
        steps_per_rev=200,
        record=False,
    )
    m = po.multipliers()
    assert np.allclose(np.abs(m), 1.0, atol=1e-8)
    assert abs(np.prod(m) - 1.0) < 1e-8  # Liouville: det = 1
    assert po.stability == "neutral" and not po.stable
    # the first tongue of period 2 pi (b1 < a < a1): real negative multipliers
    po = periodic_orbit(
        MathieuParams(a=1.0, q=0.3),
        model=model,
        period=1,
        y0=np.zeros(2),
        steps_per_rev=200,
        record=False,
    )
    m = po.multipliers()
    assert np.all(np.abs(m.imag) < 1e-12) and np.all(m.real < 0)
    assert po.stability == "unstable"


def test_lorenz_origin_multipliers():
    p = LorenzParams(rho=0.5, dt=0.1)
    po = periodic_orbit(
        p, model=Lorenz(), period=1, y0=np.zeros(3), steps_per_rev=160, record=False
    )
    sig, rho, beta = 10.0, 0.5, 8.0 / 3.0
    disc = np.sqrt((sig + 1) ** 2 + 4 * sig * (rho - 1))
    lam = [-beta, (-(sig + 1) + disc) / 2, (-(sig + 1) - disc) / 2]
    assert _match(po.multipliers(), np.exp(np.array(lam) * 0.1)) < 1e-9
    assert po.stable


@pytest.fixture(scope="module")
def switched_orbit():
    p = rj.Params()
    sol = rj.simulate(p, 1.4, model="lateral", n_rev=300, n_keep=24)
    return (
        p,
        sol,
        periodic_orbit(
            p, 1.4, contact="switched", y0=sol, record=False, model="lateral"
        ),
    )


@pytest.mark.slow
def test_orbit_from_a_solution(switched_orbit):
    _, sol, po = switched_orbit
    assert po.period == 1 and bool(po.converged)
    assert np.max(np.abs(po.state[:2] - np.asarray(sol.state[-1, :2]))) < 1e-3 * 6e-6
    assert po.stable and np.max(po.moduli) < 0.9


@pytest.mark.slow
def test_smooth_multipliers_converge_to_switched(switched_orbit):
    """Two implementations of the contact force on the same discrete map: the
    smooth law's steps, like the plain fixed-step map's, straddle the kink (a
    width of 1e-9 m is far below one step's travel), so its limit as the width
    shrinks is the switched law without events, step for step."""
    p, _, sw = switched_orbit
    plain = periodic_orbit(
        p, 1.4, contact="switched", period=1, y0=sw.state, record=False,
        events=False, check_steps=False, model="lateral"
    )  # fmt: skip
    ref = np.sort_complex(plain.multipliers())
    err = []
    for w in (1e-9, 1e-10, 1e-11):
        po = periodic_orbit(
            p, 1.4, contact=rj.Smooth(width=w), period=1, y0=sw.state,
            record=False, check_steps=False, model="lateral"
        )  # fmt: skip
        err.append(np.max(np.abs(np.sort_complex(po.multipliers()) - ref)))
    # measured 1.0e-6, 1.0e-7, 1.0e-8: first order in the width
    assert err[2] < 1e-6
    assert err[0] > 5 * err[1] > 25 * err[2]


def test_classify_and_errors():
    assert classify_multipliers([0.5, -0.2]) == "stable"
    assert classify_multipliers([1.0 + 1e-9]) == "neutral"
    assert classify_multipliers([1.2]) == "unstable"
    with pytest.raises(TypeError):
        periodic_orbit(MathieuParams(), model="lateral")
    with pytest.raises(ShootingError):
        # Lorenz at rho = 28 from a point on the attractor: no short period
        periodic_orbit(
            LorenzParams(), model=Lorenz(), y0=np.array([1.0, 1.0, 20.0]), n_warmup=0
        )


@pytest.mark.slow
def test_analyse_command_prints_one_json_line(capsys):
    import argparse
    import json

    from rubjax.cli import analyse

    parser = argparse.ArgumentParser()
    analyse.register(parser.add_subparsers())
    argv = "analyse --s 1.4 --model lateral --n-rev 300 --n-keep 24 --json"
    args = parser.parse_args(argv.split())
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["period"] == 1 and out["class"] == "period-1"
    assert out["stable"] is True
    # the exponent agrees with the Floquet multipliers: ln|m| / T (1/s)
    T = float(rj.Params().period(1.4))
    expected = np.log(max(out["floquet_moduli"])) / T
    assert abs(out["lyapunov"] - expected) < 0.05 * abs(expected)
    assert len(out["floquet_moduli"]) == 4 and max(out["floquet_moduli"]) < 0.9
