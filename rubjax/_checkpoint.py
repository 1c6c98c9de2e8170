"""Chunk checkpoints for long sweeps: finished work survives a kill.

A checkpoint folder holds `manifest.json` (what is being computed, and how it
is cut into chunks) and one `chunk_NNNNN.npz` per finished chunk, each written
atomically (`_io.atomic_path`), so a kill at any moment leaves only complete
chunks under their final names. Resuming checks that the manifest describes
the same computation and the same chunking before it trusts any chunk, and
checks each chunk's points and shapes as it loads it, so a folder can never
silently mix two different sweeps.

A chunk holds its points and every stored field of the sweep's record
(`rubjax._record.Record`: the engine's `status`, `final`, `revolutions`, the
recorders' `samples` and whatever else a sweep's recorders declare), each
checked on loading against its declaration (`rubjax._recorder.Field`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from pathlib import Path

import numpy as np

from . import _io
from ._recorder.base import check_values

__all__ = ["MAY_LACK", "ChunkStore"]

MANIFEST = "manifest.json"

#: fields that chunks written before they existed lack (loaded without them)
MAY_LACK = frozenset({"revolutions"})


def _fingerprint(meta: dict, grid: dict[str, np.ndarray]) -> str:
    """Hash of everything that determines the numbers (not package versions)."""
    keep = {k: v for k, v in meta.items() if k != "versions"}
    doc = json.dumps(keep, sort_keys=True) + json.dumps(
        {k: np.asarray(v).tolist() for k, v in grid.items()}, sort_keys=True
    )
    return hashlib.sha256(doc.encode()).hexdigest()


def _describe_chunking(chunk_size) -> str:
    if isinstance(chunk_size, str):
        return "chunks by expected run time"
    return f"chunks of {chunk_size} points"


def _resume_hint(chunk_size) -> str:
    if isinstance(chunk_size, str):
        return "the default chunking (no chunk_size / --chunk-size)"
    return f"chunk_size={chunk_size} (--chunk-size)"


class ChunkStore:
    """Saves and loads finished chunks of one sweep in a folder.

    Args:
        folder: the checkpoint folder (created if missing).
        meta: the sweep's metadata (what determines the numbers).
        grid: the swept axes, name -> values.
        resume: continue a sweep already in `folder`; without it an existing
            manifest is an error (so one folder never silently holds two runs).
        chunk_size: points per chunk, or a string describing chunks cut by
            expected work; a resumed sweep must use the chunking its chunks
            were cut with, since chunk k holds different points otherwise.
        what: what the folder holds, in its messages (default "sweep"; a
            two-parameter continuation keeps its pieces under the same
            manifest, `rubjax._attractors.bifset_checkpoint`).
    """

    def __init__(
        self,
        folder,
        meta: dict,
        grid: dict,
        *,
        resume: bool,
        chunk_size: int | str | None = None,
        what: str = "sweep",
    ):
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise ValueError(
                f"checkpoint {str(self.folder)!r} exists and is not a folder"
            )
        self.fingerprint = _fingerprint(meta, grid)
        manifest = self.folder / MANIFEST
        if manifest.exists():
            try:
                old = json.loads(manifest.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                raise ValueError(f"checkpoint {str(manifest)!r} is damaged") from None
            if not isinstance(old, dict) or "fingerprint" not in old:
                raise ValueError(
                    f"{str(manifest)!r} is not a rubjax checkpoint manifest"
                )
            if not resume:
                raise ValueError(
                    f"checkpoint folder {str(self.folder)!r} already holds a {what}; "
                    "pass resume=True (--resume) to continue it, or choose another "
                    "folder"
                )
            if old.get("fingerprint") != self.fingerprint:
                raise ValueError(
                    f"checkpoint folder {str(self.folder)!r} holds a different {what} "
                    "(other parameters, grid or protocol); refusing to mix them"
                )
            if old.get("chunk_size", chunk_size) != chunk_size:
                raise ValueError(
                    f"checkpoint folder {str(self.folder)!r} was cut into "
                    f"{_describe_chunking(old.get('chunk_size'))}; resume with "
                    f"{_resume_hint(old.get('chunk_size'))}, not "
                    f"{_resume_hint(chunk_size)}"
                )
            self._remove_stale_temporaries()
        else:
            if resume and self.folder.is_dir() and any(self.folder.glob("chunk_*.npz")):
                raise ValueError(
                    f"checkpoint folder {str(self.folder)!r} has chunks but no manifest"
                )
            self.folder.mkdir(parents=True, exist_ok=True)
            doc = {
                "fingerprint": self.fingerprint,
                "chunk_size": chunk_size,
                "meta": meta,
            }
            with _io.atomic_path(manifest) as tmp:
                tmp.write_text(json.dumps(doc))

    def _remove_stale_temporaries(self) -> None:
        """Delete temporary files a killed writer left (never a finished chunk)."""
        for p in self.folder.glob(f"{_io.TMP_PREFIX}chunk_*{_io.TMP_SUFFIX}"):
            with contextlib.suppress(OSError):
                p.unlink()

    def _path(self, index: int) -> Path:
        return self.folder / f"chunk_{index:05d}.npz"

    def has(self, index: int) -> bool:
        return self._path(index).exists()

    def save(self, index: int, points, values, fields) -> None:
        """Write chunk `index` (atomically): its `points` and the value of
        every stored field (`Field.stored`) of `fields` in `values`."""
        meta = {
            "format": "rubjax",
            "format_version": _io.FORMAT_VERSION,
            "fingerprint": self.fingerprint,
            "chunk": index,
        }
        arrays = {f.name: values[f.name] for f in fields if f.stored}
        _io.save_npz(self._path(index), meta, points=points, **arrays)

    def load(self, index: int, points, fields) -> dict:
        """The stored fields of chunk `index` by name, checked against its
        `points` and the declared `fields` (shapes per point, dtypes).

        A field a chunk may predate (`MAY_LACK`) is absent from the result
        where the file lacks it.
        """
        path = self._path(index)
        stored = tuple(f for f in fields if f.stored)
        required = ("points", *(f.name for f in stored if f.name not in MAY_LACK))
        try:
            arrays, meta = _io.load_npz(path, required=required)
        except ValueError as err:
            raise ValueError(
                f"checkpoint chunk is unusable: {err}; delete it to recompute"
            ) from None
        points = np.asarray(points)
        if meta.get("fingerprint") != self.fingerprint or meta.get("chunk") != index:
            raise ValueError(f"checkpoint chunk {str(path)!r} belongs to another sweep")
        if not np.array_equal(arrays["points"], points):
            raise ValueError(f"checkpoint chunk {str(path)!r} holds other grid points")
        present = tuple(f for f in stored if f.name in arrays)
        try:
            check_values(present, arrays, (len(points),), repr(str(path)))
        except ValueError as err:
            raise ValueError(
                f"checkpoint chunk {err} for {len(points)} points; delete it to "
                "recompute"
            ) from None
        return {f.name: arrays[f.name] for f in present}
