"""The transform tree of a recording (``/tf``, ``/tf_static``), looked up as tf2 does.

A ``geometry_msgs/TransformStamped`` with parent frame P (``header.frame_id``) and child frame C
(``child_frame_id``) is the pose of C in P: a point ``p`` in C is ``R p + t`` in P. Lookups chain
edges through the tree in either direction, at any depth. Each dynamic edge (from ``/tf``) is
interpolated between its two samples around the query stamp (translation linearly, rotation by
slerp); a static edge (from ``/tf_static``) holds at all times. A stamp before an edge's first
sample or after its last by no more than the tolerance takes that sample; further out, the
lookup fails, as it does for frames the tree does not connect.

Recordings hold far more transforms than a grasp session needs (a robot publishes its whole tree
at 50-100 Hz), so :class:`TransformCollector` keeps, per edge, only the samples that bracket the
stamps that will be looked up: memory grows with the number of queries, not the recording's
length, and the lookups are the ones the full sample set would give.

The tree is the one tf2 would keep, checked once, when the buffer is built
(:meth:`TransformCollector.buffer`):

- **One parent per frame.** A child frame published under two parents (static or moving) is a
  :class:`TreeError` naming the frame and its parents (tf2 would switch between them).
- **No cycle.** Parent links that close a loop are a :class:`TreeError` naming its frames in
  order.
- **Samples tf2 ignores are dropped and counted** (:attr:`TransformCollector.dropped`), never
  used: an empty frame id, a frame as its own parent, NaN or infinity, a translation farther
  than :data:`MAX_TRANSLATION` from the parent, or a quaternion whose squared norm is
  :data:`QUATERNION_TOLERANCE` or more from 1 (tf2's rule in ``BufferCore::setTransform``; an
  all-zero quaternion is one of them).
- **A static edge republished with a new value** (a new camera calibration) takes the new value
  from the new sample's stamp on (its header stamp, or its log time when that is zero); the
  first value also holds before it was published, as a latched static transform does. Every
  publication is kept until the buffer is made (a value republished, then a change stamped
  before it but logged after it: the republished value rules again from its stamp), so memory
  grows with the publications on ``/tf_static`` (a latched topic: a few per node start).

Quaternions and slerp come from :mod:`scipy.spatial.transform`; stamps are integer nanoseconds.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from .times import iso_time


def normalise_frame(frame: str) -> str:
    """A frame id as tf2 compares them: without a leading slash (ROS 1 wrote ``/base_link``)."""
    return frame.lstrip("/")


@dataclass(frozen=True)
class Transforms:
    """A batch of rigid transforms: ``rotation`` (n rotations) and ``translation`` (n, 3), m."""

    rotation: Rotation
    translation: np.ndarray

    @classmethod
    def identity(cls, n: int) -> Transforms:
        return cls(Rotation.identity(n), np.zeros((n, 3)))

    def __len__(self) -> int:
        return len(self.translation)

    def __getitem__(self, index: slice) -> Transforms:
        return Transforms(self.rotation[index], self.translation[index])

    def then(self, outer: Transforms) -> Transforms:
        """``outer ∘ self``: first this transform, then ``outer``."""
        return Transforms(
            outer.rotation * self.rotation,
            outer.rotation.apply(self.translation) + outer.translation,
        )

    def inverse(self) -> Transforms:
        inverse = self.rotation.inv()
        return Transforms(inverse, -inverse.apply(self.translation))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Points (n, k, 3): row i's k points moved by transform i."""
        points = np.asarray(points, dtype=float)
        n, k = points.shape[:2]
        matrices = self.rotation.as_matrix()  # (n, 3, 3)
        return np.einsum("nij,nkj->nki", matrices, points) + self.translation[:, None, :]


