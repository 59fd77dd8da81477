"""Writing a grasp session as a ROS 2 recording (MCAP, CDR), the way ``ros2 bag record -s mcap``
records the HSR's topics: profile ``ros2``, one ``ros2msg`` schema per message type with its
dependencies embedded, CDR-encoded messages, log times from the robot's clock.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer

from .atomic import atomic_output
from .errors import InputError
from .experiences import Experiences
from .profile import TopicProfile, profile_of_action
from .ros2_messages import DETECTIONS_TYPE, FLOAT64_TYPE, POSE_TYPE, STRING_TYPE, ros2msg_schema

#: Offsets of an attempt's messages from its start (the goal pose, the attempt's ``stamp``), ns.
DETECTION_LEAD_NS = 500_000_000  # the detection comes half a second before the goal
OUTCOME_DELAY_NS = 6_000_000_000
ANNOTATION_DELAY_NS = 6_100_000_000


def _time(ns: int) -> dict:
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


def _header(ns: int, frame: str) -> dict:
    return {"stamp": _time(ns), "frame_id": frame}


def _pose(position) -> dict:
    x, y, z = (float(v) for v in position)
    return {
        "position": {"x": x, "y": y, "z": z},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    }


def _detection(box: np.ndarray, ns: int, frame: str, index: int, object_type: str) -> dict:
    centre = (box[:3] + box[3:]) / 2
    size = box[3:] - box[:3]
    return {
        "header": _header(ns, frame),
        "results": [
            {
                "hypothesis": {"class_id": object_type, "score": 1.0},
                "pose": {"pose": _pose(centre), "covariance": [0.0] * 36},
            }
        ],
        "bbox": {
            "center": _pose(centre),
            "size": {"x": float(size[0]), "y": float(size[1]), "z": float(size[2])},
        },
        "id": f"handle-{index}",
    }


def session_profile(target: str | Path, experiences: Experiences) -> TopicProfile:
    """The built-in profile a session of these experiences is recorded with (their action's),
    or InputError naming ``target`` when a recording cannot hold them: an action with an angle
    parameter keeps the object's yaw apart from its axis-aligned box, and a recorded detection
    is one oriented box (its orientation would turn the box)."""
    from execmodel.core.actions import ACTIONS, DEFAULT_ACTION

    actions = sorted(set(experiences.action.tolist()))
    if len(actions) > 1:
        raise InputError(target, f"a recording holds one action, not {', '.join(actions)}")
    action = actions[0] if actions else DEFAULT_ACTION
    library = ACTIONS.get(action)
    if library is not None and any(p.kind == "angle" for p in library.parameters):
        raise InputError(
            target,
            f"the simulated {action} session is written as a table only (.parquet): a "
            "recording's detection cannot hold its axis-aligned box and its yaw apart",
        )
    return profile_of_action(action)


def write_session_mcap(
    target: str | Path,
    experiences: Experiences,
    other_boxes: list[np.ndarray] | None = None,
    profile: TopicProfile | None = None,
) -> None:
    """Write attempts as a ROS 2 MCAP recording, atomically, on the topics of ``profile``
    (None: :func:`session_profile`'s).

    Per attempt: a detection array half a second before its ``stamp`` (the attempt's handle
    first, then any ``other_boxes[i]`` rows, other handles in view), the goal pose at ``stamp``
    with each of the profile's quantities (``std_msgs/Float64``, a pull's distance and
    duration) beside it, the outcome, and for failures with ground truth the annotation (a JSON
    list of relation names).
    """
    profile = profile or session_profile(target, experiences)
    frame = profile.frame
    with atomic_output(target) as temporary, open(temporary, "wb") as stream:
        writer = Writer(stream)
        detections = writer.register_msgdef(DETECTIONS_TYPE, ros2msg_schema(DETECTIONS_TYPE))
        pose = writer.register_msgdef(POSE_TYPE, ros2msg_schema(POSE_TYPE))
        string = writer.register_msgdef(STRING_TYPE, ros2msg_schema(STRING_TYPE))
        number = (
            writer.register_msgdef(FLOAT64_TYPE, ros2msg_schema(FLOAT64_TYPE))
            if profile.quantity_topics
            else None
        )
        stamps = experiences.stamp.astype("datetime64[ns]").astype(np.int64)
        for i in range(len(experiences)):
            start = int(stamps[i])
            seen = start - DETECTION_LEAD_NS
            boxes = [experiences.boxes[i]]
            if other_boxes:
                boxes.extend(other_boxes[i])
            message = {
                "header": _header(seen, frame),
                "detections": [
                    _detection(b, seen, frame, k, str(experiences.object_type[i]))
                    for k, b in enumerate(boxes)
                ],
            }
            writer.write_message(profile.detections_topic, detections, message, log_time=seen)
            writer.write_message(
                profile.goal_topic,
                pose,
                {"header": _header(start, frame), "pose": _pose(experiences.gripper[i])},
                log_time=start,
            )
            for column, topic in profile.quantity_topics:
                value = float(experiences.extra[column][i])
                writer.write_message(topic, number, {"data": value}, log_time=start)
            if experiences.labelled[i]:
                succeeded = experiences.success[i]
                outcome = profile.success_string if succeeded else profile.failure_string
                writer.write_message(
                    profile.outcome_topic,
                    string,
                    {"data": outcome},
                    log_time=start + OUTCOME_DELAY_NS,
                )
            relations = experiences.failure_relations[i]
            if relations is not None:
                writer.write_message(
                    profile.annotation_topic,
                    string,
                    {"data": json.dumps(list(relations))},
                    log_time=start + ANNOTATION_DELAY_NS,
                )
        writer.finish()
