"""Grasp experiences from a robot recording, whatever its container (MCAP, ROS 1 bag, rosbag2).

A container reader (:mod:`.mcap_reader`, :mod:`.rosbag_reader`) implements :class:`Recording`:
it delivers the decoded messages of the topics asked for. This module turns those messages into
experiences through a topic profile:

- **Segmentation.** An attempt is one goal pose, the last detection array at or before it (by
  log time), and the first outcome after it and before the next goal; the annotation, if any,
  likewise. Goals without a detection or outcome are skipped and counted.
- **Frames.** A goal or detection whose ``header.frame_id`` is not the profile's frame is moved
  into it through the recording's own ``/tf`` and ``/tf_static`` at the message's header stamp
  (a zero stamp means the log time), see :mod:`.transforms`. Transforms are read in a second
  pass, only when some message needs them, and only the samples around the needed stamps are
  kept.
- **Boxes.** A detected box (a centre pose and a size, so an oriented box in its frame) becomes
  the axis-aligned box of its eight corners in the profile frame; the handle used is the box
  whose centre is nearest the robot (the profile frame's origin), decided after the transform.
- **Other actions' quantities** (the raw columns of the profile's action,
  ``formats.experiences.layout_of``). An angle parameter's two columns are the rotations about
  its axis, in the profile frame, of the goal pose's orientation (the gripper's:
  ``gripper_yaw``) and of the chosen box's centre orientation (the object's: ``object_yaw``),
  radians in (-π, π]; a scalar's column is the ``data`` of the message on its
  ``quantity_topics`` topic nearest the goal's log time, of those nearer to it than to the
  previous or the next goal (halfway between two goals: the later one's); a goal without one
  is skipped and counted, ``without_quantity``. An action whose
  library makes its modes of a quantity (``mode_rule``) gets them as the rows' ``mode``.
"""

from __future__ import annotations

import bisect
import contextlib
import json
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .experiences import Experiences, concatenate
from .profile import HSR_HANDLE_GRASP, TopicProfile
from .times import iso_time
from .transforms import (
    TransformBuffer,
    TransformCollector,
    TreeError,
    normalise_frame,
    quaternions,
)

#: ``sink(topic, log_time_ns, decoded_message)``: where a recording delivers its messages.
Sink = Callable[[str, int, Any], None]

#: Stands for a message of a damaged chunk (``--salvage``): its time is known, its content not.
LOST = object()


