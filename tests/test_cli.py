"""The `rubjax` command line as a package: structure, shared options, methods,
checkpoints by default, output checks before computing, and user-facing
messages.

Almost everything runs `rubjax.cli.main` in-process; the library's compute
functions are replaced by stubs wherever a test is about what happens before
or after computing. Subprocesses check `python -m rubjax.cli` and
`python -m rubjax`, and that a bad argument is answered without importing
JAX (each a fraction of a second, as none imports JAX).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import types
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

import rubjax
from rubjax import SweepResult, _io
from rubjax.cli import build_parser, main
from rubjax.cli._method_options import method_from_args

CLI_DIR = Path(rubjax.cli.__file__).parent
ROOT = Path(__file__).resolve().parents[1]
SUBCOMMANDS = {
    "simulate",
    "sweep",
    "figure3",
    "figure4",
    "figures",
    "identify",
    "design",
    "analyse",
    "branches",
    "bifset",
    "basins",
    "waterfall",
    "runup",
    "risk",
    "sensitivity",
    "redesign",
}
SHARED = (
    "--width",
    "--rts",
    "--kt-length",
    "--set",
    "--model",
    "--contact",
    "--equations",
    "--n-rev",
    "--n-keep",
    "--method",
    "--rtol",
    "--atol",
    "--steps-per-period",
    "--state-form",
    "--flavor",
    "--checkpoint",
    "--resume",
    "--keep-going",
)
TINY = ["--n-rev", "2", "--n-keep", "1"]
ENTRY_FILES = ("__init__.py", "__main__.py")  # these import main on purpose
SWEEP = ["sweep", "--param", "s", "--values", "1,2"]


@pytest.fixture
def cli(cli_text):
    """Run main() in tmp_path; return (status, stdout, stderr lines)."""

    def run(argv):
        code, out, err = cli_text(argv)
        return code, out, err.strip().splitlines()

    return run


def _one_error_line(code, err, match: str = "") -> str:
    assert code == 2, err
    assert len(err) == 1, err
    assert err[0].startswith("rubjax: error: "), err
    assert "internal error" not in err[0] and "Traceback" not in err[0]
    assert match in err[0], err[0]
    return err[0]


@pytest.fixture
def no_compute(monkeypatch):
    """Make every compute entry point fail loudly: a check must stop first."""

    def boom(*args, **kwargs):
        raise AssertionError("computing started")

    import rubjax._identify
    import rubjax._solve
    import rubjax._sweep
    import rubjax.figures

    for module, name in (
        (rubjax._solve, "simulate"),
        (rubjax._sweep, "sweep"),
        (rubjax.figures, "figure3"),
        (rubjax.figures, "figure4"),
        (rubjax._identify, "synthesize"),
        (rubjax._identify, "identify"),
    ):
        monkeypatch.setattr(module, name, boom)


# ---------------------------------------------------------------------------
# the package: entry points, registration, no second CLIError


def _env():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["PYTHONPATH"] = str(ROOT)
    return env


@pytest.mark.parametrize(
    ("entry", "argv", "match"),
    [
        # a CLIError raised in a subcommand module (a second copy of the CLI
        # module used to define a second CLIError: "internal error")
        (
            "rubjax.cli",
            ["sweep", "--param", "s", "--values", "1,2", "--out", "a.txt"],
            "--out must end in .npz or .nc",
        ),
        (
            "rubjax",
            ["simulate", "--s", "1", "--n-kep", "2", "--out", "a.npz"],
            "did you mean '--n-keep'",
        ),
    ],
)
def test_python_m_user_error_is_one_line(tmp_path, entry, argv, match):
    proc = subprocess.run(
        [sys.executable, "-m", entry, *argv],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    _one_error_line(proc.returncode, proc.stderr.strip().splitlines(), match)
    assert not any(tmp_path.iterdir())


def test_console_script_points_at_main():
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert project["project"]["scripts"]["rubjax"] == "rubjax.cli:main"
    (ep,) = metadata.entry_points(group="console_scripts", name="rubjax")
    assert ep.value == "rubjax.cli:main" and ep.load() is main


def test_every_subcommand_registers():
    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    assert set(sub.choices) == SUBCOMMANDS


def test_registration_failure_surfaces(monkeypatch):
    from rubjax.cli import identify

    def broken(sub):
        raise RuntimeError("identify failed to register")

    monkeypatch.setattr(identify, "register", broken)
    with pytest.raises(RuntimeError, match="failed to register"):
        build_parser()


def test_no_module_imports_main_back_and_no_silent_import_errors():
    forbidden = {"._main", "rubjax.cli", "rubjax.cli._main", "..cli"}
    for path in CLI_DIR.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and path.name not in ENTRY_FILES:
                target = "." * node.level + (node.module or "")
                names = {a.name for a in node.names}
                assert target not in forbidden, f"{path.name} imports {target}"
                assert not (target == "." and "_main" in names), path.name
            if isinstance(node, ast.ExceptHandler) and node.type is not None:
                caught = ast.unparse(node.type)
                assert "ImportError" not in caught, f"{path.name}: except {caught}"


# ---------------------------------------------------------------------------
# each shared option is declared once


def test_shared_options_are_declared_once_in_the_source():
    counts = dict.fromkeys(SHARED, 0)
    for path in CLI_DIR.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.Call)
                and getattr(node.func, "attr", None) == "add_argument"
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and node.args[0].value in counts
            ):
                counts[node.args[0].value] += 1
    assert counts == dict.fromkeys(SHARED, 1)


def _option_actions():
    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    found: dict[str, dict[str, object]] = {}
    for name, sp in sub.choices.items():
        for action in sp._actions:
            for opt in action.option_strings:
                found.setdefault(opt, {})[name] = action
    return found


def test_shared_options_agree_across_subcommands():
    found = _option_actions()
    for opt in SHARED:
        actions = list(found[opt].values())
        for a in actions[1:]:
            assert (a.dest, a.type, a.choices, a.nargs) == (
                actions[0].dest,
                actions[0].type,
                actions[0].choices,
                actions[0].nargs,
            ), opt
    assert {a.default for a in found["--width"].values()} == {None}
    assert "5e-08" in found["--width"]["identify"].help  # identify's own default
    # one default model and contact law everywhere, identify included
    assert {a.default for a in found["--model"].values()} == {"torsional"}
    assert {a.default for a in found["--contact"].values()} == {"switched"}
    methods = set(found["--method"])
    assert methods == {"simulate", "sweep", "figure3", "figure4", "figures"}
    assert {a.default for a in found["--method"].values()} == {"adaptive"}
    # options a command would ignore are not offered
    assert "figure4" not in found["--rts"]
    assert not {"figure3", "figure4", "figures"} & set(found["--contact"])
    assert "identify" not in found["--equations"]


def _api_functions():
    """subcommand -> the library functions whose keywords its options set."""
    import rubjax.figures
    import rubjax.plot

    return {
        "simulate": (rubjax.simulate,),
        "sweep": (rubjax.sweep,),
        "figure3": (rubjax.figures.figure3,),
        "figure4": (rubjax.figures.figure4,),
        "figures": (rubjax.figures.figure3, rubjax.figures.figure4),
        "analyse": (rubjax.simulate, rubjax.classify),
        "basins": (rubjax.basins,),
        "branches": (rubjax.continuation,),
        "waterfall": (rubjax.waterfall, rubjax.plot.waterfall),
        "runup": (rubjax.runup, rubjax.plot.runup),
        "identify": (rubjax.identify,),
    }


def _as_option_value(value):
    """A library default as the option holds it (a contact law by its name, a
    list of names comma-separated)."""
    if isinstance(value, tuple) and all(isinstance(v, str) for v in value):
        return ",".join(value)
    return getattr(value, "name", value)


def test_defaults_are_the_librarys():
    """Every option that sets a keyword of the function its command calls has
    that function's default, so a command line means what the call means.

    --method is the exception: the command line names a method (adaptive by
    default), while the library's None means its own choice (simulate:
    FixedStep, so that jit, vmap and grad pass through; sweep and figures:
    AdaptiveStep).
    """
    import inspect

    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    checked = set()
    for name, functions in _api_functions().items():
        for fn in functions:
            params = inspect.signature(fn).parameters
            for action in sub.choices[name]._actions:
                p = params.get(action.dest)
                if p is None or p.default is p.empty or action.required:
                    continue
                if action.dest == "method":
                    continue
                assert action.default == _as_option_value(p.default), (
                    name,
                    action.dest,
                )
                checked.add((name, action.dest))
    # the defaults that differed before they were read from the library
    assert {("basins", "model"), ("branches", "model"), ("branches", "s")} <= checked


def test_attractor_commands_say_which_contact_law_and_why():
    found = _option_actions()["--contact"]
    for name in ("analyse", "basins", "branches"):
        text = found[name].help
        assert text.startswith("default switched: the paper's law"), name
        assert "cut at the switch" in text and "smooth" in text, name
    assert found["simulate"].help == "default switched"


# ---------------------------------------------------------------------------
# method options


def _method(*extra):
    args = build_parser().parse_args(["simulate", "--s", "1", "--out", "a.npz", *extra])
    return method_from_args(args)


def test_method_objects():
    m = _method("--method", "fixed", "--steps-per-period", "64")
    assert isinstance(m, rubjax.FixedStep) and m.steps_per_period == 64
    assert _method("--method", "fixed") == rubjax.FixedStep()
    m = _method("--method", "reference", "--rtol", "1e-7", "--atol", "1e-8")
    assert isinstance(m, rubjax.Reference) and (m.rtol, m.atol) == (1e-7, 1e-8)
    m = _method("--rtol", "1e-6")
    assert isinstance(m, rubjax.AdaptiveStep) and m.rtol == 1e-6
    m = _method("--method", "classic", "--state-form", "phi")
    assert isinstance(m, rubjax.Classic) and m.state_form == "phi"
    assert m.flavor == rubjax.Classic().flavor == "matlab"
    m = _method("--method", "classic", "--flavor", "octave")
    assert isinstance(m, rubjax.Classic) and m.flavor == "octave"
    assert m.state_form == rubjax.Classic().state_form


def test_flavor_reaches_the_classic_integrator_and_the_file(cli, tmp_path):
    """`--flavor octave` runs GNU Octave's ode45 (the cross-check of the
    MATLAB emulation) and the file's metadata says so."""
    argv = ["simulate", "--s", "1.4", "--model", "lateral", *TINY, "--method"]
    code, _, err = cli([*argv, "classic", "--flavor", "octave", "--out", "o.npz"])
    assert code == 0, err
    _, meta = _io.load_npz(tmp_path / "o.npz")
    assert meta["method"]["kind"] == "classic"
    assert meta["method"]["solver"] == "ode45 (octave)"
    code, _, err = cli([*argv, "classic", "--flavor", "scilab", "--out", "s.npz"])
    _one_error_line(code, err, "argument --flavor: invalid choice: 'scilab'")
    assert "'matlab', 'octave'" in err[0]


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--state-form", "twist"], "--state-form applies only with --method classic"),
        (["--flavor", "octave"], "--flavor applies only with --method classic"),
        (
            ["--method", "fixed", "--flavor", "matlab"],
            "--flavor applies only with --method classic (not fixed)",
        ),
        (["--steps-per-period", "64"], "--steps-per-period applies only with --method"),
        (
            ["--method", "reference", "--steps-per-period", "64"],
            "--steps-per-period applies only",
        ),
        (
            ["--method", "fixed", "--rtol", "1e-6"],
            "--rtol applies only to the adaptive",
        ),
        (["--method", "fixed", "--atol", "1e-6"], "--atol applies only"),
        (["--method", "reference", "--rtol", "0"], "--rtol must lie in (0, 1)"),
        (["--method", "reference", "--atol", "inf"], "--atol must lie in (0, inf)"),
    ],
)
def test_method_option_refusals(cli, no_compute, extra, match):
    for argv in (
        ["simulate", "--s", "1", *extra, "--out", "a.npz"],
        ["figure3", "--reduced", *extra, "--out", "d"],
        ["sweep", "--param", "s", "--values", "1,2", *extra, "--out", "a.npz"],
    ):
        code, _, err = cli(argv)
        _one_error_line(code, err, match)


