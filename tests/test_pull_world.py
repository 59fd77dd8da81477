"""The pull library (execmodel.core.pull) and the simulated pull world
(execmodel.core.world_pull): determinism, the share of successes, ground-truth labels against
the geometry and the motion, modes by the library's rule, and the library on the raw columns."""

from __future__ import annotations

import numpy as np
import pytest
from execmodel.core import world
from execmodel.core import world_pull as w
from execmodel.core.actions import action_library
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.core.pull import PULL

NOISELESS = w.PullParams.noiseless()
START, PERIOD = 1_767_603_600 * 10**9, 30 * 10**9


def _boxes(n: int = 400, seed: int = 1) -> np.ndarray:
    return world.sample_handles(n, np.random.default_rng(seed), NOISELESS.handles).true_boxes


def _pull(boxes, goal, distance=0.3, duration=2.0, params=NOISELESS) -> w.GraspOutcomes:
    n = len(boxes)
    return w.execute_pulls(
        boxes,
        goal,
        np.full(n, distance),
        np.full(n, duration),
        np.random.default_rng(0),
        params,
    )


# The library


def test_the_pull_library() -> None:
    assert action_library("pull") is PULL
    assert PULL.parameter_names == ("x", "y", "z", "distance", "duration")
    assert [p.kind for p in PULL.parameters] == ["position"] * 3 + ["scalar"] * 2
    assert [p.unit for p in PULL.parameters] == ["m"] * 4 + ["s"]
    assert PULL.names == (
        "in_front_of_x",
        "behind_x",
        "in_front_of_y",
        "behind_y",
        "above",
        "below",
        "centered_along_x",
        "centered_along_y",
        "centered_along_z",
        "short_motion",
    )
    handle = {r.name: r for r in HANDLE_GRASP.relations}
    for relation in PULL.relations[:9]:
        assert relation.bounds == handle[relation.name].bounds
        assert relation.parameter == handle[relation.name].parameter
    short = PULL.relations[PULL.index("short_motion")]
    assert short.parameter == PULL.parameter_names.index("duration")
    assert PULL.thresholds() == {"eps": 0.05, "short_duration": 1.5}
    rule = PULL.mode_rule
    assert (rule.column, rule.threshold, rule.below, rule.above) == (
        "distance",
        0.15,
        "short",
        "long",
    )
    assert PULL.causes_of(("short_motion",)) == ["too_fast"]
    assert "{d}" in short.beyond


@pytest.mark.parametrize(
    ("duration", "short"), [(0.2, True), (1.4999, True), (1.5, False), (3.0, False)]
)
def test_short_motion_is_a_duration_under_one_and_a_half_seconds(duration, short) -> None:
    params = np.array([[0.0, 0.0, 0.0, 0.3, duration]])
    values = PULL.evaluate(params, np.full((1, 5), 0.02), PULL.thresholds())
    assert values[0, PULL.index("short_motion")] == short


# The world


def test_sessions_are_deterministic_per_seed() -> None:
    a, b = w.simulate_session(300, 5), w.simulate_session(300, 5)
    np.testing.assert_array_equal(a.commanded, b.commanded)
    np.testing.assert_array_equal(a.duration, b.duration)
    np.testing.assert_array_equal(a.outcomes.success, b.outcomes.success)
    assert a.outcomes.failure_relations == b.outcomes.failure_relations
    # The handles are the handle world's of the same seed.
    np.testing.assert_array_equal(
        a.handles.true_boxes, world.simulate_session(300, 5).handles.true_boxes
    )
    other = w.simulate_session(300, 6, handles_seed=5)
    np.testing.assert_array_equal(other.handles.true_boxes, a.handles.true_boxes)
    assert not np.array_equal(other.commanded, a.commanded)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_random_policy_succeeds_in_a_realistic_share(seed) -> None:
    outcomes = w.simulate_session(2000, seed).outcomes
    assert 0.25 <= outcomes.success.mean() <= 0.6
    fast = np.array(["too_fast" in c for c in outcomes.causes])
    assert 0.15 <= fast[~outcomes.success].mean() <= 0.6


def test_a_pull_at_the_handle_centre_opens_the_drawer() -> None:
    boxes = _boxes()
    for distance in (0.05, 0.149, 0.15, 0.4):
        outcomes = _pull(boxes, w.nominal_pull(boxes), distance=distance, duration=1.5)
        assert outcomes.success.all()
        assert all(r == () for r in outcomes.failure_relations)