class Recording(ABC):
    """One recording: a file, or the files of one bag folder or split bag, read as a whole.

    ``source`` names it in reports and errors; ``name`` and :meth:`start_ns` make the prefix
    of its episode ids (:meth:`episode_prefix`). A recording may hold resources while it is
    read (a staged copy of a bag); :meth:`close`, or ``with recording:``, releases them.
    """

    source: Path
    name: str

    @abstractmethod
    def start_ns(self) -> int:
        """The log time of the recording's first message, ns since the epoch (UTC), as its
        container states it (what ``mcap info`` and ``ros2 bag info`` show as its start)."""

    def episode_prefix(self) -> str:
        """``<name>-<start>``: the start as UTC ``YYYYmmddTHHMMSS`` (``grasps-20260210T140014``),
        so that two recordings of one name get different ids whatever else is read."""
        import time

        if "_episode_prefix" not in self.__dict__:  # asked once per attempt: the start once
            start = time.gmtime(self.start_ns() // 10**9)
            self._episode_prefix = f"{self.name}-{time.strftime('%Y%m%dT%H%M%S', start)}"
        return self._episode_prefix

    def close(self) -> None:  # noqa: B027 - most readers hold nothing between reads
        """Release what reading holds (nothing, unless a reader says otherwise)."""

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    @abstractmethod
    def read(self, topics: Sequence[str], sink: Sink, salvage: bool) -> str:
        """Deliver every message of ``topics`` to ``sink`` (in any order).

        Returns what ``salvage`` had to skip ("" when nothing). Raises InputError.
        """

    @abstractmethod
    def topic_types(self) -> dict[str, str]:
        """Every topic of the recording with its message type."""

    def file_of(self, topic: str) -> Path:
        """The file to name in an error about a message on ``topic``."""
        return self.source


@dataclass(frozen=True)
class ExtractionReport:
    """What reading one recording found and skipped."""

    source: str
    goals: int = 0
    skipped_without_outcome: int = 0
    skipped_without_detection: int = 0
    skipped_unknown_outcome: int = 0
    skipped_damaged: int = 0  # attempts whose messages sat in a damaged chunk (--salvage)
    skipped_untransformable: int = 0  # attempts whose frames had no transform (--salvage)
    salvage: str = ""  # what --salvage could not read, "" when the file was intact
    #: TF samples dropped as tf2 drops them (NaN or infinity, a quaternion not of unit norm,
    #: ...: ``transforms.DROP_REASONS``), never used; 0 when no transform was read.
    dropped_transforms: int = 0
    #: Those samples in words, each reason with its count and first sample ("" when none).
    dropped_transforms_why: str = ""
    #: The outcome strings that were neither the success nor the failure string, with counts.
    unknown_outcomes: tuple[tuple[str, int], ...] = ()
    #: Goals without a message on a quantity topic of theirs (a pull's distance or duration).
    skipped_without_quantity: int = 0
    #: The action its attempts are of (the profile's it was read with).
    action: str = ""

    def skipped(self) -> dict[str, int]:
        """Attempts skipped, per reason (every reason, zero included, but ``without_quantity``
        only when some were: recordings of actions without quantities never have one), as
        ``--json`` gives it."""
        skipped = {
            "without_outcome": self.skipped_without_outcome,
            "without_detection": self.skipped_without_detection,
            "unknown_outcome": self.skipped_unknown_outcome,
            "damaged": self.skipped_damaged,
            "untransformable": self.skipped_untransformable,
        }
        if self.skipped_without_quantity:
            skipped["without_quantity"] = self.skipped_without_quantity
        return skipped


def skipped_attempts(reports: Sequence[ExtractionReport]) -> dict[str, int]:
    """The attempts the recordings skipped, summed per reason over ``reports``."""
    total = ExtractionReport(source="").skipped()
    for report in reports:
        for reason, count in report.skipped().items():
            total[reason] = total.get(reason, 0) + count
    return total


class FieldError(Exception):
    """A message lacks a field the profile needs, or holds a non-finite number there."""


_PATHS: dict[str, tuple[str, ...]] = {}  # dotted path -> its names, split once


def get_field(message: Any, path: str) -> Any:
    """A field by dotted path, from decoded ROS objects or JSON dicts alike."""
    value = message
    names = _PATHS.get(path)
    if names is None:
        names = _PATHS[path] = tuple(path.split("."))
    for name in names:
        try:
            value = value[name] if isinstance(value, dict) else getattr(value, name)
        except (KeyError, AttributeError, TypeError):
            raise FieldError(f"no field {path!r}") from None
    return value


def _numbers(message: Any, path: str, axes: str) -> tuple[float, ...]:
    """The named components of a field (``xyz`` of a Point, ``xyzw`` of a Quaternion), finite."""
    v = get_field(message, path)
    raw = [get_field(v, axis) for axis in axes]
    # Numbers only: a JSON string or boolean is not a coordinate (float() would take both).
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in raw):
        raise FieldError(f"field {path!r} is not numeric")
    values = tuple(float(x) for x in raw)
    if not all(np.isfinite(values)):
        raise FieldError(f"field {path!r} holds NaN or infinity")
    return values


def vector(message: Any, path: str) -> tuple[float, float, float]:
    return _numbers(message, path, "xyz")  # type: ignore[return-value]


def quaternion(message: Any, path: str) -> tuple[float, float, float, float]:
    return _numbers(message, path, "xyzw")  # type: ignore[return-value]


_SECONDS = ("sec", "secs")  # ROS 2 / JSON, ROS 1
_NANOSECONDS = ("nanosec", "nsec", "nsecs")


def stamp_ns(header: Any, log_time: int) -> int:
    """A header's stamp in ns; a zero stamp (unset) is the message's log time."""
    stamp = get_field(header, "stamp")
    parts = []
    for names in (_SECONDS, _NANOSECONDS):
        for name in names:
            with contextlib.suppress(FieldError):
                parts.append(get_field(stamp, name))
                break
        else:
            raise FieldError(f"no field 'header.stamp.{names[0]}'")
    total = time_ns(parts[0], parts[1], "header.stamp")
    return total if total else log_time


#: Seconds of a stamp are below this (the year 2242): a nanosecond count then fits in int64.
MAX_STAMP_SECONDS = 2**33


def time_ns(sec: Any, nanosec: Any, what: str = "stamp") -> int:
    """A ROS/Foxglove time (whole seconds, nanoseconds) in ns, checked: both integral numbers
    (an integral float too, as JSON may write them), ``0 <= sec < 2**33``, ``0 <= nanosec <
    10**9``. FieldError otherwise (a string, a list, a bool, NaN, 1e300, a fraction)."""
    for value in (sec, nanosec):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise FieldError(f"{what} is not numeric")
        if isinstance(value, float) and not value.is_integer():
            raise FieldError(f"{what} holds a fraction or is not finite")
    if not (0 <= sec < MAX_STAMP_SECONDS and 0 <= nanosec < 10**9):
        raise FieldError(f"{what} is out of range")
    return int(sec) * 10**9 + int(nanosec)


