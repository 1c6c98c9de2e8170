"""The lane engine's contract, run over every stepper, controller and method.

As diffrax's `test/helpers.py` lists its solvers, `CASES` lists what runs on
the lane engine (`rubjax._lanes`): every method that runs there, and every
stepper and controller through at least one case (`test_every_plugin_has_a_case`
keeps the lists complete). For each case:

* the lane count (2 lanes with a queue, or 4), the segment length (the loop
  cut into short compiled calls) and the device count (two XLA host devices,
  all cases in one subprocess per tier) leave every output bit for bit
  unchanged;
* `simulate(..., method=m)` equals a one-point `sweep` (bit for bit where
  simulate runs on lanes; `FixedStep` runs its own `lax.scan`, see
  `test_simulate_equals_a_one_point_sweep`);
* a sweep interrupted between checkpointed chunks resumes to the bits of an
  uninterrupted one;
* a bad input is refused with a clear error that names it.

`Reference` (diffrax's `diffeqsolve`, the reference) does not run on lanes:
`sweep` refuses it.

Cost: tiny grids (the lateral model, 5 points, 12 revolutions, 3 kept), and
the same static configuration throughout, so that the checks of a case share
its compiled programs (the lane count and the point count are shapes: each
case compiles for 2 and 4 lanes of 5 points, and for 2 lanes of 1 and 2
points). Only the defaults, `FixedStep()` and `AdaptiveStep()`, are in the
quick subset; the other cases (10-50 s each on 2 cores, mostly compiling)
are marked slow.
"""

from __future__ import annotations

import dataclasses
import inspect
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import rubjax as rj
from rubjax import Status, _lanes
from rubjax import _controller as controllers
from rubjax import _stepper as steppers
from rubjax._chaos.lyapunov import TangentStep
from rubjax._controller import ConstantSteps
from rubjax._controller.base import AbstractController
from rubjax._controller.ode45 import ODE45_PAIR
from rubjax._lanes import run_lanes
from rubjax._methods import AbstractMethod, LaneParts, run_method
from rubjax._recorder.lyapunov import Lyapunov
from rubjax._recorder.samples import Samples
from rubjax._settle import make_settle
from rubjax._stepper import (
    RK4,
    AbstractStepper,
    EmbeddedPair,
    SolverStepper,
    Switching,
    Tangent,
)
from rubjax._sweep import Progress
from rubjax._vector_field import make_model, point_coefficients

MODEL = make_model("lateral")
#: periodic, quasi-periodic and chaotic speeds, and a point started from NaN
S = np.array([0.6, 1.4, 2.85, 3.85, 1.0])
N_REV, N_KEEP = 12, 3
COEFFS = point_coefficients(MODEL, rj.Params(), S)
Y0 = np.zeros((len(S), MODEL.n_state))
Y0[-1] = np.nan
#: what the engine returns that a case's bits are compared on
OUTPUTS = (
    "samples",
    "status",
    "final",
    "revolutions",
    "accepted",
    "rejected",
    "exponents",
)


class StopAtSwitch(rj.AdaptiveStep):
    """`AdaptiveStep` with its tries stopped at the switching surface
    (`Switching(stop=True)`: a try advances only to the crossing, which the
    controller reads from `Step.h_taken`). No public method builds it
    (benchmarks/bench_events.py measures it), so the test builds it here."""

    def lane_parts(self, model):
        parts = rj.AdaptiveStep.lane_parts(self, model)
        return LaneParts(
            model, Switching(EmbeddedPair(self.pair), stop=True), parts.controller
        )