def quaternions(xyzw: np.ndarray) -> Rotation:
    """Rotations from (n, 4) quaternions (x, y, z, w); all zeros (an unset field) is identity.

    For orientations of detected boxes, which detectors leave unset; a TF sample with an all-zero
    quaternion is no rotation and is dropped instead (:func:`rejected`).
    """
    xyzw = np.array(xyzw, dtype=float).reshape(-1, 4)
    unset = ~np.any(xyzw, axis=1)
    xyzw[unset] = (0.0, 0.0, 0.0, 1.0)
    return Rotation.from_quat(xyzw)


#: tf2 ignores a transform whose quaternion's squared norm differs from 1 by this or more
#: (``QUATERNION_NORMALIZATION_TOLERANCE = 10e-3`` in geometry2's ``tf2/src/buffer_core.cpp``,
#: ``BufferCore::setTransformImpl``, ROS 1 and ROS 2 alike).
QUATERNION_TOLERANCE = 1e-2

#: A translation longer than this (m) is no pose of a frame relative to its parent. tf2 itself
#: rejects only NaN; this bound stops a corrupt 1e308 while keeping every frame a robot on or
#: around the Earth uses (REP 105's ``earth`` frame is about 6.4e6 m from the Earth's centre,
#: UTM northings reach 1e7 m).
MAX_TRANSLATION = 1e9

#: Why a TF sample was dropped: key -> what the sample had, completing "samples with ...".
DROP_REASONS = {
    "no_frame": "an empty frame id",
    "self": "a frame as its own parent",
    "not_finite": "NaN or infinity",
    "far": "a translation longer than 1e9 m",
    "quaternion": f"a quaternion whose squared norm is {QUATERNION_TOLERANCE:g} or more from 1",
}


def rejected(
    parent: str,
    child: str,
    translation: tuple[float, float, float],
    quaternion: tuple[float, float, float, float],
) -> str | None:
    """Why tf2 would not keep this sample (a key of :data:`DROP_REASONS`), or None.

    ``parent`` and ``child`` as :func:`normalise_frame` leaves them; ``translation`` in m.
    """
    if not parent or not child:
        return "no_frame"
    if parent == child:
        return "self"
    if not all(math.isfinite(v) for v in (*translation, *quaternion)):
        return "not_finite"
    x, y, z = translation
    if x * x + y * y + z * z > MAX_TRANSLATION**2:
        return "far"
    qx, qy, qz, qw = quaternion
    if not abs(qx * qx + qy * qy + qz * qz + qw * qw - 1.0) < QUATERNION_TOLERANCE:
        return "quaternion"
    return None


class TreeError(ValueError):
    """The transforms do not form a tree tf2 would keep: a frame with two parents, a cycle."""


@dataclass(frozen=True)
class EdgeSamples:
    """Samples of one edge, sorted by stamp: stamps (n,) ns, translations (n, 3) m, rotations
    (n). For a static edge, the values in force from each stamp on (the first also before)."""

    stamps: np.ndarray
    translations: np.ndarray
    rotations: Rotation


