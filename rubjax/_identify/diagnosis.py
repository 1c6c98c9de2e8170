"""Why a fit stopped short of explaining its data, in words a person can act on.

A recording's residuals are whitened by the scatter of its own revolutions
(`signal`), so sigma, the root mean square of the whitened residuals, is
about 1 when the model explains the data to within their noise. A fit whose
sigma stays far above that has found the best its free parameters can do,
not the rig: the parameters held fixed are off the rig's (or the model is
not the rig's), and freeing more of them is what to try. For `Measurements`
sigma is the residual relative to each measurement's RMS and the data carry
no noise estimate to compare it with, so it is reported as it is.

`explain` writes the note that `identify` adds to an unconverged fit's
message, in the library's terms or (`cli=True`) in the command line's;
`suggest_free` is the set it proposes.

Between "about 1" and `MAX_SIGMA` lies a fit that converged but whose model
does not explain the data to within their noise: a contact law or an
integrator other than the rig's, a parameter held slightly off. Its
estimates may be fine, but its standard errors are not: they count only the
noise, and the model's own error biases the estimates by more than they say
(on the blind rig of tests/blind_rig.py the smooth law's fit puts beta 31
standard errors off with sigma 1.17, docs/identification.md). `sigma_limit`
is the largest sigma the noise alone explains, from the chi-square spread
of the residuals' sum of squares and of the noise estimate itself, and
`unexplained_note` the warning a fit above it carries.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

__all__ = [
    "MAX_SIGMA",
    "NOISE_Z",
    "RIG_UNKNOWNS",
    "explain",
    "misfit",
    "sigma_limit",
    "stop_kind",
    "suggest_free",
    "unexplained_note",
]

#: a recording's fit whose sigma (residual RMS / the noise estimate) exceeds
#: this does not explain the data. The noise alone gives sigma^2 a relative
#: spread of sqrt(2 / dof), 7 % for the 379 degrees of freedom of the six
#: dwells in tests/rig_recording.py, and the fit's own approximations (a
#: smoothed contact law, RK4 against the rig's integrator) add a few tens of
#: percent (sigma 1.01-1.23 measured there); 3 is far beyond both.
MAX_SIGMA = 3.0

#: standard deviations of sigma^2 above 1 beyond which a recording's noise
#: does not explain its residuals (`sigma_limit`): the one-sided normal
#: tail beyond 3 is 0.13 % (a correct model flagged once in ~700 fits; the
#: chi-square's own tail at a few hundred degrees of freedom is ~0.2 %)
NOISE_Z = 3.0

#: what a rig does not know from its drawings, in the order suggested:
#: friction, stiffness ratio, damping and unbalance (geometry and materials
#: are measured; the unbalance angle is fitted by default for a recording)
RIG_UNKNOWNS = ("mu", "beta", "zeta_l", "me")

#: the next parameter to suggest once all of `RIG_UNKNOWNS` are free: the
#: rotor's offset at rest, which sets where contact begins
NEXT_UNKNOWN = "delta"


def misfit(sigma: float, recording: bool) -> bool:
    """Whether a fit's residuals are far above the data's noise (recordings)."""
    return bool(recording) and not sigma <= MAX_SIGMA


def sigma_limit(
    n_residuals: Sequence[int],
    noise_dof: Sequence[int],
    p: int,
    z: float = NOISE_Z,
) -> float:
    """The largest sigma that a recording's noise explains, `z` deviations up.

    With residuals whitened by the true noise, SSR is chi-square with m - p
    degrees of freedom, so sigma^2 = SSR / (m - p) has mean 1 and variance
    2 / (m - p). Each dwell's noise is itself estimated, from the scatter of
    its revolutions with nu_d degrees of freedom (relative variance 2 / nu_d),
    which scales that dwell's share m_d / m of sigma^2: variance
    (m_d / m)^2 2 / nu_d more. The limit is sqrt(1 + z sqrt(the sum)).

    Args:
        n_residuals: each dwell's residual count m_d (2 k P), (D,).
        noise_dof: each dwell's degrees of freedom of its noise estimate
            nu_d (`signal.periodic_average`), (D,).
        p: the number of fitted parameters.
        z: the deviations (default `NOISE_Z`).

    Returns:
        The limit, dimensionless (sigma's unit: the noise estimate).
    """
    m = int(sum(n_residuals))
    var = 2.0 / (m - p) + sum(
        (m_d / m) ** 2 * 2.0 / nu
        for m_d, nu in zip(n_residuals, noise_dof, strict=True)
    )
    return math.sqrt(1.0 + z * math.sqrt(var))


def unexplained_note(sigma: float, limit: float) -> str:
    """The warning of a recording's fit whose sigma is above `limit`."""
    return (
        f"sigma {sigma:.3g} is above {limit:.3g}, the most the recording's noise "
        f"explains ({NOISE_Z:g} standard deviations of the residuals' chi-square): "
        "the model does not explain the data to within their noise, so the "
        "standard errors (the noise's alone) are optimistic and the estimates may "
        "be biased by more than they say; check the model, the contact law and "
        "the parameters held fixed"
    )


def stop_kind(message: str) -> str:
    """How an iteration ended, from its message (`lm.iterate`): "converged",
    "max_iter" or "failed"."""
    if message.startswith("converged"):
        return "converged"
    if message.startswith("reached max_iter"):
        return "max_iter"
    return "failed"


def suggest_free(free: Sequence[str]) -> tuple[str, ...]:
    """`free` with the rig's usual unknowns added; () when nothing is left to add.

    The unbalance angle `alpha` is left out (a recording's fit adds it unless
    its phase is held).
    """
    names = [n for n in free if n != "alpha"]
    added = [n for n in RIG_UNKNOWNS if n not in names]
    if not added and NEXT_UNKNOWN not in names:
        added = [NEXT_UNKNOWN]
    return tuple(names + added) if added else ()


def _residual(sigma: float, recording: bool) -> str:
    if recording:
        return (
            f"the residuals are {sigma:.3g} times the recording's noise estimate "
            "(sigma; it is about 1 when the model explains the data to within "
            "their noise)"
        )
    return (
        f"the residuals' RMS is {sigma:.3g} of each measurement's RMS (sigma, "
        "dimensionless; compare it with the measurements' relative noise)"
    )


def explain(
    free: Sequence[str],
    sigma: float,
    recording: bool,
    stopped: str,
    *,
    cli: bool = False,
) -> str:
    """The note on a fit that did not converge or does not explain its data.

    Args:
        free: the fitted parameters (alpha included, if fitted).
        sigma: the fit's sigma (`uncertainty.Uncertainty.sigma`).
        recording: whether the data are a recording (sigma is then in units
            of its noise estimate).
        stopped: how the iteration ended: "converged", "max_iter" or
            "failed" (any other stop).
        cli: name the command line's options (`--free a,b`, `--max-iter`)
            instead of `identify`'s arguments.

    Returns:
        One sentence: the residual against the noise, the likely cause and
        what to try.
    """
    fitted = ", ".join(free)
    suggested = suggest_free(free)
    if cli:
        option = f"try --free {','.join(suggested)}" if suggested else ""
        iterations = "--max-iter"
    else:
        option = f"try free={','.join(suggested)!r}" if suggested else ""
        iterations = "max_iter"
    note = _residual(sigma, recording)
    if misfit(sigma, recording):
        cause = (
            f"with only {fitted} free the model cannot match the data: the "
            "parameters held fixed (their --set values, else Table 1) are likely "
            "off the rig's"
            if cli
            else f"with only {fitted} free the model cannot match the data: the "
            "parameters held fixed (params0's) are likely off the rig's"
        )
        tail = option or (
            "every usual unknown is free: check the model and contact law "
            "(--model, --contact)"
            if cli
            else "every usual unknown is free: check the model and contact law"
        )
        return f"{note}: {cause}; {tail}"
    if stopped == "max_iter":
        return f"{note}: more iterations ({iterations}) may finish it"
    if recording:
        return note
    return f"{note}; if it is well above that, {option}" if option else note