# ---------------------------------------------------------------------------
# checkpoints by default


def test_sweep_checkpoints_by_default_and_resumes_without_checkpoint(
    cli, tmp_path, monkeypatch
):
    import rubjax._sweep

    real = rubjax._sweep.sweep
    seen = []

    def interrupted(*args, **kwargs):
        r = real(*args, **kwargs)
        seen.append((kwargs["checkpoint"], kwargs["resume"]))
        assert any(Path(kwargs["checkpoint"]).glob("chunk_*.npz"))
        if not kwargs["resume"]:
            raise KeyboardInterrupt  # as if killed after the last chunk
        return r

    monkeypatch.setattr(rubjax._sweep, "sweep", interrupted)
    argv = ["sweep", "--param", "s", "--values", "1,2", *TINY, "--method", "fixed"]
    ck = tmp_path / "s.npz.partial"
    code, _, err = cli([*argv, "--chunk-size", "1", "--out", "s.npz"])
    assert code == 130
    assert err[-1] == (
        f"rubjax: interrupted; finished chunks are in {ck.name} (rerun with --resume)"
    )
    assert ck.is_dir() and not (tmp_path / "s.npz").exists()
    # a rerun without --resume does not silently restart over the chunks
    code, _, err = cli([*argv, "--chunk-size", "1", "--out", "s.npz"])
    _one_error_line(code, err, "add --resume")
    code, _, err = cli([*argv, "--chunk-size", "1", "--resume", "--out", "s.npz"])
    assert code == 0, err
    assert seen == [(Path(ck.name), False), (Path(ck.name), True)]
    assert not ck.exists()  # removed on success
    assert SweepResult.load(tmp_path / "s.npz").samples.shape[0] == 2