@dataclasses.dataclass(frozen=True)
class Case:
    """One thing that runs on the lanes: a method, through the engine's one
    door (`run_method`); `public` is what `simulate` and `sweep` take to run
    it, where that is not the method itself (the tangents: a fixed-step
    run's Lyapunov exponent)."""

    name: str
    method: AbstractMethod
    slow: bool = False
    params: rj.Params | None = None
    public: dict | None = None

    @property
    def coeffs(self):
        """The points' coefficients (`params`, Table 1 by default)."""
        if self.params is None:
            return COEFFS
        return point_coefficients(MODEL, self.params, S)

    def parts(self):
        """`(stepper, controller)` of the case."""
        p = self.method.lane_parts(MODEL)
        return p.stepper, p.controller

    @property
    def entry(self) -> dict:
        """What `simulate` and `sweep` take to run the case: its method, or
        for the tangents a fixed-step run's Lyapunov exponent."""
        return {"method": self.method} if self.public is None else self.public

    @property
    def param(self):
        marks = (pytest.mark.slow,) if self.slow else ()
        return pytest.param(self, id=self.name, marks=marks)


#: the Lyapunov recorder's tangents on the fixed-step map (`rubjax.lyapunov`)
TANGENT = Tangent(Switching(SolverStepper(RK4())))

CASES = (
    Case("fixed", rj.FixedStep()),
    # damped 20 times more than Table 1 (zeta_l 0.2), so that the first
    # point settles (at revolution 8 of 12) and the others do not
    Case(
        "fixed-settle",
        rj.FixedStep(settle=1e-4),
        slow=True,
        params=rj.Params(zeta_l=0.2),
    ),
    Case("fixed-events", rj.FixedStep(events=True), slow=True),
    Case("adaptive", rj.AdaptiveStep()),
    Case("adaptive-dopri5", rj.AdaptiveStep(pair="dopri5"), slow=True),
    Case("adaptive-events", rj.AdaptiveStep(events=True), slow=True),
    Case("adaptive-stop", StopAtSwitch(), slow=True),
    Case("classic", rj.Classic(), slow=True),
    Case("classic-octave", rj.Classic(flavor="octave"), slow=True),
    Case(
        "tangent",
        TangentStep(),
        slow=True,
        public={"method": rj.FixedStep(), "lyapunov": True},
    ),
)


def engine(case: Case, y0=Y0, **kw) -> dict:
    """Every point of the case on the lane engine: the outputs compared.

    `kw`: `n_lanes`, `n_devices`, `segment_tries`, `on_segment`.
    """
    kw.setdefault("n_lanes", 4)
    kw.setdefault("n_devices", 1)
    r = run_method(
        MODEL, case.method, case.coeffs, n_rev=N_REV, n_keep=N_KEEP, y0=y0, **kw
    )
    return {k: np.asarray(r[k]) for k in OUTPUTS if k in r}


