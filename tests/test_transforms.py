"""The transform buffer: chains, inverses, interpolation, tolerance, the sample filter, and
the tree as tf2 keeps it (one parent per frame, no cycle, bad samples dropped, static changes).

Expected values are computed here with plain numpy from axis-angle rotations (Rodrigues'
formula), never through the buffer's own scipy calls.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
import pytest
from execmodel.formats.times import iso_time
from execmodel.formats.transforms import TransformCollector, TreeError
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
    assert "'pan'" in problems[1] and "'base'" in problems[1] and iso_time(late) in problems[1]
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
    # The error names the tops of both trees: the frames a transform is missing between.
    assert "'d' is in the tree under 'c', 'a' in the one under 'a'" in problem
    assert "no transform joins 'c' and 'a'" in problem and "profile's frame" in problem
    _, (problem,) = buffer.lookup("a", "camera", np.array([0]))
    assert "'camera' is in no transform on the profile's tf_topics" in problem


def test_leading_slashes_are_stripped() -> None:
    """ROS 1 frame ids may start with '/'."""
    collector = TransformCollector(np.array([0]))
    collector.add("/odom", "/base_link", 0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=True)
    buffer = collector.buffer(0)
    np.testing.assert_allclose(moved(buffer, "odom", "base_link", 0, (0, 0, 0)), (1, 0, 0))


def test_a_zero_quaternion_is_no_rotation_and_its_sample_is_dropped() -> None:
    """tf2 ignores a transform whose quaternion is all zeros (its norm is not 1): it is
    dropped and counted, never taken for the identity."""
    collector = TransformCollector(np.array([0]))
    kept = collector.add("/odom", "/base_link", 0, (1.0, 0, 0), (0.0, 0.0, 0.0, 0.0), static=True)
    assert kept is False and collector.dropped == {"quaternion": 1}
    _, (problem,) = collector.buffer(0).lookup("odom", "base_link", np.array([0]))
    assert "'base_link' is in no transform" in problem
    assert "1 TF sample dropped" in collector.dropped_why and "'odom' -> 'base_link'" in (
        collector.dropped_why
    )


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


@pytest.mark.parametrize("published_twice", [None, 0, S])
def test_a_stamp_published_twice_takes_the_later_message(published_twice: int | None) -> None:
    """Samples at -1 s, 0 (x = 0), 1 s (x = 1) and 2 s around the query at 0.5 s, the two
    bracketing ones each published first with x = 5 in turn: the later message is the sample,
    below the query as above it (each shares its bucket of samples with another)."""
    collector = TransformCollector(np.array([S // 2]))
    for stamp, x in ((-S, -1.0), (0, 0.0), (S, 1.0), (2 * S, 2.0)):
        if published_twice == stamp:
            collector.add("a", "b", stamp, (5.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=False)
        collector.add("a", "b", stamp, (x, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), static=False)
    np.testing.assert_allclose(moved(collector.buffer(0), "a", "b", S // 2, (0, 0, 0)), (0.5, 0, 0))


# --------------------------------------------------------------------------------------------
# Samples tf2 ignores: dropped, counted, and no lookup changes
# --------------------------------------------------------------------------------------------

NAN, INF = float("nan"), float("inf")
UNIT = (0.0, 0.0, 0.0, 1.0)


@pytest.mark.parametrize(
    ("translation", "rotation", "why"),
    [
        ((NAN, 0.0, 0.0), UNIT, "not_finite"),
        ((0.0, 0.0, 0.0), (0.0, NAN, 0.0, 1.0), "not_finite"),
        ((0.0, -INF, 0.0), UNIT, "not_finite"),
        ((1e308, 0.0, 0.0), UNIT, "far"),
        ((0.0, 0.0, 2e9), UNIT, "far"),
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), "quaternion"),
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.006), "quaternion"),  # |q|^2 = 1.012
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.994), "quaternion"),  # |q|^2 = 0.988
    ],
)
def test_a_sample_tf2_ignores_is_dropped_and_the_lookup_is_the_one_without_it(
    translation, rotation, why
) -> None:
    """The bad sample sits between the two good ones around the query: used, it would be the
    bracketing sample (or NaN, or the identity); dropped, the lookup is the clean one."""
    query = int(0.5 * S)
    clean, dirty = TransformCollector(np.array([query])), TransformCollector(np.array([query]))
    for collector in (clean, dirty):
        arm(collector, [0, S], yaw_rate=0.4)
    assert dirty.add("torso", "pan", int(0.6 * S), translation, rotation, static=False) is False
    assert dirty.dropped == {why: 1}
    point = (0.3, -0.2, 0.1)
    expected = truth(0.5, 0.4, point)
    np.testing.assert_allclose(moved(clean.buffer(0), "base", "pan", query, point), expected)
    np.testing.assert_allclose(moved(dirty.buffer(0), "base", "pan", query, point), expected)


def test_quaternions_within_tf2s_tolerance_are_kept_and_normalised() -> None:
    """tf2 keeps |q|^2 within 0.01 of 1: (0, 0, 0, 1.004) is kept, as the identity."""
    collector = TransformCollector(np.array([0]))
    assert collector.add("a", "b", 0, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.004), static=True)
    assert collector.add("b", "c", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, -0.996), static=True)
    assert not collector.dropped
    np.testing.assert_allclose(
        moved(collector.buffer(0), "a", "c", 0, (0.0, 1.0, 0.0)), (1.0, 1.0, 0.0), atol=1e-12
    )


def test_self_transforms_and_empty_frame_ids_are_dropped_as_tf2_does() -> None:
    collector = TransformCollector(np.array([0]))
    assert not collector.add("a", "/a", 0, (1.0, 0.0, 0.0), UNIT, static=True)
    assert not collector.add("", "b", 0, (1.0, 0.0, 0.0), UNIT, static=False)
    assert not collector.add("a", "/", 0, (1.0, 0.0, 0.0), UNIT, static=False)
    assert collector.dropped == {"self": 1, "no_frame": 2}
    assert collector.buffer(0).frames == set()  # and no cycle a -> a


# --------------------------------------------------------------------------------------------
# /tf_static that changes: each value from its stamp on
# --------------------------------------------------------------------------------------------


def test_a_republished_static_transform_applies_from_its_stamp() -> None:
    """A camera recalibrated at 10 s: before it (and before the first publication at 2 s) the
    old calibration, from it the new one; a republished identical value changes nothing."""
    old, new = (0.1, 0.0, 0.0), (0.1, 0.02, -0.01)
    old_q, new_q = quaternion((0, 0, 1), 0.0), quaternion((0, 1, 0), 0.05)
    queries = np.array([0, 5 * S, 10 * S - 1, 10 * S, 12 * S, 30 * S])
    collector = TransformCollector(queries)
    collector.add("head", "camera", 2 * S, old, old_q, static=True)
    collector.add("head", "camera", 6 * S, old, old_q, static=True)  # the same value again
    collector.add("head", "camera", 10 * S, new, new_q, static=True)
    collector.add("head", "camera", 20 * S, new, new_q, static=True)
    buffer = collector.buffer(0)
    point = np.array([0.0, 0.0, 1.0])
    expected_old = rodrigues((0, 0, 1), 0.0) @ point + old
    expected_new = rodrigues((0, 1, 0), 0.05) @ point + new
    for stamp, expected in zip(queries, [expected_old] * 3 + [expected_new] * 3, strict=True):
        np.testing.assert_allclose(
            moved(buffer, "head", "camera", int(stamp), point), expected, atol=1e-12
        )
    (change,) = collector.summary("head").static_changes
    assert (change.parent, change.child, change.stamps) == ("head", "camera", (2 * S, 10 * S))


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_static_values_in_any_order_give_the_value_in_force(data) -> None:
    """Static values (republished ones among them) delivered in any order: each stamp gets the
    value published last at or before it (the first value before them all); equal stamps: the
    later message."""
    stamps = data.draw(st.lists(st.integers(0, 100), min_size=1, max_size=8))
    values = data.draw(st.lists(st.integers(0, 2), min_size=len(stamps), max_size=len(stamps)))
    order = data.draw(st.permutations(range(len(stamps))))
    queries = data.draw(st.lists(st.integers(-10, 110), min_size=1, max_size=10))
    collector = TransformCollector(np.array(queries) * S)
    for k in order:  # publication k: a translation of values[k] metres along x
        collector.add("a", "b", stamps[k] * S, (float(values[k]), 0.0, 0.0), UNIT, static=True)
    buffer = collector.buffer(0)
    for q in queries:
        at_or_before = [j for j in order if stamps[j] <= q]  # in delivery order: the last wins
        if at_or_before:
            latest = max(stamps[j] for j in at_or_before)
            value = [j for j in at_or_before if stamps[j] == latest][-1]
        else:
            earliest = min(stamps)
            value = [j for j in order if stamps[j] == earliest][-1]
        expected = (values[value], 0, 0)
        np.testing.assert_allclose(moved(buffer, "a", "b", q * S, (0, 0, 0)), expected)


# --------------------------------------------------------------------------------------------
# Trees tf2 would not keep
# --------------------------------------------------------------------------------------------


def test_a_frame_with_two_parents_is_refused_naming_both() -> None:
    collector = TransformCollector(np.array([S]))
    arm(collector, [0, S, 2 * S], yaw_rate=0.4)  # torso -> pan on /tf
    collector.add("odom", "pan", 0, (1.0, 0.0, 0.0), UNIT, static=True)  # a stray publisher
    with pytest.raises(TreeError) as caught:
        collector.buffer(0)
    message = str(caught.value)
    assert "frame 'pan' has two parents" in message
    assert "'odom' (static" in message and "'torso' (moving" in message
    assert collector.summary("base").problem == message


def test_a_cycle_is_refused_naming_its_frames_in_order() -> None:
    collector = TransformCollector(np.array([0]))
    collector.add("base", "torso", 0, (0.0, 0.0, 0.8), UNIT, static=True)
    for parent, child in (("world", "map"), ("map", "utm"), ("utm", "world")):
        collector.add(parent, child, 0, (1.0, 0.0, 0.0), UNIT, static=True)
    with pytest.raises(TreeError, match="cycle: 'map' -> 'utm' -> 'world' -> 'map'"):
        collector.buffer(0)


# A random tree: frame i > 0 has parent parents[i] < i; each edge static (one to three values
# from increasing stamps) or moving (a rotation about its own axis at a constant rate and a
# translation moving at a constant velocity, sampled at stamps of its own, so that
# interpolation between samples gives the motion exactly).


@dataclass(frozen=True)
class RandomEdge:
    parent: str
    child: str
    static: bool
    axis: tuple[float, float, float]
    angle: float  # rad, at t = 0 (moving) or of the first value (static)
    rate: float  # rad/s (moving), or rad added by each later static value
    offset: tuple[float, float, float]  # m
    velocity: tuple[float, float, float]  # m/s (moving), or m added by each later static value
    stamps: tuple[int, ...]  # sample stamps (moving) or the stamps of the values (static), ns

    def matrix(self, stamp: int) -> np.ndarray:
        """The edge at ``stamp`` as the recording's samples give it, from the motion itself."""
        if self.static:
            k = max(0, int(np.searchsorted(self.stamps, stamp, side="right")) - 1)
            return matrix(
                self.axis,
                self.angle + k * self.rate,
                np.array(self.offset) + k * np.array(self.velocity),
            )
        t = min(max(stamp, self.stamps[0]), self.stamps[-1]) / S  # nearest sample outside
        return matrix(
            self.axis,
            self.angle + self.rate * t,
            np.array(self.offset) + t * np.array(self.velocity),
        )


