"""The named record a batched run returns: its outputs, declared and checked.

Each recorder declares its outputs (`rubjax._recorder.Field`: name, shape
per point, dtype, unit), and the engine declares its own alike
(`ENGINE_FIELDS`). `rubjax._lanes.run_lanes` returns a `Record`: the fields
by name, checked against their declarations. The sweep's chunk files
(`rubjax._checkpoint`) store whatever stored fields a record has, and its
result (`rubjax._results.SweepResult`) is built from one, so a new output is
a new recorder and nothing else.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping, Sequence

import numpy as np

from ._recorder.base import AbstractRecorder, Field, check_values

__all__ = ["ENGINE_FIELDS", "Record", "record_fields"]

#: the engine's own outputs, declared as the recorders declare theirs
ENGINE_FIELDS = (
    Field("status", (), "int32", "", "the point's `Status` code (0: ok)"),
    Field(
        "final",
        ("n_state",),
        "float64",
        "SI",
        "the state the point ended with (settled: the cycle's at revolution n_rev)",
    ),
    Field(
        "revolutions",
        (),
        "int64",
        "",
        "revolutions integrated (fewer than n_rev where it settled or failed)",
    ),
)


def record_fields(recorders: Sequence[AbstractRecorder]) -> tuple[Field, ...]:
    """The fields of a run with `recorders`: the engine's, then each
    recorder's, in order; a name declared twice is an error."""
    fields = (*ENGINE_FIELDS, *(f for r in recorders for f in r.fields()))
    names = [f.name for f in fields]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"recorders declare the output fields {twice} twice")
    return fields


@dataclasses.dataclass(frozen=True, eq=False)
class Record(Mapping):
    """What a batched run returns: its declared fields by name (a mapping).

    `record["samples"]` is the `Samples` recorder's `(P, n_keep, n)` array,
    `record["status"]` the engine's `(P,)` codes, and so on for every field
    in `fields`; a field that is not per point (`Field.per_point`, the dense
    orbits) maps point indices to arrays.

    Attributes:
        fields: the declared fields (`ENGINE_FIELDS`, then the recorders'),
            in order.
        data: name -> value, one per field (`record[name]`).
        iterations: loop iterations of the busiest device.
        n_lanes, n_devices: the lanes and devices the run used.
    """

    fields: tuple[Field, ...]
    data: dict
    iterations: int = 0
    n_lanes: int = 0
    n_devices: int = 0

    def __post_init__(self):
        if [f.name for f in self.fields] != list(self.data):
            raise ValueError(
                f"a record's values {list(self.data)} must be its fields "
                f"{[f.name for f in self.fields]}, in order"
            )

    def __getitem__(self, name: str):
        return self.data[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self.data)

    def __len__(self) -> int:
        return len(self.data)

    @classmethod
    def checked(cls, fields, values: dict, n_points: int, **counts) -> Record:
        """A record of `values` cast to the declared dtypes, after checking
        every per-point field's shape against its declaration."""
        out = {}
        for f in fields:
            v = values[f.name]
            out[f.name] = np.asarray(v, dtype=f.dtype) if f.per_point else v
        check_values(fields, out, (n_points,), "the engine's outputs")
        return cls(tuple(fields), out, **counts)

    def replace(self, **values) -> Record:
        """The record with new values for some of its fields."""
        unknown = set(values) - set(self.data)
        if unknown:
            raise KeyError(f"the record has no fields {sorted(unknown)}")
        return dataclasses.replace(self, data={**self.data, **values})

    def stored(self) -> tuple[Field, ...]:
        """The fields written to checkpoints and result files (`Field.stored`)."""
        return tuple(f for f in self.fields if f.stored)
