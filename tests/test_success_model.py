"""F with the ARD kernel (a length scale per parameter and a noise term): what it learns, its
calibration, its model file, its sparse form, and the proposals ranked by it.

Small synthetic data sets (a few hundred rows), so that every fit takes well under a second;
`benchmarks/success_model.py` measures F on the simulated world."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cli_runner import run
from execmodel.core import success_model as sm
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.core.model import data_warnings, learn_model, retrain_model
from execmodel.core.sampling import sample_parameters
from execmodel.core.success_model import (
    ARD_KERNEL,
    PAPER_KERNEL,
    SparseSuccessModel,
    SuccessModel,
    add_experiences,
    fit_ard_hyperparameters,
    fit_sparse_success_model,
    fit_success_model,
)
from execmodel.formats.errors import InputError
from execmodel.formats.model_file import read_model, write_model

HALF = np.array([0.015, 0.07, 0.0115])


def true_success(params: np.ndarray) -> np.ndarray:
    """P(success) of a grasp: a smooth band in x and z, independent of y."""
    x, z = params[:, 0], params[:, 2]
    return 0.9 * np.exp(-0.5 * ((x + 0.04) / 0.015) ** 2) * np.exp(-0.5 * (z / 0.006) ** 2)


def experiences(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(n, 3)`` grasps around a handle (metres) and their 0/1 outcomes drawn from
    :func:`true_success`."""
    rng = np.random.default_rng(seed)
    params = np.column_stack(
        [rng.uniform(-0.1, 0.0, n), rng.uniform(-0.07, 0.07, n), rng.uniform(-0.012, 0.012, n)]
    )
    return params, (rng.random(n) < true_success(params)).astype(float)


@pytest.fixture(scope="module")
def fitted() -> SuccessModel:
    params, success = experiences(250, 0)
    model = fit_success_model(params, success, rng=np.random.default_rng(1))
    assert isinstance(model, SuccessModel)
    return model


def test_the_ard_fit_finds_which_parameters_matter(fitted) -> None:
    assert fitted.kernel == ARD_KERNEL and fitted.trend is not None
    # y does not change the outcome: F (trend and GP together) is nearly flat along y through
    # the bands' centre, and rises and falls across the bands in x (15 mm) and z (6 mm).
    line = np.linspace(-1, 1, 41)
    centre = np.array([-0.04, 0.0, 0.0])
    along = {}
    for axis, half_range in ((0, 0.05), (1, 0.06), (2, 0.012)):
        points = np.tile(centre, (len(line), 1))
        points[:, axis] += half_range * line
        along[axis] = fitted.predict(points)
    spread = {axis: values.max() - values.min() for axis, values in along.items()}
    assert spread[1] < 0.15 and spread[0] > 0.4 and spread[2] > 0.3, spread
    for axis in (0, 2):  # the peak is at the band's centre, within a fifth of its range
        assert abs(line[np.argmax(along[axis])]) < 0.2, (axis, along[axis])
    # The outcomes are Bernoulli draws: the fitted noise variance is far from 0.
    assert 0.05 < fitted.jitter < 0.25
    assert fitted.prior_mean == pytest.approx(fitted.train_success.mean())
    assert fitted.at_bounds() == []


def test_ard_predictions_are_calibrated_probabilities(fitted) -> None:
    points, _ = experiences(4000, 9)
    predicted, truth = fitted.predict(points), true_success(points)
    assert np.all((predicted >= 0) & (predicted <= 1))
    # Within 0.1 of the true probability on average; the paper's kernel, which interpolates its
    # 0/1 labels, is further off on the same data.
    assert np.mean(np.abs(predicted - truth)) < 0.1
    paper = fit_success_model(fitted.train_params, fitted.train_success, kernel=PAPER_KERNEL)
    assert np.mean(np.abs(paper.predict(points) - truth)) > np.mean(np.abs(predicted - truth))


def test_the_ard_fit_is_seeded() -> None:
    params, success = experiences(80, 3)
    first, second, other = (
        fit_ard_hyperparameters(params, success, np.random.default_rng(seed)) for seed in (1, 1, 2)
    )
    assert first == second
    assert other[3] == first[3]  # the prior mean draws nothing; the extra start differs
    assert (
        fit_success_model(params, success).length_scale
        == fit_success_model(params, success).length_scale
    )