def _vectors(scale: float):
    return st.tuples(*[st.floats(-scale, scale, allow_nan=False)] * 3)


@st.composite
def random_trees(draw) -> tuple[list[str], list[RandomEdge]]:
    n = draw(st.integers(2, 7))
    names = draw(st.permutations([f"f{i}" for i in range(n)]))
    edges = []
    for i in range(1, n):
        parent = names[draw(st.integers(0, i - 1))]
        static = draw(st.booleans())
        stamps = draw(
            st.lists(st.integers(0, 10 * S), min_size=1, max_size=3 if static else 6, unique=True)
        )
        axis = draw(_vectors(1.0).filter(lambda v: np.linalg.norm(v) > 0.1))
        edges.append(
            RandomEdge(
                parent=parent,
                child=names[i],
                static=static,
                axis=axis,
                angle=draw(st.floats(-3.0, 3.0)),
                rate=draw(st.floats(-0.3, 0.3)),  # under pi between any two samples
                offset=draw(_vectors(2.0)),
                velocity=draw(_vectors(0.2)),
                stamps=tuple(sorted(stamps)),
            )
        )
    return names, edges


def to_root(edges: list[RandomEdge], frame: str, stamp: int) -> np.ndarray:
    """T_root_frame by the plain walk up the parent links."""
    parent_edge = {e.child: e for e in edges}
    m = np.eye(4)
    while frame in parent_edge:
        edge = parent_edge[frame]
        m = edge.matrix(stamp) @ m
        frame = edge.parent
    return m