@dataclass
class _Stream:
    """Decoded messages of one topic, in log-time order."""

    times: list[int] = field(default_factory=list)
    messages: list[Any] = field(default_factory=list)

    def add(self, time: int, message: Any) -> None:
        self.times.append(time)
        self.messages.append(message)

    def sort(self) -> None:
        order = sorted(range(len(self.times)), key=self.times.__getitem__)
        self.times = [self.times[i] for i in order]
        self.messages = [self.messages[i] for i in order]

    def last_at_or_before(self, time: int) -> int | None:
        i = bisect.bisect_right(self.times, time) - 1
        return i if i >= 0 else None

    def nearest_in(self, time: int, start: int, end: int) -> int | None:
        """The message nearest ``time`` with ``start <= t < end`` (the earlier of two as
        near), or None."""
        i = bisect.bisect_left(self.times, time)
        found = []
        if i < len(self.times) and self.times[i] < end:
            found.append(i)
        if i > 0 and self.times[i - 1] >= start:
            found.append(i - 1)
        if not found:
            return None
        return min(found, key=lambda j: (abs(self.times[j] - time), self.times[j]))

    def first_in(self, start: int, end: int) -> int | None:
        """First message with start <= time < end."""
        i = bisect.bisect_left(self.times, start)
        return i if i < len(self.times) and self.times[i] < end else None


class _Skip(Exception):
    """An attempt that cannot be formed; ``reason`` is the counter it goes to, ``seen`` the
    outcome string that was not known (``reason == "unknown"``)."""

    def __init__(self, reason: str, seen: str = "") -> None:
        self.reason = reason
        self.seen = seen


# Outcomes. The outcome topic may carry a string (std_msgs/String: the profile's success and
# failure strings), a boolean (std_msgs/Bool: true is success), or an action's status: a
# GoalStatusArray (ROS 2 action_msgs, ROS 1 actionlib_msgs) or a result with a ``status``
# (ROS 2 ``…/action/…_GetResult_Response``, ROS 1 ``…ActionResult``). Each message becomes the
# outcomes it announces, in order: a status array announces each goal the first time it is
# seen in a terminal state (the arrays repeat a finished goal's status for a while), and
# non-terminal statuses (accepted, executing, …) announce nothing.

#: Terminal goal states -> success, in ROS 2 (action_msgs/GoalStatus) and ROS 1
#: (actionlib_msgs/GoalStatus) numbering.
ROS2_TERMINAL = {4: True, 5: False, 6: False}  # SUCCEEDED, CANCELED, ABORTED
ROS1_TERMINAL = {3: True, 2: False, 4: False, 5: False, 8: False, 9: False}
# ROS 1: SUCCEEDED; PREEMPTED, ABORTED, REJECTED, RECALLED, LOST

#: What the outcome topic may carry, for errors.
OUTCOME_TYPES = (
    "std_msgs/String, std_msgs/Bool, action_msgs/GoalStatusArray, "
    "actionlib_msgs/GoalStatusArray, or an action result with a status"
)


@dataclass(frozen=True)
class _Unknown:
    """An outcome string that is neither the profile's success nor its failure string."""

    text: str


def _has(message: Any, path: str) -> bool:
    try:
        get_field(message, path)
    except FieldError:
        return False
    return True


def _status_code(value: Any) -> int | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or value != int(value):
        return None
    return int(value)


def _outcomes_of(message: Any, profile: TopicProfile, seen: set) -> list:
    """The outcomes (True, False or :class:`_Unknown`) one outcome message announces.

    ``seen``: the goals of status arrays already announced (updated). FieldError for a message
    of no outcome type.
    """
    if _has(message, "status_list"):
        announced = []
        for status in get_field(message, "status_list"):
            if _has(status, "goal_info"):  # ROS 2: goal_info.goal_id.uuid, codes of action_msgs
                goal = bytes(get_field(status, "goal_info.goal_id.uuid"))
                terminal = ROS2_TERMINAL
            else:  # ROS 1: goal_id.id, codes of actionlib_msgs
                goal = str(get_field(status, "goal_id.id"))
                terminal = ROS1_TERMINAL
            code = _status_code(get_field(status, "status"))
            if code in terminal and goal not in seen:
                seen.add(goal)
                announced.append(terminal[code])
        return announced
    if _has(message, "status"):
        status = get_field(message, "status")
        if _has(status, "status"):  # ROS 1 …ActionResult: an actionlib_msgs/GoalStatus
            code, terminal = _status_code(get_field(status, "status")), ROS1_TERMINAL
        else:  # ROS 2 …_GetResult_Response: an int8 of action_msgs/GoalStatus
            code, terminal = _status_code(status), ROS2_TERMINAL
        if code is None:
            raise FieldError("field 'status' is not a goal status")
        return [terminal[code]] if code in terminal else []
    data = get_field(message, "data")
    if isinstance(data, bool):
        return [data]
    if isinstance(data, str):
        text = data.strip()
        if text == profile.success_string:
            return [True]
        if text == profile.failure_string:
            return [False]
        return [_Unknown(text)]
    raise FieldError("field 'data' is neither a string nor a boolean")