def assert_same_bits(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


_REFERENCE: dict[str, dict] = {}


def reference(case: Case) -> dict:
    """The case on 4 lanes of one device in one call (computed once)."""
    if case.name not in _REFERENCE:
        _REFERENCE[case.name] = engine(case)
    return _REFERENCE[case.name]


# ---------------------------------------------------------------------------
# the lists are complete


def _concrete(module, base) -> set[type]:
    return {
        v
        for v in vars(module).values()
        if inspect.isclass(v) and issubclass(v, base) and not inspect.isabstract(v)
    }


def _stepper_classes(stepper) -> set[type]:
    """The stepper's class and those of the steppers it wraps."""
    out = {type(stepper)}
    inner = getattr(stepper, "stepper", None)
    return out | (_stepper_classes(inner) if inner is not None else set())


def test_every_plugin_has_a_case():
    """Every stepper, controller and lane method of rubjax runs in a case
    (a new one must join `CASES`); every embedded pair too."""
    got_steppers, got_controllers, pairs = set(), set(), set()
    for case in CASES:
        stepper, controller = case.parts()
        got_steppers |= _stepper_classes(stepper)
        got_controllers.add(type(controller))
        s = stepper
        while s is not None:
            if isinstance(s, EmbeddedPair):
                pairs.add(s.name)
            s = getattr(s, "stepper", None)
    assert got_steppers == _concrete(steppers, AbstractStepper)
    assert got_controllers == _concrete(controllers, AbstractController)
    assert pairs == set(steppers.pair.TABLEAUX)
    lane_methods = {
        m
        for m in (getattr(rj, name) for name in rj.__all__)  # imported on first use
        if isinstance(m, type)
        and issubclass(m, AbstractMethod)
        and not inspect.isabstract(m)
        and m().lane_parts(MODEL) is not None
    }
    assert lane_methods <= {type(c.method) for c in CASES}
    assert any(getattr(c.method, "settle", None) for c in CASES)
    assert ODE45_PAIR == rj.Classic().lane_parts(MODEL).stepper


# ---------------------------------------------------------------------------
# lanes, segments, devices


@pytest.mark.parametrize("case", [c.param for c in CASES])
def test_results_do_not_depend_on_the_lane_count(case):
    ref = reference(case)
    assert list(ref["status"]) == [0, 0, 0, 0, Status.NONFINITE]
    assert np.all(np.isfinite(ref["samples"][:4]))
    if getattr(case.method, "settle", None):
        assert list(ref["revolutions"]) == [8, N_REV, N_REV, N_REV, 0]
    assert_same_bits(engine(case, n_lanes=2), ref)


@pytest.mark.parametrize("case", [c.param for c in CASES])
def test_results_do_not_depend_on_the_segments(case, monkeypatch):
    """Short compiled calls (30 tries per lane at first, never lengthened)
    against one call to the end."""
    monkeypatch.setattr(_lanes, "SEGMENT_S", 0.0)
    calls = []
    seg = engine(case, segment_tries=30, on_segment=lambda *a: calls.append(a))
    assert len(calls) >= 3 and calls[-1][0] == len(S)
    assert_same_bits(seg, reference(case))


#: cases whose results move in the last bits between one XLA host device and
#: two (at d4b61f9 already, before the interfaces closed): the 2-device
#: program's arithmetic differs from the 1-device one's for Switching steps
#: under PIController, the MATLAB flavour of Ode45 and Tangent(Switching)
#: under ConstantSteps, while 2 lanes and 4 lanes of one device agree. Strict
#: xfails: a fix shows up as an unexpected pass.
DEVICE_DEPENDENT = {"adaptive-events", "adaptive-stop", "classic", "tangent"}

_DEVICE_SCRIPT = """
import sys
import numpy as np
sys.path.insert(0, {tests!r})
import jax
import test_lane_contract as t
assert len(jax.devices()) == 2
out = {{}}
for case in t.CASES:
    if case.slow == {slow}:
        for k, v in t.engine(case, n_devices=2).items():
            out[f"{{case.name}}/{{k}}"] = v
np.savez({path!r}, **out)
"""

_DEVICE_RUNS: dict[bool, dict] = {}


def device_runs(slow: bool, tmp_dir: Path) -> dict:
    """Every case of a tier (`Case.slow`) on two XLA host devices, in one
    subprocess (the device count is set before JAX starts)."""
    if slow not in _DEVICE_RUNS:
        path = tmp_dir / "out.npz"
        tests = str(Path(__file__).resolve().parent)
        script = _DEVICE_SCRIPT.format(tests=tests, slow=slow, path=str(path))
        env = dict(os.environ)
        env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
        env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1])
        proc = subprocess.run(
            [sys.executable, "-c", textwrap.dedent(script)],
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        with np.load(path) as f:
            _DEVICE_RUNS[slow] = {k: f[k] for k in f.files}
    return _DEVICE_RUNS[slow]


def _device_param(case: Case):
    marks = [pytest.mark.slow] if case.slow else []
    if case.name in DEVICE_DEPENDENT:
        reason = "moves in the last bits between 1 and 2 devices (DEVICE_DEPENDENT)"
        marks.append(pytest.mark.xfail(strict=True, reason=reason))
    return pytest.param(case, id=case.name, marks=marks)


@pytest.mark.parametrize("case", [_device_param(c) for c in CASES])
def test_results_do_not_depend_on_the_device_count(case, tmp_path_factory):
    """Two XLA host devices (2 lanes each, in a subprocess) against one (4
    lanes, here)."""
    runs = device_runs(case.slow, tmp_path_factory.mktemp("devices"))
    two = {k.split("/")[1]: v for k, v in runs.items() if k.split("/")[0] == case.name}
    assert_same_bits(two, reference(case))


# ---------------------------------------------------------------------------
# simulate and sweep; checkpoints

SIMULATE_KW = dict(model="lateral", n_rev=N_REV, n_keep=N_KEEP)
SWEEP_KW = {**SIMULATE_KW, "progress": False}


@pytest.mark.parametrize("case", [c.param for c in CASES])
def test_simulate_equals_a_one_point_sweep(case):
    """`simulate` at one speed against the `sweep` of that speed alone.

    On lanes (every method but `FixedStep`) `simulate` runs the sweep's
    program on two lanes, one idle: the same bits. `FixedStep`'s `simulate`
    is its own `lax.scan` (differentiable), with the lanes' arithmetic (the
    same steps at t0 = k h since the revolution's start) but another XLA
    fusion of it: the samples agree to rounding, not bit for bit (measured
    2e-13 of the amplitude here), and are held to 1e-12 of it, as
    tests/test_sweep.py holds them at 200 revolutions; settling (`settle`)
    does not end a point within 12 revolutions from rest at Table 1's
    damping, so the sweep integrates them all as `simulate` does. Lyapunov
    exponents run on lanes in both: the same bits.
    """
    s = float(S[1])
    sol = rj.simulate(s=s, **case.entry, **SIMULATE_KW)
    res = rj.sweep(over={"s": [s]}, **case.entry, **SWEEP_KW)
    assert int(sol.status) == int(res.status[0]) == 0
    got, want = res.samples[0], np.asarray(sol.state)
    if sol.lyapunov is not None:
        np.testing.assert_array_equal(sol.lyapunov, res.lyapunov[0])
    if case.entry["method"].traceable:
        amp = np.abs(want[:, :2]).max()
        np.testing.assert_allclose(got[:, :2], want[:, :2], rtol=0, atol=1e-12 * amp)
        # Velocities scale with the contact frequency Omega2 ~ 1.9e3 rad/s.
        vel = 1e-12 * amp * float(rj.Params().Omega2)
        np.testing.assert_allclose(got[:, 2:], want[:, 2:], rtol=0, atol=vel)
        if res.revolutions is not None:
            assert res.revolutions[0] == N_REV
    else:
        np.testing.assert_array_equal(got, want)


class _StopAfter(Progress):
    """Raises KeyboardInterrupt at the first progress report after `n` points."""

    def __init__(self, n_points, n):
        super().__init__(n_points, enabled=False)
        self.n = n

    def update(self, points, work_done, final=False):
        if self.base_points >= self.n:
            raise KeyboardInterrupt


def _assert_same_sweep(a, b):
    for k in ("samples", "status", "final", "n_steps", "revolutions", "lyapunov"):
        x, y = getattr(a, k), getattr(b, k)
        if x is None or y is None:
            assert x is y, k
        else:
            np.testing.assert_array_equal(x, y, err_msg=k)


@pytest.mark.parametrize("case", [c.param for c in CASES])
def test_resumed_sweep_equals_an_uninterrupted_one(case, tmp_path):
    """Interrupted after its first chunk of two points, then resumed."""
    grid = {"s": S[:4]}
    kw = {**SWEEP_KW, **case.entry, "chunk_size": 2}
    whole = rj.sweep(over=grid, **kw)
    ck = tmp_path / "ck"
    with pytest.raises(KeyboardInterrupt):
        rj.sweep(over=grid, checkpoint=ck, **{**kw, "progress": _StopAfter(4, 2)})
    assert [p.name for p in sorted(ck.glob("chunk_*.npz"))] == ["chunk_00000.npz"]
    _assert_same_sweep(rj.sweep(over=grid, checkpoint=ck, resume=True, **kw), whole)


# ---------------------------------------------------------------------------
# bad inputs


def _ode45_with_another_pair():
    """Ode45 weighs the stages of ode45's own pair: any other is refused."""
    controller = rj.Classic().controller()
    ones = np.ones(len(S), int)
    run_lanes(
        MODEL, EmbeddedPair("tsit5"), controller, COEFFS, n_steps=ones, n_rev=2,
        n_keep=1,
    )  # fmt: skip


def _tangents_that_settle():
    """Tangents cannot be filled in where a point settles early."""
    steps = np.full(len(S), 48)
    run_lanes(
        MODEL, TANGENT, ConstantSteps(), COEFFS, n_steps=steps, n_rev=2, n_keep=1,
        recorders=(Samples(), Lyapunov()), settle=make_settle(1e-6),
    )  # fmt: skip


def _instants_between_steps():
    """With fixed steps a recorded orbit's instants must fall on steps."""
    ConstantSteps().for_points(np.array([48]), np.array([5]), ())


#: per case, inputs its parts refuse: (call, error, what the message names)
BAD = {
    "fixed": [
        (lambda: rj.FixedStep(steps_per_period=2), ValueError, "'steps_per_period'"),
        (_instants_between_steps, ValueError, "instants per revolution must divide"),
    ],
    "fixed-settle": [(lambda: rj.FixedStep(settle=0.5), ValueError, "'settle'")],
    "fixed-events": [
        (lambda: rj.FixedStep(steps_per_period=4.5), TypeError, "'steps_per_period'")
    ],
    "adaptive": [
        (lambda: rj.AdaptiveStep(rtol=0.0), ValueError, "'rtol'"),
        (lambda: rj.AdaptiveStep(factormax=0.5), ValueError, "'factormax'"),
    ],
    "adaptive-dopri5": [(lambda: rj.AdaptiveStep(pair="rk4"), ValueError, "'pair'")],
    "adaptive-events": [
        (lambda: rj.AdaptiveStep(events=True, atol=1.0), ValueError, "'atol'")
    ],
    "adaptive-stop": [(lambda: StopAtSwitch(max_steps=0), ValueError, "'max_steps'")],
    "classic": [
        (lambda: rj.Classic(rtol=-1.0), ValueError, "'rtol'"),
        (_ode45_with_another_pair, TypeError, "Ode45 drives only the stepper"),
    ],
    "classic-octave": [
        (lambda: rj.Classic(flavor="julia"), ValueError, "unknown flavor 'julia'")
    ],
    "tangent": [(_tangents_that_settle, ValueError, "'settle'")],
}


def test_every_case_has_a_bad_input():
    assert set(BAD) == {c.name for c in CASES}


@pytest.mark.parametrize("case", [c.param for c in CASES])
def test_bad_inputs_are_refused(case):
    for call, error, match in BAD[case.name]:
        with pytest.raises(error, match=match):
            call()
    # the engine's door: initial states of the wrong shape
    with pytest.raises(ValueError, match="'y0'"):
        engine(case, y0=np.zeros((len(S), MODEL.n_state + 1)))
    if case.public is None:
        with pytest.raises(ValueError, match="'n_keep'"):
            rj.simulate(s=1.0, method=case.method, **{**SIMULATE_KW, "n_keep": 13})


def test_a_method_not_on_lanes_is_refused_by_sweep():
    """`Reference` (diffrax's diffeqsolve) runs `simulate` only."""
    with pytest.raises(TypeError, match="sweep's 'method' must be"):
        rj.sweep(over={"s": [1.0]}, method=rj.Reference(), **SWEEP_KW)
    with pytest.raises(TypeError, match="'method' must run on the lane engine"):
        run_method(MODEL, rj.Reference(), COEFFS, n_rev=2, n_keep=1)
