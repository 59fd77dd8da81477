"""The success model F: Gaussian-process regression on 0/1 outcomes over the action parameters."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

# scikit-learn is imported where a GP is built, not at module import: it costs about half a
# second, and commands that never evaluate F (diagnose) should not pay for it.

#: Kernel of the published implementation: constant × RBF, with these initial values and bounds.
INITIAL_CONSTANT, CONSTANT_BOUNDS = 1.0, (0.1, 100.0)
INITIAL_LENGTH_SCALE, LENGTH_SCALE_BOUNDS = 1.0, (1e-2, 1e2)

#: Added to the kernel diagonal. Larger than scikit-learn's 1e-10 so that repeated parameters with
#: different outcomes (common in robot logs) keep the kernel matrix positive definite.
DEFAULT_JITTER = 1e-6


@dataclass(frozen=True)
class SuccessModel:
    """A fitted GP success model, fully described by its hyperparameters and training set.

    Attributes
    ----------
    constant : float
        kernel amplitude (constant kernel value), dimensionless.
    length_scale : float
        RBF length scale, metres.
    jitter : float
        value added to the kernel diagonal (scikit-learn's ``alpha``).
    train_params : ndarray
        ``(N, n_parameters)`` training inputs, metres (relative to the box centre).
    train_success : ndarray
        ``(N,)`` training labels in {0, 1}.
    """

    constant: float
    length_scale: float
    jitter: float
    train_params: np.ndarray = field(repr=False)
    train_success: np.ndarray = field(repr=False)

    @cached_property
    def _regressor(self):  # sklearn.gaussian_process.GaussianProcessRegressor
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import RBF, ConstantKernel

        # Hyperparameters fixed and no optimizer: refitting on the stored training set reproduces
        # the fitted model exactly, so a saved model reloads to identical predictions.
        kernel = ConstantKernel(self.constant, "fixed") * RBF(self.length_scale, "fixed")
        regressor = GaussianProcessRegressor(kernel=kernel, alpha=self.jitter, optimizer=None)
        try:
            return regressor.fit(self.train_params, self.train_success)
        except np.linalg.LinAlgError:
            raise ValueError(
                "the kernel matrix of the training set is not positive definite (jitter "
                f"{self.jitter:g} is too small for its repeated or near-equal rows)"
            ) from None

    def at_bounds(self) -> list[str]:
        """The fitted hyperparameters that sit at a bound of their search range (a sign that
        the data cannot fix them: too few successes, or outcomes that change abruptly)."""
        out = []
        for name, value, (low, high) in (
            ("constant", self.constant, CONSTANT_BOUNDS),
            ("length scale", self.length_scale, LENGTH_SCALE_BOUNDS),
        ):
            if np.isclose(value, low, rtol=1e-3) or np.isclose(value, high, rtol=1e-3):
                bound = low if np.isclose(value, low, rtol=1e-3) else high
                out.append(f"{name} {value:.3g} at its bound {bound:g}")
        return out

    def check(self) -> None:
        """Raise ValueError now if the stored training set does not give a usable GP."""
        self._regressor  # noqa: B018 - fitting is the check

    def predict(self, params: np.ndarray) -> np.ndarray:
        """Predicted success F(x) in [0, 1] for ``(M, n_parameters)`` parameters: ``(M,)``."""
        params = np.atleast_2d(np.asarray(params, dtype=float))
        if params.shape[0] == 0:
            return np.zeros(0)
        return np.clip(self._regressor.predict(params), 0.0, 1.0)

    def predict_std(self, params: np.ndarray) -> np.ndarray:
        """Predictive standard deviation of F at ``(M, n_parameters)`` parameters: ``(M,)``."""
        params = np.atleast_2d(np.asarray(params, dtype=float))
        if params.shape[0] == 0:
            return np.zeros(0)
        _, std = self._regressor.predict(params, return_std=True)
        return std


def fit_success_model(
    params: np.ndarray, success: np.ndarray, jitter: float = DEFAULT_JITTER
) -> SuccessModel:
    """Fit F on ``(N, n_parameters)`` parameters and ``(N,)`` 0/1 outcomes.

    The hyperparameters are fitted by scikit-learn's deterministic L-BFGS-B maximisation of the
    marginal likelihood from the published initial values (no random restarts).
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    params = np.asarray(params, dtype=float)
    success = np.asarray(success, dtype=float)
    if params.ndim != 2 or params.shape[0] != success.shape[0]:
        raise ValueError("params must be (N, d) and success (N,)")
    if params.shape[0] < 2:
        raise ValueError("a success model needs at least two experiences")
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
    return SuccessModel(
        constant=float(fitted.k1.constant_value),
        length_scale=float(fitted.k2.length_scale),
        jitter=float(jitter),
        train_params=params.copy(),
        train_success=success.copy(),
    )