def test_figures_checkpoint_by_default_into_out_partial(cli, tmp_path, monkeypatch):
    import rubjax.figures

    seen = {}

    def fake(name):
        def run(out, **kw):
            ck = Path(kw["checkpoint"])
            (ck / name).mkdir(parents=True)
            (ck / name / "chunk_00000.npz").write_bytes(b"")
            seen[name] = ck
            r = types.SimpleNamespace(status=np.zeros(2, dtype=np.int32))
            return {"lateral": r, "torsional": r} if name == "figure3" else r

        return run

    for name in ("figure3", "figure4"):
        monkeypatch.setattr(rubjax.figures, name, fake(name))
    code, out, err = cli(["figures", "--reduced", "--out", "d"])
    assert code == 0, err
    assert seen == dict.fromkeys(("figure3", "figure4"), Path("d/.partial/figures"))
    assert "figure 3:" in out and "figure 4:" in out
    assert not (tmp_path / "d" / ".partial").exists()


@pytest.mark.parametrize("fails", [False, True])
def test_jax_cache_write_failures_are_held_back(cli, monkeypatch, fails):
    """JAX's warnings that its compilation cache could not be written (two
    lines per program) become one line after a run that succeeds, and none
    after one that fails: its own error line says what matters."""
    import warnings

    import rubjax.figures

    def run(out, **kw):
        for name in ("jit_a", "jit_b"):
            warnings.warn(
                "Error writing persistent compilation cache entry for "
                f"'{name}': OSError: [Errno 28] No space left on device",
                stacklevel=1,  # as JAX does: the warning is located at its call
            )
        if fails:
            raise OSError(28, "No space left on device")
        r = types.SimpleNamespace(status=np.zeros(2, dtype=np.int32))
        return {"lateral": r, "torsional": r}

    monkeypatch.setattr(rubjax.figures, "figure3", run)
    code, _, err = cli(["figure3", "--reduced", "--quiet", "--out", "d"])
    if fails:
        _one_error_line(code, err, "No space left on device")
    else:
        assert code == 0 and err == [
            "rubjax: warning: JAX could not write 2 compiled program(s) to its "
            "compilation cache ([Errno 28] No space left on device); later runs "
            "compile them again"
        ]


