"""The fit's residuals: features of a periodic orbit, and the problem built once.

`build_problem` turns measurements, initial parameters and the names of the
free parameters into a `Problem`: the model, the data and their weights, and
the static settings (step count, period, feature sizes). Everything that
evaluates residuals takes a `Problem`: `synthesize` (features at the true
parameters), `make_loss` (a differentiable loss) and `identify` (residuals
and Jacobian at each trial point of the fit).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._contact import Smooth
from .._names import FIT_WIDTH
from .._params import Params
from .._program_cache import cached_jit, register_output
from .._vector_field import AbstractModel, make_model
from .engine import COMPACT_STEPPER, lane_warmup, resolve_steps, shoot_lanes
from .measurements import Measurements
from .transforms import to_natural, transform_for, validate_free

__all__ = [
    "FIT_CONTACT",
    "N_TAIL",
    "Problem",
    "Shots",
    "build_problem",
    "fit_steps_per_rev",
    "forward_problem",
    "make_loss",
    "residuals_and_jacobian",
    "rms_weights",
    "unweigh",
    "warm_start",
    "warm_start_lanes",
    "weigh",
]

#: the default contact law for fitting: wide enough that the k-revolution map is
#: smooth at the step size used (docs/identification.md has the measurements),
#: small against the micrometre penetrations of Table 1.
FIT_CONTACT = Smooth(width=FIT_WIDTH)

#: revolutions after the warm-up whose ends are kept to read the period from
N_TAIL = 16

#: the fit's steps (warm-up and shooting): RK4 cut at the contact switch, a
#: cut step's two parts in one loop (`Switching.loop_parts`). The written-out
#: cut steps make each period group's shooting program four times larger, and
#: compiling them was nearly all of a switched fit's time: on the blind rig of
#: tests/blind_rig.py (three period groups) `rubjax identify` took 88 s of CPU
#: with an empty compilation cache, 45 s in this form (docs/identification.md).
#: The steps are the same; XLA contracts multiply-adds differently in the
#: loop, so orbits differ in the last bits (the fit's estimates and standard
#: errors there by ~1e-13 relative).
#: A smooth law does not switch, and steps as plain RK4 either way.
FIT_STEPPER = COMPACT_STEPPER


# ---------------------------------------------------------------------------
# features of a periodic orbit, traceable


def align(model_points, data_points, per_rev: int):
    """Cyclic shift (by whole revolutions) of a period-k signal that best fits data.

    A period-k orbit's Newton solution starts on any of its k revolutions; the
    measured phase is only known modulo kT. The choice is piecewise constant,
    so gradients flow through the selected points.
    """
    k = model_points.shape[0] // per_rev
    if k == 1:
        return model_points
    rolls = jnp.stack([jnp.roll(model_points, -j * per_rev, axis=0) for j in range(k)])
    distance = jnp.sum((rolls - data_points[None]) ** 2, axis=(1, 2))
    return rolls[jnp.argmin(jax.lax.stop_gradient(distance))]


def harmonic_amplitudes(xy_orbit, n_harmonics: int):
    """|X_j| of x, y at j Omega / k, j < n_harmonics, from the FFT of one period."""
    spectrum = jnp.fft.rfft(xy_orbit, axis=0)[:n_harmonics]
    n_points = xy_orbit.shape[0]
    # |X| with a floor far below any measurement (1e-15 m) keeps the
    # gradient finite at harmonics that vanish exactly.
    amplitude = (
        jnp.sqrt(spectrum.real**2 + spectrum.imag**2 + (1e-15 * n_points) ** 2)
        / n_points
    )
    one_sided = jnp.where(jnp.arange(n_harmonics) == 0, 1.0, 2.0)[:, None]
    return amplitude * one_sided


# ---------------------------------------------------------------------------
# the problem


class Problem(eqx.Module):
    """A fit's residual function: model, data, weights and static settings.

    Attributes:
        model: the rubjax model.
        params0: the parameters; the `free` ones are replaced by the fit's values.
        speeds_hz: drive speeds, Hz, (n_speeds,).
        data: kind -> measured values (n_speeds, L, 2), m.
        weights: kind -> how its residuals are weighted, per speed: scale
            factors (n_speeds, 1, 1), 1 / the RMS of that measurement for
            `Measurements`; or whitening matrices (n_speeds, 2, 2), 1/m,
            applied to each point's (x, y) difference as W (f - d), with
            W^T W the inverse covariance of a recording's averaged point
            (its x and y noise are correlated unless the probes are
            orthogonal and equally noisy).
        free: names of the fitted parameters.
        transforms: their transforms (`transforms.transform_for`).
        kinds: the measurement kinds, in residual order.
        period: k, revolutions per period.
        steps_per_rev: fixed RK4 steps per revolution, one count for all speeds.
        points_per_rev: orbit points per revolution ("orbits"), or None.
        n_harmonics: harmonic amplitudes per axis ("spectra"), or None.
    """

    model: AbstractModel
    params0: Params
    speeds_hz: np.ndarray
    data: dict[str, np.ndarray]
    weights: dict[str, np.ndarray]
    free: tuple[str, ...] = eqx.field(static=True)
    transforms: tuple[str, ...] = eqx.field(static=True)
    kinds: tuple[str, ...] = eqx.field(static=True)
    period: int = eqx.field(static=True)
    steps_per_rev: int = eqx.field(static=True)
    points_per_rev: int | None = eqx.field(static=True)
    n_harmonics: int | None = eqx.field(static=True)

    def params(self, theta) -> Params:
        """`params0` with the free parameters at the unconstrained values `theta`."""
        return self.params0.replace(**self.natural_values(theta))

    def natural_values(self, theta) -> dict:
        """Free parameter name -> natural value at `theta` (traceable)."""
        return {
            name: to_natural(kind, theta[i])
            for i, (name, kind) in enumerate(
                zip(self.free, self.transforms, strict=True)
            )
        }

    def features(self, samples, orbit, data) -> dict:
        """Model features for one speed, aligned with `data` (kind -> (L, 2))."""
        out = {}
        xy_orbit = orbit[:, :2]
        if "samples" in self.kinds:
            out["samples"] = align(samples[:, :2], data["samples"], 1)
        if "orbits" in self.kinds:
            stride = self.steps_per_rev // self.points_per_rev
            points = xy_orbit[stride - 1 :: stride]
            out["orbits"] = align(points, data["orbits"], self.points_per_rev)
        if "spectra" in self.kinds:
            out["spectra"] = harmonic_amplitudes(xy_orbit, self.n_harmonics)
        return out

    def weighted_residuals(self, features, data, weights):
        """The weighted features - data of every kind, flattened (one speed)."""
        return jnp.concatenate(
            [weigh(features[n] - data[n], weights[n]).ravel() for n in self.kinds]
        )


def weigh(difference, weight):
    """One speed's (L, 2) differences weighted: by a (1, 1) scale, or by a
    (2, 2) whitening matrix W acting on each point's (x, y), as W d."""
    if weight.shape == (2, 2):
        return difference @ weight.T
    return difference * weight


