"""Two-parameter continuation (`rubjax.bifset`) and its command.

One small chart is computed (the torsional period-2 branch over s =
2.585-2.600, mu = 0.4-0.6, three slices, no class map): its period-doubling
curve must stay inside the interval that an independent converged
computation gives (2.590-2.592 for mu = 0.4, 0.5 and 0.6), and the grazing
of the period-4 orbit must be followed as a curve too. The codimension-two
bookkeeping is checked on constructed curve points (its inputs are
multipliers and crossing counts), and the command's bad input on the parser
alone (nothing is computed).
"""

from __future__ import annotations

import os
import types

import numpy as np
import pytest

import rubjax as rj
from rubjax._attractors import bifset as bs
from rubjax._attractors.convergence import refined_monodromy
from rubjax._attractors.shooting import map_and_jacobian
from rubjax._runtime import release_programs_after_use
from rubjax.cli import main
from tests.test_grazing import P2_GUESS

#: two-parameter continuations and a class map: minutes on 2 cores
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def chart():
    # as the command line runs it: programs released once run
    with release_programs_after_use():
        return _chart()


def _chart():
    return rj.bifset(
        rj.Params(),
        ("s", "mu"),
        {"s": (2.585, 2.600), "mu": (0.4, 0.6)},
        period=2,
        orbit=np.array(P2_GUESS),
        kinds=("period-doubling", "grazing"),
        n_slices=3,
        class_map={"skip": True},
        progress=False,
    )


def test_period_doubling_curve_where_converged_computations_put_it(chart):
    """mu 0.4 -> 0.6 moves the doubling from 2.590984 to 2.590969 (the 1-D
    continuations at each mu give the same to 1e-6), inside 2.590-2.592."""
    i = list(chart.curve_type).index("period-doubling")
    c = chart.curve(i)
    assert np.allclose(c["p2"], [0.4, 0.5, 0.6])
    assert np.all((c["p1"] > 2.590) & (c["p1"] < 2.592))
    assert np.allclose(c["p1"], [2.5909844, 2.5909778, 2.5909692], atol=2e-6)
    assert np.allclose(c["multiplier"].real, -1.0, atol=1e-3)
    assert tuple(chart.curve_end[i]) == ("range", "range")


def test_seed_branch_grazes_and_doubles_again(chart):
    """The seed branch's period-4 orbit (switched onto at the doubling) gains
    a third contact per period at a grazing, s = 2.597917 (4 -> 6 crossings,
    located from the orbit itself, so without a step check), where it stays
    stable, and doubles again at 2.598088; no fold is reported."""
    seed = chart.meta["protocol"]["seed_bifurcations"]
    kinds = [b["type"] for b in seed]
    assert "fold" not in kinds
    (g,) = [b for b in seed if b["type"] == "grazing"]
    assert abs(g["param"] - 2.597917) < 1e-5 and g["crossings"] == [4, 6]
    assert g["detail"] == "4->6 crossings, stable->stable" and not g["smooth"]
    assert g["step_change"] is None
    pd = sorted(b["param"] for b in seed if b["type"] == "period-doubling")
    assert len(pd) == 2 and abs(pd[1] - 2.598088) < 1e-5


def test_grazing_curve_is_followed(chart, tmp_path):
    """The period-4 orbit's graze (4 -> 6 crossings) at s = 2.59792 moves by
    less than 1e-5 over mu 0.4-0.6; the chart saves, loads and draws."""
    i = list(chart.curve_type).index("grazing")
    c = chart.curve(i)
    assert chart.curve_period[i] == 4 and len(c["p1"]) == 3
    assert np.all(np.abs(c["p1"] - 2.597917) < 1e-5)
    assert np.all(c["crossings"] == [4, 6])
    back = rj.BifSet.load(chart.save(tmp_path / "bifset.npz"))
    for key, value in chart.arrays().items():
        assert np.array_equal(back.arrays()[key], value), key
    ax = rj.plot.bifset(back)
    assert ax.get_xlabel() and ax.get_ylabel()
    labels = ax.get_legend_handles_labels()[1]
    assert "period-doubling (period 2)" in labels and "grazing (period 4)" in labels