def _decide_outcomes(recording: Recording, profile: TopicProfile, stream: _Stream) -> _Stream:
    """The outcome topic's messages as the outcomes they announce, at their log times."""
    decided = _Stream()
    seen: set = set()
    for time, message in zip(stream.times, stream.messages, strict=True):
        if message is LOST:
            decided.add(time, LOST)
            continue
        try:
            outcomes = _outcomes_of(message, profile, seen)
        except FieldError as error:
            kind = recording.topic_types().get(profile.outcome_topic, "an unknown type")
            raise InputError(
                recording.file_of(profile.outcome_topic),
                f"{profile.outcome_topic} at {iso_time(time)} carries {kind}, not an outcome "
                f"({error}): the outcome topic must carry {OUTCOME_TYPES}; set outcome_topic = "
                "… in the profile to the topic that does",
            ) from None
        for outcome in outcomes:
            decided.add(time, outcome)
    return decided


@dataclass
class _Attempt:
    """One attempt as recorded, before its frames are resolved.

    ``gripper`` is (3,) in ``goal_frame``; ``corners`` (boxes, 8, 3) in ``box_frame``.
    """

    index: int
    time: int
    gripper: np.ndarray
    goal_frame: str
    goal_stamp: int
    corners: np.ndarray
    box_frame: str
    box_stamp: int
    success: bool
    relations: tuple[str, ...] | None
    #: The goal's orientation and each box's (``(boxes,)`` rotations), in their frames; None
    #: when the action has no angle.
    goal_rotation: Any = None
    box_rotations: Any = None
    #: Raw column -> value, from the quantity topics.
    quantities: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class _Needs:
    """What the profile's action needs of an attempt beyond the gripper and the box: each
    angle's ``(gripper's column, object's column, axis)``, each quantity's column -> topic, and
    the library (None for an action no library is registered for)."""

    angles: tuple[tuple[str, str, int], ...] = ()
    quantities: tuple[tuple[str, str], ...] = ()
    library: Any = None


def _needs(recording: Recording, profile: TopicProfile) -> _Needs:
    """What :class:`_Needs` the profile's action has; a quantity column the profile names no
    topic for is an InputError naming the profile key."""
    from execmodel.core.actions import ACTIONS

    from .experiences import layout_of

    library = ACTIONS.get(profile.action)
    if library is None:
        return _Needs()
    layout = layout_of(profile.action)
    angles = []
    for parameter in library.parameters:
        if parameter.kind == "angle":
            own, other = parameter.columns
            angles.append((own, other, int(parameter.axis)))
    from_angles = {c for own, other, _ in angles for c in (own, other)}
    topics = profile.quantity_topic
    quantities = []
    for column in layout.extra:
        if column in from_angles:
            continue
        if column not in topics:
            raise InputError(
                recording.source,
                f"action {profile.action!r} needs column {column!r}, and profile "
                f"{profile.name!r} names no topic for it (set quantity_topics = "
                f'{{ {column} = "/topic" }} in the profile)',
            )
        quantities.append((column, topics[column]))
    return _Needs(tuple(angles), tuple(quantities), library)


#: Intrinsic Euler sequences whose first angle is the rotation about axis 0, 1, 2.
_ABOUT_AXIS = ("XYZ", "YZX", "ZYX")


def rotation_about(rotations: Any, axis: int) -> np.ndarray:
    """``(n,)`` the angle of each rotation about ``axis`` (the first of the intrinsic Euler
    angles starting there: the yaw of yaw-pitch-roll for z), radians in (-π, π]."""
    import warnings

    with warnings.catch_warnings():  # gimbal lock: the first angle is still the one asked for
        warnings.simplefilter("ignore", UserWarning)
        angles = np.atleast_2d(rotations.as_euler(_ABOUT_AXIS[axis]))[:, 0]
    return np.where(angles <= -np.pi, np.pi, angles)  # scipy gives [-π, π]: -π is π here


