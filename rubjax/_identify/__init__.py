"""Identification of friction mu and stiffness ratio beta from steady-state responses.

What is fitted. Measurements are taken on the periodic steady state at a few
drive speeds, given in Hz: the speed ratio s = Omega / (Omega2 Omega_y) depends
on beta, so a test rig knows its drive frequency, not its s. Three kinds of
measurement, any subset per data set, each of shape (n_speeds, L, 2) with the
last axis (x, y) in metres:

* `samples`: Poincaré samples at t = m T, m = 1..k (once per revolution, phase
  locked to the shaft), L = k;
* `orbits`: x, y at `points_per_rev` equally spaced times per revolution over
  k revolutions, t = (i + 1) kT / L, L = k * points_per_rev;
* `spectra`: harmonic amplitudes |X_j| of x, y at frequencies j Omega / k,
  j = 0..L-1 (j = 0: the mean), from the FFT of one period kT of the orbit.

How. For each speed the model's periodic steady state is found by Newton
shooting and differentiated implicitly (`rubjax._attractors.lanes`: all speeds at
once, as lanes of one state), so the residuals and their Jacobian cost a few
k-revolution passes, independent of the transient. Parameters are fitted in
unconstrained coordinates (log for positive
parameters, logit for beta in (0, 1)) by `optimistix.LevenbergMarquardt`,
driven one `step` at a time from a host loop: at each trial point that the
solver proposes, the loop evaluates one compiled residual-and-Jacobian
function of all speeds and hands the result to the solver's next step
(`fit._AtPoint`). Between steps the loop carries each speed's periodic state to
the next Newton solve as its warm start, turns a trial point where a shooting
solve fails into an infinite loss (the solver rejects it and shrinks its step,
so no step is ever taken on a wrong orbit), and reports progress.

Residuals are weighted per speed and kind by the RMS of that measurement, so
that a relative noise level is the same everywhere and the Gauss-Newton
covariance sigma^2 (J^T J)^-1, with sigma^2 = SSR / (n - p), is meaningful.

Layout (as optimistix splits its solvers):

* `measurements`: the `Measurements` data type, its `.npz` file format
  (`save_measurements`, `load_measurements`) and `synthesize`;
* `residuals`: parameter transforms, features of a periodic orbit, the
  `Problem` built once from data (`build_problem`), the batched residual and
  residual-and-Jacobian functions, and `make_loss`;
* `fit`: `identify` as its stages (validate, warm start, iterate, covariance,
  stability) and `IdentifyResult`.
"""

from .fit import IdentifyResult, identify
from .measurements import (
    KINDS,
    Measurements,
    load_measurements,
    save_measurements,
    synthesize,
)
from .residuals import FIT_CONTACT, make_loss

__all__ = [
    "FIT_CONTACT",
    "KINDS",
    "IdentifyResult",
    "Measurements",
    "identify",
    "load_measurements",
    "make_loss",
    "save_measurements",
    "synthesize",
]
