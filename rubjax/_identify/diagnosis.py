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
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = [
    "MAX_SIGMA",
    "RIG_UNKNOWNS",
    "explain",
    "misfit",
    "stop_kind",
    "suggest_free",
]

#: a recording's fit whose sigma (residual RMS / the noise estimate) exceeds
#: this does not explain the data. The noise alone gives sigma^2 a relative
#: spread of sqrt(2 / dof), 7 % for the 379 degrees of freedom of the six
#: dwells in tests/rig_recording.py, and the fit's own approximations (a
#: smoothed contact law, RK4 against the rig's integrator) add a few tens of
#: percent (sigma 1.01-1.23 measured there); 3 is far beyond both.
MAX_SIGMA = 3.0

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
