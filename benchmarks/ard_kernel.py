"""CPU time of F's hyperparameter search with its kernel, ``core.ard_kernel.ArdKernel``, beside
scikit-learn's composed ``ConstantKernel * RBF + WhiteKernel`` it stands for.

    python benchmarks/ard_kernel.py [--sizes 100 300 600] [--seeds 1 2 3]

Each fit is the ARD search as ``learn`` runs it (``GaussianProcessRegressor`` with F's
penalised L-BFGS-B optimiser, the first start: constant 0.1, length scales 1, noise 0.1; one
BLAS thread) on F's inputs of a simulated session of N attempts (the handle grasp measured
from the detected box), standardised per column, outcomes less their mean. Printed per size:
the CPU seconds of both kernels (the mean over the seeds), their ratio, and the largest
difference of the fitted log hyperparameters θ (the two sum the likelihood's gradient in
different orders).
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from execmodel.core import world
from execmodel.core.ard_kernel import ArdKernel
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.core.model import success_frame
from execmodel.core.relations import centres_of, half_sizes_of
from execmodel.core.success_model import (
    ARD_CONSTANT_BOUNDS,
    ARD_KERNEL,
    ARD_LENGTH_SCALE_BOUNDS,
    DEFAULT_JITTER,
    NOISE_BOUNDS,
    _penalised_optimizer,
    to_inputs,
)
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from threadpoolctl import threadpool_limits


def inputs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(n, 3)`` F's standardised inputs and ``(n,)`` centred outcomes of a session."""
    s = world.simulate_session(n, seed)
    boxes = s.handles.detected_boxes
    frame = success_frame(HANDLE_GRASP, ARD_KERNEL)
    points = to_inputs(s.commanded - centres_of(boxes), half_sizes_of(boxes), frame)
    success = s.outcomes.success.astype(float)
    return points / points.std(axis=0), success - success.mean()


def kernels(n_params: int):
    """The two kernels at the search's first start."""
    bounds = (ARD_CONSTANT_BOUNDS, ARD_LENGTH_SCALE_BOUNDS, NOISE_BOUNDS)
    ones = np.ones(n_params)
    return {
        "composed": ConstantKernel(0.1, bounds[0]) * RBF(ones, bounds[1])
        + WhiteKernel(0.1, bounds[2]),
        "ArdKernel": ArdKernel(0.1, ones, 0.1, *bounds),
    }


def fitted_theta(kernel, points: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, float]:
    """θ after the search, and the CPU seconds it took."""
    started = time.process_time()
    regressor = GaussianProcessRegressor(
        kernel=kernel, alpha=DEFAULT_JITTER, optimizer=_penalised_optimizer
    ).fit(points, targets)
    return regressor.kernel_.theta, time.process_time() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 600])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    args = parser.parse_args()
    print("| attempts | composed kernel CPU s | ArdKernel CPU s | ratio | max abs Δθ |")
    print("|---|---|---|---|---|")
    warnings.simplefilter("ignore", ConvergenceWarning)  # length scales at their top: optima
    with threadpool_limits(limits=1, user_api="blas"):
        for n in args.sizes:
            seconds = {"composed": [], "ArdKernel": []}
            gap = 0.0
            for seed in args.seeds:
                points, targets = inputs(n, 100 + seed)
                thetas = {}
                for name, kernel in kernels(points.shape[1]).items():
                    thetas[name], cpu = fitted_theta(kernel, points, targets)
                    seconds[name].append(cpu)
                gap = max(gap, float(np.max(np.abs(thetas["composed"] - thetas["ArdKernel"]))))
            composed, ours = np.mean(seconds["composed"]), np.mean(seconds["ArdKernel"])
            print(f"| {n} | {composed:.3f} | {ours:.3f} | {ours / composed:.2f} | {gap:.1e} |")


if __name__ == "__main__":
    main()
