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

Quaternions and slerp come from :mod:`scipy.spatial.transform`; stamps are integer nanoseconds.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def normalise_frame(frame: str) -> str:
    """A frame id as tf2 compares them: without a leading slash (ROS 1 wrote ``/base_link``)."""
    return frame.lstrip("/")


def seconds(stamp_ns: int) -> str:
    """A stamp in seconds with nanosecond digits, for messages."""
    return f"{stamp_ns // 10**9}.{stamp_ns % 10**9:09d} s"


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
    """Rotations from (n, 4) quaternions (x, y, z, w); all zeros (an unset field) is identity."""
    xyzw = np.array(xyzw, dtype=float).reshape(-1, 4)
    unset = ~np.any(xyzw, axis=1)
    xyzw[unset] = (0.0, 0.0, 0.0, 1.0)
    return Rotation.from_quat(xyzw)


@dataclass(frozen=True)
class EdgeSamples:
    """Samples of one edge, sorted by stamp: stamps (n,) ns, translations (n, 3), quaternions
    (n, 4) x, y, z, w."""

    stamps: np.ndarray
    translations: np.ndarray
    rotations: Rotation


class TransformBuffer:
    """Transform lookups in one recording's tree.

    Parameters
    ----------
    static : dict
        ``(parent, child) -> (translation (3,), quaternion (4,))``, valid at all times.
    dynamic : dict
        ``(parent, child) -> EdgeSamples``.
    tolerance_ns : int
        How far outside an edge's samples a stamp may lie and still take the nearest sample.
    """

    def __init__(
        self,
        static: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]],
        dynamic: dict[tuple[str, str], EdgeSamples],
        tolerance_ns: int,
    ) -> None:
        self._static = static
        self._dynamic = dynamic
        self._tolerance = int(tolerance_ns)
        self._neighbours: dict[str, list[str]] = {}
        for parent, child in [*static, *dynamic]:
            self._neighbours.setdefault(parent, []).append(child)
            self._neighbours.setdefault(child, []).append(parent)
        self._slerps: dict[tuple[str, str], Slerp] = {}

    @property
    def frames(self) -> set[str]:
        return set(self._neighbours)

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
            known = (
                "it is not in the transform tree"
                if source not in self._neighbours
                else ("no chain of transforms connects them")
            )
            problem = f"no transform from frame {source!r} to {target!r} ({known})"
            return Transforms.identity(n), [f"{problem} at stamp {seconds(int(s))}" for s in stamps]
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
                        f"{seconds(int(stamps[i]))}: {reason}"
                    )
        return total, problems

    def _edge(
        self, parent: str, child: str, stamps: np.ndarray
    ) -> tuple[Transforms, dict[int, str]]:
        """The edge's transforms (child -> parent) at the stamps, and the failed indices."""
        n = len(stamps)
        samples = self._dynamic.get((parent, child))
        if samples is None:
            translation, quaternion = self._static[(parent, child)]
            return Transforms(
                quaternions(np.tile(quaternion, (n, 1))), np.tile(translation, (n, 1))
            ), {}
        first, last = int(samples.stamps[0]), int(samples.stamps[-1])
        failed: dict[int, str] = {}
        for i, stamp in enumerate(stamps):
            gap = max(first - int(stamp), int(stamp) - last)
            if gap > self._tolerance:
                failed[i] = (
                    f"{parent!r} -> {child!r} has transforms from {seconds(first)} to "
                    f"{seconds(last)}, {gap / 1e9:.3f} s away (tf_tolerance "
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


class TransformCollector:
    """Gathers a recording's transforms, keeping per edge only what lookups at ``queries`` need.

    The stamps to be looked up split time into buckets (q_{j-1}, q_j]. Of the samples of one
    edge in one bucket only the earliest (the sample after q_{j-1}) and the latest (the sample
    at or before q_j) can bracket a query, so only those two are kept; the first and last
    samples of the edge are among them, for the tolerance check.
    """

    def __init__(self, queries: np.ndarray) -> None:
        self._queries = sorted({int(q) for q in queries})
        self._static: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
        # (parent, child) -> {bucket: [(stamp, t, q) earliest, (stamp, t, q) latest]}
        self._dynamic: dict[tuple[str, str], dict[int, list]] = {}

    def add(
        self,
        parent: str,
        child: str,
        stamp: int,
        translation: tuple[float, float, float],
        quaternion: tuple[float, float, float, float],
        static: bool,
    ) -> None:
        """One transform: the pose of ``child`` in ``parent`` at ``stamp`` (ns)."""
        edge = (normalise_frame(parent), normalise_frame(child))
        if static:
            # /tf_static is latched: a later message replaces the edge.
            self._static[edge] = (np.array(translation), np.array(quaternion))
            return
        sample = (stamp, translation, quaternion)
        bucket = bisect.bisect_left(self._queries, stamp)
        buckets = self._dynamic.setdefault(edge, {})
        kept = buckets.get(bucket)
        if kept is None:
            buckets[bucket] = [sample, sample]
            return
        if stamp < kept[0][0]:
            kept[0] = sample
        if stamp >= kept[1][0]:
            kept[1] = sample

    def buffer(self, tolerance_ns: int) -> TransformBuffer:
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
                rotations=quaternions(np.array([by_stamp[s][2] for s in stamps], dtype=float)),
            )
        return TransformBuffer(self._static, dynamic, tolerance_ns)
