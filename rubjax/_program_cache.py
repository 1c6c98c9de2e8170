"""Traced programs kept on disk, so that a new process skips Python tracing.

The persistent compilation cache (`_runtime.use_compilation_cache`) keeps
XLA's compiled executables, but a new process must still trace and lower each
program in Python before it can look its executable up, and for the fit's
shooting programs that is most of a warm-cache call (1-1.5 s each;
`benchmarks/RESULTS.md`, "First-call cost"). `cached_jit(fn)` is
`equinox.filter_jit(fn)` that also keeps each traced program as a `jax.export`
artifact (serialized StableHLO, a documented, versioned format) in
`<compilation cache folder>/programs/`. A later process reads it back (a few
milliseconds) and calls it: JAX lowers only a thin wrapper around it, whose
compiled executable comes from the persistent compilation cache.

The file name is a hash of everything that determines the program: the
function, the bytes of every rubjax source file, the versions of JAX and the
libraries it traces through, the platform and float mode, the static (non-array)
arguments and the shapes and dtypes of the array arguments. A change to any
of them is a new file, never a stale program. Only calls on concrete
arrays use the kept programs: a call inside a caller's `jit`, `vmap` or
`grad` is traced into the caller's program as `equinox.filter_jit` would
(an exported program has no batching rule). Calls whose static arguments
have no stable text form (a repr holding a memory address) and programs that
cannot be exported are not kept either; they run through
`equinox.filter_jit` as usual. The outputs must be arrays in tuples, lists,
dicts or NamedTuples registered with `register_output` (the exported file
records its output structure). With the compilation cache off
(`RUBJAX_CACHE_DIR=""`) nothing is written.

Each file is a short header (`_MAGIC`, then the SHA-256 of the rest) and the
serialized program. A file that is truncated, empty, overwritten or damaged in
any byte fails that check and is traced again and replaced atomically; it is
never handed to `jax.export.deserialize`, which does not verify its input (a
damaged StableHLO payload can fail only when the program is first called, or
crash the process).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import warnings
from collections.abc import Callable
from pathlib import Path

import equinox as eqx
import jax
import jax.export
import numpy as np

from ._io import atomic_path

__all__ = ["cached_jit", "program_folder", "register_output"]

#: libraries whose code ends up inside the traced programs
_TRACED_LIBRARIES = ("jax", "jaxlib", "diffrax", "equinox", "optimistix", "lineax")


def register_output(cls: type) -> type:
    """Let a NamedTuple type be the output of a `cached_jit` function."""
    jax.export.register_namedtuple_serialization(
        cls, serialized_name=f"{cls.__module__}.{cls.__qualname__}"
    )
    return cls


def program_folder() -> Path | None:
    """Where traced programs are kept: beside the compilation cache, or None."""
    folder = jax.config.jax_compilation_cache_dir
    return Path(folder) / "programs" if folder else None


@functools.cache
def _environment_digest() -> str:
    """A hash of rubjax's source and of the versions the programs depend on."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        digest.update(path.relative_to(Path(__file__).parent).as_posix().encode())
        digest.update(path.read_bytes())
    for name in _TRACED_LIBRARIES:
        digest.update(f"{name}={importlib.metadata.version(name)}".encode())
    digest.update(jax.default_backend().encode())
    digest.update(str(jax.config.jax_enable_x64).encode())
    return digest.hexdigest()


def _key(fn, static, treedef, leaves) -> str | None:
    """The file name of one program, or None when the call has no stable key."""
    static_text = repr(static)
    if " at 0x" in static_text:
        return None
    avals = [
        (np.shape(x), str(x.dtype), bool(getattr(x, "weak_type", False)))
        for x in leaves
    ]
    text = repr((fn.__module__, fn.__qualname__, static_text, str(treedef), avals))
    digest = hashlib.sha256((_environment_digest() + text).encode()).hexdigest()
    return f"{fn.__name__}-{digest[:32]}.jaxexport"


#: the first bytes of every kept program (the layout's version is in it)
_MAGIC = b"rubjax traced program 1\n"
_DIGEST_SIZE = hashlib.sha256().digest_size


def _pack(data: bytes) -> bytes:
    """A program's file contents: header, SHA-256 of `data`, `data`."""
    return _MAGIC + hashlib.sha256(data).digest() + data


def _unpack(blob: bytes) -> bytes | None:
    """The serialized program in a file's contents, or None unless intact."""
    head = len(_MAGIC) + _DIGEST_SIZE
    if len(blob) <= head or not blob.startswith(_MAGIC):
        return None
    data = blob[head:]
    if hashlib.sha256(data).digest() != blob[len(_MAGIC) : head]:
        return None
    return data


def _read(path: Path):
    """The exported program at `path`, or None when it is missing or damaged."""
    try:
        data = _unpack(path.read_bytes())
    except OSError:  # missing or unreadable: traced again and rewritten
        return None
    if data is None:  # truncated, empty or damaged: traced again and rewritten
        return None
    try:
        return jax.export.deserialize(bytearray(data))
    except Exception:  # intact but not a program this JAX reads: traced again
        return None


def _export(fn, static, treedef, leaves, path: Path):
    """Trace `fn` for these arguments, keep the program at `path`, return it."""

    def flat(*dynamic):
        args = eqx.combine(jax.tree_util.tree_unflatten(treedef, dynamic), static)
        return fn(*args)

    shapes = [jax.ShapeDtypeStruct(np.shape(x), x.dtype) for x in leaves]
    exported = jax.export.export(jax.jit(flat))(*shapes)
    data = exported.serialize()
    try:
        with atomic_path(path) as tmp:
            tmp.write_bytes(_pack(data))
    except OSError as err:  # a read-only or full disk: run, but say so once
        warnings.warn(
            f"rubjax: could not keep a traced program in {path.parent} "
            f"({err.strerror or err})",
            RuntimeWarning,
            stacklevel=3,
        )
    return exported


def cached_jit(fn: Callable) -> Callable:
    """`equinox.filter_jit(fn)`, with its traced programs kept on disk.

    Array arguments are traced, everything else is static, as in
    `equinox.filter_jit`; keyword arguments are not supported (pass them
    positionally). See the module docstring for what is kept and when.
    """
    jitted = eqx.filter_jit(fn)
    calls: dict[str, Callable] = {}
    refused: set[str] = set()

    @functools.wraps(fn)
    def call(*args):
        folder = program_folder()
        dynamic, static = eqx.partition(args, eqx.is_array)
        leaves, treedef = jax.tree_util.tree_flatten(dynamic)
        # Under a transformation (jit, vmap, grad of a caller) the call is part
        # of the caller's program, and an exported program would not compose
        # with every transformation (it has no batching rule): trace it there.
        traced = any(isinstance(x, jax.core.Tracer) for x in leaves)
        key = None if folder is None or traced else _key(fn, static, treedef, leaves)
        if key is None or key in refused:
            return jitted(*args)
        if key not in calls:
            path = folder / key
            exported = _read(path)
            if exported is None:
                try:
                    exported = _export(fn, static, treedef, leaves, path)
                except Exception:  # not exportable: plain jit from now on
                    refused.add(key)
                    return jitted(*args)
            calls[key] = jax.jit(exported.call)
        return calls[key](*leaves)

    return call
