"""Spectra and the waterfall (rubjax._chaos.spectra): peaks where the period says.

One waterfall run, compiled once, of a period-1 and a period-3 speed side by
side (lateral model; docs/reproduction.md: s = 1.4 is period 1, s = 2.85
period 3). 120 kept revolutions, a multiple of 1, 2, 3 and 4, so every order
k Omega / p falls on an FFT bin.
"""

from __future__ import annotations

import numpy as np
import pytest

import rubjax
from rubjax._chaos.spectra import WaterfallResult, amplitude_spectrum, waterfall

SPEEDS = np.array([1.4, 2.85])
PERIODS = (1, 3)
N_KEEP = 120


@pytest.fixture(scope="module")
def wf(table1):
    return waterfall(
        table1, SPEEDS, model="lateral", n_rev=400, n_keep=N_KEEP, n_freq=2048
    )


def test_amplitude_spectrum_of_a_sinusoid():
    dt, n = 1e-3, 1000
    t = dt * np.arange(n)
    f, a = amplitude_spectrum(3.0 + 2.5 * np.cos(2 * np.pi * 50.0 * t + 0.3), dt)
    i = np.argmin(np.abs(f - 50.0))
    assert a[i] == pytest.approx(2.5, rel=1e-3)
    assert a[0] == pytest.approx(3.0)
    # the periodic Hann window: sidelobes below 1e-3 of the peak 10 bins away
    assert np.max(a[np.abs(f - 50.0) > 10.0][1:]) < 2.5e-3


def _peaks(f, a, halfwidth, rel=0.02):
    """Frequencies of the maxima over +-halfwidth (Hz) above rel * the top.

    The window (3 resolution widths) keeps the Hann sidelobes of a large
    peak from counting as peaks of their own.
    """
    a = np.nan_to_num(a)
    a[f < halfwidth] = 0.0  # the DC cell and its window leakage
    top = a.max()
    w = max(1, round(float(halfwidth / (f[1] - f[0]))))
    pad = np.pad(a, w)
    windows = np.lib.stride_tricks.sliding_window_view(pad, 2 * w + 1)
    is_max = (a >= windows.max(axis=1)) & (a > rel * top)
    return f[is_max]


def test_waterfall_shapes(wf):
    assert wf.amplitude_x.shape == wf.amplitude_y.shape == (2, 2048)
    assert wf.status.tolist() == [0, 0]
    assert wf.frequencies_hz[0] == 0.0
    np.testing.assert_allclose(wf.rotation_hz, 1 / rubjax.Params().period(SPEEDS))
    assert wf.natural_hz["in_contact"] == pytest.approx(307.76, rel=1e-3)
    assert wf.natural_hz["out_of_contact"] == pytest.approx(61.55, rel=1e-3)


@pytest.mark.parametrize("i", [0, 1])
def test_peaks_at_multiples_of_omega_over_k(wf, i):
    k = PERIODS[i]
    base = wf.rotation_hz[i] / k
    df = wf.frequencies_hz[1] - wf.frequencies_hz[0]
    hw = 3 * wf.rotation_hz[i] / N_KEEP
    for comp in (wf.amplitude_x[i], wf.amplitude_y[i]):
        peaks = _peaks(wf.frequencies_hz, comp.copy(), hw)
        assert peaks.size >= 2
        order = peaks / base
        # within one grid cell (plus the Hann main lobe's rounding) of m Omega/k
        assert np.all(np.abs(order - np.round(order)) * base <= 1.5 * df), order
    if k > 1:  # the subharmonic itself is there
        sub = _peaks(wf.frequencies_hz, wf.amplitude_y[i].copy(), hw)
        assert np.min(np.abs(sub - base)) <= 1.5 * df


def test_save_load_and_plot(wf, tmp_path):
    path = wf.save(tmp_path)
    assert path.name == "waterfall.npz"
    back = WaterfallResult.load(path)
    np.testing.assert_array_equal(back.amplitude_y, wf.amplitude_y)
    assert back.natural_hz == wf.natural_hz
    ax = rubjax.plot.waterfall(back)
    assert ax.get_ylabel() == "frequency (Hz)"
    ax.figure.savefig(tmp_path / "w.png")
