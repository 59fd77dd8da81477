"""Robot recordings written by independent writers, with the experiences they must give.

Nothing here uses ``execmodel``: the fixtures are written the way other tools write them, so the
product's reader is checked against the outside world and not against its own writer.

- ROS 2: a rosbag2 folder written by ``rosbags.rosbag2.Writer`` with MCAP storage (metadata.yaml
  beside the .mcap), messages CDR-serialized by rosbags from types registered from ``.msg`` text
  (ROS 2 Humble ``vision_msgs``, written out below), large ``sensor_msgs/Image`` distractors;
  also a standalone ROS 2 .mcap written with the ``mcap`` Writer (profile ``ros2``).
- ROS 1: an .mcap as ``mcap convert`` makes from a Noetic ``.bag``: profile ``ros1``, ``ros1msg``
  schemas (gendeps text, ``Header header`` and comments as genmsg keeps them), ``ros1`` messages
  serialized by rosbags (``serialize_ros1``, ROS 1 Noetic definitions).
- JSON: an .mcap with ``jsonschema`` schemas and ``json`` messages, written with the ``mcap``
  Writer.

Every fixture is a list of :class:`Attempt`; :func:`expected_rows` gives the experience rows
(the experience schema) the extraction must produce, computed here from the attempts.

``python tests/mcap_fixtures.py FOLDER`` writes every fixture into FOLDER for inspection.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

# --------------------------------------------------------------------------------------------
# What is recorded
# --------------------------------------------------------------------------------------------

Vec3 = tuple[float, float, float]

T0_NS = 1_767_700_000 * 10**9  # 2026-01-06T11:46:40Z
PERIOD_NS = 10 * 10**9  # one attempt every 10 s
STALE_DETECTION_LEAD_NS = 2_000_000_000
LATE_DETECTION_DELAY_NS = 1_000_000_000
DETECTION_LEAD_NS = 500_000_000
IMAGE_BEFORE_GOAL_NS = 250_000_000
OUTCOME_DELAY_NS = 6_000_000_000
SECOND_OUTCOME_DELAY_NS = 6_050_000_000
ANNOTATION_DELAY_NS = 6_100_000_000
IMAGE_AFTER_GOAL_NS = 7_000_000_000
#: Header stamps lag the log time, so a reader that takes the header stamp for ``stamp`` shows.
HEADER_LAG_NS = 3_000_000

IMAGE_TOPIC = "/camera/image_raw"
ROSOUT_TOPIC = "/rosout"


@dataclass(frozen=True)
class Topics:
    """A topic profile, as the product's ``--profile`` TOML names it."""

    detections: str = "/handle_detector/detections"
    goal: str = "/grasp_handle/goal_pose"
    outcome: str = "/grasp_handle/outcome"
    annotation: str = "/annotations/failure_relations"
    frame: str = "base_link"
    success: str = "success"
    failure: str = "failure"

    def toml(self, table: bool) -> str:
        """The profile as TOML, under ``[profile]`` or at the top level."""
        lines = [
            f'detections_topic = "{self.detections}"',
            f'goal_topic = "{self.goal}"',
            f'outcome_topic = "{self.outcome}"',
            f'annotation_topic = "{self.annotation}"',
            f'frame = "{self.frame}"',
            f'success_string = "{self.success}"',
            f'failure_string = "{self.failure}"',
        ]
        return ("[profile]\n" if table else "") + "\n".join(lines) + "\n"


DEFAULT_TOPICS = Topics()
#: A robot whose launch files name everything differently (read with a profile TOML).
RENAMED_TOPICS = Topics(
    detections="/hsrb/handle_detections",
    goal="/hsrb/grasp_goal",
    outcome="/hsrb/grasp_result",
    annotation="/labels/grasp_failure",
    frame="base_footprint",
    success="SUCCEEDED",
    failure="ABORTED",
)


@dataclass(frozen=True)
class Handle:
    """A detected handle: bounding-box centre and size, metres, in the detection's frame."""

    centre: Vec3
    size: Vec3


@dataclass(frozen=True)
class Attempt:
    """One grasp attempt as recorded.

    ``handles`` are listed in the detection array in this order; the one whose centre is nearest
    the robot (smallest Euclidean norm) is the grasped handle. ``outcome`` None: no outcome
    message (the attempt must be skipped and counted). ``stale`` is an earlier detection array
    that a later one supersedes; ``late`` one that comes after the goal (too late for this
    attempt, and nearer than the real one so using it shows). ``second_outcome`` is a
    contradicting outcome after the first (the first counts). ``detection_at_goal`` puts the
    detection at the goal's log time.
    """

    handles: tuple[Handle, ...]
    gripper: Vec3
    outcome: bool | None
    relations: tuple[str, ...] | None = None
    stale: tuple[Handle, ...] | None = None
    second_outcome: bool = False
    detection_at_goal: bool = False
    goal_frame: str | None = None  # None: the profile's frame
    detection_frame: str | None = None
    late: tuple[Handle, ...] | None = None  # a detection array after the goal: not this one's


def _handle(cx: float, cy: float, cz: float, sx=0.021, sy=0.135, sz=0.027) -> Handle:
    return Handle((cx, cy, cz), (sx, sy, sz))


