"""The success model F: Gaussian-process regression on 0/1 outcomes over the action parameters.

Up to :data:`EXACT_LIMIT` experiences F is the exact GP. Above it, F is a sparse GP with the same
kernel (constant × isotropic RBF, jitter as the noise variance): the hyperparameters are fitted by
the exact marginal likelihood on a seeded subsample of :data:`HYPERPARAMETER_ROWS` experiences,
then every experience enters a DTC (deterministic training conditional, also called projected
process) regression on :data:`INDUCING_POINTS` inducing points chosen by k-means++, streamed over
the rows in blocks of :data:`BLOCK_ROWS`.

Parameters of different units (metres, radians, seconds) are measured by F in their own
scales: a model with ``scales`` (one per parameter, the Σ anchors) evaluates its kernel on
``params / scales``, so that one isotropic length scale is meaningful; its training rows,
inducing points and successes stay in the parameters' units. ``scales`` None (every library
whose parameters are all positions) is the kernel on the parameters themselves.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

# scikit-learn and scipy.linalg are imported where a GP is built or evaluated, not at module
# import: they cost about half a second, and commands that never evaluate F (diagnose) should
# not pay for them.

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


def _at_bounds(constant: float, length_scale: float) -> list[str]:
    """The hyperparameters that sit at a bound of their search range, in words."""
    out = []
    for name, value, (low, high) in (
        ("constant", constant, CONSTANT_BOUNDS),
        ("length scale", length_scale, LENGTH_SCALE_BOUNDS),
    ):
        if np.isclose(value, low, rtol=1e-3) or np.isclose(value, high, rtol=1e-3):
            bound = low if np.isclose(value, low, rtol=1e-3) else high
            out.append(f"{name} {value:.3g} at its bound {bound:g}")
    return out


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
        kernel amplitude (constant kernel value), dimensionless.
    length_scale : float
        RBF length scale, metres (in units of ``scales`` when there are scales).
    jitter : float
        value added to the kernel diagonal (scikit-learn's ``alpha``).
    train_params : ndarray
        ``(N, n_parameters)`` training inputs, metres (relative to the box centre).
    train_success : ndarray
        ``(N,)`` training labels in {0, 1}.
    scales : tuple[float, ...] or None
        ``(n_parameters,)`` what each parameter is divided by before the kernel (the Σ
        anchors of a library with angles or scalars); None: 1 for every parameter.
    """

    constant: float
    length_scale: float
    jitter: float
    train_params: np.ndarray = field(repr=False)
    train_success: np.ndarray = field(repr=False)
    scales: tuple[float, ...] | None = None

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
        kernel = ConstantKernel(self.constant, "fixed") * RBF(self.length_scale, "fixed")
        regressor = GaussianProcessRegressor(kernel=kernel, alpha=self.jitter, optimizer=None)
        try:
            return regressor.fit(self._kernel_params, self.train_success)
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
        """``(S, n_parameters)`` the successful training inputs, metres."""
        return self.train_params[self.train_success >= 0.5]

    def at_bounds(self) -> list[str]:
        """The fitted hyperparameters that sit at a bound of their search range (a sign that
        the data cannot fix them: too few successes, or outcomes that change abruptly)."""
        return _at_bounds(self.constant, self.length_scale)

    def check(self) -> None:
        """Raise ValueError now if the stored training set does not give a usable GP."""
        self._regressor  # noqa: B018 - fitting is the check

    def predict(self, params: np.ndarray) -> np.ndarray:
        """Predicted success F(x) in [0, 1] for ``(K, n_parameters)`` parameters: ``(K,)``.

        The GP's mean k(x, X) α (α = (K + jitter I)⁻¹ y, scikit-learn's ``alpha_``), each
        point's value independent of the others in the call (:func:`pointwise_mean`).
        """
        params = _as_points(params)
        if params.shape[0] == 0:
            return np.zeros(0)
        regressor = self._regressor
        mean = pointwise_mean(
            _scaled(params, self.scales),
            self._kernel_params,
            regressor.alpha_,
            self.constant,
            self.length_scale,
        )
        return np.clip(mean, 0.0, 1.0)

    def predict_std(self, params: np.ndarray) -> np.ndarray:
        """Predictive standard deviation of F at ``(K, n_parameters)`` parameters: ``(K,)``."""
        params = _as_points(params)
        if params.shape[0] == 0:
            return np.zeros(0)
        _, std = self._regressor.predict(_scaled(params, self.scales), return_std=True)
        return std


