"""The blind rig's fit at the default steps and at twice them.

A fitted parameter's standard error rests on the Jacobian of the residuals,
a derivative of the shooting's orbits; like the estimate it converges with
the integration's steps. This fits the blind rig recording of
`tests/blind_rig.py` (made by SciPy's DOP853 with the exact switched law,
not by rubjax) with `rubjax.identify`'s defaults, then again with twice the
RK4 steps (`steps_per_period` 96 -> 192), and writes each parameter's
estimate, standard error, their changes and the error against the truth in
standard errors to `results/blind_fit_steps.{json,md}`.

Run: python -m benchmarks.blind_fit_steps
"""

from __future__ import annotations

import time

from benchmarks._common import header, table, write_results

#: the fit's free parameters (alpha, the unbalance angle from the keyphasor
#: mark, is added by `identify` for a recording)
FREE = "mu,beta,zeta_l,me"

#: the default steps per fastest natural period, and twice them
STEPS = (96, 192)


def main() -> None:
    import rubjax as rj
    from tests.blind_rig import EXPECTED, blind_recording

    recording = blind_recording()
    fits = {}
    for spp in STEPS:
        t0 = time.perf_counter()
        fit = rj.identify(recording, rj.Params(), FREE, steps_per_period=spp)
        fits[spp] = dict(
            estimates=fit.estimates,
            stderr=fit.stderr,
            sigma=fit.sigma,
            converged=fit.converged,
            seconds=time.perf_counter() - t0,
        )
    a, b = (fits[s] for s in STEPS)
    rows, out = [], {}
    for name in a["estimates"]:
        se = a["stderr"][name]
        moved = abs(b["estimates"][name] - a["estimates"][name]) / se
        se_change = abs(b["stderr"][name] / se - 1.0)
        error = (a["estimates"][name] - EXPECTED[name]) / se
        out[name] = dict(estimate_change_in_stderr=moved, stderr_rel_change=se_change)
        rows.append(
            [
                name,
                f"{a['estimates'][name]:.8g} +- {se:.4g}",
                f"{b['estimates'][name]:.8g} +- {b['stderr'][name]:.4g}",
                f"{moved:.1e}",
                f"{se_change:.1e}",
                f"{error:+.2f}",
            ]
        )
    data = dict(header("python -m benchmarks.blind_fit_steps"), fits=fits, changes=out)
    md = "\n".join(
        [
            "# The blind rig's fit at twice the steps",
            "",
            f"{data['date']}; {data['machine']['cpu']}. `rubjax.identify` of "
            f"`tests/blind_rig.py`'s recording, free {FREE} (and alpha), the "
            "switched law, at 96 and 192 RK4 steps per fastest natural period.",
            "",
            table(
                [
                    "parameter",
                    "96 steps",
                    "192 steps",
                    "estimate moved (stderr)",
                    "stderr changed (relative)",
                    "error vs truth at 96 (stderr)",
                ],
                rows,
            ),
            "",
            f"sigma {a['sigma']:.6f} / {b['sigma']:.6f}; "
            f"fits {a['seconds']:.1f} s / {b['seconds']:.1f} s.",
            "",
            "Command: `python -m benchmarks.blind_fit_steps`",
            "",
        ]
    )
    write_results("blind_fit_steps", data, md)
    print(md)


if __name__ == "__main__":
    main()