@pytest.mark.parametrize("distance", [0.05, 0.3])
def test_a_short_motion_is_labelled_as_such(distance) -> None:
    boxes = _boxes()
    outcomes = _pull(boxes, w.nominal_pull(boxes), distance=distance, duration=1.4)
    assert not outcomes.success.any()
    assert set(outcomes.failure_relations) == {("short_motion",)}


def test_the_shortest_motion_may_differ_by_mode() -> None:
    boxes = _boxes()
    params = w.PullParams(handles=NOISELESS.handles, min_duration=(0.5, 1.5))
    short = _pull(boxes, w.nominal_pull(boxes), distance=0.1, duration=1.0, params=params)
    long = _pull(boxes, w.nominal_pull(boxes), distance=0.2, duration=1.0, params=params)
    assert short.success.all() and not long.success.any()


def _goals(boxes: np.ndarray, **at) -> np.ndarray:
    """Goals at the centre but for the coordinates given, relative to the faces named."""
    goal = w.nominal_pull(boxes)
    faces = {"front": (0, 0), "back": (0, 3), "left": (1, 4), "right": (1, 1)}
    faces |= {"top": (2, 5), "bottom": (2, 2)}
    for face, offset in at.items():
        axis, column = faces[face]
        goal[:, axis] = boxes[:, column] + offset
    return goal


@pytest.mark.parametrize(
    ("at", "relations"),
    [
        ({"front": -0.002}, ("in_front_of_x", "centered_along_x")),
        ({"back": 0.002}, ("behind_x", "centered_along_x")),
        ({"left": -0.02}, ("behind_y",)),
        ({"right": 0.02}, ("in_front_of_y",)),
        ({"top": 0.001}, ("above", "centered_along_z")),
        ({"bottom": -0.001}, ("below", "centered_along_z")),
    ],
)
def test_position_failures_are_labelled(at, relations) -> None:
    boxes = _boxes()
    outcomes = _pull(boxes, _goals(boxes, **at))
    assert not outcomes.success.any()
    assert set(outcomes.failure_relations) == {relations}


def test_the_goal_may_be_anywhere_on_the_handles_depth() -> None:
    boxes = _boxes()
    assert _pull(boxes, _goals(boxes, front=0.001)).success.all()
    assert _pull(boxes, _goals(boxes, back=-0.001)).success.all()


def test_session_experiences_carry_the_raw_columns_and_the_modes() -> None:
    session = w.simulate_session(400, 3)
    e = w.session_experiences(session, START, PERIOD, prefix="pulls")
    assert len(e) == 400 and e.episode_id[12] == "pulls-00012"
    assert e.stamp[3] == np.datetime64(START + 3 * PERIOD, "ns")
    assert set(e.action) == {"pull"}
    np.testing.assert_array_equal(e.boxes, session.handles.detected_boxes)
    np.testing.assert_array_equal(e.gripper, session.commanded)
    assert set(e.extra) == {"distance", "duration"}
    np.testing.assert_array_equal(e.extra["distance"], session.distance)
    np.testing.assert_array_equal(e.extra["duration"], session.duration)
    np.testing.assert_array_equal(e.mode, np.where(session.distance < 0.15, "short", "long"))
    assert {"short", "long"} == set(e.mode)
    for ok, relations in zip(e.success, e.failure_relations, strict=True):
        assert (relations is None) == bool(ok)


def test_the_library_evaluates_on_the_worlds_raw_data() -> None:
    e = w.session_experiences(w.simulate_session(3000, 2), START, PERIOD)
    params, half_sizes = PULL.parameters_of(e)
    np.testing.assert_array_equal(params[:, 3], e.extra["distance"])
    np.testing.assert_array_equal(params[:, 4], e.extra["duration"])
    np.testing.assert_allclose(params[:, :3], e.gripper - e.centres)
    values = PULL.evaluate(params, half_sizes, PULL.thresholds())
    short = values[:, PULL.index("short_motion")]
    fast = np.array([r is not None and "short_motion" in r for r in e.failure_relations])
    np.testing.assert_array_equal(short, fast)  # the duration is executed as commanded
    assert not short[e.success].any()
    names = [name for name, _ in PULL.paper_preconditions]
    wanted = np.array([value for _, value in PULL.paper_preconditions])
    holds = (values[:, [PULL.index(n) for n in names]] == wanted).all(axis=1)
    assert holds[e.success].mean() > 0.85
    np.testing.assert_array_equal(PULL.modes_of(e), e.mode)
