"""The synthetic rig recording that the identification tests fit.

A truth that differs from Table 1 in five parameters (mu, beta, zeta_l, me
and the unbalance angle alpha), recorded at six steady speeds, period-1 at
both the truth and Table 1 (docs/identification.md, "Choosing speeds"), with
everything a rig adds: probes at 52 and 141 degrees from x (not at the axes,
not 90 degrees apart), a keyphasor mark at 137 degrees, a sampling rate of
19 997.3 Hz (incommensurate with every speed) and 2 % noise (of each probe's
RMS, independent per sample). The response comes from diffrax's Dopri8 under
step-size control (`simulate_recording`), not from the fit's fixed-step RK4.

Run as a script to write it:

    .venv/bin/python tests/rig_recording.py rig.npz      # or rig.csv
"""

from __future__ import annotations

import sys

import rubjax as rj
from rubjax._identify import FIT_CONTACT, Recording, save_recording, simulate_recording

#: the truth: Table 1 but for these five
TRUTH = rj.Params(mu=0.3, beta=0.05, zeta_l=0.02, me=35e-6, alpha=60.0)

#: the dwells' speeds, Hz (s = 0.69..1.30 of the truth)
SPEEDS_HZ = (71.3, 83.9, 96.2, 108.7, 121.1, 133.6)

MARK_DEG = 137.0
PROBE_ANGLES_DEG = (52.0, 141.0)
SAMPLE_RATE_HZ = 19_997.3
NOISE = 0.02
REVOLUTIONS = 24
SEED = 3

#: what the fit should find: alpha is measured from the keyphasor mark
EXPECTED = {
    "mu": 0.3,
    "beta": 0.05,
    "zeta_l": 0.02,
    "me": 35e-6,
    "alpha": 60.0 - MARK_DEG,
}


def rig_recording(truth: rj.Params = TRUTH, noise: float = NOISE) -> Recording:
    """The recording of `truth` under the rig settings above."""
    return simulate_recording(
        truth,
        SPEEDS_HZ,
        sample_rate_hz=SAMPLE_RATE_HZ,
        revolutions=REVOLUTIONS,
        mark_deg=MARK_DEG,
        probe_angles_deg=PROBE_ANGLES_DEG,
        noise=noise,
        seed=SEED,
        model="lateral",
        contact=FIT_CONTACT,
    )


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not argv[0].endswith((".npz", ".csv")):
        print("usage: python tests/rig_recording.py OUT.npz|OUT.csv", file=sys.stderr)
        return 2
    save_recording(argv[0], rig_recording())
    print(f"wrote {argv[0]}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
