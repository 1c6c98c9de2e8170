"""The computations that tests/test_sensitivity_cli.py and tests/test_redesign.py
share, each made once per process (both files run in one xdist group,
"sensitivity"): the torsional period-2 branch of Table 1 through its period
doubling near s = 2.591, that doubling's sensitivities, and a fit of a
synthetic recording.

The branch starts from a state of its orbit (`P2_GUESS`) as Newton's guess,
with the settings of tests/test_grazing.py, so no warm-up is compiled and
the compiled map is the same one.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

import rubjax as rj
from tests.test_grazing import P2_GUESS

#: the xdist group of both files: the fixtures below are made once
GROUP = "sensitivity"

#: the speed ratios of the synthetic recording: the period-2 regime below
#: the doubling (stable over 2.30-2.591), so the fit's model is the branch's
FIT_SPEEDS = (2.45, 2.55)

#: the parameters differentiated in, in every test (one compiled program)
NAMES = "beta,me,zeta_l,mu"

#: the fit's free parameters
FIT_FREE = ("mu", "beta")

#: the stored JSON of `synthetic_fit()`
FIT_FILE = Path(__file__).parent / "data" / "synthetic_fit.json"


@functools.cache
def branch_at(mu: float = 0.5, beta: float = 0.04):
    """The period-2 branch over s = 2.585-2.595 at Table 1 (mu, beta changed)."""
    return rj.continuation(
        rj.Params(mu=mu, beta=beta),
        "s",
        2.585,
        2.595,
        period=2,
        model="torsional",
        orbit=np.array(P2_GUESS),
        switch=False,
        ds_max=0.02,
    )


@functools.cache
def doubling():
    """The doubling's `BifurcationSensitivity` on `branch_at()` in `NAMES`
    (no step check)."""
    from rubjax._attractors.sensitivity import bifurcation_sensitivity

    return bifurcation_sensitivity(
        branch_at(), type="period-doubling", near=2.591, names=NAMES, step_check=False
    )


@functools.cache
def synthetic_fit():
    """`identify` (free mu, beta) on a synthetic recording of Table 1 at
    `FIT_SPEEDS` (2 % noise, the switched law), started 20 % off."""
    from rubjax._identify import identify, synthesize

    true = rj.Params()
    hz = [float(true.drive_speed(s)) / (2 * np.pi) for s in FIT_SPEEDS]
    data = synthesize(true, hz, noise=0.02, seed=3)
    return identify(data, rj.Params(mu=0.4, beta=0.048), free=FIT_FREE, max_iter=20)


if __name__ == "__main__":  # rewrite FIT_FILE
    FIT_FILE.write_text(json.dumps(synthetic_fit().to_dict(), indent=1) + "\n")
    print(f"wrote {FIT_FILE}")
