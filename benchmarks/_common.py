"""Shared helpers for the benchmarks: machine facts, subprocess timing, results.

* `machine()`, `versions()`, `now()`: what every result file records.
* `measure_process(cmd)`: wall time and peak resident memory of one child
  process (and the descendants it waits for), from `os.wait4`'s rusage of that
  very child, so that earlier children do not pollute the number as they would
  with `RUSAGE_CHILDREN`.
* `write_results(name, data, markdown)`: `benchmarks/results/NAME.json` and
  `NAME.md`.
* `sample_error`, `period_of`: the accuracy measure shared by all contenders.
* `fixed_steps_per_rev(s, rts)`: rubjax's fixed-step counts per point, the
  one place where the benchmarks reach into a rubjax private (see there).
"""

from __future__ import annotations

import datetime
import importlib.metadata as md
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = [
    "COMPILE_EVENTS",
    "PYTHON",
    "REPO",
    "RESULTS",
    "RUBJAX_PRIVATES",
    "compile_event_totals",
    "fixed_steps_per_rev",
    "machine",
    "measure_process",
    "now",
    "period_of",
    "sample_error",
    "table",
    "versions",
    "write_results",
]

#: repository root (the benchmarks run from here: `python -m benchmarks.X`)
REPO = Path(__file__).resolve().parent.parent
#: where every bench writes its JSON and Markdown
RESULTS = REPO / "benchmarks" / "results"
#: the interpreter running the benchmarks (the project's virtual environment)
PYTHON = sys.executable

_PACKAGES = ("rubjax", "jax", "jaxlib", "diffrax", "equinox", "numpy", "scipy", "numba")


def now() -> str:
    """Local date and time, ISO 8601 to the second."""
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


def _meminfo_total_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 2**20
    except OSError:
        return None
    return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpuinfo() -> tuple[float | None, set[str]]:
    """The highest listed clock, MHz, and the CPU flags (Linux)."""
    mhz, flags = None, set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "cpu MHz":
                mhz = max(mhz or 0.0, float(value))
            elif key.strip() == "flags":
                flags = set(value.split())
    except (OSError, ValueError):
        pass
    return mhz, flags


def peak_gflops() -> dict:
    """The machine's nominal float64 peak: cores x clock x flops per cycle.

    Flops per cycle and core: 32 with AVX-512 (two 512-bit FMA units, 8
    doubles, 2 flops each: the Xeon server parts), 16 with AVX2, else 4. The
    clock is the listed one, not a turbo or AVX-licence frequency, so the
    fraction of it a contender reaches is an estimate, good to about 1.5x.
    """
    mhz, flags = _cpuinfo()
    per_cycle = 32 if "avx512f" in flags else 16 if "avx2" in flags else 4
    cores = os.cpu_count() or 1
    gflops = None if mhz is None else cores * per_cycle * mhz / 1e3
    return dict(cores=cores, mhz=mhz, flops_per_cycle=per_cycle, gflops=gflops)


class TryCounts:
    """Counts the tries (accepted + rejected) of the lane engine's calls in a
    `with` block: `rubjax._sweep.run_method` returns them per point, and
    `sweep` drops them, so the wrapper keeps their sum in `tries`.
    (`bench_events._Counts` keeps per-call statistics as well.)"""

    def __enter__(self):
        import rubjax._sweep as sweep_module

        self._module, self._orig, self.tries = sweep_module, sweep_module.run_method, 0

        def run_method(*args, **kw):
            out = self._orig(*args, **kw)
            if "accepted" in out:
                self.tries += int(np.sum(out["accepted"]) + np.sum(out["rejected"]))
            return out

        sweep_module.run_method = run_method
        return self

    def __exit__(self, *exc):
        self._module.run_method = self._orig


def header(command: str) -> dict:
    """What every results file starts with: when, the command, the machine
    and the versions."""
    return dict(date=now(), command=command, machine=machine(), versions=versions())


