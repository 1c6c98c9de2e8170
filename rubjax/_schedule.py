"""Which lane runs which points: devices, queues, chains and lane counts (host side).

The points of a batch differ wildly in cost (the steps per revolution scale
like 1/s, so s = 0.04 costs ~100x s = 4), so the lane engine does not give
each lane a fixed share: each device holds a queue of *chains* (a chain is one
point, or a continuation run in order), costliest first, and a lane that
finishes a point takes the next point of its chain or the next chain of its
device's queue. With exact costs (fixed steps) that is the longest-processing-
time-first rule, 4/3 of the optimum at worst; with estimates (adaptive steps)
a poor estimate costs some idling at the end, never a wrong result.

Chains are spread over the devices costliest first, each to the least loaded
device. Buffers are padded to powers of two (few compiled shapes).
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
from collections.abc import Sequence

import jax
import numpy as np

from ._checks import check_int

__all__ = [
    "MIN_LANES_PER_DEVICE",
    "Layout",
    "bucket",
    "constant_block",
    "devices_and_lanes",
    "lane_count",
    "make_layout",
    "predicted_iterations",
]

#: fewest lanes per device: XLA compiles different arithmetic for a size-1 lane
#: axis, so a lone lane would differ from every other packing in the last bits;
#: with at least two, results are bit-identical for any chunking and device count.
MIN_LANES_PER_DEVICE = 2

#: smallest padded point / queue buffer per device (shapes bucketed from here)
MIN_BUCKET = 8


def bucket(n: int) -> int:
    """Round up to 1, 2, 4, 8, ... so few distinct shapes are compiled."""
    return 1 << max(0, int(n - 1).bit_length())


def _round_lanes(n: int) -> int:
    """Lanes per device: a power of two up to 8, then a multiple of 8 (SIMD width)."""
    return bucket(n) if n <= 8 else 8 * -(-n // 8)


def _unit_costs(cost: np.ndarray, chains: Sequence[Sequence[int]]) -> np.ndarray:
    return np.array([float(np.sum(cost[list(ch)])) for ch in chains])


def lane_count(
    cost,
    n_devices: int,
    max_per_device: int,
    chains: Sequence[Sequence[int]],
    simd: bool = True,
) -> int:
    """Lanes (total over devices) for chains of estimated cost.

    Enough lanes that the work spreads to the length of the costliest chain
    (which bounds the run time anyway) and no more, since every lane makes
    each lockstep iteration slower; capped per device, at least
    `MIN_LANES_PER_DEVICE`; with `simd`, rounded up as `_round_lanes` does.
    """
    units = _unit_costs(np.asarray(cost, dtype=float), chains)
    balanced = int(np.ceil(units.sum() / max(units.max(), 1e-300)))
    per_dev = max(1, -(-min(balanced, len(units)) // n_devices))
    per_dev = min(max_per_device, _round_lanes(per_dev) if simd else per_dev)
    return n_devices * max(MIN_LANES_PER_DEVICE, per_dev)


def _least_loaded(
    costs: np.ndarray, n_bins: int
) -> tuple[list[list[int]], list[float]]:
    """Costliest first, each to the least loaded bin: (items per bin, loads)."""
    order = np.argsort(-costs, kind="stable")
    heap = [(0.0, b) for b in range(n_bins)]
    bins: list[list[int]] = [[] for _ in range(n_bins)]
    for u in order:
        load, b = heapq.heappop(heap)
        bins[b].append(int(u))
        heapq.heappush(heap, (load + float(costs[u]), b))
    loads = [0.0] * n_bins
    for load, b in heap:
        loads[b] = load
    return bins, loads


@dataclasses.dataclass(frozen=True)
class Layout:
    """Chains on devices: local point numbering, queues, links, dense slots.

    Attributes:
        gidx: the global point of each local slot, -1 padded, (n_devices, Pd).
        next: the local index of the next point in its chain, -1, (n_devices, Pd).
        queue: chain heads, costliest first, -1 padded, (n_devices, Qd).
        qlen: chains per device, (n_devices,).
        dense_slot: the dense-orbit slot of each local point, -1, (n_devices, Pd).
        dense_where: global point -> (device, slot) of the recorded orbits.
        dense_len: global point -> its orbit's length (instants).
        n_points, Pd, Fd: points in all, padded points and dense slots per device.
        units: the chains (global point indices) on each device, in queue order.
    """

    gidx: np.ndarray
    next: np.ndarray
    queue: np.ndarray
    qlen: np.ndarray
    dense_slot: np.ndarray
    dense_where: dict[int, tuple[int, int]]
    dense_len: dict[int, int]
    n_points: int
    Pd: int
    Fd: int
    units: list[list[list[int]]]


def make_layout(chains, cost, n_devices: int, dense_len: dict[int, int]) -> Layout:
    """Spread `chains` over `n_devices` and number their points per device."""
    chains = [list(map(int, ch)) for ch in chains]
    per_dev, _ = _least_loaded(_unit_costs(np.asarray(cost, float), chains), n_devices)
    dev_pts = [[p for u in units for p in chains[u]] for units in per_dev]
    Pd = bucket(max(MIN_BUCKET, max(len(p) for p in dev_pts)))
    Qd = bucket(max(MIN_BUCKET, max(len(u) for u in per_dev)))
    Fd = bucket(max(1, max(sum(p in dense_len for p in pts) for pts in dev_pts)))
    gidx = np.full((n_devices, Pd), -1, np.int64)
    nxt = np.full((n_devices, Pd), -1, np.int32)
    queue = np.full((n_devices, Qd), -1, np.int32)
    qlen = np.zeros((n_devices,), np.int32)
    dslot = np.full((n_devices, Pd), -1, np.int32)
    dense_where = {}
    for d, units in enumerate(per_dev):
        local = {p: i for i, p in enumerate(dev_pts[d])}
        gidx[d, : len(dev_pts[d])] = dev_pts[d]
        for qi, u in enumerate(units):
            queue[d, qi] = local[chains[u][0]]
            for a, b in itertools.pairwise(chains[u]):
                nxt[d, local[a]] = local[b]
        qlen[d] = len(units)
        for f, p in enumerate(p for p in dev_pts[d] if p in dense_len):
            dslot[d, local[p]] = f
            dense_where[p] = (d, f)
    return Layout(
        gidx=gidx,
        next=nxt,
        queue=queue,
        qlen=qlen,
        dense_slot=dslot,
        dense_where=dense_where,
        dense_len=dict(dense_len),
        n_points=sum(len(ch) for ch in chains),
        Pd=Pd,
        Fd=Fd,
        units=[[chains[u] for u in units] for units in per_dev],
    )


def constant_block(
    stretches: np.ndarray, unroll: int, aligned: bool
) -> tuple[int, int]:
    """`(block, unroll)` of the constant controller for points whose instants
    are `stretches` steps apart.

    A block is the shortest stretch (at most one instant per lane per block),
    or, when every instant must fall on a block's end (a recorder that
    transforms the state there), their greatest common divisor.
    """
    stretches = np.asarray(stretches, dtype=np.int64)
    s = int(np.gcd.reduce(stretches)) if aligned else int(np.min(stretches))
    u = unroll if s % unroll == 0 else 1
    return max(1, s // u), u


def predicted_iterations(iterations, layout: Layout, lanes_per_device: int) -> int:
    """Iterations the busiest device needs when each point takes a known
    number of them (the dynamic queue with exact costs), for progress.

    A lane starts its next point in the iteration after it finished one, and
    one last iteration finds every lane idle.
    """
    iterations = np.ceil(np.asarray(iterations, dtype=float))
    worst = 0.0
    for units in layout.units:
        costs = np.array([float(np.sum(iterations[ch])) for ch in units])
        if costs.size:
            worst = max(worst, max(_least_loaded(costs, lanes_per_device)[1]))
    return max(1, math.ceil(worst)) + 1


def devices_and_lanes(
    cost,
    chains: Sequence[Sequence[int]],
    controller,
    n_devices: int | None = None,
    n_lanes: int | None = None,
    max_lanes: int | None = None,
) -> tuple[int, int]:
    """The devices and lanes of a batched run: the one place they are chosen.

    Args:
        cost: estimated tries per point (P,).
        chains: the run's chains (lists of point indices).
        controller: its controller (`max_lanes_per_device`, `simd_lanes`).
        n_devices: JAX devices to split the lanes (and queues) over; default
            all of them. No more are used than there are chains.
        n_lanes: total lanes, a multiple of the devices; default
            `rubjax._schedule.lane_count`: enough to spread the work, at most
            the controller's lanes per device.
        max_lanes: with the default lane count, at most this many lanes in
            all (at least two per device) instead of the controller's cap.

    Returns:
        `(n_devices, n_lanes)`.
    """
    available = len(jax.devices())
    n_devices = available if n_devices is None else n_devices
    check_int("devices", n_devices, minimum=1, maximum=available)
    n_devices = min(int(n_devices), len(chains))
    if n_lanes is None:
        per_device = controller.max_lanes_per_device
        if max_lanes is not None:
            per_device = max(2, check_int("max_lanes", max_lanes) // n_devices)
        n_lanes = lane_count(cost, n_devices, per_device, chains, controller.simd_lanes)
    if n_lanes % n_devices:
        raise ValueError(f"'n_lanes' ({n_lanes}) must be a multiple of n_devices")
    return n_devices, n_lanes