class TransformBuffer:
    """Transform lookups in one recording's tree.

    Parameters
    ----------
    static : dict
        ``(parent, child) -> EdgeSamples``: each value holds from its stamp until the next one;
        the first also before its stamp.
    dynamic : dict
        ``(parent, child) -> EdgeSamples``, interpolated between samples.
    tolerance_ns : int
        How far outside an edge's samples a stamp may lie and still take the nearest sample.
    """

    def __init__(
        self,
        static: dict[tuple[str, str], EdgeSamples],
        dynamic: dict[tuple[str, str], EdgeSamples],
        tolerance_ns: int,
    ) -> None:
        self._static = static
        self._dynamic = dynamic
        self._tolerance = int(tolerance_ns)
        self._neighbours: dict[str, list[str]] = {}
        for parent, child in dict.fromkeys([*static, *dynamic]):
            self._neighbours.setdefault(parent, []).append(child)
            self._neighbours.setdefault(child, []).append(parent)
        self._slerps: dict[tuple[str, str], Slerp] = {}
        self._parent = {child: parent for parent, child in dict.fromkeys([*static, *dynamic])}

    @property
    def frames(self) -> set[str]:
        return set(self._neighbours)

    def root_of(self, frame: str) -> str:
        """The top of ``frame``'s tree: its parent's parent's ..., as far as transforms go."""
        seen = {frame}
        while frame in self._parent and self._parent[frame] not in seen:
            frame = self._parent[frame]
            seen.add(frame)
        return frame

    def missing_link(self, source: str, target: str) -> str:
        """Why no chain of transforms joins ``source`` to ``target``, naming the frames a
        transform is missing between, and what to set instead."""
        if source not in self._neighbours:
            return (
                f"{source!r} is in no transform on the profile's tf_topics: record a transform "
                f"from {source!r} into the tree, or add the topic that has it to tf_topics"
            )
        if target not in self._neighbours:
            return (
                f"{target!r} is in no transform on the profile's tf_topics: set the profile's "
                f"frame to a frame of the tree (its top is {self.root_of(source)!r})"
            )
        top, other = self.root_of(source), self.root_of(target)
        return (
            f"{source!r} is in the tree under {top!r}, {target!r} in the one under {other!r}, "
            f"and no transform joins {top!r} and {other!r}: record one, or set the profile's "
            f"frame to a frame under {top!r}"
        )

    def path(self, source: str, target: str) -> list[str] | None:
        """The frames from ``source`` to ``target`` (both included), or None if unconnected."""
        if source == target:
            return [source]
        previous: dict[str, str] = {source: source}
        queue = deque([source])
        while queue:
            frame = queue.popleft()
            for neighbour in self._neighbours.get(frame, ()):
                if neighbour not in previous:
                    previous[neighbour] = frame
                    if neighbour == target:
                        path = [target]
                        while path[-1] != source:
                            path.append(previous[path[-1]])
                        return path[::-1]
                    queue.append(neighbour)
        return None

    def lookup(
        self, target: str, source: str, stamps: np.ndarray
    ) -> tuple[Transforms, list[str | None]]:
        """Transforms taking points in ``source`` to ``target`` at each stamp (ns).

        Returns the transforms (identity where a lookup failed) and, per stamp, None or the
        reason it failed (one sentence naming both frames and the stamp).
        """
        stamps = np.asarray(stamps, dtype=np.int64)
        n = len(stamps)
        path = self.path(source, target)
        if path is None:
            why = self.missing_link(source, target)
            problem = f"no transform from frame {source!r} to {target!r} at"
            return Transforms.identity(n), [f"{problem} {iso_time(int(s))}: {why}" for s in stamps]
        total = Transforms.identity(n)
        problems: list[str | None] = [None] * n
        for child, parent in zip(path, path[1:], strict=False):
            if (parent, child) in self._dynamic or (parent, child) in self._static:
                step, failed = self._edge(parent, child, stamps)
            else:  # walking down the tree: the inverse of the parent -> child edge
                step, failed = self._edge(child, parent, stamps)
                step = step.inverse()
            total = total.then(step)
            for i, reason in failed.items():
                if problems[i] is None:
                    problems[i] = (
                        f"no transform from frame {source!r} to {target!r} at stamp "
                        f"{iso_time(int(stamps[i]))}: {reason}"
                    )
        return total, problems

    def _edge(
        self, parent: str, child: str, stamps: np.ndarray
    ) -> tuple[Transforms, dict[int, str]]:
        """The edge's transforms (child -> parent) at the stamps, and the failed indices."""
        n = len(stamps)
        samples = self._dynamic.get((parent, child))
        if samples is None:
            static = self._static[(parent, child)]
            # The value published last at or before each stamp; the first one before them all.
            k = np.searchsorted(static.stamps, stamps, side="right") - 1
            k = np.clip(k, 0, len(static.stamps) - 1)
            return Transforms(static.rotations[k], static.translations[k]), {}
        first, last = int(samples.stamps[0]), int(samples.stamps[-1])
        failed: dict[int, str] = {}
        for i, stamp in enumerate(stamps):
            gap = max(first - int(stamp), int(stamp) - last)
            if gap > self._tolerance:
                failed[i] = (
                    f"{parent!r} -> {child!r} has transforms from {iso_time(first)} to "
                    f"{iso_time(last)}, {gap / 1e9:.3f} s away (tf_tolerance "
                    f"{self._tolerance / 1e9:g} s)"
                )
        clamped = np.clip(stamps, first, last)
        if len(samples.stamps) == 1:
            return Transforms(
                Rotation.concatenate([samples.rotations] * n) if n else Rotation.identity(0),
                np.tile(samples.translations[0], (n, 1)),
            ), failed
        # Times relative to the first sample keep nanosecond resolution in float64.
        offsets = (samples.stamps - first).astype(float)
        at = (clamped - first).astype(float)
        slerp = self._slerps.get((parent, child))
        if slerp is None:
            slerp = self._slerps[(parent, child)] = Slerp(offsets, samples.rotations)
        translation = np.column_stack(
            [np.interp(at, offsets, samples.translations[:, axis]) for axis in range(3)]
        )
        return Transforms(slerp(at), translation), failed


