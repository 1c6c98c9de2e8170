"""Files: metadata, atomic writes, and npz reading/writing without pickle.

Every results file is an `.npz` of plain numeric arrays plus one array `meta`
holding a JSON string (parameters, derived quantities, protocol, solver,
package versions, format version). Files are written to a temporary name in
the same folder and renamed into place, so an interrupted write never leaves
a truncated file under the final name; a write that fails (a full disk, a
file-size limit) raises `WriteError`, which names the file and says that the
previous one is unchanged. Files are read with `allow_pickle=False`.

One write-failure policy serves the library and the command line
(`write_with_fallback`): a result that took long to compute is written to a
fallback place when its own file cannot be, and the `WriteError` says where.
Figures are written by `save_figure`, atomically, the same way.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import platform
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator
from importlib import metadata as _md
from pathlib import Path

import numpy as np

__all__ = [
    "FORMAT_VERSION",
    "WriteError",
    "atomic_path",
    "check_npz_path",
    "check_output_dir",
    "failure_reason",
    "load_npz",
    "metadata",
    "read_arrays",
    "save_figure",
    "save_npz",
    "save_npz_safely",
    "versions",
    "write_error",
    "write_with_fallback",
]

#: version of the file layout; bumped when a reader could misread older files
FORMAT_VERSION = 1


def versions() -> dict[str, str]:
    """Versions of Python and of the packages that determine the numbers."""
    out = {"python": platform.python_version()}
    for pkg in ("rubjax", "jax", "jaxlib", "diffrax", "equinox", "numpy"):
        try:
            out[pkg] = _md.version(pkg)
        except _md.PackageNotFoundError:
            out[pkg] = "unknown"
    return out


def metadata(params, *, model, method, protocol: dict, **extra) -> dict[str, object]:
    """Everything needed to reproduce a result, as JSON-ready values.

    The model and its contact law describe themselves (`to_dict()`), so two
    settings of one law never look alike to a checkpoint's fingerprint.
    """
    described = model.to_dict()
    meta: dict[str, object] = {
        "format": "rubjax",
        "format_version": FORMAT_VERSION,
        "params": params.to_dict(),
        "derived": params.derived() if hasattr(params, "derived") else {},
        "model": model.name,
        "model_settings": described,
        "protocol": protocol,
        "method": method.to_dict(),
        "units": {"x": "m", "y": "m", "t": "s", "theta": "rad", "s": "-"},
        "versions": versions(),
    }
    contact = described.get("contact")
    if isinstance(contact, dict):
        # Flat copies for readers of format version 1 files.
        meta["contact"] = contact["name"]
        meta["equations"] = described.get("equations")
        if "width" in contact:
            meta["contact_width_m"] = float(contact["width"])
    meta.update(extra)
    return meta


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: the process's file-creation mask, read once (os.umask can only be read by setting it)
_UMASK = _umask()

#: prefix and suffix of the temporary files `atomic_path` writes (a kill can leave
#: one behind; `ChunkStore` removes them when it resumes)
TMP_PREFIX, TMP_SUFFIX = ".", ".tmp"


class WriteError(OSError):
    """A file that could not be written; what stood under its name is unchanged.

    An `OSError` with the `errno` of the failure (27 EFBIG for a file-size
    limit, 28 ENOSPC for a full disk, ...), `strerror` its reason and
    `filename` the file. `str()` is one line naming the file, the reason and
    what is left there, so that a command line can print it as it is.

    Attributes:
        existed: whether a file stood under the name before (it is unchanged).
        note: appended to the line (e.g. where the data went instead).
        fallback: the file the data were written to instead (`Path`), or
            None (`write_with_fallback`).
    """

    def __init__(
        self, errno, strerror, filename, existed=False, note="", fallback=None
    ):
        super().__init__(errno, strerror, filename)
        self.existed = existed
        self.note = note
        self.fallback = fallback

    def __str__(self) -> str:
        shown = repr(str(self.filename))
        left = (
            f"the previous {shown} is unchanged"
            if self.existed
            else "no file was left under that name"
        )
        note = f"; {self.note}" if self.note else ""
        return f"could not write {shown} ({self.strerror}); {left}{note}"


def failure_reason(err: BaseException) -> str:
    """Why a write failed, in a few words (the system's words for an OSError)."""
    if isinstance(err, OSError) and err.strerror:
        return err.strerror
    if isinstance(err, OSError):
        return str(err)
    return f"{type(err).__name__}: {err}"


def write_error(
    path, err: BaseException, existed: bool, note: str = "", fallback=None
) -> WriteError:
    """The `WriteError` for `path` that failed with `err` (its errno kept)."""
    return WriteError(
        getattr(err, "errno", None),
        failure_reason(err),
        str(path),
        existed,
        note,
        fallback,
    )


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` on success.

    The rename is atomic on POSIX filesystems, so readers see either the old
    file or the complete new one. On any error (a KeyboardInterrupt included)
    the temporary file is removed. The file is flushed to disk before the
    rename and the folder after it, so a power cut cannot leave an empty file
    under the final name either.

    Raises `WriteError` (an `OSError`) when the file cannot be written (a
    full disk, a file-size limit, a read-only folder): it names the file and
    says that the previous one, if any, is unchanged. Other errors of the
    body pass through as they are.
    """
    path = Path(path)
    existed = path.exists()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(
            prefix=f"{TMP_PREFIX}{path.name}.", suffix=TMP_SUFFIX, dir=path.parent
        )
    except OSError as err:
        raise write_error(path, err, existed) from err
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates the file 0600; give it the mode a plain open() would.
        os.chmod(tmp_path, 0o666 & ~_UMASK)
        with open(tmp_path, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp_path, path)
    except BaseException as err:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        if isinstance(err, OSError) and not isinstance(err, WriteError):
            raise write_error(path, err, existed) from err
        raise
    with contextlib.suppress(OSError):  # not every filesystem lets a folder be synced
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def _npz_payload(path: Path, meta: dict, arrays: dict) -> dict[str, np.ndarray]:
    """The arrays of an npz results file, checked: numbers only, and `meta`."""
    if path.suffix != ".npz":
        raise ValueError(f"output file must end in .npz, got {str(path)!r}")
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    for k, v in payload.items():
        if v.dtype.kind not in "biuf":  # numbers only: an object array would pickle
            raise TypeError(
                f"array {k!r} has dtype {v.dtype}; results hold numbers only"
            )
    payload["meta"] = np.asarray(json.dumps(meta, sort_keys=True))
    return payload


def _write_npz(path: Path, payload: dict[str, np.ndarray]) -> Path:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **payload)
    return path


def save_npz(path, meta: dict, **arrays) -> Path:
    """Write arrays and a JSON `meta` to `path` (.npz) atomically."""
    path = Path(path)
    return _write_npz(path, _npz_payload(path, meta, arrays))


def save_figure(fig, path) -> Path:
    """Write the matplotlib figure `fig` to `path` (150 dpi) atomically.

    The format is the suffix's (`.png`). Figures are built on
    `matplotlib.figure.Figure`, not pyplot, so writing them neither needs
    nor changes the user's backend (a notebook keeps its inline backend).
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=150, format=path.suffix.lstrip("."))
    return path


def check_npz_path(path, not_zip: str) -> Path:
    """Refuse a path that is missing, a folder, or not a zip archive (as .npz are).

    Args:
        path: the file.
        not_zip: the end of the message for a file that is not a zip archive,
            after its quoted name (e.g. "is not a .npz file").

    Raises `FileNotFoundError` for a missing file and `ValueError` otherwise;
    reads nothing but the archive's signature.
    """
    path = Path(path)
    shown = repr(str(path))
    if not path.exists():
        raise FileNotFoundError(f"no such file: {shown}")
    if path.is_dir():
        raise ValueError(f"{shown} is a folder, not a .npz file")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{shown} {not_zip}")
    return path


def read_arrays(path, *, holds: str = "rubjax files") -> dict[str, np.ndarray]:
    """All arrays of a plain `.npz`, never unpickling; errors in the user's terms.

    Args:
        path: the file.
        holds: what such files are, for the messages (e.g. "measurements").

    Raises `FileNotFoundError` for a missing file and `ValueError` for a
    folder, a file that is not a zip archive (which `np.load` would otherwise
    try to unpickle), an object (pickled) array, or a damaged archive.
    """
    path = check_npz_path(
        path,
        "is not a readable .npz file (not a zip archive): "
        f"{holds} are .npz archives of arrays",
    )
    shown = repr(str(path))
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as err:
        if "allow_pickle" in str(err):
            raise ValueError(
                f"{shown} holds an object (pickled) array; {holds} hold numbers "
                "only and pickles are never loaded"
            ) from None
        raise ValueError(f"{shown} is not a readable .npz file ({err})") from None
    except Exception as err:  # zipfile/format errors: the file is not readable npz
        raise ValueError(f"{shown} is not a readable .npz file ({err})") from None


def load_npz(
    path, *, required: tuple[str, ...] = ()
) -> tuple[dict[str, np.ndarray], dict]:
    """Read a rubjax `.npz`: (arrays, meta). Refuses foreign or damaged files.

    Never unpickles (see `read_arrays`); also refuses files without a JSON
    `meta` entry, files of another format or format version, and files lacking
    the `required` arrays.
    """
    path = Path(path)
    arrays = read_arrays(path)
    if not isinstance(arrays, dict) or "meta" not in arrays:
        raise ValueError(
            f"{str(path)!r} has no 'meta' entry: not a rubjax results file"
        )
    raw = arrays.pop("meta")
    if raw.ndim != 0 or raw.dtype.kind != "U":
        raise ValueError(f"{str(path)!r} has a 'meta' entry that is not a JSON string")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as err:
        raise ValueError(f"{str(path)!r} has a damaged 'meta' entry ({err})") from None
    if not isinstance(meta, dict) or meta.get("format") != "rubjax":
        raise ValueError(f"{str(path)!r} is not a rubjax results file")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"{str(path)!r} has format version {meta.get('format_version')!r}; "
            f"this rubjax reads version {FORMAT_VERSION}"
        )
    missing = [k for k in required if k not in arrays]
    if missing:
        raise ValueError(f"{str(path)!r} lacks the arrays {missing}")
    return arrays, meta


#: the keys of a fit's JSON (`IdentifyResult.to_dict`, `rubjax identify --json`)
FIT_KEYS = ("free", "estimates", "covariance", "params")


def read_fit_json(path) -> dict:
    """The JSON object of a fit, as `rubjax identify --json` prints it.

    Read with the standard library alone (the command line checks a fit's
    file before JAX starts). Raises `ValueError` naming the file when it is
    missing, a folder, not JSON, or JSON without a fit's `FIT_KEYS`.
    """
    hint = "write it with `rubjax identify ... --json > fit.json`"
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except FileNotFoundError:
        raise ValueError(f"no such file: {path}") from None
    except IsADirectoryError:
        raise ValueError(f"{path} is a folder, not a fit's JSON file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        where = f" ({err.msg} at line {err.lineno})" if hasattr(err, "lineno") else ""
        raise ValueError(f"{path} is not JSON{where}; {hint}") from None
    missing = [k for k in FIT_KEYS if not isinstance(data, dict) or k not in data]
    if missing:
        raise ValueError(
            f"{path} is not the JSON of a fit: it has no {', '.join(missing)} ({hint})"
        )
    return data


def check_output_dir(folder) -> Path:
    """Create `folder` if needed and prove it writable, before any computing.

    Raises `OSError` with a message that names the folder, so a long run never
    starts only to fail at its first write.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OSError(f"output folder {str(folder)!r} exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=TMP_PREFIX, suffix=TMP_SUFFIX, dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise OSError(
            f"cannot write to the output folder {str(folder)!r}: {err.strerror or err}"
        ) from None
    return folder


def write_with_fallback(
    write: Callable[[Path], object], path, fallbacks: Iterable[Path]
) -> Path:
    """Write a computed result to `path`; if that fails, to a fallback file.

    The one write-failure policy (the library's `save_npz_safely` and the
    command line's `write_or_fallback` both follow it): a result that took
    long to compute is never lost to a write that fails.

    Args:
        write: `write(p)` writes the result to `p` (atomically, as
            `atomic_path` does, so that a failed write leaves nothing).
        path: where the result is asked for.
        fallbacks: the places to try, in order, when `path` fails with any
            error (an `.npz` there must work too); a generator is read only
            then.

    Returns:
        `path`, written.

    Raises:
        WriteError: `path` could not be written. It names `path`, the
            reason and errno of that failure, and whether a previous file
            there is unchanged; `fallback` is the file written instead (its
            note says so) or None ("no fallback location could be written
            either").
    """
    path = Path(path)
    existed = path.exists()
    try:
        write(path)
        return path
    except Exception as err:  # any writer failure: never lose the computed data
        failed = err
    for fallback in fallbacks:
        try:
            write(fallback)
        except Exception:  # any writer failure: try the next place
            continue
        note = f"the results were saved to {str(fallback)!r} instead"
        raise write_error(path, failed, existed, note, fallback) from None
    note = "no fallback location could be written either"
    raise write_error(path, failed, existed, note) from None


def save_npz_safely(path, meta: dict, **arrays) -> Path:
    """`save_npz`, but computed results are never lost when the write fails.

    If writing `path` fails, the same file is written to the temporary folder
    (`write_with_fallback`) and the `WriteError` raised names both places
    (and says that a previous file at `path` is unchanged), so the user can
    recover it. Arrays that no `.npz` can hold are refused first, as
    `save_npz` refuses them.
    """
    path = Path(path)
    payload = _npz_payload(path, meta, arrays)
    fallback = Path(tempfile.gettempdir()) / f"rubjax-{os.getpid()}-{path.name}"
    return write_with_fallback(
        functools.partial(_write_npz, payload=payload), path, (fallback,)
    )
