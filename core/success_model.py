"""The success model F: a Gaussian process over the action parameters, from 0/1 outcomes.

Two kernels, both scikit-learn Gaussian-process regressions on the outcomes:

``ard`` (the default)
    constant × RBF with one length scale per parameter (automatic relevance determination) plus
    a white-noise term, around a prior mean that is a trend (:data:`TREND_PENALTY`: an additive
    spline logistic regression of the outcomes; the training set's success rate when its
    outcomes are all alike, or in files written before trends). The
    hyperparameters (the constant, the P length scales and the noise variance σ²) maximise the
    marginal likelihood times a one-sided prior against length scales shorter than the training
    set's spread (:data:`ARD_SHORT_LENGTH_SCALE`), from :data:`ARD_RESTARTS` + 1 starts (the
    extra ones drawn from a seeded numpy Generator), on at most :data:`ARD_HYPERPARAMETER_ROWS`
    experiences (a seeded subsample: about 2 CPU seconds at 2,000 experiences); the posterior then
    takes every experience. The length scales are searched in units of each parameter's spread
    over the training set, so metres, radians and seconds get bounds that mean the same. F(x) is
    the posterior mean clipped to [0, 1].
``paper``
    the published implementation's kernel: constant × isotropic RBF with no noise term (only
    :data:`DEFAULT_JITTER` on the diagonal). It interpolates its 0/1 labels: its length scale
    goes to its 0.01 lower bound, held-out AUC falls as data are added and its predictions are
    badly calibrated (docs/experiments.md). Kept to reproduce the paper.

Why GP regression with a noise term rather than GP classification
(``GaussianProcessClassifier``, Laplace approximation, the same per-parameter RBF): measured by
``benchmarks/success_model.py`` on held-out sessions of a world noisier than the one these
settings were chosen on, the classifier ranks worse (AUC 0.810 against 0.896 at 100
experiences, 0.853 against 0.902 at 300, on the same inputs, seeds 1-3; 0.790 against 0.875
and 0.839 against 0.897 in a world no setting was chosen on, ``--world arm``) and is no better
calibrated (expected calibration error 0.036-0.041 for both; the regression's is 0.025 at
2,000), takes four to five times the CPU at 300 experiences (on its own kernel; the
regression's is :class:`~.ard_kernel.ArdKernel`), and its probability at a point is averaged over
a latent variance computed with the other points of the call. The regression's mean is a
weighted sum of kernel values, k(x, X) α: a point's F has the same bits whatever other points
share the call, which corrections and chunked predictions rely on. The paper's kernel on the
same sessions: AUC 0.735, 0.646 and 0.550 at 100, 300 and 2,000 experiences, calibration error
0.12-0.36.

Up to :data:`EXACT_LIMIT` experiences F is the exact GP. Above it, F is a sparse GP with the same
kernel: the hyperparameters are fitted by the exact marginal likelihood on a seeded subsample of
:data:`HYPERPARAMETER_ROWS` experiences (for ``ard``, :data:`ARD_HYPERPARAMETER_ROWS`), then
every experience enters a DTC (deterministic training conditional, also called projected
process) regression on :data:`INDUCING_POINTS` inducing points chosen by k-means++, streamed
over the rows in blocks of :data:`BLOCK_ROWS`, with the fitted noise variance as σ² (the
paper's kernel: its jitter).

Parameters of different units (metres, radians, seconds) are measured by F in their own
scales: a model with ``scales`` (one per parameter, the Σ anchors) evaluates its kernel on
``params / scales``; its training rows, inducing points and successes stay in the parameters'
units, its length scales are in the units the kernel sees. ``scales`` None (every library
whose parameters are all positions) is the kernel on the parameters themselves.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .settings import KERNELS

# scikit-learn and scipy.linalg are imported where a GP is built or evaluated, not at module
# import: they cost about half a second, and commands that never evaluate F (diagnose) should
# not pay for them.

#: The kernels F can have (``learn --kernel``): per-parameter length scales and a noise term,
#: or the published implementation's.
ARD_KERNEL, PAPER_KERNEL = KERNELS  # declared with the other settings' bounds
DEFAULT_KERNEL = ARD_KERNEL

#: The ARD kernel's search ranges. The constant and the noise variance are in squared success
#: probability (0/1 outcomes around their mean vary by at most 0.25); the length scales are in
#: units of each parameter's standard deviation over the training set (the fit standardises the
#: columns), wide enough for a parameter F should ignore (its length scale at the top).
ARD_CONSTANT_BOUNDS = (1e-3, 10.0)
ARD_LENGTH_SCALE_BOUNDS = (0.03, 100.0)
NOISE_BOUNDS = (1e-3, 1.0)

#: Starts of the ARD fit beyond its first (constant 0.1, length scales 1, noise 0.1), each
#: drawn log-uniformly within these ranges from the fit's Generator: the marginal likelihood of
#: 0/1 outcomes has local optima (a short length scale with little noise among them).
ARD_RESTARTS = 1
ARD_START_RANGES = {"constant": (0.02, 1.0), "length_scale": (0.3, 3.0), "noise": (0.03, 0.2)}

#: The ARD fit maximises the log marginal likelihood minus ½ (log(ℓ / ARD_SHORT_LENGTH_SCALE)
#: / ARD_SHORT_LENGTH_SCALE_SD)² for each length scale ℓ shorter than ARD_SHORT_LENGTH_SCALE
#: (in units of the parameter's standard deviation over the training set; nothing for longer
#: ones). Why: with a few tens of successes (100-300 experiences) the marginal likelihood alone
#: often chose length scales of a third of the spread or less with little noise, fitting the
#: few successes, and its held-out AUC varied by seed from 0.69 to 0.91 (benchmarks/
#: success_model.py). One-sided so that a parameter F should ignore still reaches the top of
#: ARD_LENGTH_SCALE_BOUNDS (a two-sided prior pulled an irrelevant input to about 1.7 spreads
#: and cost up to 0.02 AUC at 300). Chosen on training seeds 1-6, confirmed on 7-9: mean AUC
#: at 100 experiences 0.832 -> 0.856 (seeds 1-6) and 0.821 -> 0.882 (7-9), at 300 0.868 ->
#: 0.883 and 0.890 -> 0.895, at 2,000 unchanged (0.911, seeds 1-3); calibration error
#: unchanged or lower.
ARD_SHORT_LENGTH_SCALE = 1.0
ARD_SHORT_LENGTH_SCALE_SD = 0.2

#: Experiences the ARD hyperparameters are fitted on (a seeded subsample above it); the
#: posterior takes every experience. Each likelihood evaluation costs O(rows³) and P + 2
#: gradient matrices of rows² (:class:`~.ard_kernel.ArdKernel` writes them), and a fit takes
#: 40-90 of them per start: 600 rows take about 1.5 CPU seconds.
ARD_HYPERPARAMETER_ROWS = 600

#: Kernel of the published implementation: constant × RBF, with these initial values and bounds.
INITIAL_CONSTANT, CONSTANT_BOUNDS = 1.0, (0.1, 100.0)
INITIAL_LENGTH_SCALE, LENGTH_SCALE_BOUNDS = 1.0, (1e-2, 1e2)

#: Added to the kernel diagonal. Larger than scikit-learn's 1e-10 so that repeated parameters with
#: different outcomes (common in robot logs) keep the kernel matrix positive definite.
DEFAULT_JITTER = 1e-6
#: The jitters a stored model may have (the fits use 1e-6, and 1e-6 × the constant for K_mm).
JITTER_BOUNDS = (1e-12, 1.0)

#: Exact GP up to this many experiences (learn takes about 3 s and 300 MB at 2,000); above it
#: the sparse GP.
EXACT_LIMIT = 2000

#: Experiences of the seeded subsample on which a sparse model's hyperparameters are fitted.
HYPERPARAMETER_ROWS = 2000

#: M, the sparse model's inducing points (its M × M posterior factor is about 4 MB of base64).
INDUCING_POINTS = 1000

#: k-means++ chooses the inducing points among a seeded subsample of this many rows per point.
INDUCING_POOL_FACTOR = 20

#: Successful experiences a sparse model keeps (a seeded subsample) for sampling and corrections.
SUCCESS_SAMPLE = 1000

#: Rows per block when the sparse fit streams over the experiences (M × BLOCK_ROWS floats each).
BLOCK_ROWS = 8192

#: Added to the inducing points' kernel diagonal, relative to the kernel constant: keeps K_mm
#: positive definite when inducing points are close compared with the length scale.
INDUCING_JITTER = 1e-6

#: Seed of the sparse fit's subsamples when no generator is passed in: the same experiences give
#: the same model.
FIT_SEED = 0

#: How F may measure a position parameter (a model's ``frame``, one per parameter): as the
#: parameter is, from the box centre; from the box's near face along the approach (the
#: parameter plus the half size: a finger's reach is measured from the face it meets); or as a
#: fraction of the half size (where on the handle, whatever its size). A frame None is every
#: parameter from the centre, as models written before frames measured them.
CENTRE, NEAR_FACE, FRACTION = "centre", "near_face", "fraction"
FRAMES = (CENTRE, NEAR_FACE, FRACTION)


#: The ARD kernel's prior mean is a trend, not a constant: an additive logistic regression of
#: the outcomes on the kernel's inputs, each through a cubic B-spline of TREND_KNOTS knots
#: spread evenly over its training range (scikit-learn's ``SplineTransformer``, constant
#: beyond the range, and ``LogisticRegression`` with inverse L2 strength TREND_PENALTY); the GP
#: models what the trend leaves (:class:`SuccessTrend`). Where F has seen few experiences it
#: falls back to the trend, where each parameter alone makes grasps succeed, instead of the
#: success rate everywhere; constant extrapolation keeps it from rising away from the data.
#: Why a spline and not a quadratic: a grasp succeeds on a plateau (the fingers' reach, the
#: handle's width), which a quadratic's peak misplaces. Measured by benchmarks/success_model.py
#: (held-out world, seeds 1-9, docs/experiments.md).
TREND_KNOTS = 4
TREND_DEGREE = 3
TREND_PENALTY = 3.0
#: The trend is fitted on every experience up to this many (a seeded subsample above it), not
#: on the hyperparameters' subsample: with many experiences the trend is most of F (the GP's
#: constant then often sits at its lower bound), and one fitted on 600 of 100,000 rows cost
#: 0.01 of held-out AUC (0.915 against 0.925, default world, seed 1; at 2,000, 0.914 against
#: 0.915).
#: A logistic regression on 6 spline features per parameter: about 2 CPU seconds at this size.
TREND_ROWS = 100_000


@dataclass(frozen=True)
class SuccessTrend:
    """F's prior mean m(x) = 1 / (1 + exp(−(b + Σ_i g_i(x_i)))), x the point as the kernel
    measures it and g_i the B-spline of degree ``degree`` with ``knots[i]`` (the full knot
    vector, in the kernel's units) and ``coefficients[i]``, held at its value at the ends of
    its base interval beyond them; ``intercept`` b.

    Each point's value depends on that point alone, as the GP part of F does
    (:func:`pointwise_mean`)."""

    knots: tuple[tuple[float, ...], ...]
    coefficients: tuple[tuple[float, ...], ...]
    intercept: float
    degree: int = TREND_DEGREE

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """m(x) of ``(K, P)`` points: ``(K,)`` success probabilities in (0, 1)."""
        from scipy.interpolate import BSpline
        from scipy.special import expit

        points = np.asarray(points, dtype=float)
        logit = np.full(len(points), self.intercept)
        k = self.degree
        for axis, (knots, coefficients) in enumerate(
            zip(self.knots, self.coefficients, strict=True)
        ):
            spline = BSpline(np.asarray(knots), np.asarray(coefficients), k, extrapolate=False)
            logit += spline(np.clip(points[:, axis], knots[k], knots[-k - 1]))
        return expit(logit)


def fit_trend(points: np.ndarray, success: np.ndarray) -> SuccessTrend | None:
    """The :class:`SuccessTrend` of ``(N, P)`` points (the kernel's inputs) and their ``(N,)``
    0/1 outcomes: :data:`TREND_KNOTS` knots evenly over each column's range (a column that
    does not vary: over ±1 around its value), scikit-learn's ``SplineTransformer`` and
    ``LogisticRegression``. None when the outcomes are all alike (no trend to fit: the prior
    mean is then their rate)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import SplineTransformer

    points = np.asarray(points, dtype=float)
    labels = np.asarray(success) >= 0.5
    if labels.all() or not labels.any():
        return None
    low, high = points.min(axis=0), points.max(axis=0)
    flat = high <= low
    low, high = np.where(flat, low - 1.0, low), np.where(flat, high + 1.0, high)
    knots = np.linspace(low, high, TREND_KNOTS)  # (TREND_KNOTS, P)
    splines = SplineTransformer(
        knots=knots, degree=TREND_DEGREE, extrapolation="constant", include_bias=True
    ).fit(points)
    regression = LogisticRegression(C=TREND_PENALTY, max_iter=1000)
    regression.fit(splines.transform(points), labels)
    per_axis = regression.coef_[0].reshape(points.shape[1], -1)
    return SuccessTrend(
        knots=tuple(tuple(float(v) for v in b.t) for b in splines.bsplines_),
        coefficients=tuple(tuple(float(v) for v in row) for row in per_axis),
        intercept=float(regression.intercept_[0]),
        degree=TREND_DEGREE,
    )


def check_frame(frame, n_params: int) -> tuple[str, ...] | None:
    """``frame`` as a tuple of :data:`FRAMES`, one per parameter, or None; ValueError otherwise."""
    if frame is None:
        return None
    frame = tuple(str(v) for v in frame)
    if len(frame) != n_params or not set(frame) <= set(FRAMES):
        raise ValueError(f"frame must be {n_params} of {', '.join(FRAMES)}, one per parameter")
    return frame


def to_inputs(params: np.ndarray, half_sizes, frame: tuple[str, ...] | None) -> np.ndarray:
    """F's inputs of ``(N, P)`` parameters relative to the box centre with their ``(N, P)``
    half sizes, in ``frame`` (:data:`FRAMES`): elementwise, so a row's inputs depend on that row
    alone. ``frame`` None: the parameters themselves (no half sizes needed)."""
    params = np.asarray(params, dtype=float)
    if frame is None:
        return params
    if half_sizes is None:
        raise ValueError("F measures the parameters from the box: its half sizes are needed")
    half = np.broadcast_to(np.asarray(half_sizes, dtype=float), params.shape)
    inputs = params.copy()
    for axis, kind in enumerate(frame):
        if kind == NEAR_FACE:
            inputs[:, axis] = params[:, axis] + half[:, axis]
        elif kind == FRACTION:
            inputs[:, axis] = params[:, axis] / half[:, axis]
    return inputs


def from_inputs(inputs: np.ndarray, half_sizes, frame: tuple[str, ...] | None) -> np.ndarray:
    """The parameters relative to the box centre of ``(N, P)`` inputs of F in ``frame`` for
    boxes of ``(N, P)`` half sizes: the inverse of :func:`to_inputs`."""
    inputs = np.asarray(inputs, dtype=float)
    if frame is None:
        return inputs
    half = np.broadcast_to(np.asarray(half_sizes, dtype=float), inputs.shape)
    params = inputs.copy()
    for axis, kind in enumerate(frame):
        if kind == NEAR_FACE:
            params[:, axis] = inputs[:, axis] - half[:, axis]
        elif kind == FRACTION:
            params[:, axis] = inputs[:, axis] * half[:, axis]
    return params


def _at_bounds(
    constant: float, length_scale, kernel: str = PAPER_KERNEL, noise=None, trend=None
) -> list[str]:
    """The hyperparameters that sit at a bound of their search range, in words (the ARD
    kernel's constant and noise; its length scales, in units of the data's spread, are not
    stored in those units, and one at its top is a parameter F rightly ignores; with a trend,
    a constant at its bottom is a GP that adds nothing to the trend, an optimum too)."""
    if kernel == ARD_KERNEL:
        low, high = ARD_CONSTANT_BOUNDS
        if trend is not None:
            low = 0.0  # not a bound the warning is about
        checked = [("constant", constant, (low, high)), ("noise", noise, NOISE_BOUNDS)]
    else:
        checked = [
            ("constant", constant, CONSTANT_BOUNDS),
            ("length scale", length_scale, LENGTH_SCALE_BOUNDS),
        ]
    out = []
    for name, value, (low, high) in checked:
        if np.isclose(value, low, rtol=1e-3) or np.isclose(value, high, rtol=1e-3):
            bound = low if np.isclose(value, low, rtol=1e-3) else high
            out.append(f"{name} {value:.3g} at its bound {bound:g}")
    return out


def describe_kernel(f) -> str:
    """F's kernel and hyperparameters in words, for reports: length scales in the kernel's units
    (metres for positions)."""
    if f.kernel == PAPER_KERNEL:
        return (
            f"constant × RBF, the paper's kernel (constant {f.constant:.3g}, "
            f"length scale {f.length_scale:.3g} m)"
        )
    if f.frame is not None and f.scales is None:
        words = {CENTRE: "mm", NEAR_FACE: "mm from the near face", FRACTION: "of the half size"}
        scales = ", ".join(
            f"{1000 * v:.0f} {words[k]}" if k != FRACTION else f"{v:.2g} {words[k]}"
            for v, k in zip(f.length_scale, f.frame, strict=True)
        )
    elif f.scales is None:
        scales = ", ".join(f"{1000 * v:.0f}" for v in f.length_scale) + " mm"
    else:
        scales = ", ".join(f"{v:.3g}" for v in f.length_scale) + " Σ anchors"
    around = ", around a spline trend per parameter" if f.trend is not None else ""
    return (
        f"constant × RBF per parameter + noise{around} (constant {f.constant:.3g}, length "
        f"scales {scales}, noise variance {f.jitter:.3g})"
    )


def _as_points(params: np.ndarray) -> np.ndarray:
    return np.atleast_2d(np.asarray(params, dtype=float))


def _scaled(params: np.ndarray, scales: tuple[float, ...] | None) -> np.ndarray:
    """``params / scales`` (the units F's kernel measures), or ``params`` itself when None."""
    if scales is None:
        return params
    return np.asarray(params, dtype=float) / np.asarray(scales, dtype=float)


def _check_scales(scales, n_params: int) -> tuple[float, ...] | None:
    if scales is None:
        return None
    scales = tuple(float(v) for v in scales)
    if len(scales) != n_params or not all(np.isfinite(v) and v > 0 for v in scales):
        raise ValueError(f"scales must be {n_params} positive numbers, one per parameter")
    return scales


@dataclass(frozen=True)
class SuccessModel:
    """A fitted GP success model, fully described by its hyperparameters and training set.

    Attributes
    ----------
    constant : float
        kernel amplitude (constant kernel value), squared success probability.
    length_scale : float or tuple[float, ...]
        RBF length scale, metres (in units of ``scales`` when there are scales): one for the
        paper's kernel, ``(n_parameters,)`` for the ARD kernel.
    jitter : float
        value added to the kernel diagonal (scikit-learn's ``alpha``): for the ARD kernel the
        fitted noise variance σ² of the outcomes.
    train_params : ndarray
        ``(N, n_parameters)`` training inputs, metres (relative to the box centre).
    train_success : ndarray
        ``(N,)`` training labels in {0, 1}.
    scales : tuple[float, ...] or None
        ``(n_parameters,)`` what each parameter is divided by before the kernel (the Σ
        anchors of a library with angles or scalars); None: 1 for every parameter.
    kernel : str
        :data:`ARD_KERNEL` or :data:`PAPER_KERNEL`.
    prior_mean : float
        the GP's constant prior mean, a success probability: the training set's success rate
        for the ARD kernel, 0 for the paper's; used where there is no ``trend``.
    frame : tuple[str, ...] or None
        how F measures each parameter (:data:`FRAMES`): its inputs are
        ``to_inputs(params, half_sizes, frame)``, and ``train_params`` (hence
        :attr:`successes`) hold those inputs; None: the parameters relative to the box centre.
    """

    constant: float
    length_scale: float | tuple[float, ...]
    jitter: float
    train_params: np.ndarray = field(repr=False)
    train_success: np.ndarray = field(repr=False)
    scales: tuple[float, ...] | None = None
    kernel: str = PAPER_KERNEL
    prior_mean: float = 0.0
    frame: tuple[str, ...] | None = None
    trend: SuccessTrend | None = None

    def prior(self, points: np.ndarray) -> np.ndarray:
        """The GP's prior mean at ``(K, P)`` points as the kernel measures them: ``(K,)``."""
        return _prior(self.trend, self.prior_mean, points)

    @cached_property
    def _kernel_params(self) -> np.ndarray:
        """The training inputs as the kernel measures them (``train_params / scales``)."""
        return _scaled(self.train_params, self.scales)

    @cached_property
    def _regressor(self):  # sklearn.gaussian_process.GaussianProcessRegressor
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel

        # Hyperparameters fixed and no optimizer: refitting on the stored training set reproduces
        # the fitted model exactly, so a saved model reloads to identical predictions.
        kernel = ConstantKernel(self.constant, "fixed") * RBF(
            _length_scale_value(self.length_scale), "fixed"
        )
        regressor = GaussianProcessRegressor(kernel=kernel, alpha=self.jitter, optimizer=None)
        try:
            targets = self.train_success - self.prior(self._kernel_params)
            return regressor.fit(self._kernel_params, targets)
        except np.linalg.LinAlgError:
            raise ValueError(
                "the kernel matrix of the training set is not positive definite (jitter "
                f"{self.jitter:g} is too small for its repeated or near-equal rows)"
            ) from None

    @property
    def n_experiences(self) -> int:
        """N, the experiences F was fitted on."""
        return len(self.train_success)

    @property
    def n_successes(self) -> int:
        """The successful experiences among them."""
        return int(np.sum(self.train_success >= 0.5))

    @property
    def successes(self) -> np.ndarray:
        """``(S, n_parameters)`` the successful training inputs, metres (in F's :attr:`frame`
        when it has one)."""
        return self.train_params[self.train_success >= 0.5]

    def at_bounds(self) -> list[str]:
        """The fitted hyperparameters that sit at a bound of their search range (a sign that
        the data cannot fix them: too few successes, or outcomes that change abruptly)."""
        return _at_bounds(self.constant, self.length_scale, self.kernel, self.jitter, self.trend)

    def check(self) -> None:
        """Raise ValueError now if the stored training set does not give a usable GP."""
        self._regressor  # noqa: B018 - fitting is the check

    def predict(self, params: np.ndarray, half_sizes: np.ndarray | None = None) -> np.ndarray:
        """Predicted success F(x) in [0, 1] for ``(K, n_parameters)`` parameters: ``(K,)``.

        The GP's mean m(x) + k(x, X) α (α = (K + jitter I)⁻¹ (y − m(X)), scikit-learn's
        ``alpha_``, m the prior mean: the trend, or the constant), each point's value
        independent of the others in the call (:func:`pointwise_mean`). ``half_sizes``
        ``(K, n_parameters)``: the half sizes of the points' boxes, which a model with a
        :attr:`frame` needs.
        """
        params = _as_points(params)
        if params.shape[0] == 0:
            return np.zeros(0)
        regressor = self._regressor
        points = _scaled(to_inputs(params, half_sizes, self.frame), self.scales)
        mean = pointwise_mean(
            points, self._kernel_params, regressor.alpha_, self.constant, self.length_scale
        )
        return np.clip(_plus_prior(self, mean, points), 0.0, 1.0)

    def predict_std(self, params: np.ndarray, half_sizes: np.ndarray | None = None) -> np.ndarray:
        """Predictive standard deviation of F at ``(K, n_parameters)`` parameters: ``(K,)``."""
        params = _as_points(params)
        if params.shape[0] == 0:
            return np.zeros(0)
        inputs = to_inputs(params, half_sizes, self.frame)
        _, std = self._regressor.predict(_scaled(inputs, self.scales), return_std=True)
        return std


#: Rows of a pointwise prediction evaluated together (bounds its (rows × M) kernel block).
POINTWISE_ROWS = 1024


def pointwise_mean(
    points: np.ndarray,
    centres: np.ndarray,
    weights: np.ndarray,
    constant: float,
    length_scale,
) -> np.ndarray:
    """Σ_j k(x, c_j) w_j for each of ``(K, P)`` points x: ``(K,)``, centres ``(L, P)``, metres.

    The kernel comes from :func:`kernel_matrix`, whose distances are computed pair by pair, and
    the sum runs along each row, with no matrix product, so that a point's value has the same
    bits whatever other points share the call: a failure's correction, scored by F, then does
    not depend on the other failures of the run or on how the work is cut (a matrix product's
    blocking changes the last bits with the shapes).
    """
    points = np.asarray(points, dtype=float)
    out = np.empty(len(points))
    for start in range(0, len(points), POINTWISE_ROWS):
        block = points[start : start + POINTWISE_ROWS]
        kernel = kernel_matrix(block, centres, constant, length_scale)
        out[start : start + len(block)] = (kernel * weights).sum(axis=1)
    return out


def _length_scale_value(length_scale):
    """A length scale as scikit-learn's RBF and numpy take it: a float, or a ``(P,)`` array."""
    if isinstance(length_scale, tuple):
        return np.asarray(length_scale, dtype=float)
    return length_scale


def kernel_matrix(a: np.ndarray, b: np.ndarray, constant: float, length_scale) -> np.ndarray:
    """The kernel constant × RBF between ``(K, P)`` and ``(L, P)`` points (metres): ``(K, L)``;
    ``length_scale`` one number or ``(P,)``, one per parameter.

    Computed as scikit-learn's ``ConstantKernel * RBF`` computes it (squared distances of the
    points divided by the length scale, by ``scipy.spatial.distance.cdist``), without importing
    scikit-learn, which costs most of a second: reading a sparse model needs this kernel.
    """
    from scipy.spatial.distance import cdist

    length_scale = _length_scale_value(length_scale)
    gram = cdist(a / length_scale, b / length_scale, "sqeuclidean")
    gram *= -0.5
    np.exp(gram, out=gram)
    gram *= constant
    return gram


@dataclass(frozen=True)
class SparseSuccessModel:
    """A sparse GP success model (DTC): F's kernel, on M inducing points instead of N rows.

    With u the GP's values at the inducing points Z, K_mm their kernel matrix (plus
    ``inducing_jitter``) = L Lᵀ, and B = I + L⁻¹ K_mn K_nm L⁻ᵀ / σ² = L_B L_Bᵀ (σ² the jitter),
    the predictive mean at x is m + k(x, Z) w (m the prior mean) and the predictive variance
    c − ‖L⁻¹ k(Z, x)‖² + ‖L_B⁻¹ L⁻¹ k(Z, x)‖², c the constant.

    Attributes
    ----------
    constant : float
        kernel amplitude (constant kernel value), squared success probability.
    length_scale : float or tuple[float, ...]
        RBF length scale, metres: one, or ``(n_parameters,)`` for the ARD kernel.
    jitter : float
        σ², the noise variance of the outcomes (the exact GP's jitter; the ARD kernel's fitted
        noise variance).
    inducing_jitter : float
        value added to the diagonal of K_mm.
    inducing_params : ndarray
        ``(M, n_parameters)`` Z, the inducing points, metres (relative to the box centre).
    weights : ndarray
        ``(M,)`` w = L⁻ᵀ B⁻¹ L⁻¹ K_mn y / σ², so that the mean is k(x, Z) w.
    posterior_factor : ndarray
        ``(M, M)`` L_B, the lower Cholesky factor of B.
    n_experiences, n_successes : int
        N, the experiences F was fitted on, and the successful ones among them.
    successes : ndarray
        ``(S, n_parameters)`` a seeded subsample of at most :data:`SUCCESS_SAMPLE` successful
        experiences, metres: what sampling and corrections draw around (not used by F).
    scales : tuple[float, ...] or None
        as :attr:`SuccessModel.scales`; the inducing points and successes are in the
        parameters' units.
    kernel, prior_mean, frame, trend :
        as :class:`SuccessModel`'s (``prior_mean``: the success rate of the experiences the
        model was first fitted on, and ``trend`` the one fitted on those experiences (up to
        :data:`TREND_ROWS`), both kept when experiences are added; with a ``frame``, the
        inducing points and successes are in F's inputs).
    """

    constant: float
    length_scale: float | tuple[float, ...]
    jitter: float
    inducing_jitter: float
    inducing_params: np.ndarray = field(repr=False)
    weights: np.ndarray = field(repr=False)
    posterior_factor: np.ndarray = field(repr=False)
    n_experiences: int
    n_successes: int
    successes: np.ndarray = field(repr=False)
    scales: tuple[float, ...] | None = None
    kernel: str = PAPER_KERNEL
    prior_mean: float = 0.0
    frame: tuple[str, ...] | None = None
    trend: SuccessTrend | None = None

    def prior(self, points: np.ndarray) -> np.ndarray:
        """The GP's prior mean at ``(K, P)`` points as the kernel measures them: ``(K,)``."""
        return _prior(self.trend, self.prior_mean, points)

    @cached_property
    def _kernel_inducing(self) -> np.ndarray:
        """Z as the kernel measures it (``inducing_params / scales``)."""
        return _scaled(self.inducing_params, self.scales)

    @cached_property
    def inducing_factor(self) -> np.ndarray:
        """``(M, M)`` L, the lower Cholesky factor of K_mm plus the inducing jitter."""
        return _inducing_factor(
            self._kernel_inducing, self.constant, self.length_scale, self.inducing_jitter
        )

    def at_bounds(self) -> list[str]:
        """The hyperparameters (fitted on the subsample) that sit at a bound of their range."""
        return _at_bounds(self.constant, self.length_scale, self.kernel, self.jitter, self.trend)

    def check(self) -> None:
        """Raise ValueError now if the inducing points do not give a usable GP."""
        self.inducing_factor  # noqa: B018 - the factorisation is the check

    def _variance(self, params: np.ndarray) -> np.ndarray:
        """DTC's predictive variance at ``(K, P)`` points, ``BLOCK_ROWS`` at a time: ``(K,)``."""
        from scipy.linalg import solve_triangular

        params = _scaled(params, self.scales)
        variance = np.empty(len(params))
        for start in range(0, len(params), BLOCK_ROWS):
            block = params[start : start + BLOCK_ROWS]
            cross = kernel_matrix(self._kernel_inducing, block, self.constant, self.length_scale)
            projected = solve_triangular(self.inducing_factor, cross, lower=True)
            posterior = solve_triangular(self.posterior_factor, projected, lower=True)
            variance[start : start + len(block)] = (
                self.constant
                - np.einsum("ij,ij->j", projected, projected)
                + np.einsum("ij,ij->j", posterior, posterior)
            )
        return variance

    def predict(self, params: np.ndarray, half_sizes: np.ndarray | None = None) -> np.ndarray:
        """Predicted success F(x) in [0, 1] for ``(K, n_parameters)`` parameters: ``(K,)``;
        each point's value independent of the others in the call (:func:`pointwise_mean`);
        ``half_sizes`` as :meth:`SuccessModel.predict`'s."""
        params = _as_points(params)
        points = _scaled(to_inputs(params, half_sizes, self.frame), self.scales)
        mean = pointwise_mean(
            points, self._kernel_inducing, self.weights, self.constant, self.length_scale
        )
        return np.clip(_plus_prior(self, mean, points), 0.0, 1.0)

    def predict_std(self, params: np.ndarray, half_sizes: np.ndarray | None = None) -> np.ndarray:
        """Predictive standard deviation of F at ``(K, n_parameters)`` parameters: ``(K,)``."""
        variance = self._variance(to_inputs(_as_points(params), half_sizes, self.frame))
        return np.sqrt(np.maximum(variance, 0.0))


#: F: the exact GP or, above :data:`EXACT_LIMIT` experiences, the sparse one.
AnySuccessModel = SuccessModel | SparseSuccessModel


def _prior(trend: SuccessTrend | None, prior_mean: float, points: np.ndarray) -> np.ndarray:
    """The prior mean at ``(K, P)`` kernel inputs: the trend's, or the constant."""
    if trend is not None:
        return trend(points)
    return np.full(len(points), float(prior_mean))


def _plus_prior(model: AnySuccessModel, mean: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The GP's posterior mean ``mean`` at ``(K, P)`` kernel inputs plus ``model``'s prior
    mean there (a constant 0 adds nothing, so the paper's kernel keeps the bits it had)."""
    if model.trend is None and not model.prior_mean:
        return mean
    return mean + model.prior(points)


def _inducing_factor(
    inducing: np.ndarray, constant: float, length_scale: float, inducing_jitter: float
) -> np.ndarray:
    from scipy.linalg import cholesky

    gram = kernel_matrix(inducing, inducing, constant, length_scale)
    gram[np.diag_indices_from(gram)] += inducing_jitter
    try:
        return cholesky(gram, lower=True)
    except np.linalg.LinAlgError:
        raise ValueError(
            "the kernel matrix of the inducing points is not positive definite (inducing "
            f"jitter {inducing_jitter:g} is too small)"
        ) from None


def _check_training_set(params: np.ndarray, success: np.ndarray) -> None:
    if params.ndim != 2 or success.ndim != 1 or params.shape[0] != success.shape[0]:
        raise ValueError("params must be (N, d) and success (N,)")
    if params.shape[0] < 2:
        raise ValueError("a success model needs at least two experiences")


def fit_success_model(
    params: np.ndarray,
    success: np.ndarray,
    jitter: float = DEFAULT_JITTER,
    rng: np.random.Generator | None = None,
    progress: Callable[[int], None] | None = None,
    scales: tuple[float, ...] | None = None,
    kernel: str = DEFAULT_KERNEL,
    frame: tuple[str, ...] | None = None,
) -> AnySuccessModel:
    """Fit F on ``(N, n_parameters)`` parameters (metres) and ``(N,)`` 0/1 outcomes.

    Up to :data:`EXACT_LIMIT` experiences, the exact GP. The paper's kernel: the
    hyperparameters by scikit-learn's deterministic L-BFGS-B maximisation of the marginal
    likelihood from the published initial values (no random restarts). The ARD kernel:
    :func:`fit_ard_hyperparameters`. Above the limit, :func:`fit_sparse_success_model`.

    Parameters
    ----------
    jitter : float
        the paper's kernel: σ², added to the kernel diagonal (the ARD kernel fits its own).
    rng : numpy.random.Generator, optional
        the subsamples and the ARD fit's extra starts (default: seeded with
        :data:`FIT_SEED`); the paper's exact fit draws nothing.
    progress : callable, optional
        called with a number of rows done, :func:`fit_work` of N in all.
    scales : tuple of float, optional
        ``(n_parameters,)`` each parameter's scale (the Σ anchors): the kernel measures
        ``params / scales``; None (position-only libraries): the parameters themselves.
    kernel : str
        :data:`ARD_KERNEL` (the default) or :data:`PAPER_KERNEL`.
    frame : tuple of str, optional
        the model's :attr:`SuccessModel.frame`: ``params`` are then F's inputs in that frame
        (:func:`to_inputs` of the parameters and their half sizes), not the parameters.
    """
    params = np.asarray(params, dtype=float)
    success = np.asarray(success, dtype=float)
    _check_training_set(params, success)
    _check_kernel(kernel)
    scales = _check_scales(scales, params.shape[1])
    frame = check_frame(frame, params.shape[1])
    if params.shape[0] > EXACT_LIMIT:
        return fit_sparse_success_model(
            params, success, jitter, rng, progress, scales=scales, kernel=kernel, frame=frame
        )
    trend = None
    if kernel == PAPER_KERNEL:
        constant, length_scale = _fit_hyperparameters(_scaled(params, scales), success, jitter)
        prior_mean = 0.0
    else:
        rng = np.random.default_rng(FIT_SEED) if rng is None else rng
        fitted = fit_ard_hyperparameters(_scaled(params, scales), success, rng)
        constant, length_scale, jitter, prior_mean, trend = fitted
    if progress is not None:
        progress(len(params))
    return SuccessModel(
        constant=constant,
        length_scale=length_scale,
        jitter=float(jitter),
        train_params=params.copy(),
        train_success=success.copy(),
        scales=scales,
        kernel=kernel,
        prior_mean=prior_mean,
        frame=frame,
        trend=trend,
    )


def _check_kernel(kernel: str) -> None:
    if kernel not in KERNELS:
        raise ValueError(f"unknown kernel {kernel!r} (known: {', '.join(KERNELS)})")


def fit_work(n_rows: int) -> int:
    """The rows a fit of F on ``n_rows`` experiences reports to its ``progress`` in all: the
    hyperparameter subsample and then every row for a sparse model, the rows for an exact one."""
    return n_rows + (min(HYPERPARAMETER_ROWS, n_rows) if n_rows > EXACT_LIMIT else 0)


def _fit_hyperparameters(params: np.ndarray, success: np.ndarray, jitter: float):
    """``(constant, length_scale)`` of the paper's exact GP's marginal-likelihood fit."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    kernel = ConstantKernel(INITIAL_CONSTANT, CONSTANT_BOUNDS) * RBF(
        INITIAL_LENGTH_SCALE, LENGTH_SCALE_BOUNDS
    )
    with warnings.catch_warnings():
        # A length scale at its bound is a legitimate optimum for sharp 0/1 boundaries.
        warnings.simplefilter("ignore", ConvergenceWarning)
        try:
            regressor = GaussianProcessRegressor(kernel=kernel, alpha=jitter).fit(params, success)
        except np.linalg.LinAlgError:
            raise ValueError(
                f"the kernel matrix is not positive definite (jitter {jitter:g} is too small)"
            ) from None
    fitted = regressor.kernel_
    return float(fitted.k1.constant_value), float(fitted.k2.length_scale)


def _column_units(points: np.ndarray) -> np.ndarray:
    """``(P,)`` each column's standard deviation, what the ARD fit measures length scales in
    (1 for a column that does not vary: its length scale then only has to be positive)."""
    spread = np.std(points, axis=0)
    return np.where(spread > 0, spread, 1.0)


def fit_ard_hyperparameters(
    points: np.ndarray,
    success: np.ndarray,
    rng: np.random.Generator,
    trend_rows: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[float, tuple[float, ...], float, float, SuccessTrend | None]:
    """``(constant, length_scales, noise_variance, prior_mean, trend)`` of the ARD kernel.

    ``points`` are ``(N, P)`` as the kernel sees them (metres, or ``params / scales``),
    ``success`` ``(N,)`` in {0, 1}. The prior mean is the success rate of the rows, the trend
    :func:`fit_trend`'s on every row, or on ``trend_rows`` (``(points, success)``: a sparse
    fit's every experience) when given, up to :data:`TREND_ROWS` of them (a seeded subsample
    above; None: the outcomes are all alike, and the prior mean is the constant); the rest
    maximise the marginal likelihood of the outcomes less the prior mean with the one-sided
    penalty on short length scales (:data:`ARD_SHORT_LENGTH_SCALE`), on a seeded subsample of
    at most :data:`ARD_HYPERPARAMETER_ROWS` rows, from the first start and :data:`ARD_RESTARTS` more
    drawn from ``rng`` (the best of them kept). The length scales come back ``(P,)`` in the
    units of ``points``.
    """

    points = np.asarray(points, dtype=float)
    prior_mean = float(np.mean(success))
    rows = np.arange(len(points))
    if len(points) > ARD_HYPERPARAMETER_ROWS:
        rows = np.sort(rng.choice(len(points), size=ARD_HYPERPARAMETER_ROWS, replace=False))
    units = _column_units(points[rows])
    standard = points[rows] / units
    trend_points, trend_success = (points, success) if trend_rows is None else trend_rows
    if len(trend_points) > TREND_ROWS:  # drawn only then: the draws below stay the same
        kept = np.sort(rng.choice(len(trend_points), size=TREND_ROWS, replace=False))
        trend_points, trend_success = trend_points[kept], trend_success[kept]
    trend = fit_trend(trend_points, trend_success)
    centred = success[rows] - _prior(trend, prior_mean, points[rows])
    n_params = points.shape[1]
    starts = [(0.1, np.ones(n_params), 0.1)]
    for _ in range(ARD_RESTARTS):
        draw = {
            name: np.exp(rng.uniform(np.log(low), np.log(high), size))
            for (name, (low, high)), size in zip(
                ARD_START_RANGES.items(), (1, n_params, 1), strict=True
            )
        }
        starts.append((float(draw["constant"][0]), draw["length_scale"], float(draw["noise"][0])))
    best = None
    # One BLAS thread: on matrices of at most ARD_HYPERPARAMETER_ROWS rows threads cost more
    # than they save (4x the CPU time on a shared 2-core machine), and the fit's bits then do
    # not depend on the machine's thread count.
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        best = _best_start(starts, standard, centred)
    if best is None:
        raise ValueError("the kernel matrix is not positive definite at any start of the fit")
    fitted = best[1]
    length_scales = np.atleast_1d(fitted.length_scale) * units
    return (
        float(fitted.constant),
        tuple(float(v) for v in np.broadcast_to(length_scales, (n_params,))),
        float(fitted.noise) + DEFAULT_JITTER,
        prior_mean,
        trend,
    )


def _penalised_optimizer(obj_func, initial_theta, bounds):
    """scikit-learn's L-BFGS-B search of the log hyperparameters (a ``GaussianProcessRegressor``
    ``optimizer``) on the negative log marginal likelihood plus the penalty on length scales
    shorter than :data:`ARD_SHORT_LENGTH_SCALE` (θ is log constant, P log length scales, log
    noise): ``(θ, its penalised objective)``."""
    from scipy.optimize import minimize

    short = np.zeros(len(initial_theta), dtype=bool)
    short[1:-1] = True  # the length scales

    def penalised(theta):
        value, gradient = obj_func(theta, eval_gradient=True)
        below = np.where(short, np.minimum(theta - np.log(ARD_SHORT_LENGTH_SCALE), 0.0), 0.0)
        below /= ARD_SHORT_LENGTH_SCALE_SD
        return value + 0.5 * below @ below, gradient + below / ARD_SHORT_LENGTH_SCALE_SD

    result = minimize(penalised, initial_theta, method="L-BFGS-B", jac=True, bounds=bounds)
    return result.x, float(result.fun)


def _best_start(starts, standard: np.ndarray, centred: np.ndarray):
    """``(penalised log marginal likelihood, fitted kernel)`` of the best of the fits from
    ``starts`` (``(constant, (P,) length scales, noise)`` each; the penalty
    :func:`_penalised_optimizer`'s), None when none could be fitted."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor

    from .ard_kernel import ArdKernel

    best = None
    for constant, length_scale, noise in starts:
        bounds = (ARD_CONSTANT_BOUNDS, ARD_LENGTH_SCALE_BOUNDS, NOISE_BOUNDS)
        kernel = ArdKernel(constant, length_scale, noise, *bounds)
        with warnings.catch_warnings():
            # A length scale at its top bound is a parameter that does not matter: an optimum.
            warnings.simplefilter("ignore", ConvergenceWarning)
            try:
                regressor = GaussianProcessRegressor(
                    kernel=kernel, alpha=DEFAULT_JITTER, optimizer=_penalised_optimizer
                ).fit(standard, centred)
            except np.linalg.LinAlgError:
                continue
        # The optimizer's value: the penalised likelihood, the one the starts are ranked by.
        likelihood = regressor.log_marginal_likelihood_value_
        if best is None or likelihood > best[0]:
            best = (likelihood, regressor.kernel_)
    return best


def choose_inducing_points(params: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """``(min(count, N), P)`` inducing points: k-means++ seeding (scikit-learn's
    ``kmeans_plusplus``) over a seeded subsample of :data:`INDUCING_POOL_FACTOR` × ``count``
    of the ``(N, P)`` rows (metres), so that the points spread over where the data lies."""
    from sklearn.cluster import kmeans_plusplus

    params = np.asarray(params, dtype=float)
    pool_size = min(len(params), INDUCING_POOL_FACTOR * count)
    pool = params[np.sort(rng.choice(len(params), size=pool_size, replace=False))]
    count = min(count, len(np.unique(pool, axis=0)))
    seed = int(rng.integers(2**31 - 1))  # kmeans_plusplus takes a seed, not a Generator
    centres, _ = kmeans_plusplus(pool, count, random_state=seed)
    return centres


def fit_sparse_success_model(
    params: np.ndarray,
    success: np.ndarray,
    jitter: float = DEFAULT_JITTER,
    rng: np.random.Generator | None = None,
    progress: Callable[[int], None] | None = None,
    hyperparameters: tuple[float, float] | None = None,
    inducing_params: np.ndarray | None = None,
    scales: tuple[float, ...] | None = None,
    kernel: str = DEFAULT_KERNEL,
    frame: tuple[str, ...] | None = None,
) -> SparseSuccessModel:
    """The sparse F on ``(N, n_parameters)`` parameters (metres) and ``(N,)`` 0/1 outcomes.

    Parameters
    ----------
    jitter : float
        the paper's kernel: σ², the outcomes' noise variance (the ARD kernel fits its own).
    rng : numpy.random.Generator, optional
        every subsample: the hyperparameters', the inducing points' pool and k-means++ seed,
        and the kept successes (default: seeded with :data:`FIT_SEED`).
    progress : callable, optional
        called with a number of rows done (the hyperparameter subsample once fitted, then
        each block), :func:`fit_work` of N in all when the hyperparameters are fitted here.
    hyperparameters : tuple, optional
        to use instead of fitting them on a subsample of :data:`HYPERPARAMETER_ROWS` rows by
        the exact marginal likelihood: ``(constant, length_scale)`` for the paper's kernel,
        ``(constant, length_scales, noise_variance, prior_mean, trend)`` for the ARD kernel
        (as :func:`fit_ard_hyperparameters` returns them).
    inducing_params : ndarray, optional
        ``(M, n_parameters)`` inducing points instead of :data:`INDUCING_POINTS` chosen by
        :func:`choose_inducing_points` (in the parameters' units).
    scales, kernel, frame :
        as :func:`fit_success_model`'s (with a frame, ``params`` and ``inducing_params`` are
        F's inputs).
    """
    params = np.asarray(params, dtype=float)
    success = np.asarray(success, dtype=float)
    _check_training_set(params, success)
    _check_kernel(kernel)
    scales = _check_scales(scales, params.shape[1])
    frame = check_frame(frame, params.shape[1])
    # With scales the kernel sees params / scales; the inducing points (rounded once to the
    # parameters' units, and the fit made on exactly those) and successes stay in those units.
    scaled = _scaled(params, scales)
    rng = np.random.default_rng(FIT_SEED) if rng is None else rng
    report = progress if progress is not None else (lambda rows: None)
    n = len(params)
    prior_mean, trend = 0.0, None
    if hyperparameters is None:
        rows = np.sort(rng.choice(n, size=min(HYPERPARAMETER_ROWS, n), replace=False))
        if kernel == PAPER_KERNEL:
            constant, length_scale = _fit_hyperparameters(scaled[rows], success[rows], jitter)
        else:
            fitted = fit_ard_hyperparameters(
                scaled[rows], success[rows], rng, trend_rows=(scaled, success)
            )
            constant, length_scale, jitter, _, trend = fitted
            # The prior mean of every row, not only the subsample's: the DTC regression is
            # on all of them.
            prior_mean = float(np.mean(success))
        report(len(rows))
    elif kernel == PAPER_KERNEL:
        constant, length_scale = (float(v) for v in hyperparameters)
    else:
        constant, length_scale, jitter, prior_mean, trend = hyperparameters
        constant, jitter, prior_mean = float(constant), float(jitter), float(prior_mean)
        length_scale = tuple(float(v) for v in length_scale)
    if inducing_params is None:
        inducing_params = choose_inducing_points(scaled, INDUCING_POINTS, rng)
        if scales is not None:
            inducing_params = inducing_params * np.asarray(scales)
    inducing_params = np.asarray(inducing_params, dtype=float)
    kernel_inducing = _scaled(inducing_params, scales)
    inducing_jitter = INDUCING_JITTER * constant
    factor = _inducing_factor(kernel_inducing, constant, length_scale, inducing_jitter)
    gram, projected_targets = _accumulate(
        scaled,
        success - _prior(trend, prior_mean, scaled),
        kernel_inducing,
        constant,
        length_scale,
        factor,
        jitter,
        report,
    )
    successful = np.flatnonzero(success >= 0.5)
    kept = np.sort(rng.choice(successful, size=min(SUCCESS_SAMPLE, len(successful)), replace=False))
    return _sparse_model(
        constant,
        length_scale,
        float(jitter),
        inducing_jitter,
        inducing_params,
        factor,
        gram,
        projected_targets,
        n_experiences=n,
        n_successes=len(successful),
        successes=params[kept],
        scales=scales,
        kernel=kernel,
        prior_mean=prior_mean,
        frame=frame,
        trend=trend,
    )


def _accumulate(params, success, inducing, constant, length_scale, factor, jitter, report):
    """Σ over blocks of rows of V Vᵀ and V y, V = L⁻¹ K_mn (M × block): ``(M, M)``, ``(M,)``."""
    from scipy.linalg import solve_triangular
    from scipy.linalg.blas import dsyrk

    m = len(inducing)
    gram = np.zeros((m, m), order="F")
    projected_targets = np.zeros(m)
    for start in range(0, len(params), BLOCK_ROWS):
        stop = min(start + BLOCK_ROWS, len(params))
        # K_mn of the block, Fortran-ordered (the transpose of K_nm) for LAPACK and BLAS.
        cross = kernel_matrix(params[start:stop], inducing, constant, length_scale).T
        projected = solve_triangular(
            factor, cross, lower=True, overwrite_b=True, check_finite=False
        )
        # Lower triangle only, accumulated in place: gram += projected projectedᵀ.
        gram = dsyrk(1.0, projected.T, beta=1.0, c=gram, trans=1, lower=1, overwrite_c=1)
        projected_targets += projected @ success[start:stop]
        report(stop - start)
    gram = np.tril(gram) + np.tril(gram, -1).T
    return gram / jitter, projected_targets / jitter


def _sparse_model(
    constant,
    length_scale,
    jitter,
    inducing_jitter,
    inducing_params,
    factor,
    gram,
    projected_targets,
    n_experiences,
    n_successes,
    successes,
    scales=None,
    kernel=PAPER_KERNEL,
    prior_mean=0.0,
    frame=None,
    trend=None,
) -> SparseSuccessModel:
    """The model from B − I (``gram``, M × M) and L⁻¹ K_mn y / σ² (``projected_targets``)."""
    from scipy.linalg import cho_solve, cholesky, solve_triangular

    system = gram.copy()
    system[np.diag_indices_from(system)] += 1.0
    try:
        posterior_factor = cholesky(system, lower=True)
    except np.linalg.LinAlgError:
        raise ValueError("the sparse GP's posterior matrix is not positive definite") from None
    inner = cho_solve((posterior_factor, True), projected_targets)
    weights = solve_triangular(factor, inner, lower=True, trans="T")
    return SparseSuccessModel(
        constant=float(constant),
        length_scale=(
            tuple(float(v) for v in length_scale)
            if isinstance(length_scale, tuple)
            else float(length_scale)
        ),
        jitter=float(jitter),
        inducing_jitter=float(inducing_jitter),
        inducing_params=inducing_params,
        weights=weights,
        posterior_factor=posterior_factor,
        n_experiences=int(n_experiences),
        n_successes=int(n_successes),
        successes=np.asarray(successes, dtype=float),
        scales=scales,
        kernel=kernel,
        prior_mean=float(prior_mean),
        frame=frame,
        trend=trend,
    )


def add_experiences(
    model: SparseSuccessModel,
    params: np.ndarray,
    success: np.ndarray,
    rng: np.random.Generator | None = None,
) -> SparseSuccessModel:
    """The sparse F with ``(K, n_parameters)`` more experiences and their ``(K,)`` outcomes
    (with a :attr:`~SparseSuccessModel.frame`, ``params`` are F's inputs: :func:`to_inputs`).

    The hyperparameters and inducing points are kept; the result is the DTC regression on the
    old experiences and the new ones together (their contributions to B and to L⁻¹ K_mn y / σ²
    are sums over rows). New successes join the kept ones, the whole subsampled back to at most
    :data:`SUCCESS_SAMPLE` with ``rng`` (default: seeded with :data:`FIT_SEED`).
    """
    params = np.asarray(params, dtype=float).reshape(-1, model.inducing_params.shape[1])
    success = np.asarray(success, dtype=float).reshape(-1)
    if len(params) != len(success):
        raise ValueError("params must be (K, d) and success (K,)")
    rng = np.random.default_rng(FIT_SEED) if rng is None else rng
    factor, posterior = model.inducing_factor, model.posterior_factor
    # B − I and L⁻¹ K_mn y / σ² of the old experiences, from the stored factor and weights.
    gram = posterior @ posterior.T
    gram[np.diag_indices_from(gram)] -= 1.0
    projected_targets = posterior @ (posterior.T @ (factor.T @ model.weights))
    scaled = _scaled(params, model.scales)
    new_gram, new_targets = _accumulate(
        scaled,
        success - model.prior(scaled),
        model._kernel_inducing,
        model.constant,
        model.length_scale,
        factor,
        model.jitter,
        lambda rows: None,
    )
    successes = np.vstack([model.successes, params[success >= 0.5]])
    if len(successes) > SUCCESS_SAMPLE:
        successes = successes[np.sort(rng.choice(len(successes), SUCCESS_SAMPLE, replace=False))]
    return _sparse_model(
        model.constant,
        model.length_scale,
        model.jitter,
        model.inducing_jitter,
        model.inducing_params,
        factor,
        gram + new_gram,
        projected_targets + new_targets,
        n_experiences=model.n_experiences + len(params),
        n_successes=model.n_successes + int(np.sum(success >= 0.5)),
        successes=successes,
        scales=model.scales,
        kernel=model.kernel,
        prior_mean=model.prior_mean,
        frame=model.frame,
        trend=model.trend,
    )