Edge = tuple[str, str]
#: A transform's value: (translation (x, y, z) m, quaternion (x, y, z, w)).
Value = tuple[tuple[float, ...], tuple[float, ...]]


@dataclass(frozen=True)
class Link:
    """One frame of the tree and its parent (None: a root, the parent of others only).

    ``kind``: ``static`` (``/tf_static``), ``moving`` (``/tf``) or ``root``. ``samples``: the
    samples kept (after the dropped ones), ``first``/``last``: their stamps, ns. ``reaches``: a
    chain of transforms connects the frame to the frame asked about (the profile's).
    """

    frame: str
    parent: str | None
    kind: str
    samples: int
    first: int | None
    last: int | None
    reaches: bool


@dataclass(frozen=True)
class StaticChange:
    """A static edge that took more than one value: the stamps (ns) from which each applies
    (the first: when the first value was published; it also holds before)."""

    parent: str
    child: str
    stamps: tuple[int, ...]


@dataclass(frozen=True)
class TreeSummary:
    """What a recording's transforms hold, for ``info``: the links (one per frame and parent,
    roots too), the static edges that changed, the samples dropped (reason key -> count, and a
    sentence), and what makes it no tree tf2 would keep (None when it is one)."""

    links: tuple[Link, ...]
    static_changes: tuple[StaticChange, ...]
    dropped: dict[str, int]
    dropped_why: str
    problem: str | None