def test_figure_write_failure_keeps_the_checkpoint_and_says_so(
    cli, tmp_path, monkeypatch
):
    import rubjax.figures

    def fails_to_write(out, **kw):
        ck = Path(kw["checkpoint"]) / "figure3_lateral"
        ck.mkdir(parents=True)
        (ck / "chunk_00000.npz").write_bytes(b"")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rubjax.figures, "figure3", fails_to_write)
    code, _, err = cli(["figure3", "--reduced", "--out", "d"])
    assert code == 1 and len(err) == 1
    assert "could not write into 'd'" in err[0] and "No space left" in err[0]
    assert "kept in 'd/.partial/figure3'" in err[0] and "--resume" in err[0]
    assert (tmp_path / "d/.partial/figure3/figure3_lateral/chunk_00000.npz").exists()


def test_failure_before_any_chunk_removes_the_default_folder(cli, tmp_path):
    code, _, err = cli([*SWEEP, *TINY, "--devices", "999", "--out", "s.npz"])
    _one_error_line(code, err, "'devices'")
    assert not any(tmp_path.iterdir())


# ---------------------------------------------------------------------------
# output locations are checked before computing; results are never lost


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["simulate", "--s", "1", "--out", "blocker/a.npz"], "'blocker' is a file"),
        (["simulate", "--s", "1", "--out", "blocker"], "--out must end in .npz"),
        (
            ["sweep", "--param", "s", "--values", "1,2", "--out", "blocker/a.npz"],
            "'blocker' is a file",
        ),
        (
            [*SWEEP, "--checkpoint", "blocker", "--out", "a.npz"],
            "--checkpoint 'blocker' is a file, not a folder",
        ),
        (["figure3", "--out", "blocker"], "--out 'blocker' is a file, not a folder"),
        (["figure4", "--out", "blocker/sub"], "'blocker' is a file"),
        (["figures", "--out", "taken"], "'figure3.png' there is a folder"),
        (
            ["identify", "--synthetic", "--save-data", "blocker/d.npz"],
            "'blocker' is a file",
        ),
        (["identify", "--synthetic", "--save-data", "d.txt"], "--save-data must end"),
    ],
)
def test_unwritable_output_fails_before_computing(
    cli, tmp_path, no_compute, argv, match
):
    (tmp_path / "blocker").write_text("a file where a folder should be")
    (tmp_path / "taken" / "figure3.png").mkdir(parents=True)
    code, _, err = cli(argv)
    _one_error_line(code, err, match)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker", "taken"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder_fails_before_computing(cli, tmp_path, no_compute):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        code, _, err = cli(["figure3", "--out", "ro/out"])
    finally:
        ro.chmod(0o700)
    _one_error_line(code, err, "cannot be written")