def collected(edges: list[RandomEdge], queries) -> TransformCollector:
    collector = TransformCollector(np.array(queries))
    for e in edges:
        for k, stamp in enumerate(e.stamps):
            if e.static:
                angle, offset = e.angle + k * e.rate, np.array(e.offset) + k * np.array(e.velocity)
            else:
                t = stamp / S
                angle, offset = e.angle + e.rate * t, np.array(e.offset) + t * np.array(e.velocity)
            collector.add(
                e.parent, e.child, stamp, tuple(offset), quaternion(e.axis, angle), e.static
            )
    return collector


@settings(max_examples=80, deadline=None)
@given(
    tree=random_trees(),
    queries=st.lists(st.integers(-S, 11 * S), min_size=1, max_size=6),
    pairs=st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), min_size=1, max_size=4),
)
def test_the_buffer_answers_what_a_walk_up_the_tree_answers(tree, queries, pairs) -> None:
    names, edges = tree
    buffer = collected(edges, queries).buffer(tolerance_ns=12 * S)  # every query in reach
    point = np.array([0.3, -0.2, 0.5, 1.0])
    for a, b in pairs:
        target, source = names[a % len(names)], names[b % len(names)]
        for stamp in queries:
            expected = np.linalg.inv(to_root(edges, target, stamp)) @ to_root(edges, source, stamp)
            np.testing.assert_allclose(
                moved(buffer, target, source, stamp, point[:3]), (expected @ point)[:3], atol=1e-9
            )


