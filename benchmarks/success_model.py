"""F on held-out sessions: ranking, calibration, learn time, and what corrections and proposals
scored by F do when executed. The ARD kernel (the default) beside the paper's kernel and a GP
classifier.

    python benchmarks/success_model.py [--sizes 100 300 2000] [--seeds 1 2 3]
        [--world held-out|arm|detector|noisier] [--test-seed 901]

The world F is measured in is not the one its settings were chosen on: the default simulated
world (``core.world.WorldParams()``) was used while choosing the kernel, its bounds and the
sampling rule; this benchmark trains and tests in :data:`HELD_OUT_WORLD`, whose detector errs
more (centre, size, outliers), with training sessions of seeds 101, 102, ... and one test
session of :data:`TEST_ATTEMPTS` random-policy attempts of seed 901 (other handles, other
draws).

For each size N and seed: F of each kernel is fitted on N attempts; printed are its held-out
ROC AUC and Brier score (``sklearn.metrics``), its expected calibration error over 10 equal
bins of predicted success (the attempts' share in each bin times the gap between the bin's
mean prediction and its success rate), and the CPU seconds of the fit. ``gpc`` is scikit-learn's
GaussianProcessClassifier with the same per-parameter RBF (Laplace approximation), its
hyperparameters fitted on the same subsample as the ARD regression's: the comparison by which
F is a regression.

Then, with models learned by ``core.workflows.learn`` (the ``learn`` command's work, learned
preconditions) from the 300-attempt sessions: the session's failures corrected by both
methods (``correct``), each corrected grasp executed --executions times on its true handle,
and the mean predicted success ``correct`` reports set beside the share that succeeds; and
``sample``'s proposals for 200 fresh handles per seed, each executed --executions times on
its true handle. Targets: AUC ≥ 0.85 at 100, ≥ 0.88 at 300 and 2,000, never lower with more
data; ECE ≤ 0.06; predicted success within 0.10–0.15 of the executed share; proposals
succeeding ≥ 78%. The proposals' reference printed last: the best fixed rule on the detected
box, its offset chosen with the outcomes (not a strict bound: a rule could adapt its offset to
each box).
--world measures all of it in a world no setting was chosen on (:data:`WORLDS`).
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from execmodel.core import world
from execmodel.core.experiences import simulated_experiences
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.core.model import success_frame
from execmodel.core.relations import centres_of, half_sizes_of
from execmodel.core.settings import CorrectionParams
from execmodel.core.success_model import ARD_KERNEL, fit_success_model, to_inputs
from execmodel.core.verification import calibration_error
from execmodel.core.workflows import correct, learn, propose_grasps
from sklearn.metrics import brier_score_loss, roc_auc_score

#: The world of the measurements: the default world's detector, noisier.
HELD_OUT_WORLD = world.WorldParams(
    detection_centre_noise=(0.010, 0.005, 0.0035),
    detection_size_noise=0.06,
    detection_outlier_rate=0.04,
)
#: Worlds no setting of F was chosen on, for ``--world`` (with other seeds: ``--seeds``,
#: ``--test-seed``): "arm", another arm (positioning errors of 4, 3 and 2.5 mm, 3% slips) on
#: narrower, flatter handles, its detector between the default and the held-out one;
#: "detector", a precise arm (2, 2 and 1.5 mm, 1% slips) on wider, shallower handles, with a
#: detector that errs more in y and z and in size (8%) but has fewer outliers (2%); "noisier",
#: the held-out world's detector noisier still (12, 6 and 4 mm, 7%, 5% outliers).
WORLDS = {
    "held-out": HELD_OUT_WORLD,
    "arm": world.WorldParams(
        positioning_noise=(0.004, 0.003, 0.0025),
        slip_rate=0.03,
        detection_centre_noise=(0.009, 0.005, 0.003),
        detection_size_noise=0.06,
        detection_outlier_rate=0.03,
        handle_width_range=(0.06, 0.16),
        handle_height_range=(0.012, 0.028),
    ),
    "detector": world.WorldParams(
        positioning_noise=(0.002, 0.002, 0.0015),
        slip_rate=0.01,
        detection_centre_noise=(0.007, 0.006, 0.0035),
        detection_size_noise=0.08,
        detection_outlier_rate=0.02,
        handle_depth_range=(0.015, 0.035),
        handle_width_range=(0.10, 0.24),
    ),
    "noisier": world.WorldParams(
        detection_centre_noise=(0.012, 0.006, 0.004),
        detection_size_noise=0.07,
        detection_outlier_rate=0.05,
    ),
}
TEST_ATTEMPTS = 5000
TEST_SEED = 901
FRESH_HANDLES = 200
#: "ard": F as ``learn`` fits it (the handle grasp measured from the box: x from the front
#: face, y and z as fractions of the half size, ``core.model.SUCCESS_FRAMES``); "ard-centre":
#: the same kernel on the grasp relative to the box centre (F before frames); "paper": the
#: published kernel; "gpc": a GP classifier on F's inputs.
KERNELS = ("ard", "ard-centre", "paper", "gpc")
#: The classifier is measured up to this many attempts (its Laplace fit on 2,000 takes minutes).
GPC_LIMIT = 300


def session(
    n: int, seed: int, w: world.WorldParams, handles_seed: int | None = None
) -> world.Session:
    """``n`` random-policy attempts of ``seed`` in world ``w`` (``handles_seed``: the handles'
    own seed, other handles with the same draws)."""
    return world.simulate_session(n, seed, handles_seed, world=w)


def relative(s: world.Session) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(N, 3)`` commanded grasps relative to the detected box centre (metres), ``(N, 3)``
    the detected boxes' half sizes, ``(N,)`` 0/1."""
    boxes = s.handles.detected_boxes
    params = s.commanded - centres_of(boxes)
    return params, half_sizes_of(boxes), s.outcomes.success.astype(float)


