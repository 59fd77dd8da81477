"""Tests of the handle-grasp world simulator (execmodel.core.world)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from execmodel.core.world import (
    CAUSE_RELATIONS,
    CAUSES,
    RELATION_ORDER,
    GraspOutcomes,
    Handles,
    WorldParams,
    execute_grasps,
    nominal_grasp,
    random_policy,
    sample_handles,
)

NOISELESS = WorldParams.noiseless()


def _true_boxes(n: int = 200, seed: int = 1) -> np.ndarray:
    return sample_handles(n, np.random.default_rng(seed), NOISELESS).true_boxes


def _grasp(boxes: np.ndarray, positions: np.ndarray) -> GraspOutcomes:
    return execute_grasps(boxes, positions, np.random.default_rng(0), NOISELESS)


def _random_policy_attempts(seed: int, n: int = 2000) -> GraspOutcomes:
    rng = np.random.default_rng(seed)
    handles = sample_handles(n, rng)
    commanded = random_policy(handles.detected_boxes, rng)
    return execute_grasps(handles.true_boxes, commanded, rng)


def test_cause_relations_match_the_spec() -> None:
    assert CAUSE_RELATIONS == {
        "too_far": ("far_in_front_of_x",),
        "collision": ("in_front_of_x", "centered_along_x"),
        "too_left": ("behind_y",),
        "too_right": ("in_front_of_y",),
        "too_high": ("above", "centered_along_z"),
        "too_low": ("below", "centered_along_z"),
    }
    assert CAUSES == tuple(CAUSE_RELATIONS)


def test_noiseless_nominal_grasp_succeeds() -> None:
    boxes = _true_boxes(1000)
    outcomes = _grasp(boxes, nominal_grasp(boxes))
    assert outcomes.success.dtype == np.bool_
    assert outcomes.success.shape == (1000,)
    assert outcomes.success.all()
    assert all(c == () for c in outcomes.causes)
    assert all(r == () for r in outcomes.failure_relations)


def test_noiseless_world_detects_exactly() -> None:
    handles = sample_handles(100, np.random.default_rng(3), NOISELESS)
    np.testing.assert_allclose(handles.detected_boxes, handles.true_boxes, rtol=0, atol=1e-12)


def test_nominal_grasp_geometry() -> None:
    box = np.array([[0.60, -0.05, 0.40, 0.63, 0.07, 0.42]])
    np.testing.assert_allclose(nominal_grasp(box), [[0.575, 0.01, 0.41]])


def _offset_from_centre(boxes: np.ndarray, dx_from_front=None, y=None, z=None) -> np.ndarray:
    """Palm positions: x relative to the front face, y and z absolute (default: box centre)."""
    positions = nominal_grasp(boxes)
    if dx_from_front is not None:
        positions[:, 0] = boxes[:, 0] + dx_from_front
    if y is not None:
        positions[:, 1] = y
    if z is not None:
        positions[:, 2] = z
    return positions


def test_six_centimetres_in_front_is_too_far() -> None:
    boxes = _true_boxes()
    outcomes = _grasp(boxes, _offset_from_centre(boxes, dx_from_front=-0.06))
    assert not outcomes.success.any()
    assert set(outcomes.causes) == {("too_far",)}
    assert set(outcomes.failure_relations) == {("far_in_front_of_x",)}


def test_one_centimetre_into_the_drawer_is_a_collision() -> None:
    boxes = _true_boxes()
    outcomes = _grasp(boxes, _offset_from_centre(boxes, dx_from_front=0.01))
    assert not outcomes.success.any()
    assert set(outcomes.causes) == {("collision",)}
    assert set(outcomes.failure_relations) == {("in_front_of_x", "centered_along_x")}


@pytest.mark.parametrize(
    ("axis_value", "cause", "relations"),
    [
        (lambda b: b[:, 4] + 0.01, "too_left", ("behind_y",)),
        (lambda b: b[:, 4] - 0.005, "too_left", ("behind_y",)),
        (lambda b: b[:, 1] - 0.01, "too_right", ("in_front_of_y",)),
        (lambda b: b[:, 1] + 0.005, "too_right", ("in_front_of_y",)),
    ],
)
def test_lateral_failures(axis_value, cause, relations) -> None:
    boxes = _true_boxes()
    outcomes = _grasp(boxes, _offset_from_centre(boxes, y=axis_value(boxes)))
    assert not outcomes.success.any()
    assert set(outcomes.causes) == {(cause,)}
    assert set(outcomes.failure_relations) == {relations}


@pytest.mark.parametrize(
    ("offset", "cause", "relations"),
    [
        (0.02, "too_high", ("above", "centered_along_z")),
        (-0.02, "too_low", ("below", "centered_along_z")),
    ],
)
def test_vertical_failures(offset, cause, relations) -> None:
    boxes = _true_boxes()
    centre_z = (boxes[:, 2] + boxes[:, 5]) / 2
    outcomes = _grasp(boxes, _offset_from_centre(boxes, z=centre_z + offset))
    assert not outcomes.success.any()
    assert set(outcomes.causes) == {(cause,)}
    assert set(outcomes.failure_relations) == {relations}


def test_small_offsets_within_the_fingers_still_succeed() -> None:
    boxes = _true_boxes()
    centre = (boxes[:, :3] + boxes[:, 3:]) / 2
    # Inside the finger margin (2.5 cm) on y and the pads' 60% of the half height on z.
    dz = 0.5 * (boxes[:, 5] - boxes[:, 2]) / 2
    positions = np.column_stack([boxes[:, 0] - 0.045, boxes[:, 4] - 0.03, centre[:, 2] - dz])
    assert _grasp(boxes, positions).success.all()
    positions = np.column_stack([boxes[:, 0] - 0.005, boxes[:, 1] + 0.03, centre[:, 2] + dz])
    assert _grasp(boxes, positions).success.all()


def test_several_causes_are_all_recorded_in_canonical_order() -> None:
    boxes = _true_boxes()
    centre_z = (boxes[:, 2] + boxes[:, 5]) / 2
    positions = _offset_from_centre(
        boxes, dx_from_front=-0.08, y=boxes[:, 4] + 0.01, z=centre_z - 0.03
    )
    outcomes = _grasp(boxes, positions)
    assert set(outcomes.causes) == {("too_far", "too_left", "too_low")}
    assert set(outcomes.failure_relations) == {
        ("far_in_front_of_x", "behind_y", "below", "centered_along_z")
    }
    positions = _offset_from_centre(
        boxes, dx_from_front=0.01, y=boxes[:, 1] - 0.01, z=centre_z + 0.03
    )
    outcomes = _grasp(boxes, positions)
    assert set(outcomes.causes) == {("collision", "too_right", "too_high")}
    assert set(outcomes.failure_relations) == {
        ("in_front_of_x", "in_front_of_y", "above", "centered_along_x", "centered_along_z")
    }


def test_failure_relations_are_canonical_and_unique() -> None:
    outcomes = _random_policy_attempts(seed=5, n=500)
    for causes, relations in zip(outcomes.causes, outcomes.failure_relations, strict=True):
        assert len(set(relations)) == len(relations)
        assert list(relations) == sorted(relations, key=RELATION_ORDER.index)
        assert set(relations) == {r for c in causes for r in CAUSE_RELATIONS[c]}
        assert list(causes) == sorted(causes, key=CAUSES.index)


def test_success_iff_no_cause_except_slips() -> None:
    outcomes = _random_policy_attempts(seed=2)
    has_cause = np.array([bool(c) for c in outcomes.causes])
    assert not (outcomes.success & has_cause).any()
    slips = ~outcomes.success & ~has_cause
    candidates = (~has_cause).sum()
    assert 0 < candidates
    # slip_rate = 0.02 of grasps that would otherwise hold (~300 here): a handful at most.
    assert slips.sum() <= 0.08 * candidates


def test_slip_rate_one_fails_everything_without_causes() -> None:
    boxes = _true_boxes()
    params = dataclasses.replace(NOISELESS, slip_rate=1.0)
    outcomes = execute_grasps(boxes, nominal_grasp(boxes), np.random.default_rng(0), params)
    assert not outcomes.success.any()
    assert all(
        c == () and r == ()
        for c, r in zip(outcomes.causes, outcomes.failure_relations, strict=True)
    )


def test_random_policy_failure_statistics() -> None:
    n = 2000
    outcomes = _random_policy_attempts(seed=0, n=n)
    failure_rate = 1 - outcomes.success.mean()
    assert 0.80 <= failure_rate <= 0.88

    counts = {cause: sum(cause in c for c in outcomes.causes) for cause in CAUSES}
    per_100 = {cause: 100 * count / n for cause, count in counts.items()}
    assert per_100["too_far"] > max(v for k, v in per_100.items() if k != "too_far")
    assert 45 <= per_100["too_far"] <= 75
    vertical = min(per_100["too_high"], per_100["too_low"])
    lateral = max(per_100["too_left"], per_100["too_right"])
    assert vertical > lateral
    assert min(per_100["too_left"], per_100["too_right"]) > per_100["collision"]
    assert 0.5 <= per_100["collision"] <= 8

    explained = [r for r in outcomes.failure_relations if r]
    relations_per_failure = np.mean([len(r) for r in explained])
    assert 1.6 <= relations_per_failure <= 2.8


def test_random_policy_stays_in_the_detected_box() -> None:
    rng = np.random.default_rng(4)
    handles = sample_handles(1000, rng)
    boxes = handles.detected_boxes
    commanded = random_policy(boxes, rng)
    assert commanded.shape == (1000, 3)
    assert (commanded[:, 0] <= boxes[:, 0]).all()
    assert (commanded[:, 0] >= boxes[:, 0] - 0.2).all()
    assert ((commanded[:, 1] >= boxes[:, 1]) & (commanded[:, 1] <= boxes[:, 4])).all()
    assert ((commanded[:, 2] >= boxes[:, 2]) & (commanded[:, 2] <= boxes[:, 5])).all()


def test_same_seed_gives_identical_arrays() -> None:
    first, second = (_random_policy_attempts(seed=11, n=300) for _ in range(2))
    np.testing.assert_array_equal(first.success, second.success)
    assert first.causes == second.causes
    assert first.failure_relations == second.failure_relations

    a = sample_handles(300, np.random.default_rng(11))
    b = sample_handles(300, np.random.default_rng(11))
    np.testing.assert_array_equal(a.true_boxes, b.true_boxes)
    np.testing.assert_array_equal(a.detected_boxes, b.detected_boxes)
    c = sample_handles(300, np.random.default_rng(12))
    assert not np.array_equal(a.true_boxes, c.true_boxes)


def test_does_not_touch_global_random_state() -> None:
    np.random.seed(123)  # noqa: NPY002 - the legacy global state is what we check
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    _random_policy_attempts(seed=1, n=100)
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


@pytest.mark.parametrize(
    "params",
    [
        WorldParams(),
        WorldParams.noiseless(),
        WorldParams(
            detection_size_noise=1.0, detection_outlier_rate=0.5, detection_outlier_noise=0.2
        ),
    ],
)
def test_boxes_are_well_formed(params: WorldParams) -> None:
    handles = sample_handles(5000, np.random.default_rng(7), params)
    assert isinstance(handles, Handles)
    for boxes in (handles.true_boxes, handles.detected_boxes):
        assert boxes.shape == (5000, 6)
        assert np.isfinite(boxes).all()
        assert (boxes[:, :3] <= boxes[:, 3:]).all()
    size = handles.true_boxes[:, 3:] - handles.true_boxes[:, :3]
    centre = (handles.true_boxes[:, 3:] + handles.true_boxes[:, :3]) / 2
    assert ((size >= [0.02, 0.08, 0.015]) & (size <= [0.04, 0.20, 0.03])).all()
    assert ((centre >= [0.5, -0.2, 0.3]) & (centre <= [0.8, 0.2, 0.9])).all()


def test_detection_noise_has_the_stated_size() -> None:
    params = dataclasses.replace(WorldParams(), detection_outlier_rate=0.0)
    handles = sample_handles(20000, np.random.default_rng(8), params)
    true, det = handles.true_boxes, handles.detected_boxes
    centre_error = (det[:, :3] + det[:, 3:]) / 2 - (true[:, :3] + true[:, 3:]) / 2
    np.testing.assert_allclose(centre_error.std(axis=0), params.detection_centre_noise, rtol=0.05)
    size_ratio = (det[:, 3:] - det[:, :3]) / (true[:, 3:] - true[:, :3])
    np.testing.assert_allclose(size_ratio.std(axis=0), 0.05, rtol=0.08)


def test_zero_episodes() -> None:
    rng = np.random.default_rng(0)
    handles = sample_handles(0, rng)
    assert handles.true_boxes.shape == (0, 6)
    commanded = random_policy(handles.detected_boxes, rng)
    outcomes = execute_grasps(handles.true_boxes, commanded, rng)
    assert outcomes.success.shape == (0,)
    assert outcomes.causes == () and outcomes.failure_relations == ()


def test_params_are_frozen_and_validated() -> None:
    params = WorldParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.slip_rate = 0.5  # type: ignore[misc]
    with pytest.raises(ValueError):
        WorldParams(positioning_noise=-0.1)
    with pytest.raises(ValueError):
        WorldParams(slip_rate=1.5)
    with pytest.raises(ValueError):
        WorldParams(handle_width_range=(0.2, 0.1))


def test_shape_errors() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError):
        execute_grasps(np.zeros((3, 6)), np.zeros((2, 3)), rng)
    with pytest.raises(ValueError):
        nominal_grasp(np.zeros((3, 5)))