#: Unit-box corners: every sign combination of the half sizes.
_CORNER_SIGNS = np.array(
    [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float
)


@dataclass
class ReadTrace:
    """What one extraction read, kept for a description of the recording (``info``) so that
    it is not read again: the decoded messages per topic (None until they were read) and the
    collector of the transform pass (None when no transform was read)."""

    streams: dict[str, _Stream] | None = None
    collector: TransformCollector | None = None


def read_recording_experiences(
    recording: Recording,
    profile: TopicProfile = HSR_HANDLE_GRASP,
    salvage: bool = False,
    trace: ReadTrace | None = None,
) -> tuple[Experiences, ExtractionReport]:
    """Experiences of one recording; episode ids are ``<name>-<start>-<goal index>``
    (:meth:`Recording.episode_prefix`).

    Errors name the offending file, topic and log time; with ``salvage``, damaged chunks and
    attempts whose frames cannot be transformed are skipped and counted instead. ``trace``,
    when given, is filled with what was read, even when an error is raised.
    """
    trace = ReadTrace() if trace is None else trace
    needs = _needs(recording, profile)
    topics = [
        profile.detections_topic,
        profile.goal_topic,
        profile.outcome_topic,
        profile.annotation_topic,
        *(topic for _, topic in needs.quantities),
    ]
    topics = list(dict.fromkeys(topics))
    streams = {topic: _Stream() for topic in topics}
    notes = []
    note = recording.read(topics, lambda topic, time, m: streams[topic].add(time, m), salvage)
    if note:
        notes.append(note)
    for stream in streams.values():
        stream.sort()
    trace.streams = streams
    for topic, key in (
        (profile.goal_topic, "goal_topic"),
        (profile.detections_topic, "detections_topic"),
        (profile.outcome_topic, "outcome_topic"),
    ):
        if not streams[topic].times:
            raise InputError(
                recording.source,
                f"no messages on the {key.split('_')[0]} topic {topic} (set {key} = … in the "
                f"profile); " + _topic_list(recording.topic_types()),
            )
    for column, topic in needs.quantities:
        if not streams[topic].times:
            raise InputError(
                recording.source,
                f"no messages on the {column} topic {topic} (set quantity_topics = "
                f'{{ {column} = "…" }} in the profile); ' + _topic_list(recording.topic_types()),
            )
    streams[profile.outcome_topic] = _decide_outcomes(
        recording, profile, streams[profile.outcome_topic]
    )
    attempts, skipped, damaged = _segment(recording, profile, streams, needs)
    if not attempts and not damaged:
        raise InputError(recording.source, _all_skipped(profile, skipped))
    attempts, untransformable, note, dropped = _to_profile_frame(
        recording, profile, attempts, salvage, trace
    )
    if note:
        notes.append(note)
    report = ExtractionReport(
        source=str(recording.source),
        goals=len(streams[profile.goal_topic].times),
        skipped_without_outcome=skipped["outcome"],
        skipped_without_detection=skipped["detection"],
        skipped_unknown_outcome=skipped["unknown"],
        unknown_outcomes=tuple(sorted(skipped["seen"].items(), key=lambda kv: (-kv[1], kv[0]))),
        skipped_damaged=damaged,
        skipped_untransformable=untransformable,
        salvage="; ".join(notes),
        dropped_transforms=dropped[0],
        dropped_transforms_why=dropped[1],
        skipped_without_quantity=skipped["quantity"],
        action=profile.action,
    )
    return _experiences(recording, profile, attempts, needs), report


def _all_skipped(profile: TopicProfile, skipped: dict) -> str:
    """Why a recording gave no attempt at all: each reason, with the profile key to look at."""
    goals = sum(skipped[reason] for reason in ("outcome", "detection", "unknown", "quantity"))
    reasons = []
    if skipped["unknown"]:
        seen = ", ".join(f"{text!r} ×{n}" for text, n in _most_seen(skipped["seen"]))
        reasons.append(
            f"{skipped['unknown']} with an outcome string on {profile.outcome_topic} that the "
            f"profile does not know ({seen}: set success_string = … and failure_string = … in "
            f"the profile, now {profile.success_string!r} and {profile.failure_string!r})"
        )
    if skipped["detection"]:
        reasons.append(
            f"{skipped['detection']} without a detection on {profile.detections_topic} before "
            "the goal (set detections_topic = … in the profile to the detected handles' topic)"
        )
    if skipped["outcome"]:
        reasons.append(
            f"{skipped['outcome']} without an outcome on {profile.outcome_topic} after the goal "
            "(set outcome_topic = … in the profile to the grasp outcomes' topic)"
        )
    if skipped["quantity"]:
        reasons.append(
            f"{skipped['quantity']} without a message on a quantity topic "
            f"({', '.join(topic for _, topic in profile.quantity_topics)}) near the goal"
        )
    return f"none of the {goals} goals gave an attempt: " + "; ".join(reasons)


def _most_seen(seen: dict[str, int], limit: int = 5) -> list[tuple[str, int]]:
    return sorted(seen.items(), key=lambda kv: (-kv[1], kv[0]))[:limit]


def _topic_list(types: dict[str, str]) -> str:
    if not types:
        return "the recording has no topics"
    listed = ", ".join(f"{topic} ({kind})" for topic, kind in sorted(types.items()))
    return f"the recording has: {listed}"


def _segment(
    recording: Recording,
    profile: TopicProfile,
    streams: dict[str, _Stream],
    needs: _Needs | None = None,
) -> tuple[list[_Attempt], dict[str, int], int]:
    """The attempts (in their own frames), the skip counts, and the attempts lost to damage."""
    needs = needs or _Needs()
    goals = streams[profile.goal_topic]
    detections = streams[profile.detections_topic]
    outcomes = streams[profile.outcome_topic]
    annotations = streams[profile.annotation_topic]
    attempts: list[_Attempt] = []
    skipped: dict[str, Any] = dict.fromkeys(("outcome", "detection", "unknown", "quantity"), 0)
    skipped["seen"] = {}  # unknown outcome string -> times seen
    damaged = 0
    never = np.iinfo(np.int64).max
    for index, (time, goal) in enumerate(zip(goals.times, goals.messages, strict=True)):
        next_goal = goals.times[index + 1] if index + 1 < len(goals.times) else never
        # A quantity's message belongs to the goal it is nearest (halfway: the later goal).
        start = (goals.times[index - 1] + time + 1) // 2 if index else -1
        end = (time + next_goal + 1) // 2 if next_goal != never else never
        at = {
            "detection": detections.last_at_or_before(time),
            "outcome": outcomes.first_in(time, next_goal),
            "annotation": annotations.first_in(time, next_goal),
        }
        near = {
            column: streams[topic].nearest_in(time, start, end)
            for column, topic in needs.quantities
        }
        quantity_streams = [streams[topic] for _, topic in needs.quantities]
        streams_at = zip(
            (detections, outcomes, annotations, *quantity_streams),
            (*at.values(), *near.values()),
            strict=True,
        )
        if goal is LOST or any(i is not None and s.messages[i] is LOST for s, i in streams_at):
            damaged += 1
            continue
        try:
            attempt = _attempt(recording, profile, streams, index, time, goal, at, needs)
            attempt.quantities = _quantities(recording, streams, needs, near)
            attempts.append(attempt)
        except _Skip as skip:
            skipped[skip.reason] += 1
            if skip.reason == "unknown":
                skipped["seen"][skip.seen] = skipped["seen"].get(skip.seen, 0) + 1
    return attempts, skipped, damaged


def _quantities(
    recording: Recording, streams: dict[str, _Stream], needs: _Needs, near: dict[str, int | None]
) -> dict[str, float]:
    """Each quantity column's value (the ``data`` of its message); :class:`_Skip` when one has
    no message near the goal, InputError for a message that is not a finite number."""
    values = {}
    for column, topic in needs.quantities:
        i = near[column]
        if i is None:
            raise _Skip("quantity")
        when = streams[topic].times[i]
        try:
            data = get_field(streams[topic].messages[i], "data")
        except FieldError as error:
            raise InputError(
                recording.file_of(topic), f"{topic} at {iso_time(when)}: {error}"
            ) from None
        if isinstance(data, bool) or not isinstance(data, int | float) or not np.isfinite(data):
            raise InputError(
                recording.file_of(topic),
                f"{topic} at {iso_time(when)}: field 'data' is not a finite number "
                "(std_msgs/Float64 expected)",
            )
        values[column] = float(data)
    return values


def _attempt(
    recording: Recording,
    profile: TopicProfile,
    streams: dict[str, _Stream],
    index: int,
    time: int,
    goal: Any,
    at: dict[str, int | None],
    needs: _Needs | None = None,
) -> _Attempt:
    """One attempt from its goal and the indices of its messages in the other streams.

    Raises :class:`_Skip` for an attempt without a detection or outcome, and InputError naming
    the file, topic and log time for a message that is wrong (fields, values).
    """
    target = normalise_frame(profile.frame)
    topic, when = profile.goal_topic, time
    try:
        goal_frame = normalise_frame(str(get_field(goal, "header.frame_id")))
        gripper = np.array(vector(goal, "pose.position"))
        angles = needs is not None and bool(needs.angles)
        goal_rotation = quaternions(quaternion(goal, "pose.orientation")) if angles else None
        # Header stamps matter only for a transform (and some recorders leave them out).
        goal_stamp = stamp_ns(get_field(goal, "header"), time) if goal_frame != target else time
        if at["detection"] is None:
            raise _Skip("detection")
        detections = streams[profile.detections_topic]
        topic, when = profile.detections_topic, detections.times[at["detection"]]
        array = detections.messages[at["detection"]]
        box_frame = normalise_frame(str(get_field(array, "header.frame_id")))
        box_stamp = stamp_ns(get_field(array, "header"), when) if box_frame != target else when
        corners = _box_corners(array)
        if not len(corners):
            raise _Skip("detection")
        box_rotations = _box_rotations(array) if angles else None
        if at["outcome"] is None:
            raise _Skip("outcome")
        outcomes = streams[profile.outcome_topic]
        topic, when = profile.outcome_topic, outcomes.times[at["outcome"]]
        outcome = outcomes.messages[at["outcome"]]  # True, False or _Unknown
        if isinstance(outcome, _Unknown):
            raise _Skip("unknown", outcome.text)
        relations = None
        if at["annotation"] is not None:
            annotations = streams[profile.annotation_topic]
            topic, when = profile.annotation_topic, annotations.times[at["annotation"]]
            text = get_field(annotations.messages[at["annotation"]], "data")
            relations = _relations(recording.file_of(topic), when, text)
    except FieldError as error:
        raise InputError(
            recording.file_of(topic), f"{topic} at {iso_time(when)}: {error}"
        ) from None
    return _Attempt(
        index=index,
        time=time,
        gripper=gripper,
        goal_frame=goal_frame,
        goal_stamp=goal_stamp,
        corners=corners,
        box_frame=box_frame,
        box_stamp=box_stamp,
        success=outcome,
        relations=relations,
        goal_rotation=goal_rotation,
        box_rotations=box_rotations,
    )


def _box_rotations(array: Any):
    """The detected boxes' centre orientations, ``(boxes,)`` rotations in the array's frame
    (an unset all-zero quaternion is the identity)."""
    orientations = [
        quaternion(detection, "bbox.center.orientation")
        for detection in get_field(array, "detections")
    ]
    return quaternions(np.array(orientations, dtype=float).reshape(-1, 4))


def _box_corners(array: Any) -> np.ndarray:
    """(boxes, 8, 3) corners of the detected boxes, in the array's frame."""
    boxes = []
    for detection in get_field(array, "detections"):
        centre = np.array(vector(detection, "bbox.center.position"))
        orientation = quaternion(detection, "bbox.center.orientation")
        size = np.array(vector(detection, "bbox.size"))
        if np.any(size < 0):
            raise FieldError("a detected box has a negative size")
        offsets = quaternions(np.array(orientation)).apply(_CORNER_SIGNS * (size / 2))
        boxes.append(centre + offsets)
    return np.array(boxes, dtype=float).reshape(-1, 8, 3)


def _relations(path: Path, time: int, text: Any) -> tuple[str, ...]:
    with contextlib.suppress(TypeError, ValueError):
        value = json.loads(text)
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            return tuple(value)
    raise InputError(path, f"annotation at {iso_time(time)}: not a JSON list of relation names")


def _to_profile_frame(
    recording: Recording,
    profile: TopicProfile,
    attempts: list[_Attempt],
    salvage: bool,
    trace: ReadTrace,
) -> tuple[list[_Attempt], int, str, tuple[int, str]]:
    """The attempts with grippers and corners in the profile frame.

    Returns them, the number dropped for want of a transform (``salvage`` only), what salvage
    skipped while reading the transforms, and the TF samples dropped (their number, and why in
    words; ``(0, "")`` when no transform was read).
    """
    target = normalise_frame(profile.frame)
    queries = [
        (a.goal_stamp if kind == "goal" else a.box_stamp)
        for a in attempts
        for kind, frame in (("goal", a.goal_frame), ("box", a.box_frame))
        if frame != target
    ]
    if not queries:
        return attempts, 0, "", (0, "")
    stamps = np.array(queries)
    trace.collector = TransformCollector(stamps)
    buffer, note, collector = _read_transforms(recording, profile, stamps, salvage, trace.collector)
    dropped = (sum(collector.dropped.values()), collector.dropped_why)
    problems: dict[int, tuple[str, str]] = {}  # attempt position -> (topic, why)
    for kind, topic in (("goal", profile.goal_topic), ("box", profile.detections_topic)):
        frame_of = (lambda a: a.goal_frame) if kind == "goal" else (lambda a: a.box_frame)
        for frame in sorted({frame_of(a) for a in attempts} - {target}):
            members = [i for i, a in enumerate(attempts) if frame_of(a) == frame]
            stamps = [
                attempts[i].goal_stamp if kind == "goal" else attempts[i].box_stamp for i in members
            ]
            moved, why = buffer.lookup(target, frame, np.array(stamps, dtype=np.int64))
            for k, i in enumerate(members):
                if why[k] is not None:
                    problems.setdefault(i, (topic, why[k]))
                    continue
                a = attempts[i]
                if kind == "goal":
                    a.gripper = moved[k : k + 1].apply(a.gripper[None, None, :])[0, 0]
                    if a.goal_rotation is not None:
                        a.goal_rotation = moved.rotation[k] * a.goal_rotation
                else:
                    flat = a.corners.reshape(1, -1, 3)
                    a.corners = moved[k : k + 1].apply(flat).reshape(a.corners.shape)
                    if a.box_rotations is not None:
                        a.box_rotations = moved.rotation[k] * a.box_rotations
    if problems and not salvage:
        first = min(problems)
        topic, why = problems[first]
        if not buffer.frames:
            why += f" (the recording has no transforms on {', '.join(profile.tf_topics)})"
        if dropped[0]:
            why += f" ({dropped[1]})"
        path = recording.file_of(topic)
        raise InputError(path, f"{topic} at {iso_time(attempts[first].time)}: {why}")
    kept = [a for i, a in enumerate(attempts) if i not in problems]
    return kept, len(problems), note, dropped


def _plain_transform(transform: Any, log_time: int) -> tuple | None:
    """The fields of a decoded ROS 2 TransformStamped read directly, when every one is there
    and of its type (floats, integer stamps in range); else None, and the general reading
    (dicts, ROS 1 stamps) decides, with its errors. Most samples of a recording take this
    path: a recording's TF is most of its messages."""
    try:
        stamp = transform.header.stamp
        sec, nanosec = stamp.sec, stamp.nanosec
        t = transform.transform.translation
        q = transform.transform.rotation
        translation, rotation = (t.x, t.y, t.z), (q.x, q.y, q.z, q.w)
        parent, child = transform.header.frame_id, transform.child_frame_id
    except AttributeError:
        return None
    if not (
        type(sec) is int
        and type(nanosec) is int
        and all(type(v) is float for v in (*translation, *rotation))
        and type(parent) is str
        and type(child) is str
    ):
        return None
    try:
        stamp = time_ns(sec, nanosec, "header.stamp")
    except FieldError:  # out of range: the general reading raises it
        return None
    return parent, child, stamp or log_time, translation, rotation  # a zero stamp: as stamp_ns


def _read_transforms(
    recording: Recording,
    profile: TopicProfile,
    queries: np.ndarray,
    salvage: bool,
    collector: TransformCollector | None = None,
) -> tuple[TransformBuffer, str, TransformCollector]:
    """The transform buffer for lookups at ``queries`` (ns), from the profile's TF topics, what
    salvage skipped, and the collector (its dropped samples; ``info`` passes its own, filled
    even when the tree is refused).

    One pass over the TF topics. A field that is missing or not a number is an InputError
    naming the file, topic and log time; a sample tf2 would ignore (NaN, infinity, a quaternion
    not of unit norm) is dropped and counted by the collector; a tree tf2 would not keep (two
    parents, a cycle) is an InputError naming the recording.
    """
    if collector is None:
        collector = TransformCollector(queries)
    static_topics = {t for t in profile.tf_topics if t.rstrip("/").endswith("tf_static")}

    def numbers(transform: Any, path: str, axes: str) -> Any:
        """The components as they are, numbers or FieldError: non-finite ones are dropped."""
        value = get_field(transform, path)
        raw = [get_field(value, axis) for axis in axes]
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in raw):
            raise FieldError(f"field {path!r} is not numeric")
        return tuple(float(x) for x in raw)

    def fields(transform: Any, time: int) -> tuple:
        """``(parent, child, stamp, translation, quaternion)`` of one TransformStamped."""
        plain = _plain_transform(transform, time)
        if plain is not None:
            return plain
        return (
            str(get_field(transform, "header.frame_id")),
            str(get_field(transform, "child_frame_id")),
            stamp_ns(get_field(transform, "header"), time),
            numbers(transform, "transform.translation", "xyz"),
            numbers(transform, "transform.rotation", "xyzw"),
        )

    def collect(topic: str, time: int, message: Any) -> None:
        if message is LOST:
            return
        static = topic in static_topics
        try:
            for transform in get_field(message, "transforms"):
                collector.add(*fields(transform, time), static)
        except FieldError as error:
            raise InputError(
                recording.file_of(topic), f"{topic} at {iso_time(time)}: {error}"
            ) from None

    note = recording.read(list(profile.tf_topics), collect, salvage)
    try:
        buffer = collector.buffer(round(profile.tf_tolerance * 1e9))
    except TreeError as error:
        raise InputError(recording.source, f"{', '.join(profile.tf_topics)}: {error}") from None
    return buffer, note, collector