@settings(max_examples=60, deadline=None)
@given(tree=random_trees(), data=st.data())
def test_trees_with_two_parents_or_a_cycle_are_refused(tree, data) -> None:
    names, edges = tree
    parent_of = {e.child: e.parent for e in edges}
    root = names[0]
    # A second parent for some child: any frame other than the child and its present parent.
    child = data.draw(st.sampled_from(sorted(parent_of)))
    other = data.draw(st.sampled_from(sorted({*names, "stray"} - {child, parent_of[child]})))
    collector = collected(edges, [0])
    collector.add(other, child, 0, (0.0, 0.0, 1.0), UNIT, static=data.draw(st.booleans()))
    with pytest.raises(TreeError) as caught:
        collector.buffer(0)
    assert f"frame {child!r} has two parents" in str(caught.value)
    assert repr(other) in str(caught.value) and repr(parent_of[child]) in str(caught.value)
    # A parent for the root, from one of its descendants: the loop root -> ... -> descendant.
    descendant = data.draw(st.sampled_from(sorted(parent_of)))
    chain = [descendant]
    while chain[-1] != root:
        chain.append(parent_of[chain[-1]])
    loop = chain[::-1]  # root first, each frame the parent of the next
    first = loop.index(min(loop))
    loop = loop[first:] + loop[:first]
    collector = collected(edges, [0])
    collector.add(descendant, root, 0, (0.0, 0.0, 1.0), UNIT, static=data.draw(st.booleans()))
    expected = " -> ".join(repr(f) for f in [*loop, loop[0]])
    with pytest.raises(TreeError, match=re.escape(f"cycle: {expected} (")):
        collector.buffer(0)