# Two handles in one array: the nearer listed second (attempt 1) and first (attempt 5).
ROS2_ATTEMPTS: tuple[Attempt, ...] = (
    Attempt((_handle(0.712, 0.031, 0.548),), (0.7031, 0.0287, 0.5512), True),
    Attempt(
        (_handle(1.134, -0.402, 0.905), _handle(0.688, 0.112, 0.433, 0.018, 0.121, 0.031)),
        (0.5902, 0.1093, 0.4355),
        False,
        ("far_in_front_of_x",),
    ),
    Attempt(
        (_handle(0.745, -0.058, 0.612),),
        (0.7433, -0.1391, 0.6108),
        False,
        None,
        stale=(_handle(0.95, 0.3, 0.2),),
    ),
    Attempt((_handle(0.701, 0.012, 0.498),), (0.6998, 0.0101, 0.4991), None),  # no outcome
    Attempt(
        (_handle(0.7277, 0.0443, 0.5736),), (0.7191, 0.0452, 0.5702), True, detection_at_goal=True
    ),
    Attempt(
        (_handle(0.659, -0.021, 0.377), _handle(0.803, 0.25, 0.81)),
        (0.6612, 0.0555, 0.3801),
        False,
        ("behind_y",),
        second_outcome=True,
    ),
    Attempt(
        (_handle(0.69, 0.5, 0.7), _handle(0.74, -0.012, 0.52), _handle(0.52, 0.61, 0.95)),
        (0.7342, -0.0101, 0.5566),
        False,
        ("above", "centered_along_z"),
    ),
    Attempt(
        (_handle(0.7016, 0.0203, 0.4457),),
        (0.7051, 0.0199, 0.4473),
        True,
        late=(_handle(0.3, 0.01, 0.2),),
    ),
    Attempt(
        (_handle(0.6821, -0.0377, 0.5012),),
        (0.6701, -0.0391, 0.4502),
        False,
        ("below", "centered_along_z"),
    ),
    Attempt((_handle(0.7194, 0.0566, 0.6189),), (0.7201, 0.0572, 0.6183), True),
)

ROS1_ATTEMPTS: tuple[Attempt, ...] = (
    Attempt((_handle(0.7302, 0.0012, 0.5101),), (0.7299, 0.0003, 0.5097), True),
    Attempt(
        (_handle(0.64, 0.35, 0.41), _handle(0.6105, 0.0401, 0.3912)),
        (0.5391, 0.0388, 0.3907),
        False,
        ("far_in_front_of_x",),
    ),
    Attempt((_handle(0.7055, -0.0703, 0.6644),), (0.7049, -0.0688, 0.6652), True),
    Attempt((_handle(0.7441, 0.0212, 0.4821),), (0.7387, 0.0925, 0.4818), False, ("behind_y",)),
    Attempt((_handle(0.6883, 0.0104, 0.5573),), (0.6880, 0.0110, 0.5570), True),
    Attempt(
        (_handle(0.7129, -0.0331, 0.5232),),
        (0.7137, -0.1102, 0.5229),
        False,
        ("in_front_of_y",),
    ),
    Attempt((_handle(0.6977, 0.0433, 0.6011), _handle(1.5, 0.0, 0.6)), (0.6972, 0.0431, 0.6), True),
    Attempt(
        (_handle(0.7354, 0.0088, 0.4475),),
        (0.7353, 0.0087, 0.4103),
        False,
        ("below", "centered_along_z"),
    ),
)
#: In the CRC-checked ROS 1 copy, the goal of this attempt (a success without annotation) gets a
#: corrupted byte; every other attempt stays intact.
CORRUPTED_ATTEMPT = 4

JSON_ATTEMPTS: tuple[Attempt, ...] = (
    Attempt(
        (_handle(0.7111, 0.0222, 0.5333),),
        (0.7101, 0.0219, 0.5329),
        True,
        late=(_handle(0.31, 0.02, 0.25),),
    ),
    Attempt(
        (_handle(0.9, -0.6, 1.2), _handle(0.7204, -0.0117, 0.5951)),
        (0.7209, -0.0114, 0.6422),
        False,
        ("above", "centered_along_z"),
    ),
    Attempt((_handle(0.6923, 0.0309, 0.4187),), (0.6931, 0.0311, 0.4188), None),  # no outcome
    Attempt((_handle(0.7038, 0.0011, 0.5012),), (0.6804, 0.0009, 0.5015), False, None),
    Attempt((_handle(0.7267, -0.0481, 0.5566),), (0.7261, -0.0477, 0.5561), True),
)

#: A goal pose in "map" (attempt 1): the recording is not in the profile's frame.
GOAL_IN_MAP_ATTEMPTS: tuple[Attempt, ...] = (
    ROS1_ATTEMPTS[0],
    replace(ROS1_ATTEMPTS[1], goal_frame="map"),
    ROS1_ATTEMPTS[2],
)
#: A detection array in "odom" (attempt 2).
DETECTION_IN_ODOM_ATTEMPTS: tuple[Attempt, ...] = (
    ROS1_ATTEMPTS[0],
    ROS1_ATTEMPTS[1],
    replace(ROS1_ATTEMPTS[2], detection_frame="odom"),
)


# --------------------------------------------------------------------------------------------
# Expected experiences
# --------------------------------------------------------------------------------------------


def goal_time(index: int) -> int:
    return T0_NS + index * PERIOD_NS


def nearest(handles: Sequence[Handle]) -> Handle:
    norms = [math.sqrt(sum(c * c for c in h.centre)) for h in handles]
    return handles[int(np.argmin(norms))]


