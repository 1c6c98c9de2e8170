"""Every bad input we know of, at every public entry, and what it must raise.

One table per entry point: (callable, arguments, exception, message pattern).
All of these fail during the checks on concrete values, before anything is
traced or compiled, so the whole file runs in about a second. The CLI rows
run `rubjax.cli.main` in-process and check for one line on stderr and exit
status 2. docs/reliability.md lists the same cases in prose.
"""

from __future__ import annotations

import json
import pickle
import zipfile

import numpy as np
import pytest

import rubjax
from rubjax import (
    FixedStep,
    Params,
    Reference,
    Smooth,
    SweepResult,
    _io,
    simulate,
    sweep,
)
from rubjax.plot import bifurcation

NAN, INF = float("nan"), float("inf")


def _sim(**kw):
    kw = {"s": 2.0, "n_rev": 5, "n_keep": 2, **kw}
    params = kw.pop("params", None)
    return simulate(params, kw.pop("s"), **kw)


def _sweep(**kw):
    kw = {"over": {"s": [1.0, 2.0]}, "n_rev": 5, "n_keep": 2, "progress": False, **kw}
    return sweep(kw.pop("params", None), **kw)


# (id, callable, kwargs, exception, match)
CASES = [
    # -- Params -----------------------------------------------------------------
    (
        "params-negative-mu",
        Params,
        {"mu": -0.1},
        ValueError,
        r"'mu' .* must lie in \[0, inf\)",
    ),
    (
        "params-beta-zero",
        Params,
        {"beta": 0.0},
        ValueError,
        r"'beta' .* must lie in \(0, 1\]",
    ),
    ("params-beta-above-1", Params, {"beta": 1.5}, ValueError, r"'beta'.*got 1.5"),
    ("params-nan", Params, {"E": NAN}, ValueError, r"'E' .* must be finite"),
    ("params-inf", Params, {"R0": INF}, ValueError, r"'R0' .* must be finite"),
    ("params-zero-clearance", Params, {"R0": 0.0}, ValueError, r"'R0'"),
    ("params-negative-damping", Params, {"zeta_l": -0.01}, ValueError, r"'zeta_l'"),
    ("params-string", Params, {"me": "big"}, TypeError, r"expected a real number"),
    ("params-bool", Params, {"mu": True}, TypeError, r"expected a real number"),
    ("params-kt-length", Params, {"kt_length": "ful"}, ValueError, r"'kt_length'"),
    (
        "params-array-with-bad-entry",
        Params,
        {"mu": np.array([0.1, -1.0])},
        ValueError,
        r"'mu'.*got -1",
    ),
    (
        "replace-unknown-name",
        lambda **k: Params().replace(**k),
        {"muu": 0.3},
        ValueError,
        r"unknown parameter 'muu'; did you mean 'mu'",
    ),
    # -- contact laws and methods -----------------------------------------------
    (
        "smooth-zero-width",
        Smooth,
        {"width": 0.0},
        ValueError,
        r"'width' must lie in \(0",
    ),
    ("smooth-nan-width", Smooth, {"width": NAN}, ValueError, r"'width' must be finite"),
    (
        "fixed-step-too-few",
        FixedStep,
        {"steps_per_period": 2},
        ValueError,
        r"'steps_per_period' must lie in \[4, inf\]",
    ),
    (
        "fixed-step-float",
        FixedStep,
        {"steps_per_period": 48.0},
        TypeError,
        r"'steps_per_period' must be an integer",
    ),
    # -- simulate ---------------------------------------------------------------
    ("sim-s-zero", _sim, {"s": 0.0}, ValueError, r"'s' must lie in \(0, inf\), got 0"),
    ("sim-s-negative", _sim, {"s": -1.0}, ValueError, r"'s' must lie in"),
    ("sim-s-nan", _sim, {"s": NAN}, ValueError, r"'s' must be finite"),
    ("sim-s-inf", _sim, {"s": INF}, ValueError, r"'s' must be finite"),
    ("sim-s-string", _sim, {"s": "fast"}, TypeError, r"'s' must be a real number"),
    (
        "sim-s-array",
        _sim,
        {"s": np.array([1.0, 2.0])},
        ValueError,
        r"'s' must be a scalar",
    ),
    ("sim-s-too-high", _sim, {"s": 25.0}, ValueError, r"'s' must be at most 20"),
    (
        "sim-s-too-low",
        _sim,
        {"s": 1e-5},
        ValueError,
        r"needs 14400000 steps per revolution \(limit 1048576\); "
        r"the lowest s .* is about 0.00014",
    ),
    (
        "sim-step-budget",
        _sim,
        {"s": 1e-3, "n_rev": 20_000, "n_keep": 1},
        ValueError,
        r"20000 revolutions exceed the step budget",
    ),
    (
        "sim-explicit-steps-budget",
        _sim,
        {"s": 25.0, "steps_per_rev": 2**21},
        ValueError,
        r"limit 1048576",
    ),
    (
        "sim-n-rev-zero",
        _sim,
        {"n_rev": 0},
        ValueError,
        r"'n_rev' must lie in \[1, inf\]",
    ),
    (
        "sim-n-rev-float",
        _sim,
        {"n_rev": 10.5},
        TypeError,
        r"'n_rev' must be an integer",
    ),
    ("sim-n-rev-bool", _sim, {"n_rev": True}, TypeError, r"'n_rev' must be an integer"),
    (
        "sim-n-keep-above-n-rev",
        _sim,
        {"n_rev": 10, "n_keep": 11},
        ValueError,
        r"'n_keep' must lie in \[1, 10\], got 11",
    ),
    ("sim-n-keep-zero", _sim, {"n_keep": 0}, ValueError, r"'n_keep' must lie in"),
    (
        "sim-y0-shape",
        _sim,
        {"y0": np.zeros(4)},
        ValueError,
        r"'y0' must have shape \(6,\) for the torsional",
    ),
    ("sim-y0-2d", _sim, {"y0": np.zeros((1, 6))}, ValueError, r"'y0' must have shape"),
    (
        "sim-model",
        _sim,
        {"model": "torsion"},
        ValueError,
        r"unknown model 'torsion'; did you mean 'torsional'",
    ),
    (
        "sim-contact",
        _sim,
        {"contact": "smoth"},
        ValueError,
        r"unknown contact 'smoth'; did you mean 'smooth'",
    ),
    ("sim-contact-type", _sim, {"contact": 3}, TypeError, r"'contact' must be"),
    (
        "sim-equations",
        _sim,
        {"equations": "consistant"},
        ValueError,
        r"unknown equations 'consistant'; did you mean 'consistent'",
    ),
    (
        "sim-method",
        _sim,
        {"method": "rk4"},
        TypeError,
        r"'method' must be one of FixedStep",
    ),
    ("sim-steps-per-rev", _sim, {"steps_per_rev": 0}, ValueError, r"'steps_per_rev'"),
    (
        "sim-params-type",
        _sim,
        {"params": {"mu": 0.5}},
        TypeError,
        r"'params' must be a rubjax.Params",
    ),
    # -- sweep ------------------------------------------------------------------
    ("sweep-no-over", _sweep, {"over": None}, ValueError, r"'over' is required"),
    (
        "sweep-empty-over",
        _sweep,
        {"over": {}},
        ValueError,
        r"'over' must be a dict of one or two",
    ),
    (
        "sweep-over-list",
        _sweep,
        {"over": [1.0, 2.0]},
        ValueError,
        r"'over' must be a dict",
    ),
    (
        "sweep-three-axes",
        _sweep,
        {"over": {"s": [1.0], "mu": [0.1], "rts": [1.0]}},
        ValueError,
        r"one or two",
    ),
    (
        "sweep-unknown-axis",
        _sweep,
        {"over": {"mue": [0.1]}, "s": 1.0},
        ValueError,
        r"unknown sweep parameter 'mue'; did you mean 'mu'",
    ),
    ("sweep-empty-grid", _sweep, {"over": {"s": []}}, ValueError, r"grid 's' is empty"),
    (
        "sweep-duplicates",
        _sweep,
        {"over": {"s": [1.0, 2.0, 1.0]}},
        ValueError,
        r"grid 's' contains duplicate values, e.g. 1",
    ),
    (
        "sweep-nan-grid",
        _sweep,
        {"over": {"s": [1.0, NAN]}},
        ValueError,
        r"grid 's' contains NaN or inf",
    ),
    (
        "sweep-2d-grid",
        _sweep,
        {"over": {"s": [[1.0, 2.0]]}},
        ValueError,
        r"must be 1-D",
    ),
    (
        "sweep-text-grid",
        _sweep,
        {"over": {"s": ["a", "b"]}},
        TypeError,
        r"grid 's' must be a sequence of numbers",
    ),
    (
        "sweep-s-zero-in-grid",
        _sweep,
        {"over": {"s": [0.0, 1.0]}},
        ValueError,
        r"'s' must lie in \(0, inf\), got 0",
    ),
    (
        "sweep-s-too-high",
        _sweep,
        {"over": {"s": [1.0, 30.0]}, "method": FixedStep()},
        ValueError,
        r"'s' must be at most 20 .* got 30",
    ),
    (
        "sweep-s-too-low",
        _sweep,
        {"over": {"s": [1e-5, 1.0]}, "method": FixedStep()},
        ValueError,
        r"steps per revolution \(limit",
    ),
    (
        "sweep-param-out-of-range",
        _sweep,
        {"over": {"mu": [-1.0, 0.5]}, "s": 1.0},
        ValueError,
        r"'mu' .* must lie in \[0, inf\), got -1",
    ),
    (
        "sweep-missing-s",
        _sweep,
        {"over": {"rts": [1.0, 2.0]}},
        ValueError,
        r"needs a fixed speed ratio: pass s=",
    ),
    (
        "sweep-s-twice",
        _sweep,
        {"s": 1.0},
        ValueError,
        r"'s' is swept: do not also pass",
    ),
    (
        "sweep-fixed-s-string",
        _sweep,
        {"over": {"rts": [1.0]}, "s": "fast"},
        TypeError,
        r"'s' must be a real number",
    ),
    (
        "sweep-fixed-s-array",
        _sweep,
        {"over": {"rts": [1.0]}, "s": [1.0, 2.0]},
        ValueError,
        r"'s' must be a scalar",
    ),
    (
        "sweep-mode",
        _sweep,
        {"mode": "continuous"},
        ValueError,
        r"unknown mode 'continuous'; did you mean 'continuation'",
    ),
    (
        "sweep-direction",
        _sweep,
        {"direction": "upward"},
        ValueError,
        r"unknown direction 'upward'",
    ),
    (
        "sweep-n-keep",
        _sweep,
        {"n_rev": 3, "n_keep": 4},
        ValueError,
        r"'n_keep' must lie in \[1, 3\]",
    ),
    (
        "sweep-chunk-size",
        _sweep,
        {"chunk_size": 0},
        ValueError,
        r"'chunk_size' must lie in",
    ),
    (
        "sweep-adaptive",
        _sweep,
        {"method": Reference()},
        TypeError,
        r"'method' must be AdaptiveStep\(...\) or FixedStep",
    ),
    (
        "sweep-devices-zero",
        _sweep,
        {"devices": 0},
        ValueError,
        r"'devices' must lie in \[1, ",
    ),
    (
        "sweep-devices-too-many",
        _sweep,
        {"devices": 999},
        ValueError,
        r"'devices' must lie in",
    ),
    (
        "sweep-resume-alone",
        _sweep,
        {"resume": True},
        ValueError,
        r"'resume=True' needs a checkpoint folder",
    ),
    (
        "sweep-progress-type",
        _sweep,
        {"progress": "yes"},
        TypeError,
        r"'progress' must be",
    ),
    ("sweep-model", _sweep, {"model": "lateal"}, ValueError, r"did you mean 'lateral'"),
    ("sweep-params-type", _sweep, {"params": "table1"}, TypeError, r"'params' must be"),
    # -- plots ------------------------------------------------------------------
    (
        "plot-shape",
        bifurcation,
        {"values": [1.0, 2.0], "samples": np.zeros((3, 5))},
        ValueError,
        r"'samples' must have shape \(len\(values\), n_keep\)",
    ),
    (
        "plot-status-shape",
        bifurcation,
        {"values": [1.0, 2.0], "samples": np.zeros((2, 5)), "status": [0]},
        ValueError,
        r"'status' must have shape \(2,\)",
    ),
]