def test_write_failure_after_computing_saves_a_fallback(cli, tmp_path, monkeypatch):
    real = _io.save_npz

    def refuse_target(path, meta, **arrays):
        if Path(path).name == "a.npz":
            raise OSError(28, "No space left on device")
        return real(path, meta, **arrays)

    monkeypatch.setattr(_io, "save_npz", refuse_target)
    argv = ["simulate", "--s", "1.4", "--model", "lateral", *TINY, "--method", "fixed"]
    code, _, err = cli([*argv, "--out", "a.npz"])
    assert code == 1 and len(err) == 1, err
    assert err[0].startswith("rubjax: error: could not write 'a.npz' (")
    (fallback,) = tmp_path.glob("rubjax-simulate-*.npz")
    assert f"saved to {str(fallback)!r} instead" in err[0]
    arrays, meta = _io.load_npz(fallback)
    assert arrays["y"].shape == (1,) and meta["protocol"]["n_rev"] == 2


# ---------------------------------------------------------------------------
# messages in the user's terms


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (
            ["--set", "mu=inf"],
            "--set mu=inf: parameter 'mu' (Coulomb friction coefficient) must be "
            "finite, got inf; allowed range [0, inf)",
        ),
        (["--set", "beta=-inf"], "allowed range (0, 1]"),
        (["--rts", "inf"], "--rts inf: parameter 'rts'"),
        (["--rts", "1", "--set", "rts=2"], "--rts or --set rts, not both"),
    ],
)
def test_infinite_parameter_message(cli, no_compute, argv, match):
    code, _, err = cli(["simulate", "--s", "1", *argv, "--out", "a.npz"])
    line = _one_error_line(code, err, match)
    assert "Array(" not in line


