"""The object-grasp library (execmodel.core.object_grasp), the fridge-handle library and the
simulated object world (execmodel.core.world_object): its determinism, its share of successes,
its ground-truth labels against the geometry, and the library on its raw columns."""

from __future__ import annotations

import math

import numpy as np
import pytest
from execmodel.core import world_object as w
from execmodel.core.actions import ACTIONS, action_library
from execmodel.core.fridge_handle import GRASP_FRIDGE_HANDLE
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.core.object_grasp import GRASP_OBJECT, YAW_TOLERANCE

NOISELESS = w.WorldParams.noiseless()
START, PERIOD = 1_767_603_600 * 10**9, 30 * 10**9


def _objects(n: int = 500, seed: int = 1) -> w.Objects:
    return w.sample_objects(n, np.random.default_rng(seed), NOISELESS)


def _grasp(objects: w.Objects, palm: np.ndarray, yaw: np.ndarray) -> w.GraspOutcomes:
    return w.execute_grasps(objects, palm, yaw, np.random.default_rng(0), NOISELESS)


# The libraries


def test_the_libraries_are_registered_under_their_actions() -> None:
    assert action_library("grasp_object") is GRASP_OBJECT
    assert action_library("grasp_fridge_handle") is GRASP_FRIDGE_HANDLE
    assert ACTIONS["grasp_handle"] is HANDLE_GRASP


def test_object_grasp_has_the_handle_relations_and_two_on_yaw() -> None:
    lib = GRASP_OBJECT
    assert lib.parameter_names == ("x", "y", "z", "yaw")
    yaw = lib.parameters[3]
    assert (yaw.kind, yaw.unit, yaw.axis, yaw.period) == ("angle", "rad", 2, math.pi)
    assert yaw.sigma_anchor == pytest.approx(math.radians(5), abs=0.001)
    assert lib.names == (*HANDLE_GRASP.names, "parallel_along_z", "perpendicular_along_z")
    # The position relations are the handle's, bound for bound, on the same parameters.
    for mine, handle in zip(lib.relations, HANDLE_GRASP.relations, strict=False):
        assert (mine.name, mine.parameter, mine.bounds) == (
            handle.name,
            handle.parameter,
            handle.bounds,
        )
    assert lib.disjoint_groups == (
        *HANDLE_GRASP.disjoint_groups,
        ("parallel_along_z", "perpendicular_along_z"),
    )
    assert lib.thresholds() == {"eps": 0.05, "yaw_tolerance": 0.435}
    assert lib.cause_relations == {**HANDLE_GRASP.cause_relations, "turned": ("parallel_along_z",)}
    assert lib.cause_phrases["turned"] == "turned off the object's grasp axis"
    assert dict(lib.paper_preconditions) == {
        **dict(HANDLE_GRASP.paper_preconditions),
        "parallel_along_z": True,
        "perpendicular_along_z": False,
    }


def test_the_object_grasp_speaks_of_the_object() -> None:
    words = [
        text for r in GRASP_OBJECT.relations for text in (r.phrase, r.beyond, r.close) if text
    ] + [c.phrase for c in GRASP_OBJECT.causes]
    assert all("handle" not in text and "drawer" not in text for text in words), words
    assert "{d}" in GRASP_OBJECT.relations[GRASP_OBJECT.index("parallel_along_z")].beyond
    collision = GRASP_OBJECT.cause_phrases["collision"]
    assert collision == "too close, into the object"


