"""Recordings and their signal processing (rubjax._identify.recordings, .signal).

NumPy and SciPy only (nothing is traced): analytic orbits of known shape,
sampled like a rig samples them, checked through every step of the
processing, and every bad recording refused with one line naming the problem.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from rubjax import cli
from rubjax._identify import (
    FIT_CONTACT,
    Recording,
    load_recording,
    process_recording,
    save_recording,
)
from rubjax._identify.signal import POINTS_PER_REV, probe_xy

FS = 19_997.3  # Hz, incommensurate with the speeds below
ANGLES = (52.0, 141.0)
MARK = 137.0


def _orbit(psi, subharmonic=0.0):
    """x, y (m) at shaft angle psi (rad from the mark): harmonics up to 5x."""
    x = 4e-6 * np.cos(psi + 0.3) + 1e-6 * np.cos(2 * psi - 1.0) + 4e-7 * np.cos(5 * psi)
    y = 3e-6 * np.sin(psi + 0.3) - 8e-7 * np.sin(3 * psi + 0.5) + 2e-6
    return x + subharmonic * np.cos(0.5 * psi), y


def _recording(hz=96.2, n_rev=24, noise=0.0, seed=0, extra=None, subharmonic=0.0):
    """A one-dwell recording of `_orbit` at `hz`, with optional noise (m)."""
    rng = np.random.default_rng(seed)
    t = 0.0123 + np.arange(int((n_rev + 1) * FS / hz)) / FS
    drive = 2 * np.pi * hz * t
    x, y = _orbit(drive - math.radians(MARK), subharmonic)
    if extra is not None:
        x = x + extra(t)
    a = np.deg2rad(ANGLES)
    probes = np.stack([x * np.cos(v) + y * np.sin(v) for v in a])
    probes += noise * rng.standard_normal(probes.shape)
    first = math.ceil((drive[0] - math.radians(MARK)) / (2 * np.pi))
    last = math.floor((drive[-1] - math.radians(MARK)) / (2 * np.pi))
    pulses = (math.radians(MARK) + 2 * np.pi * np.arange(first, last + 1)) / (
        2 * np.pi * hz
    )
    return dict(
        time_s=t,
        probe_a_m=probes[0],
        probe_b_m=probes[1],
        probe_angles_deg=np.array(ANGLES),
        keyphasor_s=pulses,
    )


def test_probe_axes_to_xy():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(2, 50)) * 1e-6
    a = np.deg2rad(ANGLES)
    rec = Recording(
        time_s=np.arange(50.0),
        probe_a_m=x * np.cos(a[0]) + y * np.sin(a[0]),
        probe_b_m=x * np.cos(a[1]) + y * np.sin(a[1]),
        probe_angles_deg=np.array(ANGLES),
        keyphasor_s=np.array([0.5]),
    )
    # A 2x2 solve of condition 1 / sin(89 deg): rounding only (1e-16 relative).
    np.testing.assert_allclose(probe_xy(rec), np.column_stack([x, y]), atol=1e-20)


def test_order_tracking_and_averaging_recover_the_orbit():
    (dwell,) = process_recording(Recording(**_recording()))
    psi = 2 * np.pi * np.arange(1, POINTS_PER_REV + 1) / POINTS_PER_REV
    x, y = _orbit(psi)
    # Cubic-spline error (omega h)^4 / 384 of the 5x harmonic (481 Hz at
    # 20 kHz: 1.4e-6 of its 0.4 um) is 6e-13 m; 1e-11 m (2e-6 of the
    # amplitude) bounds it with margin.
    np.testing.assert_allclose(dwell.orbit, np.column_stack([x, y]), atol=1e-11)
    assert dwell.period == 1 and dwell.n_revolutions == 24
    # the speed is the slope of exact pulse times: rounding only
    assert abs(dwell.speed_hz - 96.2) < 1e-9 * 96.2


def test_scatter_is_the_standard_error_of_the_average():
    # 60 independent noise draws of the same dwell: the spread of the averaged
    # points across draws must be what each draw's scatter says it is.
    noise = 1e-7
    dwells = [
        process_recording(Recording(**_recording(noise=noise, seed=s)))[0]
        for s in range(60)
    ]
    orbits = np.stack([d.orbit for d in dwells])  # (60, P, 2)
    observed = np.mean(np.var(orbits, axis=0, ddof=1))
    predicted = np.mean([np.mean(d.stderr_m**2) for d in dwells])
    # the observed variance pools 59 x 64 degrees of freedom: its relative
    # standard deviation is sqrt(2 / 3776) = 2.3 %; 5 of them is 12 %
    assert abs(observed / predicted - 1) < 0.12, (observed, predicted)
    assert all(d.period == 1 for d in dwells)


def test_period_two_is_detected():
    rec = Recording(**_recording(noise=2e-8, subharmonic=5e-7))
    (dwell,) = process_recording(rec)
    assert dwell.period == 2 and dwell.orbit.shape == (2 * POINTS_PER_REV, 2)


def test_noise_free_period_one():
    # What scatter there is is the spline's error (1e-13 m), below the
    # resolution floor (1e-6 of the RMS): it is not judged as noise, and the
    # smallest period, 1, is taken (the error itself nearly repeats every 8
    # revolutions at this speed and rate, 207.87 samples per revolution).
    (dwell,) = process_recording(Recording(**_recording()))
    assert dwell.period == 1 and np.all(dwell.scatter_m < 1e-12)


def test_a_dwell_that_is_not_periodic_is_refused():
    def tone(t):  # a whirl at 0.381 x the running speed: quasi-periodic
        return 1.5e-6 * np.cos(2 * np.pi * 0.381 * 96.2 * t)

    with pytest.raises(ValueError, match=r"dwell 0 \(96.2 Hz\) is not periodic"):
        process_recording(Recording(**_recording(noise=2e-8, extra=tone)))


def test_csv_round_trip(tmp_path):
    rec = Recording(**_recording(noise=1e-8))
    save_recording(tmp_path / "r.csv", rec)
    back = load_recording(tmp_path / "r.csv")
    # The keyphasor's edges are linear over 4 samples and stored to 6 digits:
    # the midpoint crossing moves by at most 1e-6 of the rise time, 2e-10 s.
    np.testing.assert_allclose(back.keyphasor_s, rec.keyphasor_s, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(back.probe_angles_deg, rec.probe_angles_deg)
    a, b = process_recording(rec)[0], process_recording(back)[0]
    # 1e-9 s of pulse timing is 6e-7 rad of shaft angle: 6e-7 of the orbit
    np.testing.assert_allclose(b.orbit, a.orbit, rtol=0, atol=1e-11)
    save_recording(tmp_path / "r.npz", rec)
    np.testing.assert_array_equal(load_recording(tmp_path / "r.npz").time_s, rec.time_s)


def test_csv_header_is_a_plain_row(tmp_path):
    """The header row is plain, as docs/files.md shows it (pandas reads it with
    comment="#"); a file whose header starts with '# ' (written before) reads
    the same."""
    rec = Recording(**_recording(noise=1e-8))
    save_recording(tmp_path / "r.csv", rec)
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert lines[0].startswith("# probe_angles_deg: ")
    assert lines[1] == "time_s,probe_a_m,probe_b_m,keyphasor,segment"
    old = tmp_path / "old.csv"
    old.write_text("\n".join([lines[0], "# " + lines[1], *lines[2:]]) + "\n")
    a, b = load_recording(tmp_path / "r.csv"), load_recording(old)
    np.testing.assert_array_equal(a.time_s, b.time_s)
    np.testing.assert_array_equal(a.keyphasor_s, b.keyphasor_s)


def _mismatched(arrays):
    arrays["probe_b_m"] = arrays["probe_b_m"][:-3]


def _nan(arrays):
    arrays["probe_a_m"][100] = np.nan


def _no_pulses(arrays):
    arrays["keyphasor_s"] = np.zeros(0)


def _same_angle(arrays):
    arrays["probe_angles_deg"] = np.array([52.0, 52.0])


def _opposite_angle(arrays):
    arrays["probe_angles_deg"] = np.array([52.0, 232.0])


def _one_pulse(arrays):
    arrays["keyphasor_s"] = arrays["keyphasor_s"][:1]


def _backwards(arrays):
    arrays["time_s"][50] = arrays["time_s"][49]


def _run_up(arrays):
    p = arrays["keyphasor_s"]
    arrays["keyphasor_s"] = p[0] + (p - p[0]) * (1 - 0.03 * np.linspace(0, 1, p.size))


BAD = [
    (_mismatched, "'probe_b_m' has 5193 values but 'time_s' has 5196"),
    (_nan, "'probe_a_m' contains NaN or inf (first at index 100)"),
    (_no_pulses, "'keyphasor_s' holds no pulses"),
    (_same_angle, "not at the same or opposite angles"),
    (_opposite_angle, "not at the same or opposite angles"),
    (_one_pulse, "too short for one revolution"),
    (_backwards, "'time_s' must increase strictly"),
    (_run_up, "not a steady dwell"),
]


@pytest.fixture
def untraced(monkeypatch):
    """Make any tracing fail loudly: a bad recording must be refused first."""
    from rubjax._identify import groups

    def boom(*args, **kwargs):
        raise AssertionError("tracing started")

    monkeypatch.setattr(groups, "warm_start_lanes", boom)
    monkeypatch.setattr(groups, "residuals_and_jacobian", boom)


@pytest.mark.parametrize("spoil, match", BAD, ids=[f.__name__ for f, _ in BAD])
def test_bad_recordings(tmp_path, capsys, untraced, spoil, match):
    from rubjax._identify import identify

    arrays = _recording()
    spoil(arrays)
    with pytest.raises(ValueError, match=re.escape(match)):
        identify(Recording(**arrays), model="lateral", contact=FIT_CONTACT)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    assert cli.main(["identify", "--data", str(path), "--free", "mu", "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert err.startswith("rubjax: error: --data") and str(path) in err
    assert match in err and err.count(str(path)) == 1


@pytest.mark.parametrize(
    "text, match",
    [
        ("time_s,probe_a_m,probe_b_m,keyphasor\n0,0,0,0\n", "the first line must be"),
        (
            "# probe_angles_deg: 0, 90\ntime_s,probe_a_m,keyphasor\n0,0,0\n",
            "lacks the column(s) ['probe_b_m']",
        ),
    ],
)
def test_bad_csv(tmp_path, capsys, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=re.escape(match)):
        load_recording(path)
    assert cli.main(["identify", "--data", str(path)]) == 2
    assert match in capsys.readouterr().err


def test_other_dwell_problems():
    few = _recording(n_rev=3)
    with pytest.raises(ValueError, match="3 complete revolution"):
        process_recording(Recording(**few))
    slow = _recording(hz=400.0)
    with pytest.raises(ValueError, match="samples per revolution"):
        process_recording(Recording(**slow))
    gap = _recording()
    keep = np.ones(gap["time_s"].size, bool)
    keep[2000:2010] = False
    gap = {k: (v[keep] if v.size == keep.size else v) for k, v in gap.items()}
    with pytest.raises(ValueError, match="gap of"):
        process_recording(Recording(**gap))


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--candidates", "60:160:x", "--dwells", "2"], "--candidates expects"),
        (["--candidates", "60,-5", "--dwells", "1"], "finite positive speeds"),
        (["--candidates", "60:160:3", "--dwells", "4"], "--dwells must lie in [1, 3]"),
        (["--candidates", "60:160:3", "--dwells", "2", "--free", "mu,nu"], "'nu'"),
    ],
)
def test_design_arguments_refused_before_computing(capsys, untraced, argv, match):
    assert cli.main(["design", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rubjax: error:") and err.count("\n") == 1 and match in err


def test_fixed_phase_holds_alpha():
    from rubjax.cli import build_parser
    from rubjax.cli._identify_options import fit_settings

    argv = ["identify", "--data", "rig.npz", "--fixed-phase", "--set", "alpha=-77"]
    args = build_parser().parse_args(argv)
    assert fit_settings(args)["phase"] is False