def machine() -> dict:
    """CPU, core count, memory and load: the facts that set the timings."""
    try:
        load = list(os.getloadavg())
    except OSError:
        load = None
    return dict(
        cpu=_cpu_model(),
        cpus=os.cpu_count(),
        memory_gib=_meminfo_total_gib(),
        platform=platform.platform(),
        load_average_1_5_15min=load,
        peak=peak_gflops(),
    )


def _git() -> dict:
    def run(*args):
        try:
            out = subprocess.run(
                ["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10
            )
        except (OSError, subprocess.TimeoutExpired):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    status = run("status", "--porcelain", "--untracked-files=no")
    return dict(
        commit=run("rev-parse", "HEAD"),
        dirty=bool(status) if status is not None else None,
    )


def versions() -> dict:
    """Python, package versions and the git commit of the code measured."""
    out = {"python": platform.python_version()}
    for pkg in _PACKAGES:
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    out["git"] = _git()
    return out


def measure_process(
    cmd: list[str],
    *,
    env: dict | None = None,
    timeout: float | None = None,
    label: str | None = None,
    cwd: str | os.PathLike | None = None,
) -> dict:
    """Run `cmd`, return its wall time, peak RSS, exit code and stdout.

    The child's stderr goes straight to ours (progress lines stay visible); its
    stdout is captured. The peak RSS is `ru_maxrss` of the rusage that
    `os.wait4` returns for this child: the largest resident set of the child
    or of any descendant it waited for (Linux reports KiB).

    Args:
        cmd: the command line (no shell).
        env: extra environment variables.
        timeout: seconds before the child is killed (then `returncode` is None).
        label: printed before the command starts.
        cwd: the child's working folder (default: the repository), which
            `python -m` puts first on the child's module path.

    Returns:
        dict with `command` (a shell-quoted string), `wall_s`, `cpu_s` (user
        plus system time of the child and its waited-for descendants, which
        other work on the machine changes far less than the wall time),
        `peak_rss_mib`, `returncode`, `stdout`.
    """
    full_env = {**os.environ, **(env or {})}
    # Make `benchmarks` importable in the child as it is here.
    full_env["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(REPO), full_env.get("PYTHONPATH", "")) if p
    )
    command = shlex.join(cmd)
    if label:
        print(f"[{label}] $ {command}", file=sys.stderr, flush=True)
    with tempfile.TemporaryFile(mode="w+") as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            cmd, cwd=cwd or REPO, env=full_env, stdout=out, stderr=None
        )
        deadline = None if timeout is None else t0 + timeout
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid == proc.pid:
                break
            if deadline is not None and time.perf_counter() > deadline:
                proc.kill()
                pid, status, usage = os.wait4(proc.pid, 0)
                status = None
                break
            time.sleep(0.02)
        wall = time.perf_counter() - t0
        proc.returncode = -1 if status is None else os.waitstatus_to_exitcode(status)
        out.seek(0)
        stdout = out.read()
    return dict(
        command=command,
        wall_s=wall,
        cpu_s=usage.ru_utime + usage.ru_stime,
        peak_rss_mib=usage.ru_maxrss / 1024.0,
        returncode=None if status is None else proc.returncode,
        stdout=stdout,
    )


def write_results(name: str, data: dict, markdown: str | None = None) -> Path:
    """Write `RESULTS/NAME.json` (and `NAME.md`); return the JSON path."""
    path = RESULTS / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default) + "\n")
    tmp.replace(path)
    if markdown is not None:
        path.with_suffix(".md").write_text(markdown)
    return path


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def sample_error(samples, reference) -> float:
    """Largest deviation of the (x, y) Poincaré samples from a reference.

    Relative to the response amplitude, the largest radius sqrt(x^2 + y^2) of
    the reference samples (the samples lie on the orbit, so this is its size).

    Args:
        samples, reference: states at the kept revolutions, (n_keep, n_state)
            with x, y first (SI units).
    """
    a = np.asarray(samples, dtype=float)[:, :2]
    r = np.asarray(reference, dtype=float)[:, :2]
    amp = float(np.max(np.hypot(r[:, 0], r[:, 1])))
    return float(np.max(np.abs(a - r)) / amp)