@pytest.mark.parametrize(
    ("degrees", "parallel", "perpendicular"),
    [
        (0.0, True, False),
        (24.0, True, False),
        (26.0, False, False),
        (-40.0, False, False),
        (180.0, True, False),  # half a turn: the same grasp
        (-175.0, True, False),
        (64.0, False, False),
        (66.0, False, True),
        (90.0, False, True),
        (-90.0, False, True),
        (270.0, False, True),
    ],
)
def test_yaw_relations_on_the_folded_angle(degrees, parallel, perpendicular) -> None:
    lib = GRASP_OBJECT
    params = np.array([[0.0, 0.0, 0.0, math.radians(degrees)]])
    values = lib.evaluate(lib.wrap_angles(params), np.full((1, 4), 0.05), lib.thresholds())
    assert values[0, lib.index("parallel_along_z")] == parallel
    assert values[0, lib.index("perpendicular_along_z")] == perpendicular
    assert math.degrees(YAW_TOLERANCE) == pytest.approx(25, abs=0.1)


def test_the_fridge_handle_is_the_handle_grasp_under_its_own_name() -> None:
    lib = GRASP_FRIDGE_HANDLE
    assert lib.action == "grasp_fridge_handle"
    assert lib.parameters == HANDLE_GRASP.parameters
    assert [(r.name, r.parameter, r.bounds) for r in lib.relations] == [
        (r.name, r.parameter, r.bounds) for r in HANDLE_GRASP.relations
    ]
    assert lib.disjoint_groups == HANDLE_GRASP.disjoint_groups
    assert lib.default_thresholds == HANDLE_GRASP.default_thresholds
    assert lib.cause_relations == HANDLE_GRASP.cause_relations
    assert lib.paper_preconditions == HANDLE_GRASP.paper_preconditions
    words = [text for r in lib.relations for text in (r.phrase, r.beyond, r.close)]
    assert not any("drawer" in text for text in words)
    assert lib.cause_phrases["collision"] == "too close, into the handle or the fridge door"


# The world


def test_sessions_are_deterministic_per_seed() -> None:
    a, b = w.simulate_session(300, 5), w.simulate_session(300, 5)
    np.testing.assert_array_equal(a.objects.detected_boxes, b.objects.detected_boxes)
    np.testing.assert_array_equal(a.commanded_yaw, b.commanded_yaw)
    np.testing.assert_array_equal(a.outcomes.success, b.outcomes.success)
    assert a.outcomes.failure_relations == b.outcomes.failure_relations
    other = w.simulate_session(300, 6)
    assert not np.array_equal(a.objects.true_boxes, other.objects.true_boxes)
    # The objects come from handles_seed alone: another policy seed sees the same objects.
    same_objects = w.simulate_session(300, 6, handles_seed=5)
    np.testing.assert_array_equal(same_objects.objects.true_boxes, a.objects.true_boxes)
    assert not np.array_equal(same_objects.commanded, a.commanded)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_random_policy_succeeds_in_a_realistic_share(seed) -> None:
    outcomes = w.simulate_session(2000, seed).outcomes
    assert 0.3 <= outcomes.success.mean() <= 0.6
    failed = ~outcomes.success
    turned = np.array(["turned" in c for c in outcomes.causes])
    # Yaw failures are a good part of the failures, but not all of them.
    assert 0.2 <= turned[failed].mean() <= 0.7


def test_detections_are_noisy_by_millimetres_and_degrees() -> None:
    objects = w.sample_objects(5000, np.random.default_rng(2))
    centre_error = (objects.detected_boxes[:, :3] + objects.detected_boxes[:, 3:]) / 2 - (
        objects.true_boxes[:, :3] + objects.true_boxes[:, 3:]
    ) / 2
    assert np.std(centre_error, axis=0) == pytest.approx([0.005] * 3, rel=0.1)
    yaw_error = w.wrap_angle(objects.detected_yaw - objects.true_yaw)
    assert np.degrees(np.std(yaw_error)) == pytest.approx(2.0, rel=0.1)
    assert np.all(objects.true_yaw >= -math.pi) and np.all(objects.true_yaw < math.pi)
    assert np.all(objects.detected_boxes[:, 3:] > objects.detected_boxes[:, :3])


