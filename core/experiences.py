"""Experiences in memory: N action attempts as numpy arrays, whatever file they came from."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .relations import centres_of, half_sizes_of


@dataclass(frozen=True)
class Experiences:
    """N grasp attempts, as numpy arrays.

    Attributes
    ----------
    episode_id, action, object_type : ndarray
        ``(N,)`` str.
    stamp : ndarray
        ``(N,)`` datetime64[ns], UTC.
    gripper : ndarray
        ``(N, 3)`` commanded gripper position, metres, robot base frame.
    boxes : ndarray
        ``(N, 6)`` detected handle box (min_x, min_y, min_z, max_x, max_y, max_z), metres.
    success : ndarray
        ``(N,)`` bool; meaningful where ``labelled``.
    labelled : ndarray
        ``(N,)`` bool, the outcome is known.
    mode : ndarray
        ``(N,)`` str, "" where the row has none.
    failure_relations : tuple[tuple[str, ...] | None, ...]
        per row, the ground-truth relation names, or None where not annotated.
    synthetic : ndarray
        ``(N,)`` bool.
    source_episode_id : ndarray
        ``(N,)`` object, str or None.
    source : ndarray
        ``(N,)`` str, the file each row was read from.
    extra : mapping of str to ndarray
        ``(N,)`` float columns an action needs beyond the gripper position and the box (an
        object grasp's ``gripper_yaw`` and ``object_yaw``, radians; a pull's ``distance``,
        metres, and ``duration``, seconds); empty for the handle grasp.
    """

    episode_id: np.ndarray
    stamp: np.ndarray
    action: np.ndarray
    object_type: np.ndarray
    gripper: np.ndarray
    boxes: np.ndarray
    success: np.ndarray
    labelled: np.ndarray
    mode: np.ndarray
    failure_relations: tuple[tuple[str, ...] | None, ...]
    synthetic: np.ndarray
    source_episode_id: np.ndarray
    source: np.ndarray
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.episode_id)

    def take(self, rows: np.ndarray) -> Experiences:
        """The rows selected by an index or boolean array."""
        rows = np.flatnonzero(rows) if np.asarray(rows).dtype == bool else np.asarray(rows)
        return Experiences(**{name: _rows_of(value, rows) for name, value in self.__dict__.items()})

    @property
    def failed(self) -> np.ndarray:
        """``(N,)`` bool: labelled failures."""
        return self.labelled & ~self.success

    @property
    def centres(self) -> np.ndarray:
        """``(N, 3)`` the centres of the detected boxes, metres."""
        return centres_of(self.boxes)

    @property
    def params(self) -> np.ndarray:
        """``(N, 3)`` the gripper relative to its box centre, metres: the action parameters."""
        return self.gripper - self.centres

    @property
    def half_sizes(self) -> np.ndarray:
        """``(N, 3)`` half the detected box sizes, metres."""
        return half_sizes_of(self.boxes)


def _rows_of(value, rows: np.ndarray):
    if isinstance(value, tuple):
        return tuple(value[i] for i in rows)
    if isinstance(value, Mapping):
        return {name: column[rows] for name, column in value.items()}
    return value[rows]


def concatenate_rows(parts: Sequence[Experiences]) -> Experiences:
    """The rows of several sets of experiences, in order; the ``extra`` columns of them all
    (NaN in the rows of a part that has none of a column)."""
    if len(parts) == 1:
        return parts[0]
    fields = {}
    for name, value in parts[0].__dict__.items():
        if isinstance(value, tuple):
            fields[name] = tuple(v for part in parts for v in getattr(part, name))
        elif isinstance(value, Mapping):
            # Every part's columns; a part without one (another action's rows) gets NaN there.
            columns = dict.fromkeys(column for part in parts for column in part.extra)
            fields[name] = {
                column: np.concatenate(
                    [part.extra.get(column, np.full(len(part), np.nan)) for part in parts]
                )
                for column in columns
            }
        else:
            fields[name] = np.concatenate([getattr(part, name) for part in parts])
    return Experiences(**fields)


#: The start a recording's episode id carries (``grasps-20260210T140014-00001``), or the
#: 8-hex content digest older versions gave a recording whose name another shared
#: (``grasps-1a2b3c4d-00001``), just before the goal number.
_RECORDING_START = re.compile(r"-(?:\d{8}T\d{6}|[0-9a-f]{8})(?=-\d+$)")


def episode_key(episode_id: str) -> str:
    """An episode id as it was before recordings' ids carried their start
    (``grasps-00001``): what keys a failure's random stream, so that its draws do not change.
    An id of another form is returned as it is."""
    return _RECORDING_START.sub("", episode_id)


def stream_keys(experiences: Experiences) -> tuple[str, ...]:
    """What names each row for its random stream: its stamp (ns) and :func:`episode_key`.

    Not its numbers: the same attempt read from a recording and from a table agrees only to
    rounding.
    """
    stamps = experiences.stamp.astype("datetime64[ns]").astype("int64").tolist()
    ids = experiences.episode_id.tolist()
    return tuple(f"{t}|{episode_key(str(e))}" for t, e in zip(stamps, ids, strict=True))


def simulated_experiences(
    detected_boxes: np.ndarray,
    commanded: np.ndarray,
    success: np.ndarray,
    failure_relations: Sequence[tuple[str, ...]],
    start_ns: int,
    period_ns: int,
    prefix: str = "sim",
) -> Experiences:
    """Experience rows for simulated attempts, one every ``period_ns`` from ``start_ns``."""
    n = len(success)
    return Experiences(
        episode_id=np.array([f"{prefix}-{i:05d}" for i in range(n)], dtype=object),
        stamp=(start_ns + period_ns * np.arange(n, dtype=np.int64)).astype("datetime64[ns]"),
        action=np.full(n, "grasp_handle", dtype=object),
        object_type=np.full(n, "DrawerHandle", dtype=object),
        gripper=np.asarray(commanded, dtype=float),
        boxes=np.asarray(detected_boxes, dtype=float),
        success=np.asarray(success, dtype=bool),
        labelled=np.ones(n, dtype=bool),
        mode=np.full(n, "", dtype=object),
        failure_relations=tuple(
            None if s else tuple(r) for s, r in zip(success, failure_relations, strict=True)
        ),
        synthetic=np.zeros(n, dtype=bool),
        source_episode_id=np.full(n, None, dtype=object),
        source=np.full(n, "", dtype=object),
    )
