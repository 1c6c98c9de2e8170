"""`SweepResult`: the samples of a sweep, with its grid and metadata, and its files.

Also the file helpers every result class shares (`save_result`, `load_result`,
`check_shapes`): one `.npz` of arrays plus a JSON `meta` (which names the
file's `kind`), written atomically and read without unpickling.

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
* `lyapunov` (*grid,) 1/s, or (*grid, n_state) (optional): the largest
  Lyapunov exponent, or the spectrum, when the sweep computed them;
* `revolutions` (*grid,) int (optional): the revolutions each point
  integrated, when the method settles (`FixedStep(settle=...)`);
* one array `(*grid, *shape)` per field of the recorders passed as
  `sweep(..., recorders=...)` (optional), named as the recorder declares it
  (`rubjax._recorder.Field`), and listed in `meta["fields"]` with its shape,
  dtype, unit and description;
* `meta`: a JSON string (parameters, derived quantities, protocol, method,
  versions, `swept` names, `state_names`).

A `SweepResult` is built from the sweep's record (`from_record`): the
engine's and the `Samples` recorder's fields become its attributes, and any
other stored field goes to `fields`, to the files and back, with no change
here.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import ClassVar

import numpy as np

from . import _io
from ._recorder.base import Field, check_values
from ._status import Status

__all__ = [
    "SavedInFolder",
    "SweepResult",
    "check_shapes",
    "extra_fields",
    "field_meta",
    "load_result",
    "save_result",
]


# -- the files of every result class ---------------------------------------------


def save_result(
    path,
    meta: dict,
    arrays: dict[str, np.ndarray],
    *,
    kind: str | None = None,
    folder_file: str | None = None,
    strings: bool = False,
) -> Path:
    """Write a results file: `arrays` and the JSON `meta`, atomically, never pickling.

    Args:
        path: the file to write (str or `Path`).
        meta: the metadata (JSON-ready dict).
        arrays: name -> array, stored in this order.
        kind: the file's kind ("branches", "basins", ...), stored as
            `meta["kind"]` for `load_result` to check; None stores none.
        folder_file: with a name (e.g. "runup.npz"), a `path` that does not
            end in `.npz` is a folder to write that file into.
        strings: also admit unicode string arrays (numbers and strings only,
            never objects); the file is then written under exactly `path`.

    Returns:
        The path written.
    """
    path = Path(path)
    if folder_file is not None and path.suffix != ".npz":
        path = path / folder_file
    if kind is not None:
        meta = {**meta, "kind": kind}
    if not strings:
        return _io.save_npz(path, meta, **arrays)
    # `_io.save_npz` stores numbers only; this is its writer with "U" admitted.
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    for k, v in payload.items():
        if v.dtype.kind not in "biufU":
            raise TypeError(f"array {k!r} has dtype {v.dtype}; not storable safely")
    payload["meta"] = np.asarray(json.dumps(meta, sort_keys=True))
    with _io.atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **payload)
    return path


class SavedInFolder:
    """A result written as `<kind>.npz`: under that name in a folder, or
    under the `.npz` name given (mixed into the result dataclasses of
    waterfalls and run-ups, which implement `file_meta` and `file_arrays`)."""

    kind: ClassVar[str]

    def save(self, path) -> Path:
        """Write the result's arrays and JSON meta, atomically (never pickles).

        Args:
            path: an `.npz` file name, or a folder (any other path), in which
                `<kind>.npz` is written.

        Returns:
            The path of the file written.
        """
        return save_result(
            path,
            self.file_meta(),
            self.file_arrays(),
            kind=self.kind,
            folder_file=f"{self.kind}.npz",
        )


def load_result(
    path, required: tuple[str, ...], *, kind: str | None = None
) -> tuple[dict[str, np.ndarray], dict]:
    """Read a file written by `save_result`: `(arrays, meta)`; never unpickles.

    Args:
        path: the `.npz` file.
        required: the arrays it must hold.
        kind: the `meta["kind"]` it must have; None checks none.

    Raises:
        ValueError: naming the file, for anything but a complete rubjax file
            of this format version and kind (see `rubjax._io.load_npz`).
    """
    arrays, meta = _io.load_npz(path, required=required)
    if kind is not None and meta.get("kind") != kind:
        raise ValueError(f"{str(path)!r} is not a rubjax {kind} file")
    return arrays, meta


def check_shapes(where: str, arrays: dict, shapes: dict[str, tuple]) -> None:
    """Raise `ValueError` (naming the file `where`) unless each array has its shape."""
    for key, shape in shapes.items():
        if arrays[key].shape != shape:
            raise ValueError(
                f"{where!r}: {key!r} has shape {arrays[key].shape}, expected {shape}"
            )


# -- sweeps ----------------------------------------------------------------------

#: the record's fields that are `SweepResult` attributes of their own
_OWN_FIELDS = ("samples", "status", "final", "revolutions")

#: names a recorder's field may not take (the result's own arrays)
_RESERVED = frozenset(
    {"values", "x", "y", "theta", "state", "n_steps", "lyapunov", "meta"}
)


def extra_fields(fields, names, state_names) -> tuple[Field, ...]:
    """The stored fields of a sweep's record beyond the result's own
    (`res.fields`), checked not to take a name the result's files use."""
    extra = tuple(f for f in fields if f.stored and f.name not in _OWN_FIELDS)
    taken = _RESERVED | set(names) | set(state_names)
    taken |= {f"final_{n}" for n in state_names}
    clash = sorted(f.name for f in extra if f.name in taken)
    if clash:
        raise ValueError(
            f"recorders' fields {clash} take names of the result's own arrays"
        )
    return extra


