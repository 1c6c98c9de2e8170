"""`SweepResult`: the samples of a sweep, with its grid and metadata, and its files.

Files are `.npz` (always) or NetCDF (through xarray, if installed). The npz
layout, format version 1:

* `values` (n0,): the first swept axis; one array per swept name as well
  (e.g. `s`, `rts`), so a 2-D map has both axes;
* `x`, `y` (*grid, n_keep) metres, `theta` (*grid, n_keep) rad (torsional),
  sampled at t = m T for the last n_keep revolutions;
* `state` (*grid, n_keep, n_state): every state component;
* `status` (*grid,) int: 0 ok, 1 NaN/inf, 2 diverged, 3 out of steps;
* `final` (*grid, n_state): state at the end of each run;
* `n_steps` (*grid,): fixed steps per revolution used at each point;
* `meta`: a JSON string (parameters, derived quantities, protocol, method,
  versions, `swept` names, `state_names`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from . import _io

__all__ = ["SweepResult"]


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """Poincaré samples over a parameter grid (NumPy arrays, SI units).

    Attributes:
        names: swept parameter names, one or two.
        axes: the grid values of each name.
        samples: (*grid, n_keep, n_state) states at t = m T.
        status: (*grid,) `Status` codes; 0 is a good run.
        final: (*grid, n_state) state at the end of each run.
        n_steps: (*grid,) steps per revolution used.
        state_names: names of the state components.
        meta: parameters, protocol, method, versions (JSON-ready dict).
    """

    names: tuple[str, ...]
    axes: tuple[np.ndarray, ...]
    samples: np.ndarray
    status: np.ndarray
    final: np.ndarray
    n_steps: np.ndarray
    state_names: tuple[str, ...]
    meta: dict

    @property
    def values(self) -> np.ndarray:
        """The first swept axis."""
        return self.axes[0]

    @property
    def shape(self) -> tuple[int, ...]:
        return self.status.shape

    def component(self, name: str) -> np.ndarray:
        """Samples of one state component, (*grid, n_keep)."""
        if name not in self.state_names:
            raise KeyError(f"no state component {name!r}; have {self.state_names}")
        return self.samples[..., self.state_names.index(name)]

    @property
    def x(self) -> np.ndarray:
        """Horizontal displacement samples, m, (*grid, n_keep)."""
        return self.component("x")

    @property
    def y(self) -> np.ndarray:
        """Vertical displacement samples, m, (*grid, n_keep)."""
        return self.component("y")

    @property
    def theta(self) -> np.ndarray:
        """Twist samples, rad, (*grid, n_keep) (torsional model)."""
        return self.component("theta")

    @property
    def ok(self) -> np.ndarray:
        """Boolean mask of the grid points whose runs succeeded."""
        return self.status == 0

    # -- files -----------------------------------------------------------------

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"values": self.values}
        for name, axis in zip(self.names, self.axes):
            out[name] = axis
        out.update(x=self.x, y=self.y, state=self.samples, status=self.status,
                   final=self.final, n_steps=self.n_steps)  # fmt: skip
        if "theta" in self.state_names:
            out["theta"] = self.theta
        return out

    def _meta(self) -> dict:
        return {**self.meta, "swept": list(self.names), "state_names": list(self.state_names)}

    def save(self, path) -> Path:
        """Write the result to `path`: `.npz`, or `.nc` (NetCDF, needs xarray)."""
        path = Path(path)
        if path.suffix == ".nc":
            ds = self.to_xarray()
            with _io.atomic_path(path) as tmp:
                ds.to_netcdf(tmp, engine=_netcdf_engine())
            return path
        return _io.save_npz(path, self._meta(), **self.arrays())

    @classmethod
    def load(cls, path) -> SweepResult:
        """Read a result written by `save` (never unpickles anything)."""
        path = Path(path)
        if path.suffix == ".nc":
            return cls._from_xarray(path)
        arrays, meta = _io.load_npz(
            path, required=("values", "state", "status", "final", "n_steps")
        )
        names = tuple(meta.get("swept", ()))
        if not names or any(n not in arrays for n in names):
            raise ValueError(f"{str(path)!r}: the swept axes in 'meta' are missing")
        axes = tuple(np.asarray(arrays[n]) for n in names)
        shape = tuple(len(a) for a in axes)
        state = arrays["state"]
        state_names = tuple(meta.get("state_names", ()))
        if state.ndim != len(shape) + 2 or state.shape[: len(shape)] != shape or (
            state.shape[-1] != len(state_names)
        ):
            raise ValueError(
                f"{str(path)!r}: 'state' has shape {state.shape}, which does not "
                f"match the grid {shape} and state {state_names}"
            )
        for key in ("status", "n_steps"):
            if arrays[key].shape != shape:
                raise ValueError(f"{str(path)!r}: {key!r} has shape {arrays[key].shape}, grid is {shape}")
        return cls(
            names=names, axes=axes, samples=state, status=arrays["status"],
            final=arrays["final"], n_steps=arrays["n_steps"],
            state_names=state_names, meta=meta,
        )  # fmt: skip

    def to_xarray(self):
        """The result as an `xarray.Dataset` (xarray must be installed)."""
        import json

        import xarray as xr

        dims = (*self.names, "revolution")
        data = {name: (dims, self.component(name)) for name in self.state_names}
        data["status"] = (self.names, self.status)
        data["n_steps"] = (self.names, self.n_steps)
        coords = {n: a for n, a in zip(self.names, self.axes)}
        coords["revolution"] = np.arange(self.samples.shape[-2])
        return xr.Dataset(data, coords=coords, attrs={"meta": json.dumps(self._meta())})

    @classmethod
    def _from_xarray(cls, path):
        import json

        import xarray as xr

        with xr.open_dataset(path, engine=_netcdf_engine()) as ds:
            meta = json.loads(ds.attrs["meta"])
            names = tuple(meta["swept"])
            state_names = tuple(meta["state_names"])
            samples = np.stack([ds[n].values for n in state_names], axis=-1)
            status = ds["status"].values
            return cls(
                names=names, axes=tuple(ds[n].values for n in names), samples=samples,
                status=status, final=np.full((*status.shape, len(state_names)), np.nan),
                n_steps=ds["n_steps"].values, state_names=state_names, meta=meta,
            )  # fmt: skip


def _netcdf_engine() -> str:
    try:
        import h5netcdf  # noqa: F401

        return "h5netcdf"
    except ImportError:
        return "scipy"