def start_stamp(first_log_ns: int) -> str:
    """A recording's start in its episode ids: the UTC second of its first message."""
    return time.strftime("%Y%m%dT%H%M%S", time.gmtime(first_log_ns // 10**9))


def episode_id(stem: str, attempts: Sequence[Attempt], index: int) -> str:
    """The id of goal ``index`` of a recording of the attempts' timeline named ``stem``."""
    return f"{stem}-{start_stamp(timeline(attempts)[0].log_time)}-{index:05d}"


def expected_rows(
    attempts: Sequence[Attempt], stem: str, first_index: int = 0, start: int | None = None
) -> list[dict]:
    """The experience rows of a recording, in goal order (attempts without outcome left out).

    Episode ids are ``<stem>-<start>-<goal number>``, the start (:func:`start_stamp`) from
    ``start`` (ns), by default the first message of the attempts' timeline.
    """
    prefix = f"{stem}-{start_stamp(timeline(attempts)[0].log_time if start is None else start)}"
    rows = []
    for offset, attempt in enumerate(attempts):
        index = first_index + offset
        if attempt.outcome is None:
            continue
        handle = nearest(attempt.handles)
        lo = [c - s / 2 for c, s in zip(handle.centre, handle.size, strict=True)]
        hi = [c + s / 2 for c, s in zip(handle.centre, handle.size, strict=True)]
        rows.append(
            {
                "episode_id": f"{prefix}-{index:05d}",
                "stamp": goal_time(index),
                "action": "grasp_handle",
                "object_type": "DrawerHandle",
                "gripper_x": attempt.gripper[0],
                "gripper_y": attempt.gripper[1],
                "gripper_z": attempt.gripper[2],
                "handle_min_x": lo[0],
                "handle_min_y": lo[1],
                "handle_min_z": lo[2],
                "handle_max_x": hi[0],
                "handle_max_y": hi[1],
                "handle_max_z": hi[2],
                "success": attempt.outcome,
                "mode": None,
                "failure_relations": (
                    None if attempt.relations is None else list(attempt.relations)
                ),
                "synthetic": False,
                "source_episode_id": None,
            }
        )
    return rows


def skipped_without_outcome(attempts: Sequence[Attempt]) -> int:
    return sum(a.outcome is None for a in attempts)


# --------------------------------------------------------------------------------------------
# The timeline of a recording
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Event:
    """One message: ``kind`` is detections, goal, outcome, annotation, image or rosout."""

    log_time: int
    kind: str
    topic: str
    frame: str = ""
    handles: tuple[Handle, ...] = ()
    position: Vec3 = (0.0, 0.0, 0.0)
    text: str = ""
    attempt: int = -1

    @property
    def stamp(self) -> int:
        return self.log_time - HEADER_LAG_NS


def timeline(
    attempts: Sequence[Attempt],
    topics: Topics = DEFAULT_TOPICS,
    images: bool = False,
    rosout: bool = False,
) -> list[Event]:
    """All messages of a recording, in log-time order."""
    events: list[Event] = []
    for i, a in enumerate(attempts):
        t = goal_time(i)
        det_frame = a.detection_frame or topics.frame
        if a.stale is not None:
            events.append(
                Event(
                    t - STALE_DETECTION_LEAD_NS,
                    "detections",
                    topics.detections,
                    det_frame,
                    a.stale,
                    attempt=i,
                )
            )
        seen = t if a.detection_at_goal else t - DETECTION_LEAD_NS
        events.append(Event(seen, "detections", topics.detections, det_frame, a.handles, attempt=i))
        if images:
            events.append(Event(t - IMAGE_BEFORE_GOAL_NS, "image", IMAGE_TOPIC, "head_rgbd"))
        if rosout:
            events.append(Event(t - 1, "rosout", ROSOUT_TOPIC, text=f"grasp {i} starting"))
        events.append(
            Event(
                t, "goal", topics.goal, a.goal_frame or topics.frame, position=a.gripper, attempt=i
            )
        )
        if a.late is not None:
            events.append(
                Event(
                    t + LATE_DETECTION_DELAY_NS,
                    "detections",
                    topics.detections,
                    det_frame,
                    a.late,
                    attempt=i,
                )
            )
        if a.outcome is not None:
            word = topics.success if a.outcome else topics.failure
            events.append(
                Event(t + OUTCOME_DELAY_NS, "outcome", topics.outcome, text=word, attempt=i)
            )
            if a.second_outcome:
                other = topics.failure if a.outcome else topics.success
                events.append(
                    Event(
                        t + SECOND_OUTCOME_DELAY_NS,
                        "outcome",
                        topics.outcome,
                        text=other,
                        attempt=i,
                    )
                )
        if a.relations is not None:
            events.append(
                Event(
                    t + ANNOTATION_DELAY_NS,
                    "annotation",
                    topics.annotation,
                    text=json.dumps(list(a.relations)),
                    attempt=i,
                )
            )
        if images:
            events.append(Event(t + IMAGE_AFTER_GOAL_NS, "image", IMAGE_TOPIC, "head_rgbd"))
    events.sort(key=lambda e: e.log_time)
    return events


# --------------------------------------------------------------------------------------------
# Message definitions (written here, not taken from the product)
# --------------------------------------------------------------------------------------------

#: ROS 2 Humble vision_msgs 4.x, with (shortened) upstream comments.
VISION_MSGS_HUMBLE = {
    "vision_msgs/msg/ObjectHypothesis": (
        "# An object hypothesis that contains no pose information.\n"
        "string class_id\n"
        "# Confidence in [0, 1].\n"
        "float64 score\n"
    ),
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "# An object hypothesis that contains pose information.\n"
        "ObjectHypothesis hypothesis\n"
        "geometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/BoundingBox3D": (
        "# A 3D bounding box that can be positioned and rotated about its center (6 DOF).\n"
        "geometry_msgs/Pose center\n"
        "# The total size of the bounding box, in meters, surrounding the object's center pose.\n"
        "geometry_msgs/Vector3 size\n"
    ),
    "vision_msgs/msg/Detection3D": (
        "# Defines a 3D detection result.\n"
        "std_msgs/Header header\n"
        "ObjectHypothesisWithPose[] results\n"
        "BoundingBox3D bbox\n"
        "# ID used for consistency across multiple detection messages.\n"
        "string id\n"
    ),
    "vision_msgs/msg/Detection3DArray": (
        "# A list of 3D detections, for a multi-object 3D detector.\n"
        "std_msgs/Header header\n"
        "Detection3D[] detections\n"
    ),
}

#: ROS 1 Noetic vision_msgs 0.0.x, as genmsg keeps the text (unqualified ``Header``, comments).
VISION_MSGS_NOETIC = {
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "# An object hypothesis that contains position information.\n"
        "\n"
        "# The unique numeric ID of object detected.\n"
        "int64 id\n"
        "\n"
        "# The probability or confidence value of the detected object.\n"
        "float64 score\n"
        "\n"
        "# The 6D pose of the object hypothesis.\n"
        "geometry_msgs/PoseWithCovariance pose\n"
    ),
    "vision_msgs/msg/BoundingBox3D": (
        "# A 3D bounding box that can be positioned and rotated about its center (6 DOF)\n"
        "# Dimensions of this box are in meters, and as such, it may be migrated to\n"
        "#   another package, such as geometry_msgs, in the future.\n"
        "\n"
        "# The 3D position and orientation of the bounding box center\n"
        "geometry_msgs/Pose center\n"
        "\n"
        "# The size of the bounding box, in meters, surrounding the object's center\n"
        "#   pose.\n"
        "geometry_msgs/Vector3 size\n"
    ),
    "vision_msgs/msg/Detection3D": (
        "# Defines a 3D detection result.\n"
        "\n"
        "Header header\n"
        "\n"
        "# Class probabilities. Does not have to include hypotheses for all possible\n"
        "#   object ids, the scores for any ids not listed are assumed to be 0.\n"
        "ObjectHypothesisWithPose[] results\n"
        "\n"
        "# 3D bounding box surrounding the object.\n"
        "BoundingBox3D bbox\n"
        "\n"
        "# The 3D data that generated these results (i.e. region proposal cropped out of\n"
        "#   the image). This information is not required for all detectors, so it may\n"
        "#   be empty.\n"
        "sensor_msgs/PointCloud2 source_cloud\n"
    ),
    "vision_msgs/msg/Detection3DArray": (
        "# A list of 3D detections, for a multi-object 3D detector.\n"
        "\n"
        "Header header\n"
        "\n"
        "# A list of the detected proposals. A multi-proposal detector might generate\n"
        "#   this list with many candidate detections generated from a single input.\n"
        "Detection3D[] detections\n"
    ),
}

DETECTIONS_TYPE = "vision_msgs/msg/Detection3DArray"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
STRING_TYPE = "std_msgs/msg/String"
IMAGE_TYPE = "sensor_msgs/msg/Image"
ROSOUT_TYPE = "rosgraph_msgs/msg/Log"
SEPARATOR = "=" * 80


def _typestore(store: Stores, definitions: dict[str, str]) -> Typestore:
    typestore = get_typestore(store)
    types = {}
    for name, text in definitions.items():
        types.update(get_types_from_msg(text, name))
    typestore.register(types)
    return typestore


def ros2_typestore() -> Typestore:
    return _typestore(Stores.ROS2_HUMBLE, VISION_MSGS_HUMBLE)


def ros1_typestore() -> Typestore:
    return _typestore(Stores.ROS1_NOETIC, VISION_MSGS_NOETIC)


def _short(typename: str) -> str:
    package, _, name = typename.split("/")
    return f"{package}/{name}"


def message_definition(
    typestore: Typestore, typename: str, ros_version: int, own: dict[str, str]
) -> str:
    """The definition text with dependencies, as a recorder embeds it.

    rosbags generates the ``MSG:``-separated concatenation; the blocks of the types written in
    ``own`` are replaced by that text (comments and short names, as the real packages ship).
    """
    generated, _ = typestore.generate_msgdef(typename, ros_version=ros_version)
    blocks = generated.split(f"{SEPARATOR}\n")
    out = []
    for k, block in enumerate(blocks):
        if k == 0:
            out.append(own.get(typename, block))
            continue
        header, _, body = block.partition("\n")
        name = header.removeprefix("MSG: ").strip()
        full = f"{name.split('/')[0]}/msg/{name.split('/')[1]}"
        out.append(f"{header}\n{own.get(full, body)}")
    return f"{SEPARATOR}\n".join(out)


# --------------------------------------------------------------------------------------------
# Messages as rosbags objects
# --------------------------------------------------------------------------------------------


def typename_of(event: Event) -> str:
    return {
        "detections": DETECTIONS_TYPE,
        "goal": POSE_TYPE,
        "image": IMAGE_TYPE,
        "rosout": ROSOUT_TYPE,
    }.get(event.kind, STRING_TYPE)


def detection_3d(T, version: int, pose, size, score: float, header, cloud_header, k: int):
    """A ``vision_msgs/Detection3D`` of handle ``k`` in the layout of ROS ``version`` (1: Noetic,
    with an empty source cloud; 2: Humble, with an id), built from the typestore's classes ``T``."""
    with_cov = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=pose, covariance=np.zeros(36, dtype=np.float64)
    )
    if version == 1:
        hypothesis = T["vision_msgs/msg/ObjectHypothesisWithPose"](
            id=17, score=score, pose=with_cov
        )
    else:
        hypothesis = T["vision_msgs/msg/ObjectHypothesisWithPose"](
            hypothesis=T["vision_msgs/msg/ObjectHypothesis"](class_id="handle", score=score),
            pose=with_cov,
        )
    bbox = T["vision_msgs/msg/BoundingBox3D"](center=pose, size=size)
    fields = {"header": header, "results": [hypothesis], "bbox": bbox}
    if version == 1:
        fields["source_cloud"] = T["sensor_msgs/msg/PointCloud2"](
            header=cloud_header,
            height=0,
            width=0,
            fields=[],
            is_bigendian=False,
            point_step=0,
            row_step=0,
            data=np.zeros(0, dtype=np.uint8),
            is_dense=False,
        )
    else:
        fields["id"] = f"handle-{k}"
    return T["vision_msgs/msg/Detection3D"](**fields)