@pytest.mark.parametrize(
    ("func", "kwargs", "exc", "match"),
    [c[1:] for c in CASES],
    ids=[c[0] for c in CASES],
)
def test_bad_input_raises_naming_it(func, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        func(**kwargs)


# ---------------------------------------------------------------------------
# bad files: SweepResult.load refuses them with a message naming the file


def _good_result(tmp_path) -> tuple[SweepResult, object]:
    """A small, hand-made result (no simulation) and its saved file."""
    rng = np.random.default_rng(0)
    axes = (np.array([1.0, 2.0, 3.0]),)
    r = SweepResult(
        names=("s",),
        axes=axes,
        samples=rng.normal(size=(3, 4, 6)),
        status=np.array([0, 1, 0], np.int32),
        final=rng.normal(size=(3, 6)),
        n_steps=np.array([144, 72, 48]),
        state_names=rubjax.Torsional.state_names,
        meta={"format": "rubjax", "format_version": _io.FORMAT_VERSION},
    )
    return r, r.save(tmp_path / "good.npz")


def _rewrite(path, **changes):
    """Rewrite an npz with some entries replaced (None deletes), bypassing checks."""
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    with open(path, "wb") as f:
        np.savez(f, **d)


def _meta(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return json.loads(str(z["meta"]))


def _truncate(p):
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])