class TransformCollector:
    """Gathers a recording's transforms, keeping per edge only what lookups at ``queries`` need.

    The stamps to be looked up split time into buckets (q_{j-1}, q_j]. Of the samples of one
    edge in one bucket only the earliest (the sample after q_{j-1}) and the latest (the sample
    at or before q_j) can bracket a query, so only those two are kept; the first and last
    samples of the edge are among them, for the tolerance check. A static edge keeps every
    publication (one per stamp, the later message), reduced to its changes of value when the
    buffer is made. Samples tf2 would ignore are counted in :attr:`dropped` (reason key
    of :data:`DROP_REASONS` -> count) and kept nowhere.
    """

    def __init__(self, queries: np.ndarray) -> None:
        self._queries = sorted({int(q) for q in queries})
        # (parent, child) -> {stamp: value}, every publication (a stamp twice: the later one).
        self._static: dict[Edge, dict[int, Value]] = {}
        # (parent, child) -> {bucket: [(stamp, t, q) earliest, (stamp, t, q) latest]}
        self._dynamic: dict[Edge, dict[int, list]] = {}
        self._samples: Counter[Edge] = Counter()  # samples kept per edge, counted only
        self.dropped: Counter[str] = Counter()
        self._first_dropped: dict[str, str] = {}  # reason -> the first such sample, in words

    def add(
        self,
        parent: str,
        child: str,
        stamp: int,
        translation: tuple[float, float, float],
        quaternion: tuple[float, float, float, float],
        static: bool,
    ) -> bool:
        """One transform: the pose of ``child`` in ``parent`` at ``stamp`` (ns).

        Returns False (and counts it) for a sample tf2 would ignore (:func:`rejected`).
        """
        edge = (normalise_frame(parent), normalise_frame(child))
        why = rejected(*edge, translation, quaternion)
        if why is not None:
            self.dropped[why] += 1
            self._first_dropped.setdefault(why, f"{edge[0]!r} -> {edge[1]!r} at {iso_time(stamp)}")
            return False
        self._samples[edge] += 1
        if static:
            value = (tuple(map(float, translation)), tuple(map(float, quaternion)))
            self._add_static(edge, stamp, value)
            return True
        sample = (stamp, translation, quaternion)
        bucket = bisect.bisect_left(self._queries, stamp)
        buckets = self._dynamic.setdefault(edge, {})
        kept = buckets.get(bucket)
        if kept is None:
            buckets[bucket] = [sample, sample]
            return True
        # A stamp published twice: the later message, at either end of the bucket.
        if stamp <= kept[0][0]:
            kept[0] = sample
        if stamp >= kept[1][0]:
            kept[1] = sample
        return True

    def _add_static(self, edge: Edge, stamp: int, value: Value) -> None:
        """A static value from ``stamp`` on (the same stamp published twice: the later one)."""
        self._static.setdefault(edge, {})[stamp] = value

    def _static_changes(self, edge: Edge) -> list[tuple[int, Value]]:
        """An edge's static values in stamp order, each where it starts to differ from the one
        before: ``(stamp, value)``, the first also in force before its stamp."""
        changes: list[tuple[int, Value]] = []
        for stamp, value in sorted(self._static[edge].items()):
            if not changes or changes[-1][1] != value:
                changes.append((stamp, value))
        return changes

    @property
    def dropped_why(self) -> str:
        """The dropped samples in words ("" when none), each reason with its first sample."""
        if not self.dropped:
            return ""
        parts = [
            f"{count} with {DROP_REASONS[why]} (first {self._first_dropped[why]})"
            for why, count in sorted(self.dropped.items(), key=lambda item: -item[1])
        ]
        total = sum(self.dropped.values())
        return f"{total} TF sample{'s' if total > 1 else ''} dropped, as tf2 would: " + "; ".join(
            parts
        )

    def _edges(self) -> dict[Edge, bool]:
        """Every edge, and whether it is static (an edge on both /tf and /tf_static moves)."""
        edges = {edge: True for edge in self._static}
        edges.update(dict.fromkeys(self._dynamic, False))
        return edges

    def _span(self, edge: Edge) -> tuple[int, int]:
        """The first and last stamps (ns) of an edge's samples."""
        if edge in self._dynamic:
            kept = self._dynamic[edge].values()
            return min(k[0][0] for k in kept), max(k[1][0] for k in kept)
        changes = self._static_changes(edge)
        return changes[0][0], changes[-1][0]

    def check(self) -> None:
        """Raise :class:`TreeError` unless every frame has one parent and no parents loop."""
        edges = self._edges()
        parents: dict[str, list[str]] = {}
        for parent, child in sorted(edges):
            parents.setdefault(child, []).append(parent)
        for child, of in sorted(parents.items()):
            if len(of) > 1:
                listed = [
                    f"{p!r} ({'static' if edges[(p, child)] else 'moving'}, from stamp "
                    f"{iso_time(self._span((p, child))[0])})"
                    for p in of
                ]
                count = "two" if len(of) == 2 else str(len(of))
                raise TreeError(
                    f"frame {child!r} has {count} parents: {', '.join(listed[:-1])} and "
                    f"{listed[-1]}; tf2 keeps one parent per frame"
                )
        parent_of = {child: of[0] for child, of in parents.items()}
        done: set[str] = set()
        for start in sorted(parent_of):
            walked: dict[str, int] = {}  # frame -> its place on the walk up from start
            frame = start
            while frame in parent_of and frame not in done:
                if frame in walked:
                    loop = list(walked)[walked[frame] :][::-1]  # parent -> child order
                    first = loop.index(min(loop))
                    loop = loop[first:] + loop[:first]
                    names = " -> ".join(repr(f) for f in [*loop, loop[0]])
                    raise TreeError(
                        f"the transform tree has a cycle: {names} (each frame the parent of "
                        "the next); tf2 needs a tree"
                    )
                walked[frame] = len(walked)
                frame = parent_of[frame]
            done.update(walked)

    def buffer(self, tolerance_ns: int) -> TransformBuffer:
        """The buffer for lookups; :class:`TreeError` if the transforms form no tree."""
        self.check()
        dynamic = {}
        for edge, buckets in self._dynamic.items():
            by_stamp: dict[int, tuple] = {}
            for earliest, latest in buckets.values():
                by_stamp[earliest[0]] = earliest
                by_stamp[latest[0]] = latest  # a stamp published twice: the later message
            stamps = sorted(by_stamp)
            dynamic[edge] = EdgeSamples(
                stamps=np.array(stamps, dtype=np.int64),
                translations=np.array([by_stamp[s][1] for s in stamps], dtype=float),
                rotations=Rotation.from_quat(np.array([by_stamp[s][2] for s in stamps])),
            )
        static = {}
        for edge in self._static:
            changes = self._static_changes(edge)
            static[edge] = EdgeSamples(
                stamps=np.array([c[0] for c in changes], dtype=np.int64),
                translations=np.array([c[1][0] for c in changes], dtype=float),
                rotations=Rotation.from_quat(np.array([c[1][1] for c in changes], dtype=float)),
            )
        return TransformBuffer(static, dynamic, tolerance_ns)

    def summary(self, frame: str) -> TreeSummary:
        """The tree as collected, for a description: links, whether each reaches ``frame``,
        static changes, dropped samples, and the :class:`TreeError` it would raise, in words."""
        edges = self._edges()
        neighbours: dict[str, set[str]] = {}
        for parent, child in edges:
            neighbours.setdefault(parent, set()).add(child)
            neighbours.setdefault(child, set()).add(parent)
        frame = normalise_frame(frame)
        reached, queue = {frame}, deque([frame])
        while queue:
            for neighbour in neighbours.get(queue.popleft(), ()):
                if neighbour not in reached:
                    reached.add(neighbour)
                    queue.append(neighbour)
        children = {child for _, child in edges}
        links = [
            Link(
                child,
                parent,
                "static" if static else "moving",
                self._samples[(parent, child)],
                *self._span((parent, child)),
                child in reached,
            )
            for (parent, child), static in edges.items()
        ]
        links += [
            Link(root, None, "root", 0, None, None, root in reached)
            for root in {parent for parent, _ in edges} - children
        ]
        # Each root, then the frames below it, depth first (siblings by name); frames on a
        # cycle, which no root reaches, last.
        below: dict[str | None, list[Link]] = {}
        for link in sorted(links, key=lambda link: link.frame):
            below.setdefault(link.parent, []).append(link)
        ordered: list[Link] = []
        stack = below.get(None, [])[::-1]
        while stack:
            link = stack.pop()
            if link in ordered:  # a frame with two parents, reached twice
                continue
            ordered.append(link)
            stack += below.get(link.frame, [])[::-1]
        links = ordered + sorted(set(links) - set(ordered), key=lambda k: (k.frame, k.parent))
        by_edge = {edge: self._static_changes(edge) for edge in sorted(self._static)}
        changes = tuple(
            StaticChange(parent, child, tuple(c[0] for c in found))
            for (parent, child), found in by_edge.items()
            if len(found) > 1
        )
        try:
            self.check()
            problem = None
        except TreeError as error:
            problem = str(error)
        return TreeSummary(tuple(links), changes, dict(self.dropped), self.dropped_why, problem)