def _experiences(
    recording: Recording,
    profile: TopicProfile,
    attempts: list[_Attempt],
    needs: _Needs | None = None,
) -> Experiences:
    needs = needs or _Needs()
    n = len(attempts)
    boxes = np.empty((n, 6))
    extra = {column: np.empty(n) for own, other, _ in needs.angles for column in (own, other)}
    extra.update({column: np.empty(n) for column, _ in needs.quantities})
    for row, a in enumerate(attempts):
        low, high = a.corners.min(axis=1), a.corners.max(axis=1)  # (boxes, 3) each
        nearest = int(np.argmin(np.linalg.norm((low + high) / 2, axis=1)))
        boxes[row] = (*low[nearest], *high[nearest])
        for own, other, axis in needs.angles:
            extra[own][row] = rotation_about(a.goal_rotation, axis)[0]
            extra[other][row] = rotation_about(a.box_rotations[nearest], axis)[0]
        for column, value in a.quantities.items():
            extra[column][row] = value
    experiences = Experiences(
        episode_id=np.array(
            [f"{recording.episode_prefix()}-{a.index:05d}" for a in attempts], dtype=object
        ),
        stamp=np.array([a.time for a in attempts], dtype=np.int64).astype("datetime64[ns]"),
        action=np.full(n, profile.action, dtype=object),
        object_type=np.full(n, profile.object_type, dtype=object),
        gripper=np.array([a.gripper for a in attempts], dtype=float).reshape(n, 3),
        boxes=boxes,
        success=np.array([a.success for a in attempts], dtype=bool),
        labelled=np.ones(n, dtype=bool),
        mode=np.full(n, "", dtype=object),
        failure_relations=tuple(a.relations for a in attempts),
        synthetic=np.zeros(n, dtype=bool),
        source_episode_id=np.full(n, None, dtype=object),
        source=np.full(n, str(recording.source), dtype=object),
        extra=extra,
    )
    if needs.library is not None and needs.library.mode_rule is not None and n:
        experiences = replace(experiences, mode=needs.library.modes_of(experiences))
    return concatenate([experiences])
