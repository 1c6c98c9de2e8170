"""Bifurcation sensitivities (`rubjax._attractors.sensitivity`) against
independent answers.

* The torsional period-2 branch's period doubling near s = 2.591 (Table 1):
  the implicit-function sensitivities to beta, me and zeta_l against central
  finite differences of the doubling re-continued (`rubjax.continuation`, its
  own locator) at theta (1 +- h), for two h that agree (truncation
  negligible), the locating error (the continuation's place of the doubling
  against Newton's on the augmented system) shown far below the shifts; mu's
  small and negative. The batched re-location at the same parameters against
  the same continuations.
* A grazing of the linear Jeffcott orbit (lateral model, the stator offset
  delta = R0 - 3 um so that the free orbit is a circle about the origin):
  the orbit first touches where |Z(s)| + delta = R0, Z the closed-form
  unbalance response, so every parameter's sensitivity is -G_theta / G_s of
  G = |Z| + delta - R0; and against finite differences of re-continued
  grazings, as for the doubling.
* The step check and the errors (cheap, on a constructed branch result).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rubjax as rj
from rubjax import _io
from rubjax._attractors import (
    BifurcationSensitivity,
    bifurcation_sensitivity,
    locate_bifurcation,
)
from rubjax._attractors.sensitivity import _eigen, sensitivity_at
from rubjax._methods import FixedStep
from tests.sensitivity_cases import branch_at

#: the half-width of the windows the finite differences re-continue in
PD_WINDOW = 0.003


# -- cheap: the choice of the bifurcation and the errors ---------------------


def _fake_branches(types, values, model="torsional"):
    """A branch result with bifurcations of `types` at `values` (no points)."""
    mdl = rj.make_model("torsional")
    meta = _io.metadata(
        rj.Params(),
        model=mdl,
        method=FixedStep(),
        protocol={"param": "s", "steps_per_rev": 56, "s": 1.0, "period": 2},
    )
    meta["model"] = model
    m, ns = len(types), 6
    return rj.BranchResult(
        param="s",
        values=np.zeros(0),
        state=np.zeros((0, ns)),
        points=np.zeros((0, 2, ns)),
        multipliers=np.zeros((0, ns), complex),
        stability=np.zeros(0, np.int64),
        branch=np.zeros(0, np.int64),
        period=np.zeros(0, np.int64),
        bif_param=np.asarray(values, float),
        bif_type=np.asarray(types, dtype="U16"),
        bif_branch=np.zeros(m, np.int64),
        bif_state=np.zeros((m, ns)),
        bif_multiplier=np.full(m, -1.0 + 0j),
        state_names=tuple(mdl.state_names),
        meta=meta,
    )


def test_no_bifurcation_of_the_type_names_those_present():
    res = _fake_branches(["period-doubling", "grazing"], [2.591, 2.5979])
    with pytest.raises(ValueError, match="no located fold") as err:
        bifurcation_sensitivity(res, type="fold", near=2.59)
    assert "period-doubling at s = 2.591" in str(err.value)
    assert "grazing at s = 2.5979" in str(err.value)
    with pytest.raises(ValueError, match="'type' must be one of"):
        bifurcation_sensitivity(res, type="flip", near=2.59)


def test_a_model_the_meta_cannot_give_back_is_refused():
    res = _fake_branches(["period-doubling"], [2.591], model="mathieu")
    with pytest.raises(ValueError, match="pass model="):
        bifurcation_sensitivity(res, type="period-doubling", near=2.591)


def test_names_are_checked():
    res = _fake_branches(["period-doubling"], [2.591])
    with pytest.raises(ValueError, match="not one of"):
        bifurcation_sensitivity(res, type="period-doubling", near=2.591, names="Mu")
    with pytest.raises(ValueError, match="the branch's parameter"):
        bifurcation_sensitivity(res, type="period-doubling", near=2.591, names="s")


# -- the torsional period-2 doubling --------------------------------------------


@pytest.fixture(scope="module")
def pd_file(tmp_path_factory):
    """The period-2 branch through the doubling, as `rubjax branches` saves it
    (the branch of the CLI's tests, made once per process)."""
    return branch_at().save(tmp_path_factory.mktemp("sensitivity") / "branches.npz")


@pytest.fixture(scope="module")
def pd_sens(pd_file):
    return bifurcation_sensitivity(pd_file, type="period-doubling", near=2.591)


def _doubling_at(params, sens):
    """The period doubling re-continued at `params` (the continuation's own
    locator, the same steps), in a window around `sens`'s."""
    res = rj.continuation(
        params,
        "s",
        sens.value - PD_WINDOW,
        sens.value + PD_WINDOW,
        period=2,
        model="torsional",
        orbit=np.asarray(sens.state),
        switch=False,
        ds_max=0.02,
        steps_per_rev=sens.steps_per_rev,
    )
    found = [b["param"] for b in res.bifurcations() if b["type"] == "period-doubling"]
    assert len(found) == 1, found
    return found[0]


#: the parameters checked by finite differences, and the relative steps h:
#: two for beta, whose agreement shows the truncation negligible (measured:
#: 1e-5 relative between them, and 5e-9 for me, 2e-6 for zeta_l when these
#: had two as well); one for the others, to keep the suite's time (each
#: step is two continuations)
PD_STEPS = {"beta": (5e-3, 1e-2), "me": (1e-2,), "zeta_l": (1e-2,)}


@pytest.fixture(scope="module")
def pd_fd(pd_sens):
    """name -> {h: (doubling at theta (1 - h), at theta (1 + h))}."""
    base = rj.Params()
    out = {}
    for name, hs in {**PD_STEPS, "mu": (0.1,)}.items():
        th = float(getattr(base, name))
        out[name] = {
            h: tuple(
                _doubling_at(base.replace(**{name: th * (1 + sgn * h)}), pd_sens)
                for sgn in (-1, 1)
            )
            for h in hs
        }
    return out


def _central(fd, name, h, theta):
    lo, hi = fd[name][h]
    return (hi - lo) / (2 * theta * h)


@pytest.mark.slow
def test_doubling_sensitivities_against_finite_differences(pd_sens, pd_fd):
    """Table 1: d s / d beta, me, zeta_l within 1 % of central differences of
    the re-continued doubling (measured: within 1e-5); the two steps h agree
    to 1e-3 for beta (truncation negligible); the continuation's own locating error
    (its place against Newton's) is below 1e-6 of the smallest shift; mu's
    is small (relative below 1e-3) and negative, as its difference."""
    sens, base = pd_sens, rj.Params()
    assert isinstance(sens, BifurcationSensitivity)
    assert sens.type == "period-doubling" and sens.param == "s" and sens.period == 2
    assert abs(sens.value - 2.5909778) < 1e-6
    assert abs(sens.multiplier + 1.0) < 1e-9
    locating = abs(sens.meta["protocol"]["located_in_file"] - sens.value)
    for name, hs in PD_STEPS.items():
        th = float(getattr(base, name))
        fds = [_central(pd_fd, name, h, th) for h in hs]
        assert abs(fds[0] - fds[-1]) < 1e-3 * abs(fds[-1]), (name, fds)
        assert abs(sens.sensitivity[name] - fds[-1]) < 1e-2 * abs(fds[-1]), name
        shift = min(abs(v - sens.value) for v in pd_fd[name][hs[0]])
        assert locating < 1e-6 * shift, (name, locating, shift)
    mu_fd = _central(pd_fd, "mu", 0.1, 0.5)
    assert sens.sensitivity["mu"] < 0 and mu_fd < 0
    assert abs(sens.relative["mu"]) < 1e-3
    assert abs(sens.sensitivity["mu"] - mu_fd) < 0.05 * abs(mu_fd)


@pytest.mark.slow
def test_doubling_step_check_and_json(pd_sens):
    """The step check recomputes everything at twice the steps: the relative
    sensitivities move by less than 1e-5 of the largest (|relative| of R0
    and delta is ~530: the place depends on delta - R0 over a micrometre
    orbit), the place by less than 1e-6; the JSON has the issue's keys."""
    sens = pd_sens
    top = max(abs(v) for v in sens.relative.values())
    assert sens.step_change < 1e-5 * top
    assert abs(sens.step_shift) < 1e-6
    d = sens.to_dict()
    for key in ("type", "param", "value", "sensitivity", "relative", "step_change"):
        assert key in d
    assert set(d["sensitivity"]) == set(sens.names) == set(d["relative"])
    assert "s" not in sens.names and len(sens.names) == len(rj.Params.NUMERIC) - 1
    # relative = theta / value * d value / d theta
    assert d["relative"]["beta"] == pytest.approx(
        0.04 / sens.value * sens.sensitivity["beta"], rel=1e-12
    )


@pytest.mark.slow
def test_batched_relocation_against_the_continuations(pd_sens, pd_fd):
    """`locate_bifurcation` on a batch of beta (and one lane of me = 0, which
    has no doubling: the trivial orbit) puts the doubling where the
    re-continuations do, to 1e-9, and says which lane failed."""
    h = PD_STEPS["beta"][1]
    betas = 0.04 * np.array([1 - h, 1 + h, 1.0])
    me = np.array([25e-6, 25e-6, 0.0])
    values, states, ok = locate_bifurcation(
        pd_sens, rj.Params(beta=jnp.asarray(betas), me=jnp.asarray(me))
    )
    assert values.shape == (3,) and states.shape == (3, 6) and ok.shape == (3,)
    assert list(ok) == [True, True, False]
    assert np.all(np.isnan(values[~ok])) and np.all(np.isnan(states[~ok]))
    assert np.allclose(values[:2], pd_fd["beta"][h], rtol=0, atol=1e-9)
    moved = sensitivity_at(pd_sens, rj.Params(beta=float(betas[1])))
    assert moved.value == pytest.approx(values[1], abs=1e-10)
    assert moved.sensitivity["beta"] == pytest.approx(
        pd_sens.sensitivity["beta"], rel=0.05
    )


# -- a grazing of the linear Jeffcott orbit -------------------------------------

#: the stator offset: 3 um inside the clearance, so that the free orbit (a
#: circle of radius |Z| about the origin) grazes the stator at |Z| = R0 - delta
GRAZE_PARAMS = {"delta": 1e-3 - 3e-6}


def _gap(s, params):
    """|Z(s)| + delta - R0, m: the free orbit's farthest point from the
    stator's centre, less the clearance (Z the Jeffcott response)."""
    c = params.coefficients(s)
    w = c.Omega
    Z = c.me * w**2 / (c.K1 - c.M * w**2 + 1j * c.Cl * w)
    return jnp.abs(Z) + params.delta - params.R0


@pytest.fixture(scope="module")
def jeffcott_grazing(jeffcott):
    """The closed-form grazing speed s* and every parameter's -G_theta / G_s."""
    params = rj.Params(**GRAZE_PARAMS)
    s = 0.9
    for _ in range(30):
        s = s - _gap(s, params) / jax.grad(_gap)(s, params)
    s = float(s)
    g_s = float(jax.grad(_gap)(s, params))
    g_theta = jax.grad(_gap, argnums=1)(s, params)
    exact = {n: -float(getattr(g_theta, n)) / g_s for n in rj.Params.NUMERIC[:-1]}
    return s, exact


def _grazing_at(params, s_star, jeffcott):
    start = s_star + 0.004
    res = rj.continuation(
        params,
        "s",
        start,
        s_star - 0.0003,
        period=1,
        model="lateral",
        orbit=jeffcott(params, start)[0],
        switch=False,
        ds_max=0.05,
        steps_per_rev=GRAZE_STEPS,
    )
    return res


#: steps per period of the grazing's branches (the policy's at s = 0.85)
GRAZE_STEPS = 184


@pytest.fixture(scope="module")
def graze_sens(jeffcott_grazing, jeffcott):
    s_star, _ = jeffcott_grazing
    res = _grazing_at(rj.Params(**GRAZE_PARAMS), s_star, jeffcott)
    return bifurcation_sensitivity(res, type="grazing", near=s_star)


#: relative steps of the grazing's finite differences (R0's place moves
#: 170 times faster than R0, relatively)
GRAZE_FD = {"R0": (5e-7, 1e-6), "me": (2e-4,), "zeta_l": (1e-2,)}


@pytest.mark.slow
def test_grazing_against_the_closed_form(graze_sens, jeffcott_grazing):
    """Where the linear orbit first touches: the place within 1e-8 of s*,
    every sensitivity within 2e-5 of the closed form's (measured: 2.5e-7
    for R0, delta, me, a, h, rho, 5e-7 for beta, 9e-6 for zeta_l), the
    parameters the free orbit does not feel (mu, zeta_t, rts, G) exactly
    zero, and the closed form's relations between them (|Z| is linear in
    me, and delta - R0 is what the free orbit feels): d/d delta = -d/d R0
    and me d/d me = -(R0 - delta) d/d R0, to the same 2e-5."""
    sens, (s_star, exact) = graze_sens, jeffcott_grazing
    assert sens.type == "grazing" and sens.period == 1
    assert abs(sens.value - s_star) < 1e-8
    assert np.isnan(sens.multiplier)
    for name in ("R0", "delta", "me", "a", "h", "rho", "beta", "zeta_l"):
        assert sens.sensitivity[name] == pytest.approx(exact[name], rel=2e-5), name
    for name in ("mu", "zeta_t", "rts", "G"):
        assert sens.sensitivity[name] == 0.0, name
    d = sens.sensitivity
    assert d["delta"] == pytest.approx(-d["R0"], rel=2e-5)
    gap = float(sens.params.R0 - sens.params.delta)
    assert float(sens.params.me) * d["me"] == pytest.approx(-gap * d["R0"], rel=2e-5)
    # the step check: relative sensitivities to 1e-6 of the largest (R0's)
    assert sens.step_change < 1e-6 * abs(sens.relative["R0"])
    assert abs(sens.step_shift) < 1e-7


@pytest.mark.slow
def test_grazing_against_finite_differences(graze_sens, jeffcott_grazing, jeffcott):
    """The grazing re-continued at theta (1 +- h) for R0, me and zeta_l: R0's
    two h agree to 1e-3 (one h for the others, whose two agreed to 2e-8
    and 1.6e-6 when measured), and the implicit-function sensitivity lies
    within 1e-3 of them."""
    sens, (s_star, _) = graze_sens, jeffcott_grazing
    base = rj.Params(**GRAZE_PARAMS)
    for name, hs in GRAZE_FD.items():
        th = float(getattr(base, name))
        fds = []
        for h in hs:
            at = []
            for sgn in (-1, 1):
                res = _grazing_at(
                    base.replace(**{name: th * (1 + sgn * h)}), s_star, jeffcott
                )
                found = [
                    b["param"] for b in res.bifurcations() if b["type"] == "grazing"
                ]
                assert len(found) == 1, (name, h, found)
                at.append(found[0])
            fds.append((at[1] - at[0]) / (2 * th * h))
        assert abs(fds[0] - fds[-1]) < 1e-3 * abs(fds[-1]), (name, fds)
        assert abs(sens.sensitivity[name] - fds[-1]) < 1e-3 * abs(fds[-1]), name


def test_multiplier_derivative_by_its_eigenvectors():
    """d lambda = u^T (dM) v with u^T v = 1 (`_eigen`), for the complex pair
    of a Neimark-Sacker point, the multiplier nearest -1 and nearest +1,
    against central differences of the eigenvalues of M(x) = M0 + x M1."""
    rng = np.random.default_rng(3)
    rot = 0.98 * np.array([[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]])
    M0 = np.zeros((4, 4))
    M0[:2, :2], M0[2, 2], M0[3, 3] = rot, -0.97, 1.01
    Q = rng.normal(size=(4, 4))
    M0 = Q @ M0 @ np.linalg.inv(Q)
    M1 = rng.normal(size=(4, 4))
    for kind, pick in (
        ("neimark-sacker", lambda ev: ev[np.argmin(np.abs(ev - 0.98 * np.exp(0.7j)))]),
        ("period-doubling", lambda ev: ev[np.argmin(np.abs(ev + 1.0))]),
        ("fold", lambda ev: ev[np.argmin(np.abs(ev - 1.0))]),
    ):
        _, lam, v, u = _eigen(kind, M0[None])
        assert lam[0] == pytest.approx(pick(np.linalg.eigvals(M0)), abs=1e-12)
        exact = complex(u[0] @ M1 @ v[0])
        h = 1e-6
        fd = (
            pick(np.linalg.eigvals(M0 + h * M1)) - pick(np.linalg.eigvals(M0 - h * M1))
        ) / (2 * h)
        assert abs(exact - fd) < 1e-6 * abs(fd), kind