#: Rows of a pointwise prediction evaluated together (bounds its (rows × M) kernel block).
POINTWISE_ROWS = 1024


def pointwise_mean(
    points: np.ndarray,
    centres: np.ndarray,
    weights: np.ndarray,
    constant: float,
    length_scale: float,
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


def kernel_matrix(a: np.ndarray, b: np.ndarray, constant: float, length_scale: float) -> np.ndarray:
    """The kernel constant × RBF between ``(K, P)`` and ``(L, P)`` points (metres): ``(K, L)``.

    Computed as scikit-learn's ``ConstantKernel * RBF`` computes it (squared distances of the
    points divided by the length scale, by ``scipy.spatial.distance.cdist``), without importing
    scikit-learn, which costs most of a second: reading a sparse model needs this kernel.
    """
    from scipy.spatial.distance import cdist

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
    the predictive mean at x is k(x, Z) w and the predictive variance
    c − ‖L⁻¹ k(Z, x)‖² + ‖L_B⁻¹ L⁻¹ k(Z, x)‖², c the constant.

    Attributes
    ----------
    constant : float
        kernel amplitude (constant kernel value), dimensionless.
    length_scale : float
        RBF length scale, metres.
    jitter : float
        σ², the noise variance of the outcomes (the exact GP's jitter).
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
    """

    constant: float
    length_scale: float
    jitter: float
    inducing_jitter: float
    inducing_params: np.ndarray = field(repr=False)
    weights: np.ndarray = field(repr=False)
    posterior_factor: np.ndarray = field(repr=False)
    n_experiences: int
    n_successes: int
    successes: np.ndarray = field(repr=False)
    scales: tuple[float, ...] | None = None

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
        return _at_bounds(self.constant, self.length_scale)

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

    def predict(self, params: np.ndarray) -> np.ndarray:
        """Predicted success F(x) in [0, 1] for ``(K, n_parameters)`` parameters: ``(K,)``;
        each point's value independent of the others in the call (:func:`pointwise_mean`)."""
        params = _as_points(params)
        mean = pointwise_mean(
            _scaled(params, self.scales),
            self._kernel_inducing,
            self.weights,
            self.constant,
            self.length_scale,
        )
        return np.clip(mean, 0.0, 1.0)

    def predict_std(self, params: np.ndarray) -> np.ndarray:
        """Predictive standard deviation of F at ``(K, n_parameters)`` parameters: ``(K,)``."""
        variance = self._variance(_as_points(params))
        return np.sqrt(np.maximum(variance, 0.0))


#: F: the exact GP or, above :data:`EXACT_LIMIT` experiences, the sparse one.
AnySuccessModel = SuccessModel | SparseSuccessModel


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
) -> AnySuccessModel:
    """Fit F on ``(N, n_parameters)`` parameters (metres) and ``(N,)`` 0/1 outcomes.

    Up to :data:`EXACT_LIMIT` experiences, the exact GP: the hyperparameters are fitted by
    scikit-learn's deterministic L-BFGS-B maximisation of the marginal likelihood from the
    published initial values (no random restarts). Above it, :func:`fit_sparse_success_model`.

    Parameters
    ----------
    jitter : float
        σ², added to the kernel diagonal.
    rng : numpy.random.Generator, optional
        the sparse fit's subsamples (default: seeded with :data:`FIT_SEED`); the exact fit
        draws nothing.
    progress : callable, optional
        called with a number of rows done, :func:`fit_work` of N in all.
    scales : tuple of float, optional
        ``(n_parameters,)`` each parameter's scale (the Σ anchors): the kernel measures
        ``params / scales``; None (position-only libraries): the parameters themselves.
    """
    params = np.asarray(params, dtype=float)
    success = np.asarray(success, dtype=float)
    _check_training_set(params, success)
    scales = _check_scales(scales, params.shape[1])
    if params.shape[0] > EXACT_LIMIT:
        return fit_sparse_success_model(params, success, jitter, rng, progress, scales=scales)
    constant, length_scale = _fit_hyperparameters(_scaled(params, scales), success, jitter)
    if progress is not None:
        progress(len(params))
    return SuccessModel(
        constant=constant,
        length_scale=length_scale,
        jitter=float(jitter),
        train_params=params.copy(),
        train_success=success.copy(),
        scales=scales,
    )


def fit_work(n_rows: int) -> int:
    """The rows a fit of F on ``n_rows`` experiences reports to its ``progress`` in all: the
    hyperparameter subsample and then every row for a sparse model, the rows for an exact one."""
    return n_rows + (min(HYPERPARAMETER_ROWS, n_rows) if n_rows > EXACT_LIMIT else 0)


def _fit_hyperparameters(params: np.ndarray, success: np.ndarray, jitter: float):
    """``(constant, length_scale)`` of the exact GP's marginal-likelihood fit."""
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
) -> SparseSuccessModel:
    """The sparse F on ``(N, n_parameters)`` parameters (metres) and ``(N,)`` 0/1 outcomes.

    Parameters
    ----------
    jitter : float
        σ², the outcomes' noise variance.
    rng : numpy.random.Generator, optional
        every subsample: the hyperparameters', the inducing points' pool and k-means++ seed,
        and the kept successes (default: seeded with :data:`FIT_SEED`).
    progress : callable, optional
        called with a number of rows done (the hyperparameter subsample once fitted, then
        each block), :func:`fit_work` of N in all when the hyperparameters are fitted here.
    hyperparameters : tuple of float, optional
        ``(constant, length_scale)`` to use instead of fitting them on a subsample of
        :data:`HYPERPARAMETER_ROWS` rows by the exact marginal likelihood.
    inducing_params : ndarray, optional
        ``(M, n_parameters)`` inducing points instead of :data:`INDUCING_POINTS` chosen by
        :func:`choose_inducing_points` (in the parameters' units).
    scales : tuple of float, optional
        as :func:`fit_success_model`'s.
    """
    params = np.asarray(params, dtype=float)
    success = np.asarray(success, dtype=float)
    _check_training_set(params, success)
    scales = _check_scales(scales, params.shape[1])
    # With scales the kernel sees params / scales; the inducing points (rounded once to the
    # parameters' units, and the fit made on exactly those) and successes stay in those units.
    scaled = _scaled(params, scales)
    rng = np.random.default_rng(FIT_SEED) if rng is None else rng
    report = progress if progress is not None else (lambda rows: None)
    n = len(params)
    if hyperparameters is None:
        rows = np.sort(rng.choice(n, size=min(HYPERPARAMETER_ROWS, n), replace=False))
        constant, length_scale = _fit_hyperparameters(scaled[rows], success[rows], jitter)
        report(len(rows))
    else:
        constant, length_scale = (float(v) for v in hyperparameters)
    if inducing_params is None:
        inducing_params = choose_inducing_points(scaled, INDUCING_POINTS, rng)
        if scales is not None:
            inducing_params = inducing_params * np.asarray(scales)
    inducing_params = np.asarray(inducing_params, dtype=float)
    kernel_inducing = _scaled(inducing_params, scales)
    inducing_jitter = INDUCING_JITTER * constant
    factor = _inducing_factor(kernel_inducing, constant, length_scale, inducing_jitter)
    gram, projected_targets = _accumulate(
        scaled, success, kernel_inducing, constant, length_scale, factor, jitter, report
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
        length_scale=float(length_scale),
        jitter=float(jitter),
        inducing_jitter=float(inducing_jitter),
        inducing_params=inducing_params,
        weights=weights,
        posterior_factor=posterior_factor,
        n_experiences=int(n_experiences),
        n_successes=int(n_successes),
        successes=np.asarray(successes, dtype=float),
        scales=scales,
    )


def add_experiences(
    model: SparseSuccessModel,
    params: np.ndarray,
    success: np.ndarray,
    rng: np.random.Generator | None = None,
) -> SparseSuccessModel:
    """The sparse F with ``(K, n_parameters)`` more experiences and their ``(K,)`` outcomes.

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
    new_gram, new_targets = _accumulate(
        _scaled(params, model.scales),
        success,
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
    )