def _random_bytes(p):
    p.write_bytes(np.random.default_rng(1).bytes(4096))


def _no_meta(p):
    _rewrite(p, meta=None)


def _meta_not_json(p):
    _rewrite(p, meta=np.asarray("{not json"))


def _meta_numeric(p):
    _rewrite(p, meta=np.asarray(3.0))


def _foreign_format(p):
    _rewrite(p, meta=np.asarray(json.dumps({**_meta(p), "format": "other"})))


def _wrong_version(p):
    _rewrite(p, meta=np.asarray(json.dumps({**_meta(p), "format_version": 99})))


def _state_shape(p):
    _rewrite(p, state=np.zeros((2, 4, 6)))


def _state_columns(p):
    _rewrite(p, state=np.zeros((3, 4, 5)))


def _status_shape(p):
    _rewrite(p, status=np.zeros(4, np.int32))


def _status_float(p):
    _rewrite(p, status=np.zeros(3))


def _final_shape(p):
    _rewrite(p, final=np.zeros((3, 4)))


def _axis_missing(p):
    _rewrite(p, s=None)


def _values_differ(p):
    _rewrite(p, values=np.array([1.0, 2.0, 4.0]))


def _missing_array(p):
    _rewrite(p, n_steps=None)


def _pickled_object(p):
    """An npz whose 'state' is an object array: loading it would unpickle."""
    with np.load(p, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    d["state"] = np.array([{"payload": "would run on unpickling"}], dtype=object)
    with open(p, "wb") as f:
        np.savez(f, **d)  # np.savez pickles object arrays
    with zipfile.ZipFile(p) as zf:  # the file really does carry a pickle
        assert b"payload" in zf.read("state.npy")


FILE_FAULTS = [
    (_truncate, r"is not a readable \.npz file"),
    (_random_bytes, r"is not a readable \.npz file"),
    (_no_meta, r"has no 'meta' entry"),
    (_meta_not_json, r"damaged 'meta' entry"),
    (_meta_numeric, r"'meta' entry that is not a JSON string"),
    (_foreign_format, r"is not a rubjax results file"),
    (_wrong_version, r"has format version 99; this rubjax reads version 1"),
    (_state_shape, r"'state' has shape \(2, 4, 6\)"),
    (_state_columns, r"'state' has shape \(3, 4, 5\)"),
    (_status_shape, r"'status' has shape \(4,\)"),
    (_status_float, r"'status' .* dtype float64; expected integers"),
    (_final_shape, r"'final' has shape \(3, 4\)"),
    (_axis_missing, r"the swept axes named in 'meta' are missing"),
    (_values_differ, r"'values' differs from the axis 's'"),
    (_missing_array, r"lacks the arrays \['n_steps'\]"),
    (_pickled_object, r"holds an object \(pickled\) array"),
]


@pytest.mark.parametrize(
    ("damage", "match"), FILE_FAULTS, ids=[f[0].__name__[1:] for f in FILE_FAULTS]
)
def test_damaged_or_foreign_file_is_refused(tmp_path, damage, match):
    _, path = _good_result(tmp_path)
    SweepResult.load(path)  # intact: loads
    damage(path)
    with pytest.raises(ValueError, match=match) as info:
        SweepResult.load(path)
    assert "good.npz" in str(info.value)


def test_pickle_is_never_run(tmp_path, monkeypatch):
    """Even a file built to run code when unpickled is refused without unpickling."""
    called = []

    class Payload:
        def __reduce__(self):
            return (called.append, ("ran",))

    _, path = _good_result(tmp_path)
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    d["status"] = np.array([Payload()], dtype=object)
    with open(path, "wb") as f:
        np.savez(f, **d)
    monkeypatch.setattr(pickle, "loads", lambda *a, **k: called.append("loads"))
    with pytest.raises(ValueError, match="pickled"):
        SweepResult.load(path)
    assert called == []


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such file"):
        SweepResult.load(tmp_path / "nope.npz")
    (tmp_path / "dir.npz").mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        SweepResult.load(tmp_path / "dir.npz")


def test_netcdf_round_trip_and_damage(tmp_path):
    pytest.importorskip("xarray")
    r, _ = _good_result(tmp_path)
    path = r.save(tmp_path / "good.nc")
    back = SweepResult.load(path)
    np.testing.assert_array_equal(back.samples, r.samples)
    np.testing.assert_array_equal(back.status, r.status)
    np.testing.assert_array_equal(back.final, r.final)
    path.write_bytes(np.random.default_rng(2).bytes(2048))
    with pytest.raises(ValueError, match=r"good.nc' is not a readable NetCDF file"):
        SweepResult.load(path)


def test_writer_refuses_object_arrays(tmp_path):
    with pytest.raises(TypeError, match=r"array 'x' has dtype object"):
        _io.save_npz(
            tmp_path / "a.npz", {"format": "rubjax"}, x=np.array([{}], dtype=object)
        )
    assert not any(tmp_path.iterdir())


# ---------------------------------------------------------------------------
# the CLI: one line on stderr, exit status 2, before any computation

CLI_SIM = ["simulate", "--n-rev", "5", "--n-keep", "2"]
CLI_SWEEP = ["sweep", "--n-rev", "5", "--n-keep", "2"]

CLI_CASES = [
    (["--s", "0", "--out", "a.npz"], r"'s' must lie in \(0, inf\)"),
    (["--s", "nan", "--out", "a.npz"], r"'s' must be finite"),
    (["--s", "100", "--method", "fixed", "--out", "a.npz"], r"'s' must be at most 20"),
    (
        ["--s", "1e-5", "--method", "fixed", "--out", "a.npz"],
        r"steps per revolution \(limit",
    ),
    (["--s", "fast", "--out", "a.npz"], r"argument --s: invalid float value"),
    (["--s", "1", "--out", "a.txt"], r"--out must end in .npz"),
    (["--s", "1", "--out", "a.npz", "--set", "mu=-1"], r"'mu' .* must lie in"),
    (["--s", "1", "--out", "a.npz", "--set", "muu=0.3"], r"did you mean 'mu'"),
    (
        ["--s", "1", "--out", "a.npz", "--set", "mu=abc"],
        r"--set mu: 'abc' is not a number",
    ),
    (["--s", "1", "--out", "a.npz", "--set", "mu"], r"--set expects NAME=VALUE"),
    (["--s", "1", "--out", "a.npz", "--n-keep", "9"], r"'n_keep' must lie in \[1, 5\]"),
    (
        ["--s", "1", "--out", "a.npz", "--model", "torsion"],
        r"invalid choice: 'torsion'",
    ),
    (["--s", "1", "--out", "a.npz", "--n-kep", "2"], r"did you mean '--n-keep'"),
    (["--s", "1", "--out", "a.npz", "--width", "1e-9"], r"--width applies only"),
    (
        ["--s", "1", "--out", "a.npz", "--contact", "smooth", "--width", "-1"],
        r"'width' must lie in",
    ),
    (
        ["--s", "1", "--out", "a.npz", "--method", "fixed", "--steps-per-period", "2"],
        r"'steps_per_period'",
    ),
    (["--s", "1", "--out", "a.npz", "--n-rev", "ten"], r"invalid int value"),
]
CLI_SWEEP_CASES = [
    (
        ["--param", "speed", "--values", "1,2", "--out", "a.npz"],
        r"unknown sweep parameter 'speed'",
    ),
    (["--param", "mue", "--values", "1,2", "--out", "a.npz"], r"did you mean 'mu'"),
    (["--param", "s", "--values", "1,1", "--out", "a.npz"], r"duplicate values"),
    (
        ["--param", "s", "--values", "1,a", "--out", "a.npz"],
        r"--values must be numbers",
    ),
    (["--param", "s", "--values", ",", "--out", "a.npz"], r"grid 's' is empty"),
    (["--param", "s", "--values", "1,nan", "--out", "a.npz"], r"NaN or inf"),
    (
        ["--param", "s", "--values", "1", "--start", "1", "--out", "a.npz"],
        r"either --values",
    ),
    (
        ["--param", "s", "--start", "1", "--out", "a.npz"],
        r"all of --start, --stop and --num",
    ),
    (
        ["--param", "s", "--start", "1", "--stop", "2", "--num", "0", "--out", "a.npz"],
        r"--num must be at least 1",
    ),
    (["--param", "s", "--values", "1,2", "--s", "1", "--out", "a.npz"], r"drop --s"),
    (
        [
            "--param",
            "rts",
            "--values",
            "1,2",
            "--s",
            "25",
            "--method",
            "fixed",
            "--out",
            "a.npz",
        ],
        r"at most 20",
    ),
    (
        ["--param", "s", "--values", "1,2", "--resume", "--out", "a.npz"],
        r"needs a checkpoint",
    ),
    (
        ["--param", "s", "--values", "1,2", "--out", "a.csv"],
        r"--out must end in .npz or .nc",
    ),
    (
        ["--param", "s", "--values", "1,2", "--chunk-size", "0", "--out", "a.npz"],
        r"'chunk_size'",
    ),
    (
        ["--param", "s", "--values", "1,2", "--devices", "999", "--out", "a.npz"],
        r"'devices'",
    ),
    (
        ["--param", "s", "--values", "1,2", "--mode", "cont", "--out", "a.npz"],
        r"invalid choice",
    ),
    (
        ["--param", "s", "--values", "1,2", "--chunksize", "1", "--out", "a.npz"],
        r"did you mean '--chunk-size'",
    ),
]


@pytest.fixture
def cli(cli_text):
    """Run the CLI in-process in tmp_path; return (status, stderr lines)."""

    def run(argv):
        code, _, err = cli_text(argv)
        return code, err.strip().splitlines()

    return run


@pytest.mark.parametrize(
    ("argv", "match"),
    [(CLI_SIM + a, m) for a, m in CLI_CASES]
    + [(CLI_SWEEP + a, m) for a, m in CLI_SWEEP_CASES],
)
def test_cli_bad_input_is_one_line_status_2(cli, tmp_path, argv, match):
    import re

    code, err = cli(argv)
    assert code == 2
    assert len(err) == 1, err
    assert err[0].startswith("rubjax: error: ")
    assert re.search(match, err[0]), err[0]
    assert not any(tmp_path.iterdir())  # nothing was written
