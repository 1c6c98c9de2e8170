"""Identification of Table 1's parameters from steady-state responses.

What is fitted. Any subset of Table 1's parameters (`free`, by the names of
`Params`), from the periodic steady state at a few drive speeds, given in Hz
(the speed ratio s depends on beta, so a rig knows its drive frequency, not
its s). Two kinds of data:

* `Measurements`, already in the model's terms, each of shape
  (n_speeds, L, 2) with the last axis (x, y) in metres: Poincaré samples at
  t = m T (`samples`), orbits at equally spaced shaft angles (`orbits`),
  harmonic amplitudes (`spectra`);
* a `Recording` of a test rig: two proximity probes at their own angles and a
  keyphasor, sampled at a rate of their own over one or more dwells. The
  signal processing (`signal`) turns each dwell into an orbit at equally
  spaced shaft angles from the keyphasor (order tracking), averaged over the
  revolutions of its period k, with the revolution-to-revolution scatter as
  the standard error that weights the residuals. The unbalance angle `alpha`
  is then measured from the keyphasor mark and is fitted by default.

How. For each speed the model's periodic steady state is found by Newton
shooting and differentiated implicitly (`rubjax._attractors.lane_newton`: all speeds of
one period at once, as lanes of one state), so the residuals and their
Jacobian cost a few k-revolution passes, independent of the transient.
Parameters are fitted in unconstrained coordinates (`transforms`) by
`optimistix.LevenbergMarquardt`, driven one `step` at a time from a host loop
(`lm`). The Gauss-Newton covariance, the identifiability warnings
(`uncertainty`), the profile likelihoods (`profiles`) and the D-optimal choice
of the next speeds (`design`) all come from the same residual Jacobians.

Layout:

* `transforms`: which parameters can be fitted, their unconstrained
  coordinates;
* `measurements`: the `Measurements` type and its `.npz` format;
  `synthetic`: `synthesize`;
* `recordings`: the `Recording` type, its checks, its `.npz`/`.csv` files;
  `signal`: probes to (x, y), order tracking, averaging, periods;
  `rig`: `simulate_recording`, a simulated rig;
* `residuals`: features of a periodic orbit, the `Problem` of one period
  group, the residual-and-Jacobian program, `make_loss`;
  `groups`: a `FitProblem` over groups of periods; `dataset`: data to a
  `FitProblem`;
* `lm`: the host-driven Levenberg-Marquardt loop; `fit`: `identify` and
  `IdentifyResult`; `uncertainty`; `profiles`; `diagnosis`: what an
  unconverged fit's message says (the residual against the noise, what to
  free); `waiting`: the progress line of one long call; `design`;
  `figures`: the
  pictures of notebook 04 and docs/identification.md;
* `engine`: the one place that imports the shooting engine.
"""

from .design import Design, design
from .fit import IdentifyResult, identify
from .measurements import (
    KINDS,
    Measurements,
    load_measurements,
    save_measurements,
)
from .profiles import Profile
from .recordings import Recording, load_recording, save_recording
from .residuals import FIT_CONTACT, make_loss
from .rig import simulate_recording
from .signal import Dwell, process_recording
from .synthetic import synthesize

__all__ = [
    "FIT_CONTACT",
    "KINDS",
    "Design",
    "Dwell",
    "IdentifyResult",
    "Measurements",
    "Profile",
    "Recording",
    "design",
    "identify",
    "load_measurements",
    "load_recording",
    "make_loss",
    "process_recording",
    "save_measurements",
    "save_recording",
    "simulate_recording",
    "synthesize",
]
