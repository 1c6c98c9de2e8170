"""Chunk checkpoints for long sweeps: finished work survives a kill.

A checkpoint folder holds `manifest.json` (what is being computed, and how it
is cut into chunks) and one `chunk_NNNNN.npz` per finished chunk, each written
atomically (`_io.atomic_path`), so a kill at any moment leaves only complete
chunks under their final names. Resuming checks that the manifest describes
the same computation and the same chunking before it trusts any chunk, and
checks each chunk's points and shapes as it loads it, so a folder can never
silently mix two different sweeps.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from pathlib import Path

import numpy as np

from . import _io

__all__ = ["ChunkStore"]

MANIFEST = "manifest.json"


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
    """

    def __init__(
        self,
        folder,
        meta: dict,
        grid: dict,
        *,
        resume: bool,
        chunk_size: int | str | None = None,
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
                    f"checkpoint folder {str(self.folder)!r} already holds a sweep; "
                    "pass resume=True (--resume) to continue it, or choose another "
                    "folder"
                )
            if old.get("fingerprint") != self.fingerprint:
                raise ValueError(
                    f"checkpoint folder {str(self.folder)!r} holds a different sweep "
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

    def save(self, index: int, points, samples, status, final, revolutions=None):
        """Write chunk `index` (atomically); `revolutions` (n,) if known."""
        meta = {
            "format": "rubjax",
            "format_version": _io.FORMAT_VERSION,
            "fingerprint": self.fingerprint,
            "chunk": index,
        }
        _io.save_npz(
            self._path(index),
            meta,
            points=points,
            samples=samples,
            status=status,
            final=final,
            **({} if revolutions is None else {"revolutions": revolutions}),
        )

    def load(self, index: int, points):
        """`(samples, status, final, {}, revolutions)` of chunk `index`, checked
        against `points` (`revolutions` None in a file without them; `{}`:
        chunks keep no dense orbits)."""
        path = self._path(index)
        try:
            arrays, meta = _io.load_npz(
                path, required=("points", "samples", "status", "final")
            )
        except ValueError as err:
            raise ValueError(
                f"checkpoint chunk is unusable: {err}; delete it to recompute"
            ) from None
        points = np.asarray(points)
        n = len(points)
        samples, status, final = arrays["samples"], arrays["status"], arrays["final"]
        if meta.get("fingerprint") != self.fingerprint or meta.get("chunk") != index:
            raise ValueError(f"checkpoint chunk {str(path)!r} belongs to another sweep")
        if not np.array_equal(arrays["points"], points):
            raise ValueError(f"checkpoint chunk {str(path)!r} holds other grid points")
        consistent = (
            samples.ndim == 3
            and samples.shape[0] == n
            and status.shape == (n,)
            and final.shape == (n, samples.shape[-1])
            and status.dtype.kind in "iu"
        )
        if not consistent:
            raise ValueError(
                f"checkpoint chunk {str(path)!r} has inconsistent shapes "
                f"(samples {samples.shape}, status {status.shape}, final {final.shape} "
                f"for {n} points); delete it to recompute"
            )
        revolutions = arrays.get("revolutions")
        if revolutions is not None and revolutions.shape != (n,):
            raise ValueError(
                f"checkpoint chunk {str(path)!r} has revolutions of shape "
                f"{revolutions.shape} for {n} points; delete it to recompute"
            )
        return samples, status, final, {}, revolutions