def unweigh(residuals, weight):
    """The differences (L, 2) behind one speed's weighted residuals (host)."""
    if weight.shape == (2, 2):
        return np.linalg.solve(weight, residuals.T).T
    return residuals / weight


def fit_steps_per_rev(
    model, params: Params, speeds_hz, steps_per_period: int, points_per_rev
) -> int:
    """One step count for all speeds: the step policy's (`resolve_steps`), raised
    to a multiple of `points_per_rev` so that the orbit points fall on steps."""
    # s = 2 pi hz / Omega_s1 on the host, as `Params.speed_ratio` computes it.
    omega_s1 = params.derived_arrays()["Omega_s1"]
    s = 2.0 * np.pi * np.asarray(speeds_hz, dtype=float) / omega_s1
    return resolve_steps(
        model, params, s, None, steps_per_period, multiple_of=points_per_rev
    )


def forward_problem(
    model,
    params: Params,
    speeds_hz,
    *,
    kinds: Sequence[str],
    steps_per_period: int,
    points_per_rev: int | None = None,
    n_harmonics: int | None = None,
) -> Problem:
    """A `Problem` with no data and no free parameters, period 1: the model at
    `params` (a warm-up, and the features once the period and data shapes are
    set), as `synthesize` and a design's candidates need."""
    return Problem(
        model=model,
        params0=params,
        speeds_hz=np.asarray(speeds_hz, dtype=float),
        data={},
        weights={},
        free=(),
        transforms=(),
        kinds=tuple(kinds),
        period=1,
        steps_per_rev=fit_steps_per_rev(
            model, params, speeds_hz, steps_per_period, points_per_rev
        ),
        points_per_rev=points_per_rev,
        n_harmonics=n_harmonics,
    )


def rms_weights(data: Measurements) -> dict[str, np.ndarray]:
    """kind -> 1 / RMS of each measurement per speed, (n_speeds, 1, 1)."""
    return {
        n: np.asarray(
            1.0 / np.sqrt(np.mean(getattr(data, n) ** 2, axis=(1, 2), keepdims=True))
        )
        for n in data.kinds
    }


