"""Accuracy of the default solver, convergence order, and the model limits.

Measured numbers quoted here are reproduced in docs/model.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from rubjax import FixedStep, Reference, Smooth, fixed_step_count, simulate

#: converged references and step-count studies: minutes on 2 cores
pytestmark = pytest.mark.slow

# Period-1, period-3 and period-4 regimes with Table 1.
SPEEDS = [1.4, 2.85, 3.85]


def test_rk4_order_on_linear_rotor(linear_params, jeffcott):
    """Smooth field (beta = 1): halving the step cuts the error 2^4 = 16x.

    At s = 1 the revolution is the natural period, so steps_per_rev is steps
    per period. Measured ratios 15.94, 16.05, 16.04 for 24 -> 48 -> 96 -> 192;
    accepted range [14, 18] (the asymptotic constant is reached from 24 steps).
    """
    u, amp = jeffcott(linear_params, 1.0)
    errs = []
    for n in (24, 48, 96, 192):
        st = np.asarray(
            simulate(
                linear_params,
                1.0,
                model="lateral",
                n_rev=200,
                n_keep=10,
                steps_per_rev=n,
            ).state
        )
        errs.append(np.max(np.abs(st[:, :2] - u[:2])) / amp)
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 14) & (ratios < 18)), (errs, ratios)


@pytest.fixture(scope="module")
def references(table1):
    """Reference Dopri8 at rtol = atol = 1e-11, lateral model, 500 revolutions."""
    ref = Reference(rtol=1e-11, atol=1e-11)
    return {
        s: np.asarray(simulate(table1, s, model="lateral", method=ref).y)
        for s in SPEEDS
    }


@pytest.fixture(scope="module")
def fixed_runs(table1):
    """RK4 runs at 24 ... 384 steps per contact period, lateral, 500 revolutions."""
    out = {}
    for s in SPEEDS:
        for spp in (24, 48, 96, 192, 384):
            m = FixedStep(steps_per_period=spp)
            out[s, spp] = np.asarray(simulate(table1, s, model="lateral", method=m).y)
    return out


@pytest.mark.parametrize("s", SPEEDS)
def test_default_step_accuracy(references, fixed_runs, amplitude, s):
    """Default FixedStep (48 steps per contact period) vs the adaptive reference.

    Documented accuracy: 1e-3 of the response amplitude in periodic regimes.
    Measured: 2.9e-4 (s = 1.4), 5.0e-5 (2.85), 2.3e-4 (3.85); see docs/model.md.
    """
    ref = references[s]
    err = np.max(np.abs(fixed_runs[s, 48] - ref)) / amplitude(ref)
    assert err <= 1e-3


@pytest.mark.parametrize("s", SPEEDS)
def test_step_refinement_converges(references, fixed_runs, amplitude, s):
    """Errors fall as the steps grow, and a 4x-finer run measures them.

    The switched law's stiffness jump makes the error irregular: under doubling
    it can stall or grow (s = 1.4: 1.0e-5 at 96, 1.5e-5 at 192 steps per
    period), because it depends on where the contact crossings fall on the step
    grid. So the decrease is checked under quadrupling, 24 -> 96 -> 384
    (measured: 1.0e-3, 1.0e-5, 1.6e-7 at s = 1.4; 1.9e-4, 2.4e-5, 3.8e-7 at
    2.85; 6.2e-4, 1.9e-4, 2.8e-6 at 3.85): each smaller, and 384 at least 100x
    below 24 and under 1e-5. For 24, 48 and 96 the difference to the 4x-finer run
    estimates the true error within 2x (measured ratios 0.88 to 1.3).
    """
    ref = references[s]
    amp = amplitude(ref)
    err = {
        spp: np.max(np.abs(fixed_runs[s, spp] - ref)) / amp for spp in (24, 48, 96, 384)
    }
    assert err[24] > err[96] > err[384], err
    assert err[384] < 1e-2 * err[24] and err[384] < 1e-5, err
    for spp in (24, 48, 96):
        est = np.max(np.abs(fixed_runs[s, spp] - fixed_runs[s, 4 * spp])) / amp
        assert 0.5 * err[spp] <= est <= 2.0 * err[spp], (spp, est, err[spp])


def test_default_step_accuracy_torsional(table1, amplitude):
    """Torsional model, s = 2.85: default vs adaptive reference (measured 5.0e-5)."""
    s = 2.85
    ref = np.asarray(simulate(table1, s, method=Reference(rtol=1e-11, atol=1e-11)).y)
    ours = np.asarray(simulate(table1, s).y)
    assert np.max(np.abs(ours - ref)) / amplitude(ref) <= 1e-3


@pytest.mark.parametrize("s", [1.4, 2.85])
def test_smooth_contact_tends_to_switched(table1, amplitude, s):
    """Smooth(width) -> Switched as width -> 0, linearly in the width.

    The smooth penetration differs from max(0, z) by at most w/2, so the
    response differs by O(w). Measured at 200 revolutions (the periodic orbit
    is reached by then), relative to the amplitude, for widths 1e-7 ... 1e-9:
    s = 1.4: 2.9e-2, 8.6e-3, 2.9e-3, 8.7e-4, 2.9e-4;
    s = 2.85: 2.0e-2, 5.8e-3, 1.9e-3, 5.8e-4, 1.9e-4.
    Checked: strictly decreasing, and difference / width constant within 1.5x.
    """
    kw = dict(model="lateral", n_rev=200, n_keep=20)
    sw = np.asarray(simulate(table1, s, contact="switched", **kw).y)
    widths = np.array([1e-7, 3e-8, 1e-8, 3e-9, 1e-9])
    diffs = np.array(
        [
            np.max(
                np.abs(
                    np.asarray(simulate(table1, s, contact=Smooth(width=w), **kw).y)
                    - sw
                )
            )
            for w in widths
        ]
    ) / amplitude(sw)
    assert np.all(np.diff(diffs) < 0), diffs
    per_width = diffs / widths
    assert per_width.max() / per_width.min() < 1.5, per_width


def test_torsional_tends_to_lateral_as_shaft_stiffens(table1, amplitude):
    """rts -> infinity locks the twist, recovering the lateral model.

    Same step count for every run (the one rts = 1e4 needs, 960 per
    revolution at s = 2.85), so only the model differs. Measured relative
    differences for rts = 0.01, 1, 100, 1e3, 1e4 at 200 revolutions:
    2.8e-3, 1.2e-5, 2.0e-6, 4.2e-8, 4.0e-9 (the twist a mu Fc / Kt falls as
    1/rts, hence ~10x per decade at large rts).
    """
    s = 2.85
    n = fixed_step_count(table1.replace(rts=1e4), s)
    kw = dict(n_rev=200, n_keep=20, steps_per_rev=n)
    lat = np.asarray(simulate(table1, s, model="lateral", **kw).y)
    amp = amplitude(lat)
    diffs = []
    for rts in (0.01, 1.0, 100.0, 1e3, 1e4):
        tor = np.asarray(
            simulate(table1.replace(rts=rts), s, model="torsional", **kw).y
        )
        diffs.append(np.max(np.abs(tor - lat)) / amp)
    assert np.all(np.diff(diffs) < 0), diffs
    assert diffs[-1] < 1e-7, diffs
    assert 5 < diffs[-2] / diffs[-1] < 20, diffs