def field_meta(fields) -> dict:
    """`{"fields": {name: {shape, dtype, unit, doc}}}`: what the metadata
    says of a result's extra fields (JSON)."""
    return {
        "fields": {
            f.name: {"shape": list(f.shape), "dtype": f.dtype, "unit": f.unit,
                     "doc": f.doc}
            for f in fields
        }
    }  # fmt: skip


def _declared(meta: dict, where: str) -> tuple[Field, ...]:
    """The extra fields a result file's `meta` declares."""
    decl = meta.get("fields", {})
    try:
        return tuple(
            Field(name, tuple(d["shape"]), str(d["dtype"]), str(d["unit"]),
                  str(d["doc"]))
            for name, d in decl.items()
        )  # fmt: skip
    except (AttributeError, KeyError, TypeError):
        raise ValueError(f"{where!r}: 'meta' has unreadable 'fields'") from None


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """Poincaré samples over a parameter grid (NumPy arrays, SI units).

    Attributes:
        names: swept parameter names, one or two ("s" or numeric fields of the
            model's parameters).
        axes: the grid values of each name, one 1-D array per name (in that
            name's units; `s` is the dimensionless speed ratio); `*grid` below
            is `tuple(len(a) for a in axes)`.
        samples: (*grid, n_keep, n_state) states at t = m T, SI units (m,
            m/s, rad, rad/s), for the last n_keep revolutions.
        status: (*grid,) `Status` codes; `Status.OK` (0) is a good run.
        final: (*grid, n_state) state at the end of each run.
        n_steps: (*grid,) fixed steps per revolution used.
        state_names: names of the state components.
        meta: parameters, protocol, method, versions (JSON-ready dict).
        lyapunov: (*grid,) largest Lyapunov exponent, 1/s, or (*grid, n_state)
            the spectrum; None unless the sweep was asked for it.
        dense: {flat point index: (n_keep * 64, n_state)} whole orbits over the
            kept revolutions, for the points `sweep(..., dense=...)` named
            (kept in memory, not written to files); None otherwise.
        revolutions: (*grid,) revolutions each point integrated, where the
            method settles (`FixedStep(settle=...)`): fewer than n_rev where
            a point ended early on a cycle (its later samples filled from it)
            or failed; None for a method that integrates every revolution.
        fields: the stored fields of the recorders passed as `sweep(...,
            recorders=...)`, name -> (*grid, *shape) array (declared in
            `meta["fields"]`: shape per point, dtype, unit, description);
            written to and read from the files.
    """

    names: tuple[str, ...]
    axes: tuple[np.ndarray, ...]
    samples: np.ndarray
    status: np.ndarray
    final: np.ndarray
    n_steps: np.ndarray
    state_names: tuple[str, ...]
    meta: dict
    lyapunov: np.ndarray | None = None
    dense: dict | None = None
    revolutions: np.ndarray | None = None
    fields: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def from_record(
        cls, record, *, names, axes, n_steps, state_names, meta, lyapunov, settles
    ) -> SweepResult:
        """The result of a sweep's record (`rubjax._record.Record`, points in
        flat C order over the grid): its own fields become attributes, the
        other stored fields `fields`, each reshaped to the grid."""
        shape = tuple(len(a) for a in axes)

        def grid(name):
            a = np.asarray(record[name])
            return a.reshape(*shape, *a.shape[1:])

        extra = extra_fields(record.fields, names, state_names)
        return cls(
            names=tuple(names),
            axes=tuple(axes),
            samples=grid("samples"),
            status=grid("status"),
            final=grid("final"),
            n_steps=n_steps,
            state_names=tuple(state_names),
            meta=meta,
            lyapunov=lyapunov,
            dense=record.get("dense") or None,
            revolutions=grid("revolutions") if settles else None,
            fields={f.name: grid(f.name) for f in extra},
        )

    @property
    def values(self) -> np.ndarray:
        """The first swept axis, (n0,) (same as `axes[0]`)."""
        return self.axes[0]

    @property
    def shape(self) -> tuple[int, ...]:
        """The grid shape `(n0,)` or `(n0, n1)`: one length per swept name."""
        return self.status.shape

    def component(self, name: str) -> np.ndarray:
        """Samples of one state component, (*grid, n_keep).

        Args:
            name: a name from `state_names` ("x", "y", "vx", ...).

        Returns:
            The samples in that component's SI unit (m, m/s, rad or rad/s).

        Raises:
            KeyError: if the model has no such component.
        """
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
        """Boolean mask of the grid points whose runs succeeded, (*grid,)."""
        return self.status == Status.OK

    # -- files -----------------------------------------------------------------

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays written to an `.npz` file, by name (see the module docstring).

        Returns:
            `values` (n0,) and one axis per swept name; `x`, `y` (*grid, n_keep)
            m; `state` (*grid, n_keep, n_state); `status` (*grid,);
            `final` (*grid, n_state); `n_steps` (*grid,); plus `theta`
            (*grid, n_keep) rad for the torsional model, `lyapunov` when
            computed, `revolutions` when the method settles, and the
            recorders' `fields`. The `meta` dict is not included.
        """
        out = {"values": self.values}
        for name, axis in zip(self.names, self.axes, strict=False):
            out[name] = axis
        out.update(
            x=self.x,
            y=self.y,
            state=self.samples,
            status=self.status,
            final=self.final,
            n_steps=self.n_steps,
        )
        if "theta" in self.state_names:
            out["theta"] = self.theta
        if self.lyapunov is not None:
            out["lyapunov"] = self.lyapunov
        if self.revolutions is not None:
            out["revolutions"] = self.revolutions
        out.update(self.fields)
        return out

    def _meta(self) -> dict:
        return {
            **self.meta,
            "swept": list(self.names),
            "state_names": list(self.state_names),
        }

    def save(self, path) -> Path:
        """Write the result to `path`: `.npz`, or `.nc` (NetCDF, needs xarray).

        Args:
            path: file name (str or `Path`) ending in `.npz` or `.nc` (NetCDF);
                any other suffix raises `ValueError`.

        Returns:
            The path written.
        """
        path = Path(path)
        if path.suffix == ".nc":
            ds = self.to_xarray()
            with _io.atomic_path(path) as tmp:
                ds.to_netcdf(tmp, engine=_netcdf_engine())
            return path
        return save_result(path, self._meta(), self.arrays())

    @classmethod
    def load(cls, path) -> SweepResult:
        """Read a result written by `save` (never unpickles anything).

        Refuses, with a `ValueError` naming the file, anything that is not a
        complete rubjax result of this format version: unreadable or truncated
        files, files without `meta`, another format version, object (pickle)
        arrays, and arrays whose shapes do not fit the grid.
        """
        path = Path(path)
        if path.suffix == ".nc":
            return cls._from_xarray(path)
        arrays, meta = load_result(
            path, ("values", "state", "status", "final", "n_steps")
        )
        missing = [f.name for f in _declared(meta, str(path)) if f.name not in arrays]
        if missing:
            raise ValueError(f"{str(path)!r} lacks the fields {missing} it declares")
        return cls._checked(str(path), meta, arrays, arrays["state"], arrays["final"])

    @classmethod
    def _checked(cls, where: str, meta: dict, arrays, state, final) -> SweepResult:
        """Build a result from file contents after checking their shapes."""
        names = tuple(meta.get("swept", ()))
        if not 1 <= len(names) <= 2 or any(n not in arrays for n in names):
            raise ValueError(f"{where!r}: the swept axes named in 'meta' are missing")
        axes = tuple(np.asarray(arrays[n]) for n in names)
        for n, a in zip(names, axes, strict=False):
            if a.ndim != 1 or a.size == 0 or a.dtype.kind != "f":
                raise ValueError(
                    f"{where!r}: axis {n!r} must be a non-empty 1-D float array, "
                    f"got shape {a.shape} dtype {a.dtype}"
                )
        shape = tuple(len(a) for a in axes)
        state_names = tuple(meta.get("state_names", ()))
        if not state_names:
            raise ValueError(f"{where!r}: 'meta' does not name the state components")
        n_state = len(state_names)
        if (
            state.ndim != len(shape) + 2
            or state.shape[: len(shape)] != shape
            or (state.shape[-1] != n_state)
            or state.dtype.kind != "f"
        ):
            raise ValueError(
                f"{where!r}: 'state' has shape {state.shape} dtype {state.dtype}, "
                "which "
                f"does not match the grid {shape} and state {state_names}"
            )
        check_shapes(where, {"final": final}, {"final": (*shape, n_state)})
        for key in ("status", "n_steps", "revolutions"):
            if key not in arrays:  # only "revolutions" is optional (required=)
                continue
            a = np.asarray(arrays[key])
            if a.shape != shape or a.dtype.kind not in "iu":
                raise ValueError(
                    f"{where!r}: {key!r} has shape {a.shape} dtype {a.dtype}; expected "
                    f"integers of the grid's shape {shape}"
                )
        if "values" in arrays and not np.array_equal(arrays["values"], axes[0]):
            raise ValueError(f"{where!r}: 'values' differs from the axis {names[0]!r}")
        lyap = arrays.get("lyapunov")
        if lyap is not None:
            lyap = np.asarray(lyap)
            if lyap.shape not in (shape, (*shape, n_state)) or lyap.dtype.kind != "f":
                raise ValueError(
                    f"{where!r}: 'lyapunov' has shape {lyap.shape} dtype "
                    f"{lyap.dtype}; expected floats of shape {shape} or "
                    f"{(*shape, n_state)}"
                )
        extra = _declared(meta, where)
        check_values(extra, arrays, shape, repr(where))
        return cls(
            names=names,
            axes=axes,
            samples=state,
            status=np.asarray(arrays["status"]),
            final=final,
            n_steps=np.asarray(arrays["n_steps"]),
            state_names=state_names,
            meta=meta,
            lyapunov=lyap,
            revolutions=(
                np.asarray(arrays["revolutions"]) if "revolutions" in arrays else None
            ),
            fields={f.name: np.asarray(arrays[f.name]) for f in extra},
        )

    def to_xarray(self):
        """The result as an `xarray.Dataset` (xarray must be installed).

        Returns:
            A dataset with dims `(*names, "revolution")`: one variable per
            state component, `final_<name>`, `status`, `n_steps`,
            `revolutions` (when the method settles), `lyapunov` (when
            computed; extra dim "exponent" for a spectrum), each of the
            recorders' `fields` (extra dims `<name>_<i>`, its unit in the
            variable's `attrs["unit"]`), and the metadata as a JSON string
            in `attrs["meta"]`.
        """
        import xarray as xr

        dims = (*self.names, "revolution")
        data = {name: (dims, self.component(name)) for name in self.state_names}
        for i, name in enumerate(self.state_names):
            data[f"final_{name}"] = (self.names, self.final[..., i])
        data["status"] = (self.names, self.status)
        if self.lyapunov is not None:
            dims_l = (
                self.names
                if self.lyapunov.ndim == len(self.names)
                else (
                    *self.names,
                    "exponent",
                )
            )
            data["lyapunov"] = (dims_l, self.lyapunov)
        if self.revolutions is not None:
            data["revolutions"] = (self.names, self.revolutions)
        data["n_steps"] = (self.names, self.n_steps)
        units = {f.name: f.unit for f in _declared(self.meta, "result")}
        for name, a in self.fields.items():
            extra = tuple(f"{name}_{i}" for i in range(a.ndim - len(self.names)))
            data[name] = ((*self.names, *extra), a, {"unit": units.get(name, "")})
        coords = {n: a for n, a in zip(self.names, self.axes, strict=False)}
        coords["revolution"] = np.arange(self.samples.shape[-2])
        return xr.Dataset(data, coords=coords, attrs={"meta": json.dumps(self._meta())})

    @classmethod
    def _from_xarray(cls, path):
        import xarray as xr

        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no such file: {str(path)!r}")
        try:
            ds = xr.open_dataset(path, engine=_netcdf_engine())
        except Exception as err:  # any reader error: the file is not readable NetCDF
            raise ValueError(
                f"{str(path)!r} is not a readable NetCDF file ({err})"
            ) from None
        with ds:
            try:
                meta = json.loads(ds.attrs["meta"])
            except (KeyError, TypeError, json.JSONDecodeError):
                raise ValueError(
                    f"{str(path)!r} has no readable 'meta' attribute: not a rubjax file"
                ) from None
            if not isinstance(meta, dict) or meta.get("format") != "rubjax":
                raise ValueError(f"{str(path)!r} is not a rubjax results file")
            if meta.get("format_version") != _io.FORMAT_VERSION:
                raise ValueError(
                    f"{str(path)!r} has format version {meta.get('format_version')!r}; "
                    f"this rubjax reads version {_io.FORMAT_VERSION}"
                )
            names = tuple(meta.get("swept", ()))
            state_names = tuple(meta.get("state_names", ()))
            need = (*names, *state_names, "status", "n_steps")
            missing = [n for n in need if n not in ds.variables]
            if missing or not names or not state_names:
                raise ValueError(f"{str(path)!r} lacks the variables {missing}")
            arrays = {n: ds[n].values for n in (*names, "status", "n_steps")}
            for name in ("lyapunov", "revolutions"):
                if name in ds.variables:
                    arrays[name] = ds[name].values
            for f in _declared(meta, str(path)):
                if f.name not in ds.variables:
                    raise ValueError(f"{str(path)!r} lacks the field {f.name!r}")
                arrays[f.name] = ds[f.name].values
            samples = np.stack([ds[n].values for n in state_names], axis=-1)
            final = (
                np.stack([ds[f"final_{n}"].values for n in state_names], axis=-1)
                if all(f"final_{n}" in ds.variables for n in state_names)
                else np.full((*arrays["status"].shape, len(state_names)), np.nan)
            )
        return cls._checked(str(path), meta, arrays, samples, final)


def _netcdf_engine() -> str:
    """h5netcdf (NetCDF4) where it can run, else SciPy's NetCDF3 writer."""
    try:
        import h5netcdf  # noqa: F401
        import h5py  # noqa: F401  (h5netcdf's backend; installed separately)

        return "h5netcdf"
    except ImportError:
        return "scipy"