def build_problem(
    data: Measurements,
    params0: Params,
    free: Sequence[str],
    *,
    model,
    contact,
    steps_per_period: int,
    natural: bool = False,
    weights: dict[str, np.ndarray] | None = None,
) -> Problem:
    """The `Problem` of fitting `free` to `data` from `params0`.

    `natural=True` fits the natural values themselves (identity transforms:
    `make_loss`); otherwise each parameter gets the transform of its range.
    `weights` (kind -> per speed (1, 1) scales or (2, 2) whitening matrices,
    see `Problem`) replaces the default 1 / RMS of each measurement per
    speed: a recording's come from its revolution-to-revolution scatter.
    """
    free = validate_free(free)
    transforms = tuple("identity" if natural else transform_for(n) for n in free)
    model = make_model(model, contact)  # a name or an instance -> an instance
    hz = np.asarray(data.speeds_hz)
    return Problem(
        model=model,
        params0=params0,
        speeds_hz=hz,
        data={n: np.asarray(getattr(data, n)) for n in data.kinds},
        weights=rms_weights(data) if weights is None else weights,
        free=free,
        transforms=transforms,
        kinds=data.kinds,
        period=data.period,
        steps_per_rev=fit_steps_per_rev(
            model, params0, hz, steps_per_period, data.points_per_rev
        ),
        points_per_rev=data.points_per_rev,
        n_harmonics=data.n_harmonics,
    )


# ---------------------------------------------------------------------------
# all speeds at once: the speeds are lanes of one state


@register_output
class Shots(NamedTuple):
    """What the fit keeps of each speed's periodic orbit.

    Attributes:
        states: the periodic state at t = 0 (mod kT), (n_speeds, n_state), SI.
        ok: whether the shooting solve converged, (n_speeds,).
        residual: max |Phi_k(u) - u| / scale, (n_speeds,).
        newton_steps: Newton iterations, (n_speeds,).
        monodromy: the scaled monodromy at the orbit, (n_speeds, n, n); its
            eigenvalues are the orbit's Floquet multipliers.
    """

    states: jax.Array
    ok: jax.Array
    residual: jax.Array
    newton_steps: jax.Array
    monodromy: jax.Array


def _speed_coefficients(model, params: Params, speeds_hz):
    """The model's coefficients at every speed, leaves (n_speeds,)."""
    return model.coefficients(params, params.speed_ratio(speeds_hz))


def _coefficients(problem: Problem, theta):
    """The coefficients at every speed with the free parameters at `theta`."""
    return _speed_coefficients(problem.model, problem.params(theta), problem.speeds_hz)


@cached_jit
def residuals_and_jacobian(problem: Problem, theta, u_guess):
    """Residuals, their Jacobian and the orbits, at all speeds in one program.

    The periodic orbits come from `shoot_lanes` (the speeds are lanes), with
    their derivatives along each free parameter from the implicit function
    theorem; the Jacobian of the features is their forward derivative along
    those orbit derivatives. `theta` may be empty (no free parameters, as in
    `synthesize`): the Jacobian then has no columns.

    Args:
        problem: the `Problem`; theta: unconstrained coordinates, (p,).
        u_guess: Newton warm starts, (n_speeds, n_state), SI.

    Returns:
        `(r, J, shots)`: weighted residuals (n_speeds, m), Jacobian
        (n_speeds, m, p) and the `Shots`.
    """
    p = theta.shape[0]
    c = _coefficients(problem, theta)
    c_tangents = None
    if p:
        c_tangents = jax.vmap(
            lambda e: jax.jvp(lambda th: _coefficients(problem, th), (theta,), (e,))[1]
        )(jnp.eye(p))
    shot = shoot_lanes(
        problem.model,
        c,
        c_tangents,
        u_guess.T,
        problem.steps_per_rev,
        problem.period,
        stepper=FIT_STEPPER,
    )

    def speed_lanes_first(x):
        return jnp.moveaxis(x, -1, 0)

    samples, orbit = speed_lanes_first(shot.samples), speed_lanes_first(shot.orbit)

    def one(samples, orbit, data, weights):
        feats = problem.features(samples, orbit, data)
        return problem.weighted_residuals(feats, data, weights)

    r = jax.vmap(one)(samples, orbit, problem.data, problem.weights)
    if p:

        def one_jacobian(samples, orbit, d_samples, d_orbit, data, weights):
            def along(ds, do):
                return jax.jvp(
                    lambda s, o: one(s, o, data, weights), (samples, orbit), (ds, do)
                )[1]

            return jax.vmap(along, out_axes=1)(d_samples, d_orbit)

        jacobian = jax.vmap(one_jacobian)(
            samples,
            orbit,
            speed_lanes_first(shot.d_samples),
            speed_lanes_first(shot.d_orbit),
            problem.data,
            problem.weights,
        )
    else:
        jacobian = jnp.zeros((*r.shape, 0))
    shots = Shots(
        states=shot.state.T,
        ok=shot.ok,
        residual=shot.residual,
        newton_steps=shot.newton_steps,
        monodromy=shot.monodromy,
    )
    return r, jacobian, shots


