"""Identification with the switched contact law: steps cut at the switch.

The fit's shooting runs on the lane engine with `Switching` steps, so its
Jacobians (the AD sensitivities of the orbits) are those of the piecewise
flow at RK4's order. Data synthesised with the switched law at four speeds
(1 % noise), fitted with the switched law from Table 1's mu = 0.5,
beta = 0.04: both come back within three standard errors of the truth
(measured: 0.9 and 1.0 standard errors).
"""

from __future__ import annotations

import numpy as np
import pytest

import rubjax as rj

#: a fit with the switched law's cut steps: about a minute on 2 cores
pytestmark = pytest.mark.slow


def test_mu_and_beta_recovered_with_the_switched_law():
    truth = rj.Params(mu=0.3, beta=0.06)
    data = rj.synthesize(
        truth,
        [80.0, 95.0, 110.0, 125.0],
        noise=0.01,
        contact=rj.Switched(),
        kinds=("samples",),
        model="lateral",
    )
    fit = rj.identify(
        data, rj.Params(), ("mu", "beta"), contact=rj.Switched(), model="lateral"
    )
    assert fit.converged
    for name, true in (("mu", 0.3), ("beta", 0.06)):
        z = (fit.estimates[name] - true) / fit.stderr[name]
        assert abs(z) < 3.0, (name, fit.estimates[name], z)
    assert np.all(np.isfinite(list(fit.stderr.values())))
