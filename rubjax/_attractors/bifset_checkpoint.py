"""The checkpoint of a two-parameter continuation (`rubjax.bifset`): its
finished pieces, so that a killed run goes on where it stopped.

A bifset runs in pieces: the seed branch (a continuation in the first
parameter), then one curve per bifurcation found on it, then the class map (a
sweep). The checkpoint folder holds

* `manifest.json`, with the fingerprint of everything that determines the
  numbers (`rubjax._checkpoint.ChunkStore`'s manifest: a resumed run with
  other inputs is refused, never mixed);
* `seed.npz`, the seed branch (a `BranchResult` file), once it is finished;
* `curve_NNN.npz`, each finished curve: its points (p1, p2, state,
  critical multiplier, crossings on either side) and how it ended;
* `class_map/`, the class map's sweep chunks (a sweep checkpoint of its own).

Each file is written atomically (`rubjax._io.atomic_path`) and carries the
fingerprint, so a kill at any moment leaves only complete pieces, and a
piece of another run is refused on loading. What a piece holds is exactly
what the result is assembled from, so a resumed run's result is the same,
bit for bit, as an uninterrupted one's.
"""

from __future__ import annotations

import contextlib
import dataclasses
from pathlib import Path

import numpy as np

from .._checkpoint import MANIFEST, ChunkStore
from .._io import FORMAT_VERSION
from .._results import check_shapes, load_result, save_result
from .branch_result import BranchResult

__all__ = ["BifsetStore", "Curve", "describe"]

#: the seed branch's file, and the class map's folder, in the checkpoint
SEED, CLASS_MAP = "seed.npz", "class_map"

#: what the manifest says a bifset checkpoint is cut into
PIECES = "bifset pieces"


@dataclasses.dataclass(frozen=True)
class Curve:
    """One followed curve, as the result is assembled from it.

    Attributes:
        kind: the bifurcation ("fold", ...); k: the orbit's period.
        end: how it ended towards the lower and the upper end of p2.
        flags: the codimension-two points met inside it, (type, p1, p2).
        p1, p2: (n,) its points' parameters, ordered by p2.
        state: (n, n_state) the orbit at each (SI).
        multiplier: (n,) complex, the critical multiplier at each.
        crossings: (n, 2) int, the contact switch's crossings per period
            below and above each point's p1.
    """

    kind: str
    k: int
    end: tuple[str, str]
    flags: tuple[tuple[str, float, float], ...]
    p1: np.ndarray
    p2: np.ndarray
    state: np.ndarray
    multiplier: np.ndarray
    crossings: np.ndarray


class BifsetStore:
    """Saves and loads the finished pieces of one bifset in a folder.

    Args:
        folder: the checkpoint folder (created if missing).
        meta: what determines the numbers (parameters, model, protocol).
        inputs: arrays among the inputs (a starting orbit), name -> array.
        resume: continue the bifset already in `folder`; without it a
            folder that holds one is refused.
    """

    def __init__(self, folder, meta: dict, inputs: dict, *, resume: bool):
        store = ChunkStore(
            folder,
            meta,
            inputs,
            resume=resume,
            chunk_size=PIECES,
            what="two-parameter continuation",
        )
        self.folder = store.folder
        self.fingerprint = store.fingerprint

    @property
    def class_map_folder(self) -> Path:
        """The class map's sweep checkpoint (inside this one)."""
        return self.folder / CLASS_MAP

    def _check(self, path: Path, meta: dict) -> None:
        if meta.get("checkpoint") != self.fingerprint:
            raise ValueError(
                f"checkpoint piece {str(path)!r} belongs to another run; delete it "
                "to recompute"
            )

    def seed(self) -> BranchResult | None:
        """The finished seed branch, or None."""
        path = self.folder / SEED
        if not path.exists():
            return None
        res = _loaded(BranchResult.load, path)
        self._check(path, res.meta)
        return res

    def save_seed(self, seed: BranchResult, n_curves: int) -> None:
        """Write the seed branch, and how many curves follow from it."""
        meta = {**seed.meta, "checkpoint": self.fingerprint, "n_curves": n_curves}
        dataclasses.replace(seed, meta=meta).save(self.folder / SEED)

    def _curve_path(self, i: int) -> Path:
        return self.folder / f"curve_{i:03d}.npz"

    def curve(self, i: int) -> Curve | None:
        """Curve `i` if finished, else None."""
        path = self._curve_path(i)
        if not path.exists():
            return None
        arrays, meta = _loaded(
            lambda p: load_result(p, _CURVE_ARRAYS, kind="bifset curve"), path
        )
        self._check(path, meta)
        n = arrays["p1"].shape[0]
        ns = arrays["state"].shape[-1] if arrays["state"].ndim == 2 else -1
        check_shapes(
            str(path),
            arrays,
            {
                "p2": (n,),
                "state": (n, ns),
                "multiplier_re": (n,),
                "multiplier_im": (n,),
                "crossings": (n, 2),
            },
        )
        return Curve(
            kind=str(meta["curve_kind"]),
            k=int(meta["k"]),
            end=tuple(meta["end"]),
            flags=tuple((str(t), float(a), float(b)) for t, a, b in meta["flags"]),
            p1=arrays["p1"],
            p2=arrays["p2"],
            state=arrays["state"],
            multiplier=arrays["multiplier_re"] + 1j * arrays["multiplier_im"],
            crossings=arrays["crossings"],
        )

    def save_curve(self, i: int, c: Curve) -> None:
        """Write finished curve `i`."""
        meta = {
            "format": "rubjax",
            "format_version": FORMAT_VERSION,
            "checkpoint": self.fingerprint,
            "curve_kind": c.kind,
            "k": int(c.k),
            "end": list(c.end),
            "flags": [[t, float(a), float(b)] for t, a, b in c.flags],
        }
        arrays = {
            "p1": c.p1,
            "p2": c.p2,
            "state": c.state,
            "multiplier_re": c.multiplier.real.copy(),
            "multiplier_im": c.multiplier.imag.copy(),
            "crossings": c.crossings,
        }
        save_result(self._curve_path(i), meta, arrays, kind="bifset curve")


_CURVE_ARRAYS = ("p1", "p2", "state", "multiplier_re", "multiplier_im", "crossings")


def _loaded(read, path: Path):
    try:
        return read(path)
    except ValueError as err:
        raise ValueError(
            f"checkpoint piece is unusable: {err}; delete it to recompute"
        ) from None


def describe(folder) -> str:
    """What a bifset checkpoint folder holds, in words, for the line printed
    when a run is interrupted: "the seed branch and 2 of 5 curve(s) are
    kept in FOLDER", or that nothing is kept yet."""
    folder = Path(folder)
    if not (folder / MANIFEST).is_file():
        return f"nothing is kept in {folder} yet"
    n_curves = None
    with contextlib.suppress(ValueError, OSError, KeyError):
        _, meta = load_result(folder / SEED, (), kind="branches")
        n_curves = int(meta["n_curves"])
    if n_curves is None:
        return f"the seed branch was running: nothing is kept in {folder} yet"
    done = len(list(folder.glob("curve_*.npz")))
    chunks = len(list((folder / CLASS_MAP).glob("chunk_*.npz")))
    parts = ["the seed branch", f"{done} of {n_curves} curve(s)"]
    if chunks:
        parts.append(f"{chunks} chunk(s) of the class map")
    what = ", ".join(parts[:-1]) + " and " + parts[-1]
    return f"{what} are kept in {folder}"