def test_the_box_is_the_objects_extent_in_the_robot_frame() -> None:
    objects = _objects(2000)
    size = objects.true_boxes[:, 3:] - objects.true_boxes[:, :3]
    params = w.WorldParams()
    # A turned object fills more along x and y than its width, at most length + width.
    assert np.all(size[:, :2] >= params.width_range[0] - 1e-12)
    assert np.all(size[:, :2] <= params.length_range[1] + params.width_range[1] + 1e-12)
    bottom = objects.true_boxes[:, 2]
    assert np.all((bottom >= params.table_z_range[0]) & (bottom <= params.table_z_range[1]))


def test_the_nominal_grasp_succeeds_and_half_a_turn_is_the_same_grasp() -> None:
    objects = _objects()
    palm, yaw = w.nominal_grasp(objects.true_boxes, objects.true_yaw)
    for turn in (0.0, math.pi, -math.pi, 2 * math.pi):
        outcomes = _grasp(objects, palm, w.wrap_angle(yaw + turn))
        assert outcomes.success.all(), turn
        assert all(r == () for r in outcomes.failure_relations)


@pytest.mark.parametrize("degrees", [40.0, -40.0, 90.0, 140.0, 220.0])
def test_a_turned_grasp_is_labelled_with_the_yaw_relation(degrees) -> None:
    objects = _objects()
    palm, yaw = w.nominal_grasp(objects.true_boxes, objects.true_yaw)
    outcomes = _grasp(objects, palm, yaw + math.radians(degrees))
    assert not outcomes.success.any()
    assert set(outcomes.causes) == {("turned",)}
    assert set(outcomes.failure_relations) == {("parallel_along_z",)}


def test_the_yaw_tolerance_is_the_worlds() -> None:
    objects = _objects()
    palm, yaw = w.nominal_grasp(objects.true_boxes, objects.true_yaw)
    tolerance = w.WorldParams().yaw_tolerance
    assert _grasp(objects, palm, yaw + 0.99 * tolerance).success.all()
    assert not _grasp(objects, palm, yaw - 1.01 * tolerance).success.any()


@pytest.mark.parametrize(
    ("shift", "relations"),
    [
        ((-0.08, 0.0, 0.0), ("far_in_front_of_x",)),
        ((0.03, 0.0, 0.0), ("in_front_of_x", "centered_along_x")),
        ((0.0, 0.2, 0.0), ("behind_y",)),
        ((0.0, -0.2, 0.0), ("in_front_of_y",)),
        ((0.0, 0.0, 0.3), ("above", "centered_along_z")),
        ((0.0, 0.0, -0.3), ("below", "centered_along_z")),
    ],
)
def test_position_failures_are_labelled_as_for_the_handle(shift, relations) -> None:
    objects = _objects()
    palm, yaw = w.nominal_grasp(objects.true_boxes, objects.true_yaw)
    outcomes = _grasp(objects, palm + np.array(shift), yaw)
    assert not outcomes.success.any()
    assert set(outcomes.failure_relations) == {relations}


def test_labels_name_relations_in_the_librarys_order() -> None:
    outcomes = w.simulate_session(2000, 2).outcomes
    for relations in outcomes.failure_relations:
        assert list(relations) == [r for r in GRASP_OBJECT.names if r in relations]
        assert GRASP_OBJECT.causes_of(relations) or relations == ()


def test_session_experiences_carry_the_raw_columns() -> None:
    session = w.simulate_session(200, 3)
    e = w.session_experiences(session, START, PERIOD, prefix="objects")
    assert len(e) == 200
    assert e.episode_id[7] == "objects-00007"
    assert e.stamp[1] - e.stamp[0] == np.timedelta64(PERIOD, "ns")
    assert e.stamp[0] == np.datetime64(START, "ns")
    assert set(e.action) == {"grasp_object"}
    np.testing.assert_array_equal(e.boxes, session.objects.detected_boxes)
    np.testing.assert_array_equal(e.gripper, session.commanded)
    assert set(e.extra) == {"gripper_yaw", "object_yaw"}
    np.testing.assert_array_equal(e.extra["gripper_yaw"], session.commanded_yaw)
    np.testing.assert_array_equal(e.extra["object_yaw"], session.objects.detected_yaw)
    assert e.labelled.all()
    for ok, relations in zip(e.success, e.failure_relations, strict=True):
        assert (relations is None) == bool(ok)


