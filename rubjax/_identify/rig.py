"""A simulated test rig: what two probes and a keyphasor would record.

`simulate_recording` runs the model at each dwell's speed from rest with
diffrax's 8th-order Dormand-Prince method under step-size control (not the
fit's fixed-step RK4, so that a fit to its recording is not a fit to its own
discretisation), reads the response at a sampling rate of its own, projects
it on two probe axes, adds Gaussian noise, and times the keyphasor's pulses
from the drive angle Omega t and a mark angle. It is the rehearsal of an
experiment: the same `Recording` a rig would give, from a known truth.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_int, check_real
from .._params import Params
from .._vector_field import make_model
from .recordings import Recording

__all__ = ["simulate_recording"]

#: pause of the recorder's clock between two dwells, s (the speed changes)
DWELL_GAP_S = 0.5


@jax.jit
def _responses(model, params: Params, s, ts, rtol):
    """The model's state at the times `ts` (D, n) from rest, per speed (D,)."""

    def one(s, ts):
        c = params.coefficients(s)
        scale = model.scales(c)
        solution = diffrax.diffeqsolve(
            diffrax.ODETerm(model),
            diffrax.Dopri8(),
            t0=0.0,
            t1=ts[-1],
            dt0=0.01 * model.period(c),
            y0=jnp.zeros(model.n_state),
            args=c,
            saveat=diffrax.SaveAt(ts=ts),
            stepsize_controller=diffrax.PIDController(rtol=rtol, atol=rtol * scale),
            max_steps=2**20,
        )
        return solution.ys

    return jax.vmap(one)(s, ts)


def _pulses(omega: float, t0: float, t1: float, mark: float) -> np.ndarray:
    """Times in [t0, t1] at which the drive angle omega t passes `mark` (rad)."""
    first = math.ceil((omega * t0 - mark) / (2 * math.pi))
    last = math.floor((omega * t1 - mark) / (2 * math.pi))
    return (mark + 2 * math.pi * np.arange(first, last + 1)) / omega


def simulate_recording(
    truth: Params,
    speeds_hz: Sequence[float],
    *,
    sample_rate_hz: float = 20_000.0,
    revolutions: int = 24,
    mark_deg: float = 0.0,
    probe_angles_deg: Sequence[float] = (45.0, 135.0),
    noise: float = 0.02,
    seed: int = 0,
    model="torsional",
    contact="switched",
    n_warmup: int = 150,
    rtol: float = 1e-10,
) -> Recording:
    """A rig's recording of the model's steady state at `truth`, one dwell per speed.

    Args:
        truth: the true parameters (`alpha`: the unbalance's angle from the
            model's x axis, degrees).
        speeds_hz: the dwells' drive speeds, Hz, (D,).
        sample_rate_hz: the sampling rate, Hz (default 20 kHz).
        revolutions: complete revolutions recorded per dwell (default 24).
        mark_deg: the keyphasor mark's drive angle, degrees: a pulse fires
            each time Omega t passes it (default 0).
        probe_angles_deg: each probe's measuring direction, degrees from x
            towards y (default 45, 135).
        noise: each probe's noise, Gaussian and independent per sample, as a
            fraction of the RMS of that probe's reading in that dwell
            (default 0.02).
        seed: random seed of the noise and of where sampling starts.
        model, contact: the simulated system (default "torsional" with the
            switched law, as every entry point).
        n_warmup: revolutions from rest before recording (default 150).
        rtol: relative tolerance of the step-size control (atol = rtol times
            the state's natural scales); default 1e-10.

    Returns:
        The `Recording`: dwell d (segment d) records its speed for
        `revolutions` + 1 revolutions; the clock pauses `DWELL_GAP_S` between
        dwells.
    """
    hz = np.asarray(speeds_hz, dtype=float)
    check_real("speeds_hz", hz, lo=0.0)
    fs = float(check_real("sample_rate_hz", sample_rate_hz, lo=0.0))
    revolutions = check_int("revolutions", revolutions, minimum=1)
    check_real("noise", noise, lo=0.0, lo_inclusive=True)
    mdl = make_model(model, contact)
    rng = np.random.default_rng(seed)
    # Recording starts at a random point of a revolution after the warm-up.
    t_start = (n_warmup + rng.uniform(0.0, 1.0, hz.size)) / hz
    counts = np.ceil((revolutions + 1) * fs / hz).astype(int)
    ts = t_start[:, None] + np.arange(counts.max())[None, :] / fs
    s = 2 * np.pi * hz / float(truth.derived_arrays()["Omega_s1"])
    states = np.asarray(_responses(mdl, truth, jnp.asarray(s), jnp.asarray(ts), rtol))
    a = np.deg2rad(np.asarray(probe_angles_deg, dtype=float))
    columns, offset = [], 0.0
    for d, n in enumerate(counts):
        xy = states[d, :n, :2]
        probes = xy @ np.stack([np.cos(a), np.sin(a)])  # (n, 2): x cos a + y sin a
        rms = np.sqrt(np.mean(probes**2, axis=0))
        probes = probes + noise * rms * rng.standard_normal(probes.shape)
        t = ts[d, :n]
        pulses = _pulses(2 * np.pi * hz[d], t[0], t[-1], math.radians(mark_deg))
        shift = offset - t[0]
        columns.append((t + shift, probes, pulses + shift, np.full(n, d)))
        offset = t[-1] + shift + DWELL_GAP_S
    time_s, probes, pulses, segment = (
        np.concatenate([c[i] for c in columns]) for i in range(4)
    )
    return Recording(
        time_s=time_s,
        probe_a_m=probes[:, 0],
        probe_b_m=probes[:, 1],
        probe_angles_deg=np.asarray(probe_angles_deg, dtype=float),
        keyphasor_s=pulses,
        segment=segment,
    )
