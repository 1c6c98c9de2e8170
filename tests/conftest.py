"""Shared fixtures for the core test suite.

Importing rubjax turns on float64; every tolerance below is stated for float64.
Runs are kept short (tens to a few hundred revolutions) wherever the physics
allows, and the compiled kernels are reused across tests by keeping the static
configuration (step count, revolutions, model, method) the same.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

import rubjax


@pytest.fixture(scope="session")
def table1() -> rubjax.Params:
    """Table 1 parameters (the defaults)."""
    return rubjax.Params()


@pytest.fixture(scope="session")
def amplitude():
    """Size of a response sample set: max(peak-to-peak, max |value|), in its units.

    Errors in the suite are quoted relative to this, so that a period-1 response
    (zero spread) and a multi-periodic one (large spread) are measured alike.
    """

    def _amplitude(values) -> float:
        v = np.asarray(values, dtype=float)
        return float(max(np.ptp(v), np.max(np.abs(v))))

    return _amplitude


@pytest.fixture(scope="session")
def linear_params() -> rubjax.Params:
    """A linear Jeffcott rotor: beta = 1 (K2 = K1, no stator stiffness), mu = 0.

    zeta_l = 0.05 (instead of Table 1's 0.01) makes the start-up transient decay
    as exp(-zeta_l * 2 pi * n / s) over n revolutions, i.e. below 1e-9 of the
    steady state after ~66 s revolutions, so 200 revolutions reach the steady
    state for every s <= 2 used here.
    """
    return rubjax.Params(beta=1.0, mu=0.0, zeta_l=0.05)


@pytest.fixture(scope="session")
def jeffcott():
    """Closed-form steady unbalance response of the linear rotor.

    M z'' + Cl z' + K1 z = me Omega^2 exp(i (Omega t - alpha)), z = x + i y,
    is the pair of equations M x'' + Cl x' + K1 x = me Omega^2 cos(Omega t - alpha)
    and the same for y with sin. Its periodic solution is
    z = Z exp(i Omega t), Z = me Omega^2 exp(-i alpha) / (K1 - M Omega^2 + i Cl Omega),
    so at the Poincaré times t = m T the state is (Re Z, Im Z, Re iOmegaZ, Im iOmegaZ).

    Returns a function `(params, s) -> (state (4,) SI, amplitude |Z| m)`.
    """

    def _steady(params: rubjax.Params, s: float):
        M, K1, Cl = float(params.M), float(params.K1), float(params.Cl)
        W = float(params.drive_speed(s))
        alpha = np.deg2rad(float(params.alpha))
        Z = (
            float(params.me)
            * W**2
            * np.exp(-1j * alpha)
            / (K1 - M * W**2 + 1j * Cl * W)
        )
        V = 1j * W * Z
        return np.array([Z.real, Z.imag, V.real, V.imag]), abs(Z)

    return _steady


#: test files that share one session's work and so must run in one process
#: when the suite is spread over processes (pytest-xdist): the site is
#: rendered from the notebooks the notebook tests executed
_SHARED_SESSION = {"test_notebooks.py": "notebooks", "test_site.py": "notebooks"}


def pytest_collection_modifyitems(config, items):
    """Group the tests by file for `--dist loadgroup`.

    A file's module-scoped fixtures (a continuation, a class map) cost tens
    of seconds; a file kept in one worker computes them once. A test that
    names its own group (the documented commands, by page and subcommand)
    keeps it.
    """
    for item in items:
        if item.get_closest_marker("xdist_group") is None:  # a test's own wins
            name = item.path.name
            item.add_marker(pytest.mark.xdist_group(_SHARED_SESSION.get(name, name)))
    # The longest groups first (the workers take groups in this order): a
    # long group started last would leave one worker running alone at the end.
    items.sort(key=lambda item: _LONGEST_FIRST.get(item.path.name, len(_LONGEST_FIRST)))


#: files whose groups take longest (minutes of CPU on 2 cores), longest first;
#: the site after the notebooks it renders
_LONGEST_FIRST = {
    "test_notebooks.py": 0,
    "test_site.py": 0,
    "test_documented_commands.py": 1,
}


@pytest.fixture
def cli_text(tmp_path, monkeypatch, capsys):
    """Run the `rubjax` command in-process in tmp_path.

    Returns `run(argv) -> (status, stdout, stderr)`; an argparse error's
    SystemExit becomes its status.
    """
    from rubjax.cli import main

    monkeypatch.chdir(tmp_path)
    # main() exports XLA_FLAGS for JAX; keep it from leaking into later tests.
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))

    def run(argv):
        try:
            code = main(argv)
        except SystemExit as exit_:  # argparse errors
            code = exit_.code
        cap = capsys.readouterr()
        return code, cap.out, cap.err

    return run
