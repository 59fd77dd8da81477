"""Corrections beyond the local search: from a violation, aimed at the middle of R, gated by F.

Expected points are worked out here from the relation definitions (box-relative coordinates:
the box spans ±half on each axis; eps = 0.05 m), not from the code under test.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from cli_runner import run
from execmodel.core.batch import FailureBatch
from execmodel.core.correction import (
    BELOW_MIN_SUCCESS,
    FROM_VIOLATION,
    LOCAL,
    CorrectionParams,
    correct_failures,
)
from execmodel.core.handle_grasp import HANDLE_GRASP, PAPER_PRECONDITIONS
from execmodel.core.preconditions import PreconditionSet
from execmodel.core.streams import FailureStreams

HALF = np.array([[0.01, 0.06, 0.012]])
EPS = {"eps": 0.05}
NAMES = HANDLE_GRASP.names


def masks(values: dict[str, bool]) -> tuple[np.ndarray, np.ndarray]:
    required, expected = PreconditionSet(values).masks(HANDLE_GRASP)
    return required[None, :], expected[None, :]


def flags(*names: str) -> np.ndarray:
    out = np.zeros((1, len(NAMES)), dtype=bool)
    for name in names:
        out[0, NAMES.index(name)] = True
    return out


def constant(value: float):
    return lambda points: np.full(len(points), value)


DEFAULT = CorrectionParams()


def correct(grasp, diagnosed, falsifying=None, params=DEFAULT, pre=None, **kw):
    required, expected = masks(pre or PAPER_PRECONDITIONS)
    grasp = np.array([grasp], dtype=float)
    return correct_failures(
        FailureBatch(HANDLE_GRASP, grasp, HALF, EPS, required, expected),
        diagnosed,
        grasp if falsifying is None else np.array([falsifying]),
        kw.pop("F", constant(0.7)),
        params,
        FailureStreams.numbered(0, 1),
        **kw,
    )


def test_a_too_far_grasp_is_moved_into_R_and_to_the_middle_of_its_x_interval() -> None:
    # The paper's R on x: in front of the box (x < -0.01) but not far (x >= -0.01 - 0.05).
    c = correct([-0.20, 0.02, 0.004], flags("far_in_front_of_x"))
    assert c.ok[0] and c.how[0] == FROM_VIOLATION
    np.testing.assert_allclose(c.corrected[0], [(-0.06 + -0.01) / 2, 0.02, 0.004])


def test_a_diagnosed_axis_goes_to_the_middle_and_the_others_stay() -> None:
    # Above the middle of z but inside R (R on z: inside the box, |z| <= 0.012); diagnosed above.
    c = correct([-0.03, -0.05, 0.011], flags("above"), falsifying=[-0.03, -0.05, 0.0125])
    assert c.ok[0] and c.how[0] == LOCAL
    np.testing.assert_allclose(c.corrected[0], [-0.03, -0.05, 0.0])


def test_min_success_refuses_corrections_the_model_does_not_believe() -> None:
    c = correct(
        [-0.20, 0.0, 0.0],
        flags("far_in_front_of_x"),
        params=CorrectionParams(min_success=0.5),
        F=constant(0.3),
    )
    assert not c.ok[0] and c.reason[0] == BELOW_MIN_SUCCESS
    assert np.isnan(c.corrected[0]).all()
    assert correct(
        [-0.2, 0, 0],
        flags("far_in_front_of_x"),
        F=constant(0.5),
        params=CorrectionParams(min_success=0.5),
    ).ok[0]


def test_an_interval_open_on_one_side_aims_at_the_successes_inside_it() -> None:
    # Without far_in_front_of_x, R on x is x < -0.01 only: no middle; the successes' median.
    pre = {k: v for k, v in PAPER_PRECONDITIONS.items() if k != "far_in_front_of_x"}
    successes = np.array([[-0.02, 0, 0], [-0.035, 0, 0], [-0.04, 0, 0], [0.2, 0, 0]])
    c = correct([0.005, 0.0, 0.0], flags("in_front_of_x"), pre=pre, successes=successes)
    assert c.ok[0] and c.how[0] == FROM_VIOLATION  # x = 0.005 violates in_front_of_x
    np.testing.assert_allclose(c.corrected[0], [-0.035, 0.0, 0.0])  # 0.2 lies outside R


def test_the_paper_method_from_a_violation_steps_into_the_interval() -> None:
    params = CorrectionParams(method="paper", candidates=50)
    c = correct([-0.20, 0.0, 0.0], flags("far_in_front_of_x"), params=params)
    assert c.ok[0] and c.how[0] == FROM_VIOLATION
    assert -0.06 <= c.corrected[0, 0] < -0.01
    np.testing.assert_allclose(c.corrected[0, 1:], [0.0, 0.0])


def test_corrections_satisfy_the_preconditions_on_random_failures() -> None:
    rng = np.random.default_rng(4)
    grasps = rng.uniform([-0.2, -0.1, -0.03], [0.03, 0.1, 0.03], size=(300, 3))
    required, expected = masks(PAPER_PRECONDITIONS)
    values = HANDLE_GRASP.evaluate(grasps, HALF, EPS)
    diagnosed = required & (values != expected)
    for method in ("centre", "paper"):
        c = correct_failures(
            FailureBatch(HANDLE_GRASP, grasps, HALF, EPS, required, expected),
            diagnosed,
            grasps,
            constant(0.9),
            CorrectionParams(method=method),
            FailureStreams.numbered(1, len(grasps)),
        )
        fixed = c.corrected[c.ok]
        violating = int(diagnosed.any(axis=1).sum())
        # The middle is always inside R; Algorithm 2's random steps may all overshoot it.
        assert len(fixed) == violating if method == "centre" else len(fixed) >= 0.95 * violating
        after = HANDLE_GRASP.evaluate(fixed, HALF, EPS)
        assert not np.any(required & (after != expected))


@pytest.mark.parametrize(
    ("field", "value"), [("method", "nearest"), ("min_success", 1.5), ("candidates", 0)]
)
def test_correction_params_are_validated(field: str, value) -> None:
    with pytest.raises(ValueError, match=field.split("_")[0]):
        CorrectionParams(**{field: value})


# --------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs"


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("correct")
    result = run(
        folder,
        "learn",
        SAMPLE / "handle_grasps.parquet",
        "--preconditions",
        SAMPLE / "paper_preconditions.toml",
        "-o",
        "model.json",
    )
    assert result.returncode == 0, result.stderr
    return folder


def test_correct_writes_how_each_correction_was_made(work: Path) -> None:
    result = run(
        work,
        "correct",
        SAMPLE / "handle_grasps.parquet",
        "-m",
        "model.json",
        "-o",
        "c.parquet",
        "--json",
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    table = pq.read_table(work / "c.parquet").to_pydict()
    assert len(table["episode_id"]) == summary["corrected"] == summary["failures"]
    assert set(table["correction"]) == {LOCAL, FROM_VIOLATION}
    assert table["correction"].count(FROM_VIOLATION) == summary["corrected_from_violation"]
    boxes = np.column_stack([table[f"handle_{e}_{a}"] for e in ("min", "max") for a in "xyz"])
    grasps = np.column_stack([table[f"gripper_{a}"] for a in "xyz"])
    centre, half = (boxes[:, :3] + boxes[:, 3:]) / 2, (boxes[:, 3:] - boxes[:, :3]) / 2
    required, expected = masks(PAPER_PRECONDITIONS)
    values = HANDLE_GRASP.evaluate(grasps - centre, half, EPS)
    assert not np.any(required & (values != expected))
    assert all(table["success"]) and all(table["synthetic"])


def test_min_success_refusals_are_counted(work: Path) -> None:
    result = run(
        work,
        "correct",
        SAMPLE / "handle_grasps.parquet",
        "-m",
        "model.json",
        "-o",
        "gated.parquet",
        "--min-success",
        "0.5",
        "--json",
    )
    summary = json.loads(result.stdout)
    table = pq.read_table(work / "gated.parquet").to_pydict()
    assert summary["below_min_success"] == summary["failures"] - summary["corrected"] > 0
    assert min(table["predicted_success"]) >= 0.5


@pytest.mark.parametrize(
    ("option", "value"), [("--method", "nearest"), ("--min-success", "2"), ("--kappa", "0.5")]
)
def test_bad_correction_options_are_one_line_naming_the_option(work, option, value) -> None:
    result = run(
        work,
        "correct",
        SAMPLE / "handle_grasps.parquet",
        "-m",
        "model.json",
        "-o",
        "bad.parquet",
        option,
        value,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0], result.stderr
    assert not (work / "bad.parquet").exists()
