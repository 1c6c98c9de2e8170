"""Basins of attraction (`rubjax.basins`) at s = 2.5, lateral model, switched law.

docs/reproduction.md's table: from the 25 starts x0, y0 in {-10, -5, 0, 5,
10} µm, 24 reach the period-5 orbit and 1 the period-2 orbit. `basins` on the
same 5 x 5 grid reproduces it (the sampling error of a 25-start fraction near
0.04 is sqrt(0.04 * 0.96 / 25) = 0.04); both orbits are stable by their
Floquet multipliers; the labels are canonical, so another grid gives the
same attractors the same labels.
"""

from __future__ import annotations

import numpy as np
import pytest

import rubjax as rj
from rubjax._attractors.basins import BasinResult, basins
from rubjax._attractors.lane_newton import COMPACT_STEPPER, shoot_lanes
from rubjax._attractors.plot import basins as plot_basins
from rubjax._attractors.shooting import newton_shoot, sorted_eigvals
from rubjax._runtime import release_programs_after_use
from rubjax._step_policy import DEFAULT_STEPS_PER_PERIOD, resolve_steps
from rubjax._vector_field import make_model, model_params

#: basin maps with Floquet multipliers: tens of seconds
pytestmark = pytest.mark.slow

P = rj.Params()


@pytest.fixture(scope="module")
def grid5():
    # as the command line runs it: programs released once run
    with release_programs_after_use():
        return basins(
            P, 2.5, x0=(-1e-5, 1e-5), y0=(-1e-5, 1e-5), grid=5, model="lateral"
        )


@pytest.fixture(scope="module")
def grid4(grid5):
    return basins(
        P, 2.5, x0=(-8e-6, 1.2e-5), y0=(-1.2e-5, 8e-6), grid=4, model="lateral"
    )


def test_reproduces_the_25_start_table(grid5):
    assert grid5.labels.shape == (5, 5)
    assert list(grid5.periods) == [2, 5]
    frac = dict(zip(grid5.periods.tolist(), grid5.fractions.tolist(), strict=True))
    sigma = np.sqrt(0.04 * 0.96 / 25)
    assert abs(frac[5] - 24 / 25) <= 2 * sigma
    assert abs(frac[2] - 1 / 25) <= 2 * sigma
    assert abs(sum(frac.values()) - 1.0) < 1e-12
    # the period-2 orbit's y values of docs/reproduction.md: 1.39 and 3.39 µm
    y2 = np.sort(grid5.points[0, :2, 1])
    np.testing.assert_allclose(y2, [1.39e-6, 3.39e-6], atol=0.01e-6)
    # the period-5 orbit's smallest and largest y: -2.29 and 15.0 µm
    y5 = grid5.points[1, :5, 1]
    assert abs(y5.min() + 2.29e-6) < 0.01e-6 and abs(y5.max() - 15.0e-6) < 0.05e-6


def test_both_orbits_are_stable(grid5):
    assert list(grid5.stable) == [1, 1]
    assert np.all(grid5.max_modulus < 1.0)


def test_floquet_holds_one_shooting_program_at_a_time(grid5):
    """Bounded memory: each period's shooting program (a hundred MB or more
    on XLA:CPU) is released before the next period's is loaded, and the last
    once the map is done, so after a map with two periods none is held."""
    assert list(grid5.periods) == [2, 5]
    assert shoot_lanes._cached._cache_size() == 0


def test_labels_are_canonical_across_grids(grid5, grid4):
    assert grid4.labels.shape == (4, 4)
    assert list(grid4.periods) == list(grid5.periods)
    for i, k in enumerate(grid4.periods):
        d = np.abs(grid4.points[i, :k, :2] - grid5.points[i, :k, :2]).max()
        assert d < 1e-3 * 15e-6
    # with a reference, a grid that reaches only one attractor keeps its label
    rest = basins(
        P, 2.5, x0=(0.0, 0.0), y0=(0.0, 0.0), grid=1, reference=grid5, model="lateral"
    )
    assert rest.labels[0, 0] == 1 and rest.periods[1] == 5
    assert rest.fractions[0] == 0.0


def test_file_round_trip_and_plot(grid5, tmp_path):
    path = grid5.save(tmp_path / "basins.npz")
    back = BasinResult.load(path)
    np.testing.assert_array_equal(back.labels, grid5.labels)
    np.testing.assert_array_equal(back.x0, grid5.x0)
    np.testing.assert_array_equal(back.fractions, grid5.fractions)
    with np.load(path, allow_pickle=False) as z:
        assert z["labels"].dtype.kind == "i" and z["labels"].shape == (5, 5)
    ax = plot_basins(back)
    ax.figure.savefig(tmp_path / "b.png")
    assert (tmp_path / "b.png").stat().st_size > 1000


def test_no_periodic_start_is_one_class():
    """A grid none of whose starts has settled (4 revolutions at s = 2.5, a
    period-5 or period-2 attractor, looked for up to period 1) gives one
    "not periodic" class holding every start, not an error."""
    res = basins(
        P, 2.5, grid=2, n_rev=4, n_keep=3, max_period=1, floquet=False, model="lateral"
    )
    assert list(res.periods) == [0] and list(res.fractions) == [1.0]
    np.testing.assert_array_equal(res.labels, np.zeros((2, 2), int))
    assert res.table()[0]["class"] == "not periodic"


def test_compact_shooting_program_gives_the_default_multipliers(grid5):
    """Basins shoot with `COMPACT_STEPPER` (a cut step's parts and the
    crossing's Newton in loops: a quarter of the program). It takes the same
    steps as `STEPPER`: the same Newton iterations and the same monodromy up
    to round-off (XLA contracts multiply-adds differently in it)."""
    mdl = make_model("lateral")
    params = model_params(mdl, P)
    n_steps = int(resolve_steps(mdl, params, 2.5, None, DEFAULT_STEPS_PER_PERIOD))
    u = grid5.points[1, 4]  # the period-5 attractor's last sample
    default = newton_shoot(mdl, params, 2.5, u, n_steps, 5)
    compact = newton_shoot(mdl, params, 2.5, u, n_steps, 5, stepper=COMPACT_STEPPER)
    assert default[5] and compact[5]
    assert default[4] == compact[4]  # Newton steps
    np.testing.assert_allclose(compact[2], default[2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(compact[0], default[0], rtol=1e-12, atol=0)
    modulus = np.abs(sorted_eigvals(default[2])[0])
    np.testing.assert_allclose(grid5.max_modulus[1], modulus, rtol=1e-12)
