"""Process-wide JAX settings that rubjax's command line and cluster workers use.

The library itself changes nothing global beyond float64 (see the README);
these are called by the `rubjax` command, by Dask workers, and by users who
want the same behaviour in a notebook. `release_programs` is called by the
analyses themselves, and does something only where `release_programs_after_use`
turned it on (the command line does): it drops compiled programs of rubjax's
own that a call will not run again, and hands the freed memory back to the
system.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import sys
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "compilation_cache_configured",
    "default_cache_dir",
    "release_all_programs",
    "release_programs",
    "release_programs_after_use",
    "trim_heap",
    "use_all_cores",
    "use_compilation_cache",
    "use_float64",
]

#: compilations shorter than this are not written to the cache. Zero: reading a
#: small program back (~5 ms) beats compiling it (20-40 ms), and a command-line
#: call compiles dozens of small ones (eager array operations)
MIN_CACHED_COMPILE_S = 0.0


def use_all_cores(n: int | None = None) -> None:
    """Expose `n` CPU cores (default: all) as JAX devices, for sharded sweeps.

    Only effective before JAX creates its CPU backend (the first computation);
    an explicit `--xla_force_host_platform_device_count` in XLA_FLAGS is left
    alone.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = n or os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = (
            f"{flags} --xla_force_host_platform_device_count={n}".strip()
        )


def default_cache_dir() -> str:
    """$RUBJAX_CACHE_DIR, else ~/.cache/rubjax/xla ("" means no cache)."""
    return os.environ.get("RUBJAX_CACHE_DIR", str(Path.home() / ".cache/rubjax/xla"))


def _set(option: str, value) -> None:
    """Set the JAX option `option`: with `jax.config.update` once JAX is
    imported, else in the environment variable JAX reads it from when it is
    (so that setting it imports no JAX: the command line checks its arguments
    before JAX is imported)."""
    jax = sys.modules.get("jax")
    if jax is not None and hasattr(jax, "config"):
        jax.config.update(option, value)
    else:
        os.environ[option.upper()] = str(value)


def use_float64() -> None:
    """Turn on JAX's 64-bit mode (`jax_enable_x64`), now or when JAX is imported."""
    _set("jax_enable_x64", True)


def use_compilation_cache(folder: str | None = None) -> str:
    """Keep compiled XLA programs on disk, so a repeated run skips compilation.

    Args:
        folder: the cache folder; default `default_cache_dir()`. An empty
            string turns the cache off. On a cluster, a folder on shared
            storage lets every worker reuse one compilation.

    Returns the folder in use ("" when off). What is cached: every compiled
    XLA program that took at least `MIN_CACHED_COMPILE_S` to compile, keyed by
    the program and the JAX/XLA versions. What is not: Python tracing and
    lowering, which every new process repeats, except for the programs kept
    traced in `<folder>/programs/` (`rubjax._program_cache`: the fit's).
    Before JAX is imported this imports none: the settings are left in the
    environment variables JAX reads at import.
    """
    folder = default_cache_dir() if folder is None else folder
    if folder:
        _set("jax_compilation_cache_dir", folder)
        _set("jax_persistent_cache_min_compile_time_secs", MIN_CACHED_COMPILE_S)
    elif "jax" not in sys.modules:
        # off: also a folder this process inherited for JAX from its parent
        os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    return folder


def compilation_cache_configured() -> bool:
    """Whether a persistent compilation cache folder is set (in JAX, or for
    JAX in its environment variable), without importing JAX."""
    jax = sys.modules.get("jax")
    if jax is not None and hasattr(jax, "config"):
        return bool(jax.config.jax_compilation_cache_dir)
    return bool(os.environ.get("JAX_COMPILATION_CACHE_DIR"))


#: whether `release_programs` drops programs: off in the library, where a
#: notebook or a test session calls `continuation` or `basins` again and again
#: and should reuse what it compiled; on in the `rubjax` command, which runs
#: each program once and should hold one at a time
_RELEASE = {"on": False}


@contextlib.contextmanager
def release_programs_after_use() -> Iterator[None]:
    """Within the block, the analyses drop their compiled shooting programs
    once run (`release_programs`): bounded memory for a one-shot command (the
    `rubjax` command runs inside one), at the price of loading a program
    again (from the persistent compilation cache) when a later call needs it.
    """
    before = _RELEASE["on"]
    _RELEASE["on"] = True
    try:
        yield
    finally:
        _RELEASE["on"] = before


def release_programs(*functions) -> None:
    """Drop the compiled programs of `functions` and return the freed memory,
    where `release_programs_after_use` turned it on; nothing otherwise.

    On XLA:CPU one compiled program of the shooting family (a Newton solve or
    a Jacobian through the switched map) holds 100-300 MB, and loading or
    compiling it as much again in transient heap, which glibc keeps for the
    process after it is freed. An analysis that runs one such program per
    period (basins' Floquet multipliers, continuation's step checks) would
    hold them all at once; it releases each when it is done with it instead,
    so its peak is one program's. A later call loads the program again (from
    the persistent compilation cache when there is one).

    Args:
        functions: `jax.jit` or `equinox.filter_jit` wrapped functions (others
            are ignored).
    """
    if not _RELEASE["on"]:
        return
    for f in functions:
        # equinox's filter_jit keeps its jax.jit function as `_cached`
        clear = getattr(getattr(f, "_cached", f), "clear_cache", None)
        if clear is not None:
            clear()
    gc.collect()
    trim_heap()


def release_all_programs() -> None:
    """Drop every compiled program JAX holds (`jax.clear_caches`) and return
    the freed memory, where `release_programs_after_use` turned it on;
    nothing otherwise. For an analysis moving to a phase that runs none of
    the programs before it (basins' Floquet step after its runs): the
    engine's programs and the small eager ones are ~60 MB of a basin map's
    floor, under the shooting program's load."""
    if not _RELEASE["on"]:
        return
    import jax

    jax.clear_caches()
    gc.collect()
    trim_heap()


def trim_heap() -> None:
    """Hand the heap's free pages back to the system (glibc's `malloc_trim`;
    nothing elsewhere)."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