def test_the_trend_is_scikit_learns_spline_logistic_regression(fitted) -> None:
    """F's prior mean evaluates the splines it stores as scikit-learn's pipeline does, inside
    the training range and beyond it (held at the ends there)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import SplineTransformer

    params, success = fitted.train_params, fitted.train_success
    knots = np.linspace(params.min(axis=0), params.max(axis=0), sm.TREND_KNOTS)
    pipeline = make_pipeline(
        SplineTransformer(knots=knots, degree=sm.TREND_DEGREE, extrapolation="constant"),
        LogisticRegression(C=sm.TREND_PENALTY, max_iter=1000),
    ).fit(params, success > 0.5)
    points, _ = experiences(500, 11)
    points = points * 1.5  # a third of them outside the training range
    expected = pipeline.predict_proba(points)[:, 1]
    np.testing.assert_allclose(fitted.trend(points), expected, atol=1e-9)
    assert sm.fit_trend(params, np.zeros(len(params))) is None  # no success: no trend


@pytest.mark.parametrize("n_params", [1, 3])
def test_the_ard_kernel_has_the_bits_of_scikit_learns_composed_kernel(n_params) -> None:
    """ArdKernel is ConstantKernel * RBF + WhiteKernel: the same θ, bounds, k(X, X), gradient,
    k(X, Y) and diagonal bit for bit (one length scale is RBF's isotropic case), and a fit
    with it ends at the same θ and likelihood (to rounding: the likelihood's gradient sums
    the same numbers in another order)."""
    from execmodel.core.ard_kernel import ArdKernel
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    rng = np.random.default_rng(n_params)
    points, other = rng.normal(size=(60, n_params)), rng.normal(size=(7, n_params))
    scales = rng.uniform(0.5, 2.0, n_params)
    bounds = (sm.ARD_CONSTANT_BOUNDS, sm.ARD_LENGTH_SCALE_BOUNDS, sm.NOISE_BOUNDS)
    ours = ArdKernel(0.3, scales, 0.05, *bounds)
    theirs = ConstantKernel(0.3, bounds[0]) * RBF(scales, bounds[1]) + WhiteKernel(0.05, bounds[2])
    np.testing.assert_array_equal(ours.theta, theirs.theta)
    np.testing.assert_array_equal(ours.bounds, theirs.bounds)
    (kernel, gradient), (expected, expected_gradient) = (
        k(points, eval_gradient=True) for k in (ours, theirs)
    )
    np.testing.assert_array_equal(kernel, expected)
    np.testing.assert_array_equal(gradient, expected_gradient)
    np.testing.assert_array_equal(ours(points), theirs(points))
    np.testing.assert_array_equal(ours(points, other), theirs(points, other))
    np.testing.assert_array_equal(ours.diag(points), theirs.diag(points))
    outcomes = (points[:, 0] + rng.normal(0, 0.5, 60) > 0) - 0.5
    fits = [
        GaussianProcessRegressor(kernel=k, alpha=sm.DEFAULT_JITTER).fit(points, outcomes)
        for k in (ours, theirs)
    ]
    np.testing.assert_allclose(fits[0].kernel_.theta, fits[1].kernel_.theta, rtol=1e-9)
    assert fits[0].log_marginal_likelihood_value_ == pytest.approx(
        fits[1].log_marginal_likelihood_value_, rel=1e-12
    )


def test_an_unknown_kernel_is_refused() -> None:
    params, success = experiences(50, 1)
    with pytest.raises(ValueError, match="unknown kernel 'matern'"):
        fit_success_model(params, success, kernel="matern")


@pytest.fixture(scope="module")
def learned(fitted, tmp_path_factory):
    """A handle-grasp model learned from ``fitted``'s experiences, and its model file."""
    n = len(fitted.train_success)
    model = learn_model(
        HANDLE_GRASP, fitted.train_params, np.tile(HALF, (n, 1)), fitted.train_success > 0, [""] * n
    )
    path = tmp_path_factory.mktemp("learned") / "m.json"
    write_model(path, model, {})
    return model, path


def test_an_ard_model_file_round_trips_bit_for_bit(learned) -> None:
    model, path = learned
    document = json.loads(path.read_text())
    assert document["version"] == 3
    assert document["success_model"]["kernel"] == "constant * ard_rbf + white"
    assert len(document["success_model"]["length_scale"]) == 3
    f = read_model(path).model.success_model
    points, _ = experiences(200, 5)
    assert f.kernel == ARD_KERNEL and f.length_scale == model.success_model.length_scale
    # F measures the handle grasp from the box: its frame round trips, and it takes the boxes'
    # half sizes.
    assert document["success_model"]["frame"] == ["near_face", "fraction", "fraction"]
    assert f.frame == model.success_model.frame == ("near_face", "fraction", "fraction")
    half = np.tile(HALF, (len(points), 1))
    assert f.predict(points, half).tolist() == model.success_model.predict(points, half).tolist()
    with pytest.raises(ValueError, match="half sizes"):
        f.predict(points)
    # Retraining keeps the kernel and the frame.
    halves = {"failed_half_sizes": half[:5], "synthetic_half_sizes": half[5:10]}
    retrained = retrain_model(model, points[:5], points[5:10], **halves)
    assert retrained.success_model.kernel == ARD_KERNEL
    assert retrained.success_model.frame == model.success_model.frame


@pytest.mark.parametrize(
    ("key", "value", "problem"),
    [
        ("length_scale", [0.01, 0.02], "expected 3 numbers"),
        ("length_scale", [0.01, -1.0, 0.02], "expected 3 numbers"),
        ("prior_mean", 1.5, "success probability"),
        ("noise_variance", 0.0, "positive"),
        ("kernel", "constant * rbf", r"expected 'constant \* ard_rbf \+ white'"),
        ("jitter", 1e-6, "unknown"),
        ("trend", {"degree": 3, "knots": [[0, 1]], "coefficients": [[1]], "intercept": 0}, "rows"),
        ("trend", {"slope": 1.0}, "unknown"),
    ],
)
def test_a_bad_ard_hyperparameter_names_its_key(learned, tmp_path, key, value, problem) -> None:
    document = json.loads(learned[1].read_text())
    document["success_model"][key] = value
    (tmp_path / "m.json").write_text(json.dumps(document))
    with pytest.raises(InputError, match=problem) as error:
        read_model(tmp_path / "m.json")
    assert key in str(error.value)


def test_the_sparse_ard_model_with_every_row_as_inducing_point_is_the_exact_one(fitted) -> None:
    params, success = fitted.train_params, fitted.train_success
    hyper = (fitted.constant, fitted.length_scale, fitted.jitter, fitted.prior_mean, fitted.trend)
    sparse = fit_sparse_success_model(
        params, success, hyperparameters=hyper, inducing_params=params, kernel=ARD_KERNEL
    )
    points, _ = experiences(300, 4)
    # Equal up to the inducing points' own jitter (1e-6 of the constant on K_mm).
    np.testing.assert_allclose(sparse.predict(points), fitted.predict(points), atol=2e-5)
    np.testing.assert_allclose(sparse.predict_std(points), fitted.predict_std(points), atol=1e-4)


def test_adding_experiences_to_a_sparse_ard_model_is_fitting_on_all(fitted) -> None:
    params, success = experiences(600, 6)
    hyper = (fitted.constant, fitted.length_scale, fitted.jitter, 0.3, fitted.trend)
    inducing = params[:80]
    whole = fit_sparse_success_model(
        params, success, hyperparameters=hyper, inducing_params=inducing, kernel=ARD_KERNEL
    )
    part = fit_sparse_success_model(
        params[:400],
        success[:400],
        hyperparameters=hyper,
        inducing_params=inducing,
        kernel=ARD_KERNEL,
    )
    grown = add_experiences(part, params[400:], success[400:])
    points, _ = experiences(200, 7)
    assert grown.kernel == ARD_KERNEL and grown.prior_mean == 0.3 and grown.trend == fitted.trend
    np.testing.assert_allclose(grown.predict(points), whole.predict(points), atol=1e-9)


def test_above_the_limit_f_is_a_sparse_ard_model(monkeypatch) -> None:
    for name, value in [
        ("EXACT_LIMIT", 300),
        ("HYPERPARAMETER_ROWS", 200),
        ("ARD_HYPERPARAMETER_ROWS", 150),
        ("INDUCING_POINTS", 60),
    ]:
        monkeypatch.setattr(sm, name, value)
    params, success = experiences(900, 8)
    model = fit_success_model(params, success)
    assert isinstance(model, SparseSuccessModel) and model.kernel == ARD_KERNEL
    assert len(model.length_scale) == 3 and model.jitter > 0.05
    assert model.prior_mean == pytest.approx(success.mean())
    points, _ = experiences(2000, 9)
    assert np.mean(np.abs(model.predict(points) - true_success(points))) < 0.1


def test_hyperparameters_are_fitted_on_a_subsample_above_its_size(monkeypatch) -> None:
    params, success = experiences(200, 2)
    monkeypatch.setattr(sm, "ARD_HYPERPARAMETER_ROWS", 100)
    small = fit_ard_hyperparameters(params, success, np.random.default_rng(0))
    monkeypatch.setattr(sm, "ARD_HYPERPARAMETER_ROWS", 200)
    full = fit_ard_hyperparameters(params, success, np.random.default_rng(0))
    assert small != full
    assert small[3] == full[3] == pytest.approx(success.mean())  # the prior mean of every row
    assert small[4] == full[4] == sm.fit_trend(params, success)  # the trend of every row too


def test_the_trend_of_a_sparse_model_is_of_every_row_up_to_its_limit(monkeypatch) -> None:
    """The sparse fit's trend is fitted on all its experiences, not on its hyperparameters'
    subsample; above TREND_ROWS on a seeded subsample of that many."""
    for name, value in [("EXACT_LIMIT", 300), ("HYPERPARAMETER_ROWS", 200)]:
        monkeypatch.setattr(sm, name, value)
    monkeypatch.setattr(sm, "INDUCING_POINTS", 60)
    params, success = experiences(900, 8)
    model = fit_success_model(params, success)
    assert isinstance(model, SparseSuccessModel)
    assert model.trend == sm.fit_trend(params, success)
    monkeypatch.setattr(sm, "TREND_ROWS", 400)
    capped = fit_success_model(params, success)
    assert capped.trend not in (None, model.trend)
    assert capped.trend == fit_success_model(params, success).trend  # seeded


def test_proposals_are_the_best_by_f_of_their_candidates(fitted) -> None:
    n = 200
    required, expected = (np.zeros((n, len(HANDLE_GRASP.relations)), dtype=bool),) * 2
    common = (HANDLE_GRASP, fitted, np.tile(HALF, (n, 1)), HANDLE_GRASP.thresholds(None))
    one = sample_parameters(*common, required, expected, np.random.default_rng(0), candidates=1)
    best = sample_parameters(*common, required, expected, np.random.default_rng(0))
    assert one.accepted.all() and best.accepted.all()
    truth_one, truth_best = true_success(one.params), true_success(best.params)
    assert truth_best.mean() > truth_one.mean() + 0.05
    assert truth_best.mean() > 0.75


def test_data_warnings_name_what_is_scarce_and_what_to_do() -> None:
    assert data_warnings(14, 86) == []
    (line,) = data_warnings(4, 96)
    assert line.startswith("only 4 successes to learn from") and "record more attempts" in line
    (line,) = data_warnings(3, 2)
    assert "3 successes and 2 failures" in line


def test_learn_warns_about_few_successes_and_not_on_the_sample_logs(tmp_path) -> None:
    sample = Path(__file__).parent.parent / "sample_logs" / "handle_grasps.parquet"
    quiet = run(tmp_path, "learn", sample, "-o", "model.json")
    assert quiet.returncode == 0, quiet.stderr
    assert "Warning" not in quiet.stdout + quiet.stderr
    assert run(tmp_path, "simulate", "-o", "few.parquet", "--episodes", "30").returncode == 0
    few = run(tmp_path, "learn", "few.parquet", "-o", "few.json")
    assert few.returncode == 0, few.stderr
    assert "Warning: only" in few.stdout + few.stderr
    assert "record more attempts" in few.stdout + few.stderr


def test_learn_refuses_an_unknown_kernel_in_one_line(tmp_path) -> None:
    sample = Path(__file__).parent.parent / "sample_logs" / "handle_grasps.parquet"
    result = run(tmp_path, "learn", sample, "-o", "model.json", "--kernel", "matern")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "execmodel: error: --kernel: kernel must be one of ard, paper"
    ]
    assert not (tmp_path / "model.json").exists()