def _arm_success(true_boxes: np.ndarray, commanded: np.ndarray, w: world.WorldParams):
    """``(N,)`` the probability that each commanded grasp holds on its true handle: the arm's
    normal error per axis against the world's bounds (``world.execute_grasps``), no slip."""
    from scipy.stats import norm

    sx, sy, sz = np.broadcast_to(np.asarray(w.positioning_noise, dtype=float), (3,))
    min_x, min_y, min_z, max_x, max_y, max_z = true_boxes.T
    x, y, z = commanded.T
    px = norm.cdf((min_x - w.palm_clearance - x) / sx) - norm.cdf((min_x - w.finger_reach - x) / sx)
    py = norm.cdf((max_y - w.finger_margin - y) / sy) - norm.cdf((min_y + w.finger_margin - y) / sy)
    centre, pad = (
        (min_z + max_z) / 2,
        w.finger_pad_tolerance + w.finger_pad_fraction * (max_z - min_z) / 2,
    )
    pz = norm.cdf((centre + pad - z) / sz) - norm.cdf((centre - pad - z) / sz)
    return np.clip(px, 0, None) * np.clip(py, 0, None) * np.clip(pz, 0, None) * (1 - w.slip_rate)


def bayes_success(s: world.Session, w: world.WorldParams, draws: int = 4000) -> np.ndarray:
    """``(N,)`` P(success | the detected box, the commanded grasp): the best any F can know.
    Monte Carlo over the true handles the detection may have come from (the world's uniform
    sizes weighted by the log-normal size error; the centre error, outliers included, drawn;
    the centre's prior is flat over its range), each scored by :func:`_arm_success`."""
    rng = np.random.default_rng(0)
    low = np.array([w.handle_depth_range[0], w.handle_width_range[0], w.handle_height_range[0]])
    high = np.array([w.handle_depth_range[1], w.handle_width_range[1], w.handle_height_range[1]])
    boxes = s.handles.detected_boxes
    centres, sizes = centres_of(boxes), boxes[:, 3:] - boxes[:, :3]
    noise = np.asarray(w.detection_centre_noise, dtype=float)
    out = np.empty(len(boxes))
    for i in range(len(boxes)):
        size = rng.uniform(low, high, size=(draws, 3))
        log_weight = (-0.5 * (np.log(sizes[i] / size) / w.detection_size_noise) ** 2).sum(axis=1)
        outlier = rng.random(draws) < w.detection_outlier_rate
        std = np.where(outlier[:, None], w.detection_outlier_noise, noise)
        centre = centres[i] - std * rng.standard_normal((draws, 3))
        weight = np.exp(log_weight - log_weight.max())
        true = np.hstack([centre - size / 2, centre + size / 2])
        p = _arm_success(true, np.repeat(s.commanded[i : i + 1], draws, axis=0), w)
        out[i] = weight @ p / weight.sum()
    return out


def ceiling(test: world.Session, w: world.WorldParams) -> list[str]:
    """The AUC of the world's own success probability on the test session: knowing the true
    handle (only the arm's noise and slips unknown), and knowing what F may know (the detection)."""
    outcome = test.outcomes.success
    oracle = roc_auc_score(outcome, _arm_success(test.handles.true_boxes, test.commanded, w))
    bayes_auc = roc_auc_score(outcome, bayes_success(test, w))
    line = (
        f"ceiling: AUC {bayes_auc:.3f} of P(success | detected box, grasp) (the best any F can "
        f"do), {oracle:.3f} of P(success | true handle, grasp) (the arm's noise alone unknown)"
    )
    print(line, flush=True)
    return [line]