def period_of(samples, max_period: int = 12, rel_tol: float = 1e-5) -> int | None:
    """Smallest p with u[k + p] = u[k] (x, y, to `rel_tol` of the amplitude), or None.

    Checked over all kept samples; needs at least two full periods of them.
    The tolerance sits two orders below the 1e-3 accuracy bar, so a "periodic"
    point is one where the contenders' errors are not masked by a transient.
    """
    u = np.asarray(samples, dtype=float)[:, :2]
    amp = float(np.max(np.hypot(u[:, 0], u[:, 1])))
    for p in range(1, max_period + 1):
        if len(u) < 2 * p:
            break
        if np.max(np.abs(u[p:] - u[:-p])) <= rel_tol * amp:
            return p
    return None


def table(header, rows) -> str:
    """A Markdown table."""

    def row(cells):
        return "| " + " | ".join(str(c) for c in cells) + " |"

    return "\n".join([row(header), row(["---"] * len(header)), *(row(r) for r in rows)])


#: every private rubjax name the benchmarks' sweep code uses, all of them in
#: `fixed_steps_per_rev` below (keep this list in step with it); the first one
#: found is used
RUBJAX_PRIVATES = ("rubjax._step_policy.fixed_step_counts", "rubjax._solve.steps_array")


def _private_steps(s, rts, steps_per_period: int):
    """Per-point counts from whichever rubjax private exists, else None."""
    import rubjax as rj

    params = rj.Params()
    if np.any(rts != 1.0):
        params = params.replace(rts=rts)
    try:
        from rubjax._step_policy import fixed_step_counts
    except ImportError:
        pass
    else:
        model = rj.make_model("torsional")  # both rotor models: one fastest mode
        return fixed_step_counts(model, params, s, steps_per_period)
    try:
        from rubjax._solve import steps_array
    except ImportError:
        return None
    return steps_array(params, s, steps_per_period)


def fixed_steps_per_rev(s, rts=1.0, steps_per_period: int = 48) -> np.ndarray:
    """Steps per revolution of rubjax's `FixedStep` policy at each point.

    The ONLY use of a rubjax private in the sweep benchmark: the public
    `rubjax.fixed_step_count` returns the maximum over a batch, and the
    benchmark needs the count per point (to give numba's RK4 the same steps
    and to count point-steps). If the private moves, fix it here; without it
    the public function is called point by point (slower, same numbers).

    Args:
        s: speed ratios, any shape.
        rts: relative torsional stiffness, broadcast against `s`.
        steps_per_period: `FixedStep.steps_per_period` (48 by default).

    Returns:
        int64 array of the broadcast shape of `s` and `rts`.
    """
    import rubjax as rj

    s_arr, rts_arr = np.broadcast_arrays(
        np.asarray(s, dtype=float), np.asarray(rts, dtype=float)
    )
    out = _private_steps(s_arr.ravel(), rts_arr.ravel(), steps_per_period)
    if out is None:
        count = getattr(rj, "fixed_step_count", None) or rj.steps_per_rev
        out = [
            count(rj.Params(rts=float(r)), float(x), steps_per_period=steps_per_period)
            for x, r in zip(s_arr.ravel(), rts_arr.ravel(), strict=True)
        ]
    return np.asarray(out, dtype=np.int64).reshape(s_arr.shape)


#: JAX's monitoring events of a compilation, by the name the results use
COMPILE_EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "trace_s",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
    "/jax/core/compile/backend_compile_duration": "compile_s",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_read_s",
}


def compile_event_totals() -> dict:
    """Start summing JAX's compile events in this process; the live totals.

    Returns a dict (updated as programs compile) with the seconds of each of
    `COMPILE_EVENTS` and `programs`, the number of programs traced.
    """
    import jax.monitoring

    totals = dict.fromkeys(COMPILE_EVENTS.values(), 0.0)
    totals["programs"] = 0

    def listen(name, seconds, **_):
        if name in COMPILE_EVENTS:
            totals[COMPILE_EVENTS[name]] += seconds
            if name == "/jax/core/compile/jaxpr_trace_duration":
                totals["programs"] += 1

    jax.monitoring.register_event_duration_secs_listener(listen)
    return totals