def test_swept_parameter_is_not_also_set(cli, no_compute):
    base = ["sweep", "--param", "rts", "--values", "1,2", "--out", "a.npz"]
    _one_error_line(*cli([*base, "--rts", "2"])[::2], "drop --rts")
    _one_error_line(*cli([*base, "--set", "rts=2"])[::2], "drop --set rts")
    _one_error_line(
        *cli(["figure4", "--set", "rts=2", "--out", "d"])[::2], "drop --set rts"
    )


def test_identify_data_that_is_not_npz(cli, tmp_path, no_compute):
    (tmp_path / "m.npz").write_text("speed,x,y\n")
    np.savez(tmp_path / "o.npz", speeds_hz=np.array([{}], dtype=object))
    for name, match in (("m.npz", "is not a .npz file"), ("o.npz", "pickled")):
        code, _, err = cli(["identify", "--data", name])
        line = _one_error_line(code, err, match)
        assert "allow_pickle" not in line and "pickle.load" not in line, line
    argv = ["identify", "--data", "m.npz", "--set", "mu=0.3", "--init-mu", "0.2"]
    code, _, err = cli(argv)
    _one_error_line(code, err, "--set mu=... or --init-mu, not both")


def test_negative_numbers_after_a_space_are_values():
    """`--x0 -1e-5,1e-5` (as the README writes it) is a value, not an option."""
    parser = build_parser()
    for argv in (
        [
            "basins",
            "--s",
            "2.5",
            "--x0",
            "-1e-5,1e-5",
            "--y0",
            "-2e-5,1e-5",
            "--out",
            "b",
        ],
        ["basins", "--s", "2.5", "--x0=-1e-5,1e-5", "--y0=-2e-5,1e-5", "--out", "b"],
    ):
        args = parser.parse_args(argv)
        assert args.x0 == (-1e-5, 1e-5) and args.y0 == (-2e-5, 1e-5)


def test_an_unknown_option_is_suggested_from_its_own_subcommand(cli):
    """The suggestion comes from the subcommand typed: an option that only
    another subcommand has is reported as unknown, not 'did you mean' itself."""
    code, _, err = cli(["simulate", "--s", "1", "--out", "a.npz", "--n-kep", "2"])
    assert "did you mean '--n-keep'" in _one_error_line(code, err)
    code, _, err = cli(["figure3", "--out", "d", "--x0", "1e-5,1e-5"])
    line = _one_error_line(code, err, "unrecognized arguments: --x0")
    assert "did you mean '--x0'" not in line


def test_warnings_are_one_line_without_source(cli, monkeypatch):
    """A warning raised while a command runs is shown as one `rubjax: warning:`
    line: no file path of the installed package and no source line."""
    import warnings

    import rubjax.figures

    def run(out, **kw):
        warnings.warn(
            "the step did not\nconverge at 3 points", UserWarning, stacklevel=1
        )
        r = types.SimpleNamespace(status=np.zeros(2, dtype=np.int32))
        return {"lateral": r, "torsional": r}

    monkeypatch.setattr(rubjax.figures, "figure3", run)
    code, _, err = cli(["figure3", "--reduced", "--quiet", "--out", "d"])
    assert code == 0
    assert err == ["rubjax: warning: the step did not converge at 3 points"]


# ---------------------------------------------------------------------------
# a bad argument is answered before JAX is imported

OUT = ["--out", "a.npz"]

#: what a bad command line must not import (JAX's start-up is most of a
#: second even on a quiet machine, and many seconds under load)
HEAVY = ("jax", "equinox", "diffrax", "scipy", "matplotlib")