def classifier(params: np.ndarray, success: np.ndarray, seed: int):
    """A GaussianProcessClassifier with a per-parameter RBF on standardised parameters,
    hyperparameters fitted on the ARD regression's subsample, then fixed for all rows."""
    from sklearn.gaussian_process import GaussianProcessClassifier
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    units = params.std(axis=0)
    rng = np.random.default_rng(seed)
    rows = rng.choice(len(params), size=min(1000, len(params)), replace=False)
    kernel = ConstantKernel(1.0, (1e-2, 1e2)) * RBF(np.ones(params.shape[1]), (0.03, 100.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fitted = GaussianProcessClassifier(kernel).fit(params[rows] / units, success[rows])
        model = GaussianProcessClassifier(fitted.kernel_, optimizer=None)
        model.fit(params / units, success)
    return lambda x: model.predict_proba(x / units)[:, 1]


def fit(kernel: str, params: np.ndarray, half: np.ndarray, success: np.ndarray, seed: int):
    """``predict(params, half_sizes)`` of F of ``kernel`` fitted on the attempts."""
    if kernel == "gpc":
        frame = success_frame(HANDLE_GRASP, ARD_KERNEL)
        predict = classifier(to_inputs(params, half, frame), success, seed)
        return lambda p, h: predict(to_inputs(p, h, frame))
    if kernel == "ard-centre":
        centre = fit_success_model(params, success, kernel=ARD_KERNEL)
        return lambda p, h: centre.predict(p)
    frame = success_frame(HANDLE_GRASP, kernel)
    f = fit_success_model(to_inputs(params, half, frame), success, kernel=kernel, frame=frame)
    return f.predict


def held_out_table(
    sizes: list[int], seeds: list[int], w: world.WorldParams, test_seed: int
) -> list[str]:
    test = session(TEST_ATTEMPTS, test_seed, w)
    test_params, test_half, test_success = relative(test)
    lines = [
        f"held-out session: {TEST_ATTEMPTS} attempts, {test_success.mean():.1%} succeed",
        *ceiling(test, w),
        "| attempts | F | AUC (mean; per seed) | Brier | ECE (10 bins) | learn CPU s |",
        "|---|---|---|---|---|---|",
    ]
    for n in sizes:
        for kernel in KERNELS:
            if kernel == "gpc" and n > GPC_LIMIT:
                continue
            rows = []
            for seed in seeds:
                params, half, success = relative(session(n, 100 + seed, w))
                started = time.process_time()
                predict = fit(kernel, params, half, success, seed)
                cpu = time.process_time() - started
                p = predict(test_params, test_half)
                rows.append(
                    (
                        roc_auc_score(test_success, p),
                        brier_score_loss(test_success, p),
                        calibration_error(p, test_success),
                        cpu,
                    )
                )
            r = np.array(rows)
            per_seed = ", ".join(f"{v:.3f}" for v in r[:, 0])
            lines.append(
                f"| {n} | {kernel} | {r[:, 0].mean():.3f} ({per_seed}) | {r[:, 1].mean():.3f} | "
                f"{r[:, 2].mean():.3f} (max {r[:, 2].max():.3f}) | {r[:, 3].mean():.1f} |"
            )
            print(lines[-1], flush=True)
    return lines


def experiences_of(s: world.Session):
    return simulated_experiences(
        s.handles.detected_boxes,
        s.commanded,
        s.outcomes.success,
        s.outcomes.failure_relations,
        start_ns=0,
        period_ns=30 * 10**9,
        prefix="sim",
    )


def executed_share(
    true_boxes, grasps, seed: list[int], executions: int, w: world.WorldParams, counted=None
) -> float:
    """The share of ``grasps`` that succeed on their ``true_boxes`` in world ``w``, each
    executed ``executions`` times with fresh arm noise (generator ``[*seed, k]`` for execution
    k); a grasp outside ``counted`` (``(N,)`` bool, default all) counts as a failure."""
    counted = np.ones(len(grasps), dtype=bool) if counted is None else counted
    return float(
        np.mean(
            [
                world.execute_grasps(
                    true_boxes, grasps, np.random.default_rng([*seed, k]), w
                ).success
                & counted
                for k in range(executions)
            ]
        )
    )


def fixed_rule_share(
    seeds: list[int], executions: int, w: world.WorldParams
) -> tuple[float, float]:
    """The proposals' reference: the executed share of the best fixed rule on the detected box
    (the palm at the box's centre in y and z, ``dx`` in front of its front face, ``dx`` the
    best of a 1.5 mm grid with the outcomes themselves, an optimistic choice) on the fresh
    handles of ``seeds``, and its ``dx``."""
    handles = {seed: session(FRESH_HANDLES, 100 + seed, w, 1000 + seed).handles for seed in seeds}
    best = (0.0, 0.0)
    for dx in np.arange(-0.036, 0.0005, 0.0015):
        shares = []
        for seed, fresh in handles.items():
            boxes = fresh.detected_boxes
            centres = centres_of(boxes)
            grasps = np.column_stack([boxes[:, 0] + dx, centres[:, 1], centres[:, 2]])
            shares.append(executed_share(fresh.true_boxes, grasps, [seed, 4], executions, w))
        best = max(best, (float(np.mean(shares)), float(dx)))
    return best


def downstream(n: int, seeds: list[int], executions: int, w: world.WorldParams) -> list[str]:
    """Corrections' predicted against executed success, and proposals' executed success."""
    lines = [
        f"models from {n} attempts (learned preconditions), {len(seeds)} seeds:",
        "| F | correct method | corrected | predicted success | executed success | gap |",
        "|---|---|---|---|---|---|",
    ]
    sampled = []
    for kernel in ("ard", "paper"):
        gaps = {}
        for seed in seeds:
            s = session(n, 100 + seed, w)
            rows = experiences_of(s)
            model = learn(rows, HANDLE_GRASP, kernel=kernel).model
            for method in ("centre", "paper"):
                done = correct(model, rows, CorrectionParams(method=method), seed=seed)
                c = done.corrections
                ok = c.ok
                ids = done.failures.failures.episode_id[ok]
                index = np.array([int(e.rsplit("-", 1)[1]) for e in ids], dtype=int)
                true = s.handles.true_boxes[index]
                grasps = c.corrected[ok] + centres_of(s.handles.detected_boxes[index])
                executed = executed_share(true, grasps, [seed, 7], executions, w)
                gaps.setdefault(method, []).append(
                    (ok.sum(), float(np.mean(c.predicted_success[ok])), executed)
                )
            fresh = session(FRESH_HANDLES, 100 + seed, w, 1000 + seed)  # only its handles used
            grasps, accepted = propose_grasps(
                model, fresh.handles.detected_boxes, np.random.default_rng([seed, 3])
            )
            # Each proposal executed --executions times on its true handle, as the corrections
            # are: 200 handles executed once leave a standard error of about 1.7 points.
            executed = executed_share(
                fresh.handles.true_boxes, np.nan_to_num(grasps), [seed, 4], executions, w, accepted
            )
            expected = _arm_success(fresh.handles.true_boxes, np.nan_to_num(grasps), w)
            sampled.append((kernel, float(executed), float(np.mean(expected * accepted))))
        for method, runs in gaps.items():
            r = np.array(runs)
            lines.append(
                f"| {kernel} | {method} | {r[:, 0].mean():.0f} | {r[:, 1].mean():.2f} | "
                f"{r[:, 2].mean():.2f} | {r[:, 1].mean() - r[:, 2].mean():+.2f} |"
            )
            print(lines[-1], flush=True)
    lines += [
        f"sample: proposals for {FRESH_HANDLES} fresh handles per seed, executed:",
        f"| F | proposals succeed, each executed {executions} times (mean; per seed) "
        "| true success probability |",
        "|---|---|---|",
    ]
    for kernel in ("ard", "paper"):
        mine = [v for k, v, _ in sampled if k == kernel]
        truth = [e for k, _, e in sampled if k == kernel]
        per_seed = ", ".join(f"{v:.1%}" for v in mine)
        lines.append(f"| {kernel} | {np.mean(mine):.1%} ({per_seed}) | {np.mean(truth):.1%} |")
        print(lines[-1], flush=True)
    share, dx = fixed_rule_share(seeds, executions, w)
    lines.append(
        f"the best fixed rule on the detected box (dx {dx * 1000:.1f} mm, chosen with the "
        f"outcomes) succeeds {share:.1%} on the same handles"
    )
    print(lines[-1], flush=True)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 2000])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--executions", type=int, default=10)
    parser.add_argument("--skip-table", action="store_true", help="only the downstream part")
    parser.add_argument("--skip-downstream", action="store_true", help="only the table")
    parser.add_argument("--world", choices=sorted(WORLDS), default="held-out")
    parser.add_argument("--test-seed", type=int, default=TEST_SEED)
    args = parser.parse_args()
    w = WORLDS[args.world]  # every session and execution below is in --world
    lines = [] if args.skip_table else held_out_table(args.sizes, args.seeds, w, args.test_seed)
    if not args.skip_downstream:
        lines += downstream(300, args.seeds, args.executions, w)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
