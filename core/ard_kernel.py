"""The ARD kernel of F's hyperparameter search, as one scikit-learn kernel.

``ArdKernel(constant, length_scale, noise)`` is scikit-learn's
``ConstantKernel(constant) * RBF(length_scale) + WhiteKernel(noise)``: the same hyperparameters
in the same order (θ = log constant, P log length scales, log noise), the same bounds, and the
same numbers (bit for bit) in k(X, X) and in its gradient in θ. It exists for speed: the
marginal likelihood's optimiser evaluates the kernel and its ``(N, N, P + 2)`` gradient 40-90
times per start on the same rows, and the composed kernel recomputes the rows' squared
differences per parameter at every evaluation and copies the gradient twice (``Product`` and
``Sum`` stack their parts). This one keeps the squared differences of the last rows it saw and
writes the gradient once, one parameter after another, and hands it over as an ``(N, N, P +
2)`` view; scikit-learn's ``GaussianProcessRegressor`` sums it into the likelihood's gradient
faster that way too, in another order (θ then differs from the composed kernel's in the
eleventh digit or beyond). A fit of 100 to 600 rows takes 0.3-0.5 of the composed kernel's CPU
time (``python benchmarks/ard_kernel.py``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist, pdist, squareform
from sklearn.gaussian_process.kernels import Hyperparameter, Kernel, StationaryKernelMixin


class ArdKernel(StationaryKernelMixin, Kernel):
    """constant × RBF with a length scale per parameter + white noise of variance ``noise``.

    ``constant`` and ``noise`` are variances (squared outcome units), ``length_scale`` is
    ``(P,)`` in the units of the points; each ``*_bounds`` is a ``(low, high)`` pair.
    """

    def __init__(
        self,
        constant: float = 1.0,
        length_scale: np.ndarray | float = 1.0,
        noise: float = 1.0,
        constant_bounds: tuple[float, float] = (1e-5, 1e5),
        length_scale_bounds: tuple[float, float] = (1e-5, 1e5),
        noise_bounds: tuple[float, float] = (1e-5, 1e5),
    ) -> None:
        self.constant = constant
        self.length_scale = length_scale
        self.noise = noise
        self.constant_bounds = constant_bounds
        self.length_scale_bounds = length_scale_bounds
        self.noise_bounds = noise_bounds

    # Hyperparameters are listed in the order of their attribute names (scikit-learn sorts
    # them): constant, length_scale, noise, the order of ConstantKernel * RBF + WhiteKernel.
    @property
    def hyperparameter_constant(self) -> Hyperparameter:
        return Hyperparameter("constant", "numeric", self.constant_bounds)

    @property
    def hyperparameter_length_scale(self) -> Hyperparameter:
        return Hyperparameter(
            "length_scale", "numeric", self.length_scale_bounds, np.size(self.length_scale)
        )

    @property
    def hyperparameter_noise(self) -> Hyperparameter:
        return Hyperparameter("noise", "numeric", self.noise_bounds)

    def _squared_differences(self, points: np.ndarray) -> np.ndarray:
        """``(P, N, N)`` (x_i - x_j)² per parameter, kept while the same array comes back (the
        optimiser passes its training rows at every evaluation)."""
        kept = getattr(self, "_kept", None)
        if kept is None or kept[0] is not points:
            columns = points.T[:, :, np.newaxis]
            kept = self._kept = (points, (columns - columns.transpose(0, 2, 1)) ** 2)
        return kept[1]

    def __call__(self, X, Y=None, eval_gradient=False):
        """k(X, Y) ``(N, M)`` (``Y`` None: k(X, X) with the noise on its diagonal), and with
        ``eval_gradient`` its ``(N, N, P + 2)`` gradient in θ; the operations (and so the bits)
        of scikit-learn's composed kernel."""
        points = np.atleast_2d(X)
        # As RBF's: one length scale (P = 1, or a scalar) is its isotropic formula.
        length_scale = np.squeeze(np.asarray(self.length_scale, dtype=float))
        if Y is not None:
            if eval_gradient:
                raise ValueError("the gradient is of k(X, X) only")
            other = np.atleast_2d(Y)
            distances = cdist(points / length_scale, other / length_scale, "sqeuclidean")
            return np.full(distances.shape, self.constant) * np.exp(-0.5 * distances)
        distances = pdist(points / length_scale, metric="sqeuclidean")
        rbf = squareform(np.exp(-0.5 * distances))
        np.fill_diagonal(rbf, 1)
        count = len(points)
        scaled = np.full((count, count), self.constant) * rbf
        white = self.noise * np.eye(count)
        if not eval_gradient:
            return scaled + white
        n_scales = np.size(self.length_scale)
        # Written one parameter after another (contiguous), handed over as (N, N, P + 2).
        gradient = np.empty((n_scales + 2, count, count))
        gradient[0] = scaled
        by_scale = gradient[1 : 1 + n_scales]
        if length_scale.ndim == 0:
            by_scale[0] = rbf * squareform(distances)
        else:
            squares = self._squared_differences(points)
            np.divide(squares, (length_scale**2)[:, np.newaxis, np.newaxis], out=by_scale)
            by_scale *= rbf
        by_scale *= self.constant
        gradient[-1] = white
        return scaled + white, gradient.transpose(1, 2, 0)

    def diag(self, X) -> np.ndarray:
        """``(N,)`` k(x, x) = constant + noise."""
        return np.full(len(X), self.constant) + np.full(len(X), self.noise)