@cached_jit
def _warm_start(model, params, speeds_hz, y0, n_steps: int, n_warmup: int):
    c = _speed_coefficients(model, params, speeds_hz)
    return lane_warmup(model, c, y0, n_steps, n_warmup, N_TAIL, FIT_STEPPER)


def warm_start(problem: Problem, n_warmup: int):
    """States after `n_warmup` revolutions from rest at `params0`, every speed.

    Returns the states (n_speeds, n_state), the Newton warm starts, and the
    ends of the `N_TAIL` revolutions after them (n_speeds, N_TAIL, n_state),
    to read the period from.
    """
    return warm_start_lanes(
        problem.model,
        problem.params0,
        problem.speeds_hz,
        problem.steps_per_rev,
        n_warmup,
    )


def warm_start_lanes(model, params0: Params, speeds_hz, steps_per_rev: int, n_warmup):
    """`warm_start` of `model` at `params0` at the speeds `speeds_hz` (Hz),
    `steps_per_rev` fixed steps per revolution at every speed."""
    n_speeds = np.shape(speeds_hz)[0]
    y0 = np.zeros((model.n_state, n_speeds))
    states, ends = _warm_start(
        model, params0, np.asarray(speeds_hz), y0, steps_per_rev, n_warmup
    )
    return np.asarray(states).T, np.moveaxis(np.asarray(ends), -1, 0)


# ---------------------------------------------------------------------------
# the loss as a function


def make_loss(
    data: Measurements,
    params0: Params | None = None,
    free: Sequence[str] = ("mu", "beta"),
    *,
    model="torsional",
    contact="switched",
    steps_per_period: int = 96,
    n_warmup: int = 150,
) -> Callable:
    """The fit's loss 0.5 * sum(r^2) as a differentiable function of the free values.

    `jax.grad(loss)` is the gradient J^T r, with the Jacobian J of the
    residuals from the implicit function theorem at each periodic orbit. The
    Newton warm starts are fixed at the end of an `n_warmup`-revolution
    transient at `params0`. The residuals r are those
    of `identify`: each measurement weighted by 1 / its RMS per speed.

    Args:
        data: the `Measurements` to fit.
        params0: the parameters at which the non-free fields are held (and the
            warm start and step count are set); None (default) is `Params()`.
        free: names of the parameters the loss is a function of (any of
            `Params.NUMERIC` except "Kt_ref"); default ("mu", "beta").
        model: "torsional" (default), "lateral" or a model instance.
        contact: contact law (name or instance), default "switched"
            (the exact law, as everywhere; `FIT_CONTACT` is the fit's smooth
            law, 5e-8 m, for faster fits); ignored when `model` is an instance.
        steps_per_period: RK4 steps per fastest natural period of `params0`
            at the slowest speed, one count for all speeds (default 96).
        n_warmup: transient revolutions before the Newton warm start
            (default 150).

    Returns:
        `loss(values)`, jitted: `values` are the natural (not transformed)
        values of `free`, shape (p,), in their `Params` units; the result is
        a 0-d float (dimensionless), NaN when any shooting solve fails.
        `jax.grad` (and any first derivative: `jvp`, `jacfwd`, `jacrev`)
        gives the exact derivative of the discretised fixed point; second
        derivatives are not supported (they would miss the implicit terms).
    """
    params0 = Params() if params0 is None else params0
    problem = build_problem(
        data,
        params0,
        free,
        model=model,
        contact=contact,
        steps_per_period=steps_per_period,
        natural=True,
    )
    y_warm, _ = warm_start(problem, n_warmup)

    def value_and_gradient(values):
        r, jacobian, shots = residuals_and_jacobian(problem, values, y_warm)
        r, jacobian = r.ravel(), jacobian.reshape(r.size, -1)
        # NaN rather than a silently wrong number when a shooting solve fails.
        ok = jnp.all(shots.ok)
        return (
            jnp.where(ok, 0.5 * jnp.sum(r**2), jnp.nan),
            jnp.where(ok, jacobian.T @ r, jnp.nan),
        )

    # The gradient J^T r comes with the residuals (forward tangents through
    # the orbits, the implicit function theorem at the fixed point), so the
    # loss states its own first derivative instead of being traced through.
    @jax.custom_jvp
    def loss(values):
        return value_and_gradient(values)[0]

    @loss.defjvp
    def _loss_jvp(primals, tangents):
        value, gradient = value_and_gradient(primals[0])
        return value, gradient @ tangents[0]

    return jax.jit(loss)
