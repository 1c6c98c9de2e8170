"""Chunk checkpoints for long sweeps: finished work survives a kill.

A checkpoint folder holds `manifest.json` (what is being computed) and one
`chunk_NNNNN.npz` per finished chunk, each written atomically. Resuming
checks that the manifest describes the same computation before it trusts any
chunk, so a folder can never silently mix two different sweeps.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from . import _io

__all__ = ["ChunkStore"]


def _fingerprint(meta: dict, grid: dict[str, np.ndarray]) -> str:
    """Hash of everything that determines the numbers (not package versions)."""
    keep = {k: v for k, v in meta.items() if k != "versions"}
    doc = json.dumps(keep, sort_keys=True) + json.dumps(
        {k: np.asarray(v).tolist() for k, v in grid.items()}, sort_keys=True
    )
    return hashlib.sha256(doc.encode()).hexdigest()


class ChunkStore:
    """Saves and loads finished chunks of one sweep in a folder."""

    def __init__(self, folder, meta: dict, grid: dict, *, resume: bool):
        self.folder = Path(folder)
        self.fingerprint = _fingerprint(meta, grid)
        manifest = self.folder / "manifest.json"
        if manifest.exists():
            try:
                old = json.loads(manifest.read_text())
            except json.JSONDecodeError:
                raise ValueError(f"checkpoint {str(manifest)!r} is damaged") from None
            if not resume:
                raise ValueError(
                    f"checkpoint folder {str(self.folder)!r} already holds a sweep; "
                    "pass resume=True (--resume) to continue it, or choose another folder"
                )
            if old.get("fingerprint") != self.fingerprint:
                raise ValueError(
                    f"checkpoint folder {str(self.folder)!r} holds a different sweep "
                    "(other parameters, grid or protocol); refusing to mix them"
                )
        else:
            self.folder.mkdir(parents=True, exist_ok=True)
            with _io.atomic_path(manifest) as tmp:
                tmp.write_text(json.dumps({"fingerprint": self.fingerprint, "meta": meta}))

    def _path(self, index: int) -> Path:
        return self.folder / f"chunk_{index:05d}.npz"

    def has(self, index: int) -> bool:
        return self._path(index).exists()

    def save(self, index: int, points, samples, status, final) -> None:
        meta = {"format": "rubjax", "format_version": _io.FORMAT_VERSION,
                "fingerprint": self.fingerprint, "chunk": index}  # fmt: skip
        _io.save_npz(self._path(index), meta, points=points, samples=samples,
                     status=status, final=final)  # fmt: skip

    def load(self, index: int, points):
        arrays, meta = _io.load_npz(self._path(index),
                                    required=("points", "samples", "status", "final"))  # fmt: skip
        if meta.get("fingerprint") != self.fingerprint or not np.array_equal(
            arrays["points"], points
        ):
            raise ValueError(f"checkpoint chunk {str(self._path(index))!r} does not match")
        return arrays["samples"], arrays["status"], arrays["final"]