def _cp(p1, p2, mult, crossings=2, n_same=1, kind="period-doubling"):
    pt = types.SimpleNamespace(mult=np.asarray(mult, complex), crossings=crossings)
    return bs._CurvePoint(p1, p2, types.SimpleNamespace(kind=kind, pt=pt), n_same)


def test_programs_run_once_are_released(chart):
    """Bounded memory: the step checks' doubled-map programs and, before the
    class map, the curves' (a few hundred MB each on XLA:CPU) are not held
    once the chart no longer runs them."""
    assert chart.curve_type.size
    assert refined_monodromy._cached._cache_size() == 0
    assert map_and_jacobian._cached._cache_size() == 0


def test_codimension_two_flags():
    """A period-doubling curve along which the other pair of multipliers
    leaves the unit circle meets a Neimark-Sacker curve there (interpolated
    linearly in |m| - 1); one whose orbit's crossings change crosses a
    grazing curve; a fold curve that had two folds in its window and then
    none ends in a cusp; a curve lost where the contact changed ends at a
    grazing."""
    a = _cp(2.0, 0.0, [-1.0, 0.9 + 0.3j, 0.9 - 0.3j])  # |pair| 0.949
    b = _cp(2.1, 1.0, [-1.0, 1.0 + 0.3j, 1.0 - 0.3j])  # |pair| 1.044
    ((kind, p1, p2),) = bs._flags("period-doubling", a, b)
    w = (abs(0.9 + 0.3j) - 1) / (abs(0.9 + 0.3j) - abs(1.0 + 0.3j))
    assert kind == "pd-ns" and np.isclose(p2, w) and np.isclose(p1, 2.0 + 0.1 * w)
    # the pair turned real (no complex pair to test): only the contact change
    c = _cp(2.2, 2.0, [-1.0, 0.5, 0.1], crossings=4)
    assert [f[0] for f in bs._flags("period-doubling", b, c)] == ["grazing"]
    fold = _cp(2.0, 0.0, [1.0, 0.5], n_same=2, kind="fold")
    assert bs._end_of("fold", fold, [], "") == "cusp"
    assert bs._end_of("period-doubling", a, [], "crossings changed") == "grazing"
    assert bs._end_of("period-doubling", a, [], "") == "lost"


def test_a_start_that_is_not_a_bifurcation_is_refused():
    seed = types.SimpleNamespace(
        bif_type=np.array(["period-doubling"]),
        bif_branch=np.array([0]),
        bif_param=np.array([2.591]),
        period=np.array([2, 2]),
        branch=np.array([0, 0]),
    )
    with pytest.raises(ValueError, match=r"no fold within .*found: period-doubling"):
        bs._seeds(seed, bs.CURVE_TYPES, ("fold", 2.5), 2.4, 2.7)
    assert bs._seeds(seed, bs.CURVE_TYPES, ("period-doubling", 2.5911), 2.4, 2.7)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--mu=-0.1:0.3"], "parameter 'mu' (Coulomb friction coefficient) must lie"),
        (["--mu", "0.7:0.3"], "START < STOP"),
        (["--beta", "0.1:0.5"], "--beta is given, but beta is not in --params"),
        (["--params", "s,foo"], "'foo' is not s or a Table 1 parameter"),
        (["--from", "cusp@2.5"], "expects TYPE@VALUE"),
        (["--map", "1x5"], "NX, NY >= 2"),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))
    base = ["bifset", "--params", "s,mu", "--s", "2.4:2.7", "--mu", "0.3:0.7"]
    try:
        code = main([*base, *argv, "--out", str(tmp_path / "out")])
    except SystemExit as exit_:  # argparse errors
        code = exit_.code
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and message in err, err


def test_bad_beta_range_is_refused_before_tracing():
    with pytest.raises(ValueError, match=r"beta"):
        rj.bifset(None, ("s", "beta"), {"s": (2.4, 2.7), "beta": (0.5, 1.5)})