_MAIN_THEN_MODULES = f"""\
import json, sys
import rubjax.cli
try:
    code = rubjax.cli.main(sys.argv[1:])
except SystemExit as exit_:
    code = exit_.code
heavy = [m for m in {HEAVY!r} if m in sys.modules]
print(json.dumps(dict(code=code, heavy=heavy)))
"""


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["simulate", "--s", "-1", "--out", "a.npz"], "argument --s: 's' must lie in"),
        (["simulate", "--s", "nan", "--out", "a.npz"], "'s' must be finite"),
        (["simulate", "--s", "1"], "the following arguments are required: --out"),
        ([*SWEEP, "--mu", "2", "--out", "a.npz"], "unrecognized arguments: --mu 2"),
        (["simulate", "--s", "1", "--n-kep", "2", "--out", "a.npz"], "'--n-keep'"),
        (["simulat", "--s", "1"], "invalid choice: 'simulat'"),
        (
            ["basins", "--s", "2.5", "--grid", "0", "--out", "bs"],
            "argument --grid: must be at least 1, got 0",
        ),
        (["simulate", "--s", "1", "--set", "mu=-1", "--out", "a.npz"], "'mu'"),
        (["simulate", "--s", "1", "--rts", "0", "--out", "a.npz"], "--rts 0"),
        (
            ["simulate", "--s", "1", "--method", "fixed", "--rtol", "1e-6", *OUT],
            "--rtol applies only",
        ),
        (["branches", "--model", "torsion", "--out", "b"], "invalid choice"),
        (["simulate", "--s", "1", "--width", "1e-9", *OUT], "--width applies only"),
        (
            ["simulate", "--s", "1", "--contact", "smooth", "--width", "-1", *OUT],
            "'width' must lie in (0, inf)",
        ),
        (["sweep", "--param", "mue", "--values", "1,2", *OUT], "did you mean 'mu'"),
        ([*SWEEP[:-1], "1,1", *OUT], "grid 's' contains duplicate values"),
        (["identify", "--data", "rig.npz"], "--data: no such file"),
        (["identify", "--synthetic", "--free", "zeta_1"], "did you mean 'zeta_l'"),
        (
            ["design", "--candidates", "50:90:5", "--dwells", "3", "--free", "muu"],
            "'mu'",
        ),
    ],
)
def test_a_bad_argument_is_answered_without_jax(tmp_path, argv, match):
    """One line, exit status 2, and neither JAX nor the other heavy imports."""
    import json

    proc = subprocess.run(
        [sys.executable, "-c", _MAIN_THEN_MODULES, *argv],
        cwd=tmp_path,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    out = json.loads(proc.stdout)
    _one_error_line(out["code"], proc.stderr.strip().splitlines(), match)
    assert out["heavy"] == [], out["heavy"]
    assert not any(tmp_path.iterdir())


def test_import_rubjax_imports_no_jax_yet_turns_on_float64(tmp_path):
    """`import rubjax` imports no JAX; float64 and the compilation cache are
    on whether JAX is imported after rubjax, before it, or by a submodule."""
    code = (
        "import sys\n"
        "{before}\n"
        "import rubjax\n"
        "assert ('jax' in sys.modules) == {jax_first}, 'import rubjax imported jax'\n"
        "{after}\n"
        "import jax, jax.numpy as jnp\n"
        "assert jnp.zeros(1).dtype == jnp.float64\n"
        "assert jax.config.jax_compilation_cache_dir == sys.argv[1]\n"
    )
    cache = str(tmp_path / "cache")
    env = {**_env(), "RUBJAX_CACHE_DIR": cache}
    for k in ("JAX_ENABLE_X64", "JAX_COMPILATION_CACHE_DIR"):
        env.pop(k, None)
    for before, after in (
        ("", ""),
        ("import jax", ""),
        ("", "import rubjax._sweep"),
        ("", "import rubjax.cli; rubjax.cli.build_parser()"),
    ):
        done = subprocess.run(
            [
                sys.executable,
                "-c",
                code.format(before=before, after=after, jax_first=bool(before)),
                cache,
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 0, (before, after, done.stderr[-2000:])


def test_every_public_name_resolves():
    """Each name of `__all__` is in the table of names imported on first use
    and among the imports editors see (`if TYPE_CHECKING:`), and resolves."""
    tree = ast.parse(Path(rubjax.__file__).read_text())
    (block,) = [
        n
        for n in tree.body
        if isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test)
    ]
    seen = {
        a.asname or a.name
        for node in ast.walk(block)
        if isinstance(node, ast.ImportFrom)
        for a in node.names
    }
    assert (
        set(rubjax.__all__) == set(rubjax._WHERE) - {"examples"} == seen - {"examples"}
    )
    assert set(rubjax.__all__) <= set(dir(rubjax))
    for name in rubjax.__all__:
        assert getattr(rubjax, name) is not None, name
    assert rubjax.Params is rubjax._params.Params
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        rubjax.nonsense  # noqa: B018


def test_defaults_read_from_the_source_are_the_imported_librarys():
    """Every default the parser read from the library's source (functions'
    and dataclasses') equals the imported library's."""
    import dataclasses
    import importlib
    import inspect

    from rubjax.cli._library_source import READ

    build_parser()
    assert {"rubjax._solve:simulate", "rubjax._params:Params"} <= READ
    for spec in sorted(READ):
        module, _, name = spec.partition(":")
        obj = getattr(importlib.import_module(module), name)
        if inspect.isclass(obj):
            from rubjax.cli._arguments import field_defaults

            real = {
                f.name: f.default
                for f in dataclasses.fields(obj)
                if f.default is not dataclasses.MISSING
            }
            read = field_defaults(spec)
        else:
            from rubjax.cli._arguments import api_defaults

            real = {
                k: p.default
                for k, p in inspect.signature(obj).parameters.items()
                if p.default is not p.empty
            }
            read = api_defaults(spec)
        assert set(read) <= set(real), spec
        for k, v in read.items():
            assert type(v) is type(real[k]) and v == real[k], (spec, k, v, real[k])
        # what could not be read is not a literal (a call such as RK4())
        for k in set(real) - set(read):
            assert not isinstance(real[k], int | float | str | tuple | type(None)), (
                spec,
                k,
            )


def test_the_plain_python_names_are_the_librarys():
    """`_names` (what the parser offers before JAX) matches the library."""
    import dataclasses

    from rubjax import _names
    from rubjax._contact import CONTACTS
    from rubjax._vector_field import MODELS

    assert all(cls.name == name for name, cls in MODELS.items())
    assert all(cls.name == name for name, cls in CONTACTS.items())
    with_width = {
        name
        for name, cls in CONTACTS.items()
        if "width" in {f.name for f in dataclasses.fields(cls)}
    }
    assert with_width == set(_names.WIDTH_LAWS)
    assert float(rubjax.Smooth().width) == _names.SMOOTH_WIDTH
    from rubjax._identify import FIT_CONTACT

    assert float(FIT_CONTACT.width) == _names.FIT_WIDTH
    assert rubjax.Params.NUMERIC == tuple(_names.PARAM_RANGES)


def test_an_interrupt_with_nothing_kept_says_so(cli, monkeypatch):
    """A command that keeps no checkpoint says nothing was kept and how to go
    on, instead of a bare 'interrupted'."""
    import rubjax._solve

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rubjax._solve, "simulate", interrupted)
    code, _, err = cli(["simulate", "--s", "1.4", "--out", "a.npz"])
    assert code == 130
    assert err[-1] == (
        "rubjax: interrupted; nothing was kept (rubjax simulate writes its result "
        "only when it ends): run the command again"
    )


def test_rubjax_cache_dir_wins_over_an_inherited_jax_cache_folder(tmp_path):
    """A process started by one that imported rubjax inherits its
    JAX_COMPILATION_CACHE_DIR; RUBJAX_CACHE_DIR, where set, still decides
    (a folder, or "" for none)."""
    code = (
        "import sys, rubjax, jax\nprint(jax.config.jax_compilation_cache_dir or '')\n"
    )
    inherited = str(tmp_path / "inherited")
    for ours, expected in ((str(tmp_path / "ours"), str(tmp_path / "ours")), ("", "")):
        env = {
            **_env(),
            "JAX_COMPILATION_CACHE_DIR": inherited,
            "RUBJAX_CACHE_DIR": ours,
        }
        done = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True,
            timeout=120,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr[-2000:]
        assert done.stdout.strip() == expected