def test_a_policy_that_proposes_nothing_leaves_the_rows_out() -> None:
    def policy(boxes, yaw, rng):
        palm, grasp_yaw = w.nominal_grasp(boxes, yaw)
        proposed = np.arange(len(boxes)) % 2 == 0
        palm[~proposed] = np.nan
        return palm, grasp_yaw, proposed

    session = w.simulate_session(100, 4, policy=policy)
    assert not session.outcomes.success[1::2].any()
    assert session.outcomes.success[::2].mean() > 0.8
    e = w.session_experiences(session, START, PERIOD)
    assert len(e) == 50 and e.episode_id[1] == "sim-00002"


def test_the_library_evaluates_on_the_worlds_raw_data() -> None:
    lib = GRASP_OBJECT
    session = w.simulate_session(3000, 1)
    e = w.session_experiences(session, START, PERIOD)
    params, half_sizes = lib.parameters_of(e)
    expected = w.wrap_angle(e.extra["gripper_yaw"] - e.extra["object_yaw"], math.pi)
    np.testing.assert_allclose(params[:, 3], expected, atol=1e-12)
    np.testing.assert_allclose(params[:, :3], e.gripper - e.centres)
    assert np.all((params[:, 3] >= -math.pi / 2) & (params[:, 3] < math.pi / 2))
    values = lib.evaluate(params, half_sizes, lib.thresholds())
    parallel = values[:, lib.index("parallel_along_z")]
    # The world tolerates what the library calls parallel; the detector and the arm err by 2°
    # and 1°, so nearly every success is parallel and nearly every grasp labelled turned not.
    assert parallel[e.success].mean() > 0.97
    turned = np.array([r is not None and "parallel_along_z" in r for r in e.failure_relations])
    assert (~parallel[turned]).mean() > 0.9
    # The hand-set preconditions hold for nearly every success.
    names = [name for name, _ in lib.paper_preconditions]
    wanted = np.array([value for _, value in lib.paper_preconditions])
    holds = (values[:, [lib.index(n) for n in names]] == wanted).all(axis=1)
    assert holds[e.success].mean() > 0.9


def test_the_diagnosis_finds_the_yaw_cause_of_turned_grasps() -> None:
    """learn_model -> diagnose_failures on a session's failures (a development seed): the
    grasps labelled turned are diagnosed with parallel_along_z."""
    from execmodel.core.batch import FailureBatch
    from execmodel.core.diagnosis import diagnose_failures
    from execmodel.core.experiences import stream_keys
    from execmodel.core.model import learn_model
    from execmodel.core.settings import SearchParams
    from execmodel.core.streams import FailureStreams

    lib = GRASP_OBJECT
    e = w.session_experiences(w.simulate_session(400, 1), START, PERIOD)
    params, half_sizes = lib.parameters_of(e)
    model = learn_model(lib, params, half_sizes, e.success, e.mode.tolist())
    assert model.preconditions[""].values["parallel_along_z"] is True
    failed = np.flatnonzero(e.failed)[:50]
    failures = e.take(failed)
    required, expected = model.precondition_masks(failures.mode.tolist())
    batch = FailureBatch(
        lib, params[failed], half_sizes[failed], model.thresholds, required, expected
    )
    search = SearchParams(sigma=model.sigma_anchor, runs=10, max_expansions=40)
    found = diagnose_failures(batch, search, FailureStreams(0, stream_keys(failures), "diagnosis"))
    turned = np.array(["parallel_along_z" in r for r in failures.failure_relations])
    assert turned.sum() >= 12
    assert found.relations[turned, lib.index("parallel_along_z")].mean() >= 0.9