class RosMessages:
    """Builds the rosbags message objects of the events, for ROS 1 or ROS 2."""

    def __init__(
        self,
        typestore: Typestore,
        ros_version: int,
        image_bytes: int = 0,
        image_shape: tuple[int, int] | None = None,
    ):
        self.ts = typestore
        self.version = ros_version
        self.T = typestore.types
        self.seq = 0
        if image_bytes and image_shape is None:
            image_shape = (max(1, image_bytes // (640 * 3)), 640)
        if image_shape is not None:
            height, width = image_shape
            self.image_shape = image_shape
            rng = np.random.default_rng(7)
            self.image_data = rng.integers(0, 256, height * width * 3, dtype=np.uint8)

    def time(self, ns: int):
        return self.T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    def header(self, ns: int, frame: str):
        if self.version == 1:
            self.seq += 1
            return self.T["std_msgs/msg/Header"](seq=self.seq, stamp=self.time(ns), frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=self.time(ns), frame_id=frame)

    def pose(self, position: Vec3):
        return self.T["geometry_msgs/msg/Pose"](
            position=self.T["geometry_msgs/msg/Point"](x=position[0], y=position[1], z=position[2]),
            orientation=self.T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )

    def detection(self, handle: Handle, ns: int, frame: str, k: int):
        size = self.T["geometry_msgs/msg/Vector3"](
            x=handle.size[0], y=handle.size[1], z=handle.size[2]
        )
        pose = self.pose(handle.centre)
        # Two headers, as the message has two (ROS 1 numbers each one: seq goes up twice).
        header, cloud_header = self.header(ns, frame), self.header(ns, frame)
        return detection_3d(self.T, self.version, pose, size, 0.93, header, cloud_header, k)

    def build(self, event: Event):
        """``(typename, message object)``."""
        T = self.T
        if event.kind == "detections":
            array = T[DETECTIONS_TYPE](
                header=self.header(event.stamp, event.frame),
                detections=[
                    self.detection(h, event.stamp, event.frame, k)
                    for k, h in enumerate(event.handles)
                ],
            )
            return DETECTIONS_TYPE, array
        if event.kind == "goal":
            goal = T[POSE_TYPE](
                header=self.header(event.stamp, event.frame), pose=self.pose(event.position)
            )
            return POSE_TYPE, goal
        if event.kind in ("outcome", "annotation"):
            return STRING_TYPE, T[STRING_TYPE](data=event.text)
        if event.kind == "image":
            height, width = self.image_shape
            image = T[IMAGE_TYPE](
                header=self.header(event.stamp, event.frame),
                height=height,
                width=width,
                encoding="rgb8",
                is_bigendian=0,
                step=width * 3,
                data=self.image_data,
            )
            return IMAGE_TYPE, image
        if event.kind == "rosout":
            fields = {
                "header": self.header(event.stamp, ""),
                "level": 2,
                "name": "/grasp_handle",
                "msg": event.text,
                "file": "grasp.py",
                "function": "execute",
                "line": 42,
            }
            fields["topics"] = ["/grasp_handle/goal_pose"]
            return ROSOUT_TYPE, T[ROSOUT_TYPE](**fields)
        raise ValueError(event.kind)

    def serialize(self, message, typename: str) -> bytes:
        if self.version == 1:
            return bytes(self.ts.serialize_ros1(message, typename))
        return bytes(self.ts.serialize_cdr(message, typename))


# --------------------------------------------------------------------------------------------
# Writers
# --------------------------------------------------------------------------------------------


def write_rosbag2(
    folder: Path,
    attempts: Sequence[Attempt],
    topics: Topics = DEFAULT_TOPICS,
    image_bytes: int = 0,
    events: Iterable[Event] | None = None,
    image_shape: tuple[int, int] | None = None,
    compression: CompressionMode = CompressionMode.NONE,
) -> Path:
    """A rosbag2 folder (metadata.yaml + one .mcap) written by rosbags, CDR messages.

    ``image_bytes`` (about) or ``image_shape`` (height, width) size the rgb8 camera images;
    ``events`` replaces the default timeline of ``attempts``. ``compression`` STORAGE: zstd
    chunks; MESSAGE: each message zstd-compressed (metadata.yaml ``compression_mode: message``).
    """
    typestore = ros2_typestore()
    messages = RosMessages(typestore, 2, image_bytes, image_shape)
    if events is None:
        events = timeline(attempts, topics, images=image_bytes > 0 or image_shape is not None)
    writer = Rosbag2Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        connections = {}
        for event in events:
            typename, message = messages.build(event)
            if event.topic not in connections:
                msgdef = message_definition(typestore, typename, 2, VISION_MSGS_HUMBLE)
                connections[event.topic] = writer.add_connection(
                    event.topic, typename, msgdef=msgdef, rihs01=typestore.hash_rihs01(typename)
                )
            writer.write(
                connections[event.topic], event.log_time, messages.serialize(message, typename)
            )
    return folder


def _write_mcap(
    path: Path,
    events: Iterable[Event],
    profile: str,
    schema_encoding: str,
    message_encoding: str,
    schema_of: Callable[[Event], tuple[str, bytes]],
    data_of: Callable[[Event], bytes],
    compression: CompressionType,
    chunk_size: int,
    extra: Callable[[McapWriter], None] | None = None,
    chunked: bool = True,
) -> Path:
    with open(path, "wb") as stream:
        writer = McapWriter(
            stream, chunk_size=chunk_size, compression=compression, use_chunking=chunked
        )
        writer.start(profile=profile, library="execmodel-tests (independent fixture writer)")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        sequence = 0
        for event in events:
            if event.topic not in channels:
                name, data = schema_of(event)
                if name not in schemas:
                    schemas[name] = writer.register_schema(name, schema_encoding, data)
                channels[event.topic] = writer.register_channel(
                    event.topic, message_encoding, schemas[name]
                )
            sequence += 1
            writer.add_message(
                channels[event.topic],
                log_time=event.log_time,
                data=data_of(event),
                publish_time=event.log_time,
                sequence=sequence,
            )
        if extra is not None:
            extra(writer)
        writer.finish()
    return path


def write_ros2_mcap(
    path: Path,
    attempts: Sequence[Attempt],
    topics: Topics = DEFAULT_TOPICS,
    compression: CompressionType = CompressionType.ZSTD,
) -> Path:
    """A standalone ROS 2 .mcap (profile ros2, ros2msg, cdr), mcap Writer + rosbags CDR."""
    typestore = ros2_typestore()
    messages = RosMessages(typestore, 2)

    def schema_of(event: Event) -> tuple[str, bytes]:
        typename = typename_of(event)
        text = message_definition(typestore, typename, 2, VISION_MSGS_HUMBLE)
        return typename, text.encode()

    def data_of(event: Event) -> bytes:
        typename, message = messages.build(event)
        return messages.serialize(message, typename)

    return _write_mcap(
        path,
        timeline(attempts, topics),
        "ros2",
        "ros2msg",
        "cdr",
        schema_of,
        data_of,
        compression,
        1 << 20,
    )


def write_ros1_mcap(
    path: Path,
    attempts: Sequence[Attempt],
    topics: Topics = DEFAULT_TOPICS,
    compression: CompressionType = CompressionType.ZSTD,
    chunk_size: int = 1 << 20,
    rosout: bool = True,
) -> Path:
    """An .mcap as ``mcap convert`` writes from a Noetic bag: ros1 profile, ros1msg, ros1."""
    typestore = ros1_typestore()
    messages = RosMessages(typestore, 1)

    def schema_of(event: Event) -> tuple[str, bytes]:
        typename = typename_of(event)
        text = message_definition(typestore, typename, 1, VISION_MSGS_NOETIC)
        return _short(typename), text.encode()

    def data_of(event: Event) -> bytes:
        typename, message = messages.build(event)
        return messages.serialize(message, typename)

    return _write_mcap(
        path,
        timeline(attempts, topics, rosout=rosout),
        "ros1",
        "ros1msg",
        "ros1",
        schema_of,
        data_of,
        compression,
        chunk_size,
    )


def _number() -> dict:
    return {"type": "number"}


def _object(**properties) -> dict:
    return {"type": "object", "properties": properties}


_JSON_TIME = _object(sec=_number(), nanosec=_number())
_JSON_HEADER = _object(stamp=_JSON_TIME, frame_id={"type": "string"})
_JSON_VECTOR = _object(x=_number(), y=_number(), z=_number())
_JSON_POSE = _object(
    position=_JSON_VECTOR, orientation=_object(x=_number(), y=_number(), z=_number(), w=_number())
)
JSON_SCHEMAS = {
    DETECTIONS_TYPE: _object(
        header=_JSON_HEADER,
        detections={
            "type": "array",
            "items": _object(
                header=_JSON_HEADER,
                results={"type": "array"},
                bbox=_object(center=_JSON_POSE, size=_JSON_VECTOR),
                id={"type": "string"},
            ),
        },
    ),
    POSE_TYPE: _object(header=_JSON_HEADER, pose=_JSON_POSE),
    STRING_TYPE: _object(data={"type": "string"}),
}


def _json_pose(position: Vec3) -> dict:
    return {
        "position": {"x": position[0], "y": position[1], "z": position[2]},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    }


def json_message(event: Event) -> dict:
    header = {
        "stamp": {"sec": event.stamp // 10**9, "nanosec": event.stamp % 10**9},
        "frame_id": event.frame,
    }
    if event.kind == "detections":
        return {
            "header": header,
            "detections": [
                {
                    "header": header,
                    "results": [{"hypothesis": {"class_id": "handle", "score": 0.9}}],
                    "bbox": {
                        "center": _json_pose(h.centre),
                        "size": {"x": h.size[0], "y": h.size[1], "z": h.size[2]},
                    },
                    "id": f"handle-{k}",
                }
                for k, h in enumerate(event.handles)
            ],
        }
    if event.kind == "goal":
        return {"header": header, "pose": _json_pose(event.position)}
    return {"data": event.text}


def write_json_mcap(
    path: Path,
    attempts: Sequence[Attempt],
    topics: Topics = DEFAULT_TOPICS,
    foreign_channel: bool = False,
    chunked: bool = True,
    reorder: bool = False,
) -> Path:
    """An .mcap of ``json`` messages with ``jsonschema`` schemas, LZ4 chunks, mcap Writer.

    ``foreign_channel`` adds a protobuf channel (as Foxglove tools record) the reader must ignore.
    ``chunked`` False: messages straight in the data section. ``reorder``: each attempt's
    messages written latest first (log times unchanged), as a recorder with several
    subscriber threads may write them.
    """
    events = timeline(attempts, topics)
    if reorder:
        events = sorted(events, key=lambda e: (e.attempt, -e.log_time))

    def schema_of(event: Event) -> tuple[str, bytes]:
        name = typename_of(event)
        return name, json.dumps(JSON_SCHEMAS[name]).encode()

    def data_of(event: Event) -> bytes:
        return json.dumps(json_message(event)).encode()

    def add_foreign(writer: McapWriter) -> None:
        schema = writer.register_schema("foxglove.Log", "protobuf", b"\x0a\x03not-a-real-fds")
        channel = writer.register_channel("/foxglove/log", "protobuf", schema)
        for i in range(3):
            writer.add_message(
                channel, log_time=T0_NS + i, data=b"\xff\x00\x13" * 5, publish_time=T0_NS + i
            )

    return _write_mcap(
        path,
        events,
        "",
        "jsonschema",
        "json",
        schema_of,
        data_of,
        CompressionType.LZ4,
        4096,
        add_foreign if foreign_channel else None,
        chunked,
    )


# --------------------------------------------------------------------------------------------
# Damaged copies
# --------------------------------------------------------------------------------------------

FOOTER_RECORD_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, offset start, crc
MAGIC_BYTES = 8


def summary_start(path: Path) -> int:
    data = path.read_bytes()
    footer = len(data) - MAGIC_BYTES - FOOTER_RECORD_BYTES
    assert data[footer] == 0x02, "no footer record where the MCAP spec puts it"
    return int.from_bytes(data[footer + 9 : footer + 17], "little")


def truncated_copy(source: Path, target: Path, at: int) -> Path:
    target.write_bytes(source.read_bytes()[:at])
    return target


def summary_cut(path: Path) -> int:
    """An offset in the middle of the summary section (after the data section's DataEnd)."""
    start = summary_start(path)
    assert start > 0
    end = path.stat().st_size - MAGIC_BYTES - FOOTER_RECORD_BYTES
    return (start + end) // 2


@dataclass(frozen=True, order=True)
class ChunkSpan:
    start: int
    end: int  # one past the chunk record
    first_ns: int
    last_ns: int


def chunk_spans(path: Path) -> list[ChunkSpan]:
    """The chunks of an intact file, from its summary (third-party reader)."""
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    return sorted(
        ChunkSpan(
            c.chunk_start_offset,
            c.chunk_start_offset + c.chunk_length,
            c.message_start_time,
            c.message_end_time,
        )
        for c in summary.chunk_indexes
    )


def attempt_times(attempts: Sequence[Attempt], topics: Topics = DEFAULT_TOPICS) -> list[list[int]]:
    """Per attempt, the log times of its own messages (detections, goal, outcomes, annotation)."""
    times: list[list[int]] = [[] for _ in attempts]
    for event in timeline(attempts, topics):
        if event.attempt >= 0:
            times[event.attempt].append(event.log_time)
    return times


def salvage_bounds(
    attempts: Sequence[Attempt], spans: Sequence[ChunkSpan], cut: int
) -> tuple[int, int]:
    """``(fewest, most)`` leading attempts a salvage of a copy cut at ``cut`` can give.

    Fewest: attempts whose messages are all in chunks that end before the cut. Most: attempts
    whose messages are all in chunks that start before it (a reader may recover the messages
    of the cut chunk that precede the cut).
    """
    complete = [s for s in spans if s.end <= cut]
    begun = [s for s in spans if s.start < cut]
    complete_until = max((s.last_ns for s in complete), default=-1)
    begun_until = max((s.last_ns for s in begun), default=-1)
    times = attempt_times(attempts)

    def leading(until: int) -> int:
        n = 0
        for t in times:
            if max(t) > until:
                break
            n += 1
        return n

    return leading(complete_until), leading(begun_until)


def corrupt_goal_copy(
    source: Path, target: Path, attempts: Sequence[Attempt], index: int
) -> tuple[Path, int]:
    """Flip the sign bit of goal ``index``'s x in an uncompressed-chunk ROS 1 file.

    The chunk's CRC no longer matches; without a CRC check the goal reads as x -> -x.
    Returns the target and the offset of the flipped byte.
    """
    typestore = ros1_typestore()
    messages = RosMessages(typestore, 1)
    goal, frame = b"", 0
    for event in timeline(attempts, rosout=True):  # replay the header seq counter
        typename, message = messages.build(event)
        if event.kind == "goal" and event.attempt == index:
            goal, frame = messages.serialize(message, typename), len(event.frame.encode())
            break
    data = bytearray(source.read_bytes())
    found = data.find(goal)
    assert found > 0 and data.find(goal, found + 1) < 0, "goal bytes not found exactly once"
    x_high_byte = found + 4 + 8 + 4 + frame + 7  # seq, stamp, frame_id, then position.x LE
    data[x_high_byte] ^= 0x80
    target.write_bytes(bytes(data))
    return target, x_high_byte


def renamed_rosbag2(folder: Path, target: Path) -> Path:
    """Rename a rosbags-written bag's .mcap the way ``ros2 bag record`` names it (``_0``)."""
    shutil.copytree(folder, target)
    old = target / f"{folder.name}.mcap"
    new = target / f"{target.name}_0.mcap"
    old.rename(new)
    metadata = (target / "metadata.yaml").read_text()
    metadata = metadata.replace(f"{folder.name}.mcap", new.name)
    (target / "metadata.yaml").write_text(metadata)
    return target


def write_split_rosbag2(
    folder: Path,
    attempts: Sequence[Attempt],
    split_ns: int,
    image_bytes: int = 0,
) -> Path:
    """A rosbag2 folder split in two files at ``split_ns``, as ``ros2 bag record -b`` splits.

    Each part is written by rosbags as a bag of its own (self-contained .mcap: its own schemas
    and channels); the parts are then named ``<folder>_0.mcap``, ``<folder>_1.mcap`` and one
    metadata.yaml lists both, with per-file information and summed topic counts.
    """
    from ruamel.yaml import YAML

    events = timeline(attempts, images=image_bytes > 0)
    parts = [
        [e for e in events if e.log_time < split_ns],
        [e for e in events if e.log_time >= split_ns],
    ]
    staging = folder.parent / f".{folder.name}-parts"
    staging.mkdir()
    yaml = YAML(typ="safe")
    infos = []
    folder.mkdir()
    for k, part in enumerate(parts):
        bag = write_rosbag2(staging / f"part{k}", attempts, image_bytes=image_bytes, events=part)
        name = f"{folder.name}_{k}.mcap"
        (bag / f"part{k}.mcap").rename(folder / name)
        info = yaml.load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        info["files"][0]["path"] = name
        infos.append(info)
    shutil.rmtree(staging)
    merged = dict(infos[0])
    merged["files"] = [info["files"][0] for info in infos]
    merged["relative_file_paths"] = [info["files"][0]["path"] for info in infos]
    merged["message_count"] = sum(info["message_count"] for info in infos)
    start = infos[0]["starting_time"]["nanoseconds_since_epoch"]
    end = max(
        info["starting_time"]["nanoseconds_since_epoch"] + info["duration"]["nanoseconds"]
        for info in infos
    )
    merged["duration"] = {"nanoseconds": end - start}
    topics: dict[str, dict] = {}
    for info in infos:
        for entry in info["topics_with_message_count"]:
            name = entry["topic_metadata"]["name"]
            if name in topics:
                topics[name]["message_count"] += entry["message_count"]
            else:
                topics[name] = dict(entry)
    merged["topics_with_message_count"] = list(topics.values())
    with open(folder / "metadata.yaml", "w") as stream:
        out = YAML()
        out.default_flow_style = False
        out.dump({"rosbag2_bagfile_information": merged}, stream)
    return folder


#: The split of the two-file bag: between goal 5's pose and its outcome.
SPLIT_NS = T0_NS + 5 * PERIOD_NS + 3 * 10**9


# --------------------------------------------------------------------------------------------
# The whole set
# --------------------------------------------------------------------------------------------

ROS2_IMAGE_BYTES = 1_000_000


@dataclass
class FixtureSet:
    root: Path
    paths: dict[str, Path] = field(default_factory=dict)


def write_all(root: Path) -> FixtureSet:
    """Every fixture of ``tests/test_mcap_reading.py``, under ``root``."""
    fixtures = FixtureSet(root)
    p = fixtures.paths
    p["rosbag2"] = write_rosbag2(
        root / "hsr_session_ros2", ROS2_ATTEMPTS, image_bytes=ROS2_IMAGE_BYTES
    )
    p["ros2_mcap"] = write_ros2_mcap(root / "ros2_standalone.mcap", ROS2_ATTEMPTS)
    p["ros1"] = write_ros1_mcap(root / "noetic_converted.mcap", ROS1_ATTEMPTS)
    p["json"] = write_json_mcap(root / "json_session.mcap", JSON_ATTEMPTS)
    p["json_foreign"] = write_json_mcap(
        root / "json_with_protobuf.mcap", JSON_ATTEMPTS, foreign_channel=True
    )
    p["renamed"] = write_ros1_mcap(root / "renamed_topics.mcap", ROS1_ATTEMPTS, RENAMED_TOPICS)
    (root / "profiles").mkdir()
    p["profile_table"] = root / "profiles" / "hsrb_table.toml"
    p["profile_table"].write_text(RENAMED_TOPICS.toml(table=True))
    p["profile_top"] = root / "profiles" / "hsrb_top.toml"
    p["profile_top"].write_text(RENAMED_TOPICS.toml(table=False))
    p["goal_in_map"] = write_ros1_mcap(root / "goal_in_map.mcap", GOAL_IN_MAP_ATTEMPTS)
    p["detection_in_odom"] = write_json_mcap(
        root / "detection_in_odom.mcap", DETECTION_IN_ODOM_ATTEMPTS
    )
    ros2_file = p["rosbag2"] / f"{p['rosbag2'].name}.mcap"
    (root / "damaged").mkdir()
    p["cut_half"] = truncated_copy(
        ros2_file, root / "damaged" / "cut_half.mcap", ros2_file.stat().st_size // 2
    )
    p["cut_summary"] = truncated_copy(
        ros2_file, root / "damaged" / "cut_summary.mcap", summary_cut(ros2_file)
    )
    p["ros1_crc"] = write_ros1_mcap(
        root / "ros1_crc.mcap", ROS1_ATTEMPTS, compression=CompressionType.NONE, chunk_size=64
    )
    p["corrupt"], _ = corrupt_goal_copy(
        p["ros1_crc"], root / "damaged" / "corrupt_chunk.mcap", ROS1_ATTEMPTS, CORRUPTED_ATTEMPT
    )
    p["rosbag2_named_0"] = renamed_rosbag2(p["rosbag2"], root / "hsr_session_record")
    p["rosbag2_split"] = write_split_rosbag2(root / "hsr_session_split", ROS2_ATTEMPTS, SPLIT_NS)
    p["rosbag2_zstd"] = write_rosbag2(
        root / "hsr_session_zstd",
        ROS2_ATTEMPTS,
        image_bytes=ROS2_IMAGE_BYTES,
        compression=CompressionMode.STORAGE,
    )
    p["rosbag2_message_zstd"] = write_rosbag2(
        root / "hsr_session_msgzstd", ROS2_ATTEMPTS, compression=CompressionMode.MESSAGE
    )
    p["json_unchunked"] = write_json_mcap(
        root / "json_unchunked.mcap", JSON_ATTEMPTS, chunked=False
    )
    p["json_reordered"] = write_json_mcap(root / "json_reordered.mcap", JSON_ATTEMPTS, reorder=True)
    return fixtures


if __name__ == "__main__":
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    for name, path in write_all(out).paths.items():
        print(f"{name:18} {path}")
