"""The sparse success model: its agreement with the exact GP, its model file, its determinism.

These tests are of the paper's kernel (constant × isotropic RBF, version 2 model files), whose
models must keep working; tests/test_success_model.py has the ARD kernel's sparse form.

The module's sizes (the exact limit, the hyperparameter subsample, M) are made small here so
that every fit takes a fraction of a second; `benchmarks/learn_scale.py` measures the real ones.
"""

from __future__ import annotations

import base64
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from cli_runner import run
from execmodel.core import success_model as sm
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.core.model import learn_model, retrain_model, retrain_work
from execmodel.core.success_model import (
    PAPER_KERNEL,
    SparseSuccessModel,
    SuccessModel,
    add_experiences,
    fit_sparse_success_model,
    fit_success_model,
    fit_work,
)
from execmodel.formats.errors import InputError
from execmodel.formats.model_file import packed_floats, read_model, write_model

HALF = np.array([0.015, 0.07, 0.0115])


def experiences(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(n, 3)`` grasps around a handle (metres) and their noisy 0/1 outcomes."""
    rng = np.random.default_rng(seed)
    params = np.column_stack(
        [rng.uniform(-0.13, -0.01, n), rng.uniform(-0.11, 0.11, n), rng.uniform(-0.017, 0.017, n)]
    )
    success = (params[:, 0] > -0.07) & (np.abs(params[:, 2]) < 0.01)
    return params, np.where(rng.random(n) < 0.1, ~success, success).astype(float)


SMALL_SIZES = [
    ("EXACT_LIMIT", 300),
    ("HYPERPARAMETER_ROWS", 200),
    ("INDUCING_POINTS", 60),
    ("SUCCESS_SAMPLE", 50),
    ("BLOCK_ROWS", 128),
]


@pytest.fixture
def small_sizes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Sparse above 300 rows, hyperparameters on 200, M = 60, blocks of 128 rows."""
    for name, value in SMALL_SIZES:
        monkeypatch.setattr(sm, name, value)


def sparse_model(n: int = 800, seed: int = 0):
    params, success = experiences(n, seed)
    return learn_model(
        HANDLE_GRASP, params, np.tile(HALF, (n, 1)), success > 0, [""] * n, kernel=PAPER_KERNEL
    )


def test_sparse_gp_matches_the_exact_gp_with_the_same_hyperparameters() -> None:
    # N = 2,000, M = 1,000 (the module's), a length scale of 5 cm and a noise variance of 0.01:
    # mean within 1e-3 and std within 2e-4 (F is in [0, 1]; measured: 1.2e-4 and 1.1e-5).
    constant, length_scale, jitter = 1.0, 0.05, 1e-2
    params, success = experiences(2000, 1)
    exact = SuccessModel(constant, length_scale, jitter, params, success)
    sparse = fit_sparse_success_model(
        params,
        success,
        jitter,
        np.random.default_rng(0),
        hyperparameters=(constant, length_scale),
        kernel=PAPER_KERNEL,
    )
    points, _ = experiences(500, 2)
    np.testing.assert_allclose(sparse.predict(points), exact.predict(points), atol=1e-3)
    np.testing.assert_allclose(sparse.predict_std(points), exact.predict_std(points), atol=2e-4)


def test_inducing_points_at_every_row_give_the_exact_mean() -> None:
    params, success = experiences(400, 3)
    exact = SuccessModel(100.0, 0.01, 1e-6, params, success)
    sparse = fit_sparse_success_model(
        params,
        success,
        1e-6,
        hyperparameters=(100.0, 0.01),
        inducing_params=params,
        kernel=PAPER_KERNEL,
    )
    points, _ = experiences(300, 4)
    np.testing.assert_allclose(sparse.predict(points), exact.predict(points), atol=1e-5)


@pytest.mark.usefixtures("small_sizes")
def test_above_the_limit_the_model_is_sparse_and_reports_its_progress() -> None:
    params, success = experiences(1000, 5)
    done: list[int] = []
    model = fit_success_model(params, success, progress=done.append, kernel=PAPER_KERNEL)
    assert isinstance(model, SparseSuccessModel)
    assert (model.n_experiences, model.n_successes) == (1000, int(success.sum()))
    assert len(model.weights) == 60 and len(model.successes) == 50
    assert sum(done) == fit_work(1000) == 1200
    assert isinstance(fit_success_model(params[:300], success[:300]), SuccessModel)
    # Sharp 0/1 boundaries: the subsample's fit ends at the smallest length scale it may have.
    assert model.length_scale == pytest.approx(sm.LENGTH_SCALE_BOUNDS[0])
    assert model.at_bounds() == ["length scale 0.01 at its bound 0.01"]


#: (constant, length scale) -> what at_bounds says: inside both ranges, at each of the four
#: bounds, within its relative tolerance of 1e-3 of one, just outside it, and at two at once.
AT_BOUNDS = [
    ((1.0, 0.05), []),
    ((0.1, 0.05), ["constant 0.1 at its bound 0.1"]),
    ((100.0, 0.05), ["constant 100 at its bound 100"]),
    ((1.0, 0.01), ["length scale 0.01 at its bound 0.01"]),
    ((1.0, 100.0), ["length scale 100 at its bound 100"]),
    ((0.10009, 0.05), ["constant 0.1 at its bound 0.1"]),
    ((99.95, 0.05), ["constant 100 at its bound 100"]),
    ((0.1002, 0.05), []),
    ((1.0, 0.01003), []),
    ((0.1, 100.0), ["constant 0.1 at its bound 0.1", "length scale 100 at its bound 100"]),
]


@pytest.mark.parametrize(
    ("hyperparameters", "words"), AT_BOUNDS, ids=[str(h) for h, _ in AT_BOUNDS]
)
def test_at_bounds_names_each_hyperparameter_at_a_bound(
    hyperparameters: tuple[float, float], words: list[str]
) -> None:
    """Both kinds of F (the exact one and, with the same hyperparameters, the sparse one)."""
    assert (sm.CONSTANT_BOUNDS, sm.LENGTH_SCALE_BOUNDS) == ((0.1, 100.0), (1e-2, 1e2))
    constant, length_scale = hyperparameters
    params, success = experiences(50, 9)
    exact = SuccessModel(constant, length_scale, 1e-6, params, success)
    sparse = fit_sparse_success_model(
        params,
        success,
        1e-6,
        hyperparameters=(1.0, 0.05),
        inducing_params=params[:10],
        kernel=PAPER_KERNEL,
    )
    sparse = replace(sparse, constant=constant, length_scale=length_scale)
    assert exact.at_bounds() == words
    assert sparse.at_bounds() == words


@pytest.mark.usefixtures("small_sizes")
def test_the_sparse_model_file_round_trips_without_training_rows(tmp_path: Path) -> None:
    model = sparse_model()
    write_model(tmp_path / "sparse.json", model, {})
    loaded = read_model(tmp_path / "sparse.json").model.success_model
    f = model.success_model
    points = np.vstack([experiences(500, 6)[0], f.successes[:20]])
    assert np.array_equal(loaded.predict(points), f.predict(points))
    assert np.array_equal(loaded.predict_std(points), f.predict_std(points))
    assert np.array_equal(loaded.successes, f.successes)
    document = json.loads((tmp_path / "sparse.json").read_text())
    assert document["version"] == 2
    assert "train_params" not in document["success_model"]
    assert "train_success" not in document["success_model"]
    # A sparse file's size depends on M, not N: at N = 3,000 it is a fraction of the exact one.
    big = sparse_model(3000)
    write_model(tmp_path / "big.json", big, {})
    exact = SuccessModel(f.constant, f.length_scale, f.jitter, *experiences(3000, 0))
    write_model(tmp_path / "exact.json", replace(big, success_model=exact), {})
    size = (tmp_path / "big.json").stat().st_size
    assert size < 1.1 * (tmp_path / "sparse.json").stat().st_size
    assert size < (tmp_path / "exact.json").stat().st_size / 4


@pytest.mark.usefixtures("small_sizes")
def test_the_same_experiences_give_the_same_bytes(tmp_path: Path) -> None:
    write_model(tmp_path / "a.json", sparse_model(800), {})
    write_model(tmp_path / "b.json", sparse_model(800), {})
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()


@pytest.mark.usefixtures("small_sizes")
def test_adding_experiences_equals_fitting_them_all() -> None:
    params, success = experiences(1000, 7)
    old = fit_success_model(params[:900], success[:900], kernel=PAPER_KERNEL)
    added = add_experiences(old, params[900:], success[900:])
    whole = fit_sparse_success_model(
        params,
        success,
        old.jitter,
        hyperparameters=(old.constant, old.length_scale),
        inducing_params=old.inducing_params,
        kernel=PAPER_KERNEL,
    )
    points, _ = experiences(300, 8)
    np.testing.assert_allclose(added.predict(points), whole.predict(points), atol=1e-6)
    np.testing.assert_allclose(added.predict_std(points), whole.predict_std(points), atol=1e-6)
    assert added.n_experiences == 1000


@pytest.mark.usefixtures("small_sizes")
def test_retraining_a_sparse_model_adds_the_corrections() -> None:
    model = sparse_model()
    failed = np.array([[-0.1, 0.0, 0.0]])
    synthetic = np.array([[-0.05, 0.0, 0.0], [-0.05, 0.01, 0.0]])
    done: list[int] = []
    new = retrain_model(model, failed, synthetic, progress=done.append)
    assert new.success_model.n_experiences == 800 + 2
    assert sum(done) == retrain_work(model, failed, synthetic) == 2
    only = retrain_model(model, failed, synthetic, only_corrections=True).success_model
    assert isinstance(only, SuccessModel) and only.train_success.tolist() == [0, 1, 1]


@pytest.mark.usefixtures("small_sizes")
def test_failures_from_logs_a_sparse_model_has_not_seen_are_added_as_0() -> None:
    model = sparse_model()
    failed = np.array([[-0.1, 0.0, 0.0], [-0.12, 0.02, 0.0]])
    synthetic = np.array([[-0.05, 0.0, 0.0]])
    new = retrain_model(model, failed, synthetic, failures_learned=False).success_model
    assert new.n_experiences == 800 + 3
    assert new.n_successes == model.success_model.n_successes + 1
    assert retrain_work(model, failed, synthetic, failures_learned=False) == 3
    points = np.array([[-0.1, 0.0, 0.0]])
    assert new.predict(points) < retrain_model(model, failed, synthetic).success_model.predict(
        points
    )


@pytest.mark.usefixtures("small_sizes")
def test_learned_from_compares_the_files_with_the_models_inputs(tmp_path: Path) -> None:
    from execmodel.formats.model_file import ModelFile, learned_from, provenance

    old, new = tmp_path / "monday.parquet", tmp_path / "tuesday.parquet"
    old.write_bytes(b"monday")
    new.write_bytes(b"tuesday")
    model_file = ModelFile(sparse_model(), provenance([old], "learn"))
    assert learned_from(model_file, [old])
    assert not learned_from(model_file, [old, new])
    # An exact F skips known rows itself: nothing to hash, whatever the files.
    exact = ModelFile(sparse_model(200), provenance([old], "learn"))
    assert isinstance(exact.model.success_model, SuccessModel)
    assert learned_from(exact, [old, new, tmp_path / "missing.parquet"])


@pytest.fixture(scope="module")
def sparse_text(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A sparse model file's text (small sizes), written once for the bad-content tests."""
    path = tmp_path_factory.mktemp("sparse") / "m.json"
    with pytest.MonkeyPatch.context() as patch:
        for name, value in SMALL_SIZES:
            patch.setattr(sm, name, value)
        write_model(path, sparse_model(800), {})
    return path.read_text()


BAD_SPARSE = [
    ("kind", "gaussian_process_regression"),
    ("approximation", "fitc"),
    ("inducing_params", []),
    ("inducing_params", [[0.0, 0.0]]),
    ("weights", [1.0, 2.0]),
    ("posterior_factor", [1.0, 0.0, 1.0]),
    ("posterior_factor", "AAAA"),
    ("posterior_factor", "not base64!"),
    ("posterior_factor", "AAAAAAAA+H8="),  # NaN
    ("posterior_factor", "AAAAAAAA8D8A"),  # 9 bytes
    ("experiences", 1),
    ("experiences", 1.5),
    ("successes", -1),
    ("success_sample", [[0.0, 0.0, float("nan")]]),
    ("inducing_jitter", 0.0),
    ("inducing_jitter", 1e-300),
    ("length_scale", 1e-200),
    ("length_scale", 1e200),
    ("constant", 1e308),
    ("jitter", 1e-300),
    ("train_params", [[0.0, 0.0, 0.0]]),
]


@pytest.mark.parametrize("key, value", BAD_SPARSE, ids=[f"{k}={v!r:.20}" for k, v in BAD_SPARSE])
def test_bad_sparse_content_is_an_input_error(
    tmp_path: Path, sparse_text: str, key: str, value: object
) -> None:
    document = json.loads(sparse_text)
    document["success_model"][key] = value
    (tmp_path / "bad.json").write_text(json.dumps(document))
    with pytest.raises(InputError) as caught:
        read_model(tmp_path / "bad.json")
    assert f"success_model.{key}" in str(caught.value) and "\n" not in str(caught.value)


def test_a_negative_factor_diagonal_exits_2_through_the_command_line(
    tmp_path: Path, sparse_text: str
) -> None:
    document = json.loads(sparse_text)
    factor = np.frombuffer(base64.b64decode(document["success_model"]["posterior_factor"]), "<f8")
    document["success_model"]["posterior_factor"] = packed_floats(np.r_[-1.0, factor[1:]])
    (tmp_path / "bad.json").write_text(json.dumps(document))
    result = run(tmp_path, "simulate", "--policy", "bad.json", "-o", "s.parquet", "--episodes", "5")
    assert result.returncode == 2
    assert "posterior_factor" in result.stderr and len(result.stderr.strip().splitlines()) == 1


@pytest.mark.usefixtures("small_sizes")
def test_a_points_prediction_does_not_depend_on_the_other_points() -> None:
    """Bit for bit, so that corrections and --jobs chunks do not change F's value of a point."""
    exact = sm.fit_success_model(*experiences(200, 5), kernel=PAPER_KERNEL)
    ard = sm.fit_success_model(*experiences(200, 5))
    sparse = sparse_model(800).success_model
    assert isinstance(sparse, sm.SparseSuccessModel)
    points, _ = experiences(3000, 6)  # more rows than one pointwise block
    for model in (exact, ard, sparse):
        together = model.predict(points)
        alone = np.concatenate([model.predict(points[i : i + 1]) for i in range(0, 3000, 7)])
        np.testing.assert_array_equal(together[::7], alone)
        shifted = model.predict(points[3:])  # other block boundaries
        np.testing.assert_array_equal(together[3:], shifted)


@pytest.mark.parametrize("key, value", [("length_scale", 1e-200), ("constant", 1e308)])
def test_an_exact_model_with_hyperparameters_out_of_range_is_an_input_error(
    tmp_path: Path, key: str, value: float
) -> None:
    params, success = experiences(60, 3)
    model = learn_model(
        HANDLE_GRASP, params, np.tile(HALF, (60, 1)), success > 0, [""] * 60, kernel=PAPER_KERNEL
    )
    write_model(tmp_path / "m.json", model, {})
    document = json.loads((tmp_path / "m.json").read_text())
    document["success_model"][key] = value
    (tmp_path / "bad.json").write_text(json.dumps(document))
    with pytest.raises(InputError, match=f"success_model.{key}'. expected a number in"):
        read_model(tmp_path / "bad.json")
