"""The transform buffer: chains, inverses, interpolation, tolerance, and the sample filter.

Expected values are computed here with plain numpy from axis-angle rotations (Rodrigues'
formula), never through the buffer's own scipy calls.
"""

from __future__ import annotations

import numpy as np
import pytest
from execmodel.formats.transforms import TransformCollector, seconds
from hypothesis import given, settings
from hypothesis import strategies as st

S = 10**9  # ns per second


def rodrigues(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def quaternion(axis, angle: float) -> tuple[float, float, float, float]:
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    x, y, z = axis * np.sin(angle / 2)
    return (float(x), float(y), float(z), float(np.cos(angle / 2)))


def matrix(axis, angle: float, translation) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rodrigues(axis, angle)
    m[:3, 3] = translation
    return m


def moved(buffer, target: str, source: str, stamp: int, point) -> np.ndarray:
    transforms, problems = buffer.lookup(target, source, np.array([stamp]))
    assert problems == [None], problems
    return transforms.apply(np.array([[point]]))[0, 0]


def arm(collector: TransformCollector, stamps, yaw_rate: float, static_first: bool = True):
    """base -> torso (static) -> pan (yaw at yaw_rate rad/s, translation moving in x)."""
    collector.add("base", "torso", 0, (0.0, 0.0, 0.8), (0.0, 0.0, 0.0, 1.0), static=True)
    for stamp in stamps:
        t = stamp / S
        collector.add(
            "torso", "pan", stamp, (0.1 * t, 0.0, 0.2), quaternion((0, 0, 1), yaw_rate * t), False
        )


def truth(t: float, yaw_rate: float, point) -> np.ndarray:
    """The point in pan, expressed in base, from the motion itself."""
    torso = matrix((0, 0, 1), 0.0, (0.0, 0.0, 0.8))
    pan = matrix((0, 0, 1), yaw_rate * t, (0.1 * t, 0.0, 0.2))
    return (torso @ pan @ np.array([*point, 1.0]))[:3]


def test_chains_up_and_down_the_tree_and_interpolates_between_samples() -> None:
    stamps = [0, S, 2 * S]
    collector = TransformCollector(np.array([int(0.5 * S), int(1.25 * S)]))
    arm(collector, stamps, yaw_rate=0.4)
    buffer = collector.buffer(tolerance_ns=S // 10)
    point = (0.3, -0.2, 0.1)
    for stamp in (int(0.5 * S), int(1.25 * S)):
        up = moved(buffer, "base", "pan", stamp, point)
        np.testing.assert_allclose(up, truth(stamp / S, 0.4, point), atol=1e-12)
        # and back down: base -> pan is the inverse
        np.testing.assert_allclose(moved(buffer, "pan", "base", stamp, up), point, atol=1e-12)


def test_the_latest_sample_is_not_the_answer_between_samples() -> None:
    """A buffer that returned the sample before the stamp would be off by centimetres here."""
    collector = TransformCollector(np.array([int(0.5 * S)]))
    arm(collector, [0, S], yaw_rate=1.0)
    buffer = collector.buffer(S // 10)
    point = (0.5, 0.0, 0.0)
    latest = truth(0.0, 1.0, point)
    interpolated = moved(buffer, "base", "pan", int(0.5 * S), point)
    np.testing.assert_allclose(interpolated, truth(0.5, 1.0, point), atol=1e-12)
    assert np.linalg.norm(interpolated - latest) > 0.05


def test_a_stamp_past_the_tolerance_fails_naming_both_frames_and_the_stamp() -> None:
    late = 2 * S + S // 2
    collector = TransformCollector(np.array([2 * S + S // 20, late]))
    arm(collector, [0, S, 2 * S], yaw_rate=0.4)
    buffer = collector.buffer(S // 10)
    _, problems = buffer.lookup("base", "pan", np.array([2 * S + S // 20, late]))
    assert problems[0] is None  # 50 ms past the last sample: within 0.1 s, the last sample
    assert "'pan'" in problems[1] and "'base'" in problems[1] and seconds(late) in problems[1]
    assert "tf_tolerance" in problems[1]


def test_within_the_tolerance_the_nearest_sample_holds() -> None:
    collector = TransformCollector(np.array([-S // 20]))
    arm(collector, [0, S], yaw_rate=0.4)
    buffer = collector.buffer(S // 10)
    point = (0.2, 0.1, 0.0)
    np.testing.assert_allclose(
        moved(buffer, "base", "pan", -S // 20, point), truth(0.0, 0.4, point), atol=1e-12
    )


def test_static_transforms_hold_at_any_time() -> None:
    collector = TransformCollector(np.array([10**6 * S]))
    collector.add("a", "b", 0, (1.0, 2.0, 3.0), quaternion((1, 0, 0), 0.3), static=True)
    buffer = collector.buffer(0)
    expected = rodrigues((1, 0, 0), 0.3) @ np.array([0.1, 0.2, 0.3]) + (1, 2, 3)
    np.testing.assert_allclose(
        moved(buffer, "a", "b", 10**6 * S, (0.1, 0.2, 0.3)), expected, atol=1e-12
    )


def test_disconnected_and_unknown_frames_fail() -> None:
    collector = TransformCollector(np.array([0]))
    collector.add("a", "b", 0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=True)
    collector.add("c", "d", 0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=True)
    buffer = collector.buffer(0)
    _, (problem,) = buffer.lookup("a", "d", np.array([0]))
    assert "'d'" in problem and "'a'" in problem and "no chain" in problem
    _, (problem,) = buffer.lookup("a", "camera", np.array([0]))
    assert "not in the transform tree" in problem


def test_leading_slashes_and_zero_quaternions() -> None:
    """ROS 1 frame ids may start with '/'; an unset quaternion (all zeros) is the identity."""
    collector = TransformCollector(np.array([0]))
    collector.add("/odom", "/base_link", 0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), static=True)
    buffer = collector.buffer(0)
    np.testing.assert_allclose(moved(buffer, "odom", "base_link", 0, (0, 0, 0)), (1, 0, 0))


@settings(max_examples=60, deadline=None)
@given(
    sample_times=st.lists(st.integers(0, 20 * S), min_size=2, max_size=40, unique=True),
    query_times=st.lists(st.integers(0, 20 * S), min_size=1, max_size=10),
    rate=st.floats(-2.0, 2.0),
)
def test_keeping_only_bracketing_samples_changes_no_lookup(sample_times, query_times, rate):
    """The filtered buffer answers every query exactly as a buffer of all samples does."""
    queries = np.array(query_times)
    filtered = TransformCollector(queries)
    everything = TransformCollector(np.array(sorted(sample_times)))  # every sample a bucket edge
    for collector in (filtered, everything):
        arm(collector, sample_times, yaw_rate=rate)
    a, pa = filtered.buffer(S).lookup("base", "pan", queries)
    b, pb = everything.buffer(S).lookup("base", "pan", queries)
    assert pa == pb
    points = np.tile([[[0.3, 0.2, 0.1]]], (len(queries), 1, 1))
    np.testing.assert_allclose(a.apply(points), b.apply(points), atol=1e-12)


@pytest.mark.parametrize("published_twice", [False, True])
def test_a_stamp_published_twice_takes_the_later_message(published_twice: bool) -> None:
    collector = TransformCollector(np.array([S // 2]))
    collector.add("a", "b", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=False)
    if published_twice:
        collector.add("a", "b", S, (5.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=False)
    collector.add("a", "b", S, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=False)
    np.testing.assert_allclose(moved(collector.buffer(0), "a", "b", S // 2, (0, 0, 0)), (0.5, 0, 0))
