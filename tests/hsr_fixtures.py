"""HSR grasp sessions as ROS 1 ``.bag`` files and rosbag2 folders, on a robot that moves.

Nothing here uses ``execmodel``: every file is written by an independent writer (rosbags'
``rosbag1.Writer`` and ``rosbag2.Writer`` with sqlite3 or MCAP storage, messages serialized by
rosbags typestores from the definitions in ``mcap_fixtures``), or patched byte by byte the way
the ROS tools leave them (an unindexed bag, a ROS bag v1.2, a Humble-era sqlite3 bag).

The session: a Toyota HSR drives and turns while its torso lifts and its head pans and tilts. The
handle detector reports boxes in the head camera's optical frame, the grasp goals are in
``odom``, and the TF tree that links them to ``base_link`` is in the recording itself:

    odom -> base_footprint                          dynamic (/tf, 50 Hz): drives and turns
    base_footprint -> base_link                     static  (/tf_static, once)
    base_link -> torso_lift_link                    dynamic (/tf, 20 Hz): lifts
    base_link -> arm_lift_link                      dynamic (/tf, 20 Hz): a branch not needed
    torso_lift_link -> head_pan_link                dynamic (/tf, 20 Hz): pans back and forth
    head_pan_link -> head_tilt_link                 dynamic (/tf, 20 Hz): tilts down
    head_tilt_link -> head_rgbd_sensor_link         static
    head_rgbd_sensor_link -> head_rgbd_sensor_rgb_frame   static, optical (z forward, x right)
    base_link -> base_range_sensor_link             static, a branch not needed

Every joint moves at a constant rate between knots that fall on its own TF samples (linear
translation, rotation about a fixed axis), so interpolating each edge between its two samples
(translation linearly, rotation by slerp) gives the motion exactly, while taking the latest
sample instead is off by millimetres. The expected ``base_link`` values are computed from the
analytic motion at each message's stamp (:func:`lookup`): never from the recorded samples.

What each grasp must give is in :func:`expected_rows`; ``python tests/hsr_fixtures.py FOLDER``
writes every fixture into FOLDER for inspection.
"""

from __future__ import annotations

import json
import math
import shutil
import sqlite3
import struct
import sys
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from io import StringIO
from pathlib import Path

import mcap_fixtures as F
import numpy as np
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # x, y, z, w (ROS order)

# --------------------------------------------------------------------------------------------
# Geometry, written out here (plain numpy)
# --------------------------------------------------------------------------------------------


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w); all zeros counts as the identity."""
    x, y, z, w = (float(v) for v in q)
    n = x * x + y * y + z * z + w * w
    if n == 0.0:
        return np.eye(3)
    s = 2.0 / n
    return np.array(
        [
            [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
            [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
            [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
        ]
    )


def matrix_to_quat(r: np.ndarray) -> Quat:
    """Unit quaternion (x, y, z, w, w >= 0) of a rotation matrix (Shepperd's method)."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4)
    elif r[0, 0] >= r[1, 1] and r[0, 0] >= r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = (s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s)
    elif r[1, 1] >= r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4, (r[1, 0] - r[0, 1]) / s)
    sign = -1.0 if q[3] < 0 else 1.0
    return tuple(float(sign * v) for v in q)  # type: ignore[return-value]


def homogeneous(r: np.ndarray, t: Sequence[float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def inverse(m: np.ndarray) -> np.ndarray:
    r, t = m[:3, :3], m[:3, 3]
    return homogeneous(r.T, -r.T @ t)


def apply(m: np.ndarray, p: Sequence[float]) -> np.ndarray:
    return m[:3, :3] @ np.asarray(p, dtype=float) + m[:3, 3]


#: head_rgbd_sensor_link -> head_rgbd_sensor_rgb_frame: the ROS optical convention (REP 103):
#: the optical frame's z is the body's x (forward), its x the body's -y (right), its y the
#: body's -z (down). Columns: the optical axes in the body frame.
OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

# --------------------------------------------------------------------------------------------
# The robot: TF tree and motion
# --------------------------------------------------------------------------------------------

T0_NS = F.T0_NS
BASE_START_NS = T0_NS + 5_000_000
BASE_PERIOD_NS = 20_000_000  # odom -> base_footprint at 50 Hz (the base controller)
JOINT_START_NS = T0_NS + 537_000_000
JOINT_PERIOD_NS = 50_000_000  # joint transforms at 20 Hz (robot_state_publisher)
STATIC_STAMP_NS = T0_NS + 1_000_000
STATIC_LOG_NS = T0_NS + 1_800_000
PERIODIC_STATIC_START_NS = T0_NS + 3_000_000
PERIODIC_STATIC_PERIOD_NS = 100_000_000  # static links on /tf at 10 Hz (old tf style)
#: The head pans back and forth, turning at knots on its own TF samples (every 80th).
PAN_KNOT_PERIOD_NS = 80 * JOINT_PERIOD_NS

CAMERA_FRAME = "head_rgbd_sensor_rgb_frame"
GOAL_FRAME = "odom"
#: A frame the recording's TF tree never mentions (the stereo camera's TF was not running).
DISCONNECTED_FRAME = "head_l_stereo_camera_frame"


def _seconds(t_ns: int) -> float:
    return (t_ns - T0_NS) / 1e9


def _pan(t_ns: int) -> float:
    """A triangle wave between -0.3 and 0.3 rad, its corners on the joint TF samples."""
    u = (t_ns - JOINT_START_NS) / PAN_KNOT_PERIOD_NS
    phase = u % 2.0
    return -0.3 + 0.6 * phase if phase < 1.0 else 0.3 - 0.6 * (phase - 1.0)


@dataclass(frozen=True)
class Edge:
    """One TF edge: the pose of ``child`` in ``parent`` (p_parent = R p_child + t) at a time.

    ``publisher``: ``base`` (50 Hz), ``joints`` (20 Hz) or ``static``.
    """

    parent: str
    child: str
    publisher: str
    motion: Callable[[int], tuple[np.ndarray, Sequence[float]]]

    def matrix(self, t_ns: int) -> np.ndarray:
        r, t = self.motion(t_ns)
        return homogeneous(r, t)


def _fixed(
    r: np.ndarray, t: Sequence[float]
) -> Callable[[int], tuple[np.ndarray, Sequence[float]]]:
    return lambda _t: (r, t)


HSR_TREE: tuple[Edge, ...] = (
    Edge(
        "odom",
        "base_footprint",
        "base",
        lambda t: (
            rot_z(0.3 + 0.07 * _seconds(t)),
            (1.2 + 0.11 * _seconds(t), -0.65 - 0.04 * _seconds(t), 0.0),
        ),
    ),
    Edge("base_footprint", "base_link", "static", _fixed(np.eye(3), (0.012, -0.004, 0.0685))),
    Edge(
        "base_link",
        "torso_lift_link",
        "joints",
        lambda t: (
            np.eye(3),
            (0.0, 0.0, 0.752 + 0.006 * _seconds(t)),
        ),
    ),
    Edge(
        "base_link",
        "arm_lift_link",
        "joints",
        lambda t: (
            np.eye(3),
            (0.0, 0.0, 0.340 + 0.012 * _seconds(t)),
        ),
    ),
    Edge(
        "torso_lift_link",
        "head_pan_link",
        "joints",
        lambda t: (
            rot_z(_pan(t)),
            (0.0, 0.0, 0.012),
        ),
    ),
    Edge(
        "head_pan_link",
        "head_tilt_link",
        "joints",
        lambda t: (
            rot_y(0.35 + 0.004 * _seconds(t)),
            (0.02, 0.0, 0.0),
        ),
    ),
    Edge(
        "head_tilt_link",
        "head_rgbd_sensor_link",
        "static",
        _fixed(rot_x(0.015), (-0.0798, 0.022, 0.2152)),
    ),
    Edge("head_rgbd_sensor_link", CAMERA_FRAME, "static", _fixed(OPTICAL, (0.0, -0.0175, 0.0))),
    Edge("base_link", "base_range_sensor_link", "static", _fixed(np.eye(3), (0.1675, 0.0, 0.1844))),
)
EDGES = {edge.child: edge for edge in HSR_TREE}

# --------------------------------------------------------------------------------------------
# The grasps
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HandleBox:
    """A detected handle as the world has it: in ``base_link`` at the detection's stamp.

    ``yaw`` turns the box about base_link's z (0: axis-aligned in base_link, hence rotated in
    the camera frame). ``zero_quaternion``: the detector writes an all-zero orientation (the
    identity), so the box is axis-aligned in the camera frame instead.
    """

    centre: Vec3
    size: Vec3 = (0.021, 0.135, 0.027)
    yaw: float = 0.0
    zero_quaternion: bool = False


@dataclass(frozen=True)
class Grasp:
    """One attempt: the detected handles (listed in this order), the commanded gripper position
    in base_link at the goal's stamp, the outcome (None: no outcome message) and annotation."""

    handles: tuple[HandleBox, ...]
    gripper: Vec3
    outcome: bool | None
    relations: tuple[str, ...] | None = None
    detection_lead_ns: int = 400_000_000
    zero_goal_stamp: bool = False  # header stamp 0: the goal's log time is its stamp
    detection_frame: str = CAMERA_FRAME


def _far(x: float, y: float, z: float) -> HandleBox:
    """A second handle, farther from the robot but nearer the camera (up at the head)."""
    return HandleBox((x, y, z), (0.019, 0.118, 0.025))


GRASPS: tuple[Grasp, ...] = (
    # 0: the detection is 31.5 ms before the first joint sample: the nearest sample is used.
    Grasp(
        (HandleBox((0.712, 0.031, 0.548)), _far(0.62, -0.35, 1.12)), (0.7031, 0.0287, 0.5512), True
    ),
    # 1: the nearer handle listed second.
    Grasp(
        (_far(0.64, 0.41, 1.16), HandleBox((0.688, 0.112, 0.433), (0.018, 0.121, 0.031))),
        (0.5902, 0.1093, 0.4355),
        False,
        ("far_in_front_of_x",),
    ),
    # 2: an all-zero box orientation; a goal with a zero header stamp.
    Grasp(
        (HandleBox((0.745, -0.058, 0.612), zero_quaternion=True), _far(0.70, 0.45, 1.05)),
        (0.7433, -0.1391, 0.6108),
        False,
        zero_goal_stamp=True,
    ),
    # 3: no outcome.
    Grasp(
        (HandleBox((0.701, 0.012, 0.498)), _far(0.58, -0.30, 1.10)), (0.6998, 0.0101, 0.4991), None
    ),
    # 4: a handle turned 0.35 rad about base_link's z (a cabinet at an angle).
    Grasp(
        (_far(0.52, 0.33, 1.14), HandleBox((0.7277, 0.0443, 0.5736), yaw=0.35)),
        (0.7191, 0.0452, 0.5702),
        True,
    ),
    Grasp(
        (HandleBox((0.659, -0.021, 0.377)), _far(0.803, 0.25, 0.81)),
        (0.6612, 0.0555, 0.3801),
        False,
        ("behind_y",),
    ),
    Grasp(
        (HandleBox((0.74, -0.012, 0.52)), _far(0.66, 0.38, 1.08)),
        (0.7342, -0.0101, 0.5566),
        False,
        ("above", "centered_along_z"),
    ),
    # 7: seen 1.6 s before the goal (the planner took its time).
    Grasp(
        (HandleBox((0.7194, 0.0566, 0.6189)), _far(0.50, 0.50, 1.10)),
        (0.7201, 0.0572, 0.6183),
        True,
        detection_lead_ns=1_600_000_000,
    ),
)

#: The attempt whose detection is in a frame the TF tree lacks (``disconnected`` fixture).
DISCONNECTED_ATTEMPT = 2

ATTEMPT_PERIOD_NS = 4_000_000_000
FIRST_GOAL_NS = T0_NS + 900_000_000
GOAL_LAG_NS = 2_300_000  # goal log time - header stamp
DETECTION_LAG_NS = 62_000_000  # detection log time - header stamp (image capture time)
OUTCOME_DELAY_NS = 2_500_000_000
ANNOTATION_DELAY_NS = 2_600_000_000
IMAGE_DELAY_NS = 1_200_000_000
IMAGE_LAG_NS = 33_000_000
SESSION_TAIL_NS = 3_000_000_000  # TF runs on this long after the last goal
#: TF stops this long before the last goal (``past_tolerance`` fixture).
TF_STOP_BEFORE_LAST_GOAL_NS = 1_000_000_000
DEFAULT_TF_TOLERANCE = 0.1

IMAGE_TOPIC = "/hsrb/head_rgbd_sensor/rgb/image_raw"
IMAGE_SHAPE = (480, 640)  # rgb8: 921,600 bytes a frame
IMAGE_ATTEMPTS = (0, 2, 4, 6)


def _on_grid(start: int, period: int, near: int, fraction: float) -> int:
    k = (near - start) // period
    return start + k * period + round(fraction * period)


def goal_query_ns(i: int) -> int:
    """The time goal ``i`` is transformed at: its header stamp, or its log time if that is 0."""
    return _on_grid(
        BASE_START_NS, BASE_PERIOD_NS, FIRST_GOAL_NS + i * ATTEMPT_PERIOD_NS, 0.31 + 0.07 * (i % 6)
    )


def goal_stamp_ns(grasps: Sequence[Grasp], i: int) -> int:
    return 0 if grasps[i].zero_goal_stamp else goal_query_ns(i)


def goal_log_ns(grasps: Sequence[Grasp], i: int) -> int:
    """The goal's log time: the experience's ``stamp``."""
    return goal_query_ns(i) if grasps[i].zero_goal_stamp else goal_query_ns(i) + GOAL_LAG_NS


def detection_stamp_ns(grasps: Sequence[Grasp], i: int) -> int:
    near = goal_query_ns(i) - grasps[i].detection_lead_ns
    return _on_grid(JOINT_START_NS, JOINT_PERIOD_NS, near, 0.37 + 0.09 * (i % 4))


def detection_log_ns(grasps: Sequence[Grasp], i: int) -> int:
    return detection_stamp_ns(grasps, i) + DETECTION_LAG_NS


# --------------------------------------------------------------------------------------------
# A session: what is recorded, and how
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Session:
    """One recording of the grasps, with its TF.

    ``tf_static_topic`` None: no static topic; the static links go on ``tf_topic`` at 10 Hz,
    as ROS 1's old ``tf/static_transform_publisher`` does. ``tf_stop_ns``: no dynamic TF sample
    after this stamp. ``slash``: ROS 1 style frame ids with a leading "/" (in the TF and on the
    detections; the goals keep "odom"). ``decoy_tf``: wrong transforms on ``/tf`` and
    ``/tf_static`` too (for a profile whose ``tf_topics`` name other topics).
    """

    grasps: tuple[Grasp, ...] = GRASPS
    topics: F.Topics = F.DEFAULT_TOPICS
    tf_topic: str = "/tf"
    tf_static_topic: str | None = "/tf_static"
    tf_stop_ns: int | None = None
    slash: bool = False
    decoy_tf: bool = False
    images: bool = True

    @property
    def end_ns(self) -> int:
        return goal_query_ns(len(self.grasps) - 1) + SESSION_TAIL_NS

    def samples(self, edge: Edge) -> np.ndarray:
        """Header stamps of the recorded samples of a non-static edge."""
        if edge.publisher == "base":
            start, period = BASE_START_NS, BASE_PERIOD_NS
        elif edge.publisher == "joints":
            start, period = JOINT_START_NS, JOINT_PERIOD_NS
        else:
            start, period = PERIODIC_STATIC_START_NS, PERIODIC_STATIC_PERIOD_NS
        stop = self.end_ns if self.tf_stop_ns is None else self.tf_stop_ns
        if edge.publisher == "static":
            stop = self.end_ns
        return np.arange(start, stop + 1, period, dtype=np.int64)

    def latched(self, edge: Edge) -> bool:
        """True: the edge holds at all times (recorded on a topic ending in ``tf_static``)."""
        return edge.publisher == "static" and self.tf_static_topic is not None

    def frame(self, name: str) -> str:
        return f"/{name}" if self.slash else name


SESSION = Session()


def past_tolerance_session() -> Session:
    last = goal_query_ns(len(GRASPS) - 1)
    return Session(tf_stop_ns=last - TF_STOP_BEFORE_LAST_GOAL_NS)


def disconnected_session() -> Session:
    grasps = list(GRASPS)
    grasps[DISCONNECTED_ATTEMPT] = replace(
        grasps[DISCONNECTED_ATTEMPT], detection_frame=DISCONNECTED_FRAME
    )
    return Session(grasps=tuple(grasps))


RENAMED_TF_TOPICS = ("/hsrb/tf", "/hsrb/tf_static")


def renamed_session() -> Session:
    """Every topic renamed, TF on /hsrb/tf*, profile frame base_footprint, decoys on /tf*."""
    return Session(
        topics=F.RENAMED_TOPICS,
        tf_topic=RENAMED_TF_TOPICS[0],
        tf_static_topic=RENAMED_TF_TOPICS[1],
        decoy_tf=True,
    )


#: A launch file that renamed the goal topic: the profile's goal topic is missing.
MISSING_GOAL_TOPIC = "/grasp_handle/target_pose"


def missing_topic_session() -> Session:
    return Session(topics=replace(F.DEFAULT_TOPICS, goal=MISSING_GOAL_TOPIC))


def renamed_profile_toml() -> str:
    tf = ", ".join(f'"{t}"' for t in RENAMED_TF_TOPICS)
    return F.RENAMED_TOPICS.toml(table=True) + f"tf_topics = [{tf}]\ntf_tolerance = 0.1\n"


#: With this tolerance the last goal of the past-tolerance session uses the last base sample.
TOLERANT_TOLERANCE = 1.5


def tolerant_profile_toml() -> str:
    return f"tf_tolerance = {TOLERANT_TOLERANCE}\n"


# --------------------------------------------------------------------------------------------
# Expected values, from the analytic motion
# --------------------------------------------------------------------------------------------


class Untransformable(Exception):
    """No transform: an unknown frame, or a stamp farther than the tolerance from the samples."""


def _strip(frame: str) -> str:
    return frame.lstrip("/")


def _chain(frame: str) -> list[Edge]:
    """Edges from ``frame`` up to the root (odom)."""
    out = []
    while frame in EDGES:
        out.append(EDGES[frame])
        frame = EDGES[frame].parent
    return out


def _known(frame: str) -> bool:
    return frame in EDGES or any(edge.parent == frame for edge in HSR_TREE)


def edge_time(session: Session, edge: Edge, query_ns: int, tolerance: float) -> int:
    """The time an edge is evaluated at for a query: the query itself inside its samples, the
    nearest sample within ``tolerance`` outside; else :class:`Untransformable`."""
    if session.latched(edge):
        return query_ns
    samples = session.samples(edge)
    first, last = int(samples[0]), int(samples[-1])
    if first <= query_ns <= last:
        return query_ns
    nearest = first if query_ns < first else last
    if abs(query_ns - nearest) <= tolerance * 1e9:
        return nearest
    raise Untransformable(f"{edge.parent} -> {edge.child} at {query_ns} (samples {first}..{last})")


def _compose(target: str, source: str, time_of: Callable[[Edge], int]) -> np.ndarray:
    """T_target_source through the lowest common ancestor only (the edges above it cancel, as
    in tf2), each edge evaluated at ``time_of(edge)``."""
    target, source = _strip(target), _strip(source)
    if target == source:
        return np.eye(4)
    if not (_known(target) and _known(source)):
        raise Untransformable(f"no path from {source} to {target}")
    up_source, up_target = _chain(source), _chain(target)
    above = {edge.child for edge in up_source} & {edge.child for edge in up_target}

    def to_ancestor(chain: list[Edge]) -> np.ndarray:
        m = np.eye(4)
        for edge in chain:
            if edge.child in above:
                break
            m = edge.matrix(time_of(edge)) @ m
        return m

    return inverse(to_ancestor(up_target)) @ to_ancestor(up_source)


def lookup(
    session: Session, target: str, source: str, query_ns: int, tolerance: float
) -> np.ndarray:
    """T_target_source (p_target = T p_source) as the recording's TF gives it at ``query_ns``:
    the analytic motion at the query, or at an edge's nearest sample within ``tolerance``."""
    return _compose(target, source, lambda edge: edge_time(session, edge, query_ns, tolerance))


def true_pose(target: str, source: str, t_ns: int) -> np.ndarray:
    """T_target_source of the real robot at ``t_ns`` (what the recorded messages are made of)."""
    return _compose(target, source, lambda _edge: t_ns)


def _corners(size: Sequence[float]) -> np.ndarray:
    half = np.asarray(size, dtype=float) / 2
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return signs * half


@dataclass(frozen=True)
class WrittenBox:
    """A box as the detection message carries it, in the detection's frame."""

    centre: np.ndarray
    orientation: Quat
    size: Vec3


def written_box(handle: HandleBox, frame: str, stamp_ns: int) -> WrittenBox:
    """The detector's message for a handle: its pose in ``frame`` (camera) at the stamp."""
    t_frame_bl = true_pose(frame, "base_link", stamp_ns)
    centre = apply(t_frame_bl, handle.centre)
    if handle.zero_quaternion:
        return WrittenBox(centre, (0.0, 0.0, 0.0, 0.0), handle.size)
    r = t_frame_bl[:3, :3] @ rot_z(handle.yaw)
    return WrittenBox(centre, matrix_to_quat(r), handle.size)


def box_in(box: WrittenBox, t_target_frame: np.ndarray) -> tuple[float, ...]:
    """(min xyz, max xyz): the axis-aligned box of the 8 corners moved into the target frame."""
    r = quat_to_matrix(box.orientation)
    corners = box.centre + _corners(box.size) @ r.T
    moved = corners @ t_target_frame[:3, :3].T + t_target_frame[:3, 3]
    return (*moved.min(axis=0), *moved.max(axis=0))


def written_goal(grasp: Grasp, i: int) -> tuple[np.ndarray, Quat]:
    """The goal message's pose in odom: the commanded base_link gripper at the goal's time."""
    t_odom_bl = true_pose(GOAL_FRAME, "base_link", goal_query_ns(i))
    position = apply(t_odom_bl, grasp.gripper)
    # The gripper points forward, palm down: only the position is used.
    orientation = matrix_to_quat(t_odom_bl[:3, :3] @ rot_y(math.pi / 2))
    return position, orientation


def expected_rows(
    session: Session,
    stem: str,
    frame: str | None = None,
    tolerance: float = DEFAULT_TF_TOLERANCE,
) -> tuple[list[dict], int]:
    """The experience rows in ``frame`` (default: the profile's), attempts without outcome or
    transform left out, and the number left out as untransformable (what ``--salvage`` skips).
    Episode ids are ``<stem>-<start>-<goal number>``, the start the recording's first message.

    Each goal and detection is moved at its own stamp with :func:`lookup` (``tolerance`` in
    seconds); the handle is the box whose axis-aligned box, in ``frame``, has the nearest centre.
    """
    frame = frame or session.topics.frame
    grasps = session.grasps
    prefix = f"{stem}-{F.start_stamp(messages(session)[0].log_time)}"  # the first message's
    rows, untransformable = [], 0
    for i, grasp in enumerate(grasps):
        try:
            goal_position, _ = written_goal(grasp, i)
            t_goal = lookup(session, frame, GOAL_FRAME, goal_query_ns(i), tolerance)
            gripper = apply(t_goal, goal_position)
            stamp = detection_stamp_ns(grasps, i)
            t_detection = lookup(session, frame, grasp.detection_frame, stamp, tolerance)
        except Untransformable:
            if grasp.outcome is not None:
                untransformable += 1
            continue
        if grasp.outcome is None:
            continue
        boxes = [box_in(written_box(h, CAMERA_FRAME, stamp), t_detection) for h in grasp.handles]
        norms = [np.linalg.norm((np.array(b[:3]) + np.array(b[3:])) / 2) for b in boxes]
        box = boxes[int(np.argmin(norms))]
        rows.append(
            {
                "episode_id": f"{prefix}-{i:05d}",
                "stamp": goal_log_ns(grasps, i),
                "action": "grasp_handle",
                "object_type": "DrawerHandle",
                "gripper_x": float(gripper[0]),
                "gripper_y": float(gripper[1]),
                "gripper_z": float(gripper[2]),
                "handle_min_x": float(box[0]),
                "handle_min_y": float(box[1]),
                "handle_min_z": float(box[2]),
                "handle_max_x": float(box[3]),
                "handle_max_y": float(box[4]),
                "handle_max_z": float(box[5]),
                "success": grasp.outcome,
                "mode": None,
                "failure_relations": None if grasp.relations is None else list(grasp.relations),
                "synthetic": False,
                "source_episode_id": None,
            }
        )
    return rows, untransformable


def nearest_index(grasp: Grasp) -> int:
    """Which listed handle is the grasped one (smallest norm of its centre in base_link)."""
    return int(np.argmin([np.linalg.norm(h.centre) for h in grasp.handles]))


def skipped_without_outcome(session: Session) -> int:
    return sum(g.outcome is None for g in session.grasps)


# --------------------------------------------------------------------------------------------
# The messages of a recording
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Transform:
    parent: str
    child: str
    stamp: int
    rotation: Quat
    translation: Vec3


@dataclass(frozen=True)
class Msg:
    """One message. ``kind``: tf, detections, goal, outcome, annotation or image."""

    log_time: int
    topic: str
    kind: str
    callerid: str
    stamp: int = 0
    frame: str = ""
    transforms: tuple[Transform, ...] = ()
    boxes: tuple[WrittenBox, ...] = ()
    position: Vec3 = (0.0, 0.0, 0.0)
    orientation: Quat = (0.0, 0.0, 0.0, 1.0)
    text: str = ""
    latched: bool = False


def _transform(session: Session, edge: Edge, stamp: int, decoy: bool = False) -> Transform:
    m = edge.matrix(stamp)
    r, t = m[:3, :3], m[:3, 3]
    if decoy:  # what some other robot's TF says: half a metre off and turned
        r = rot_z(0.4) @ r
        t = t + np.array([0.5, -0.3, 0.2])
    return Transform(
        session.frame(edge.parent),
        session.frame(edge.child),
        stamp,
        matrix_to_quat(r),
        (float(t[0]), float(t[1]), float(t[2])),
    )


def _lag(k: int, base: int, step: int, n: int) -> int:
    return base + (k % n) * step


def tf_messages(
    session: Session, tf_topic: str, static_topic: str | None, decoy: bool = False
) -> list[Msg]:
    """The TF traffic: the base controller's and robot_state_publisher's /tf, and the static
    links once on ``static_topic`` (latched) or, if None, at 10 Hz on ``tf_topic``."""
    out: list[Msg] = []
    for publisher, callerid, lag in (
        ("base", "/hsrb/omni_base_controller", (1_200_000, 150_000, 5)),
        ("joints", "/robot_state_publisher", (3_100_000, 400_000, 3)),
    ):
        edges = [e for e in HSR_TREE if e.publisher == publisher]
        stamps = session.samples(edges[0])
        if decoy:
            stamps = stamps[::5]
        for k, stamp in enumerate(stamps.tolist()):
            transforms = tuple(_transform(session, e, stamp, decoy) for e in edges)
            out.append(Msg(stamp + _lag(k, *lag), tf_topic, "tf", callerid, transforms=transforms))
    static_edges = [e for e in HSR_TREE if e.publisher == "static"]
    if static_topic is not None:
        transforms = tuple(_transform(session, e, STATIC_STAMP_NS, decoy) for e in static_edges)
        out.append(
            Msg(
                STATIC_LOG_NS,
                static_topic,
                "tf",
                "/robot_state_publisher",
                transforms=transforms,
                latched=True,
            )
        )
    else:
        for stamp in session.samples(static_edges[0]).tolist():
            transforms = tuple(_transform(session, e, stamp) for e in static_edges)
            out.append(
                Msg(
                    stamp + 900_000,
                    tf_topic,
                    "tf",
                    "/static_transform_publisher",
                    transforms=transforms,
                )
            )
    return out


def messages(session: Session) -> list[Msg]:
    """Every message of the recording, in log-time order."""
    topics = session.topics
    grasps = session.grasps
    out = tf_messages(session, session.tf_topic, session.tf_static_topic)
    if session.decoy_tf:
        out += tf_messages(session, "/tf", "/tf_static", decoy=True)
    for i, grasp in enumerate(grasps):
        stamp = detection_stamp_ns(grasps, i)
        boxes = tuple(written_box(h, CAMERA_FRAME, stamp) for h in grasp.handles)
        frame = grasp.detection_frame
        if frame == CAMERA_FRAME:
            frame = session.frame(frame)
        out.append(
            Msg(
                detection_log_ns(grasps, i),
                topics.detections,
                "detections",
                "/handle_detector",
                stamp=stamp,
                frame=frame,
                boxes=boxes,
            )
        )
        position, orientation = written_goal(grasp, i)
        out.append(
            Msg(
                goal_log_ns(grasps, i),
                topics.goal,
                "goal",
                "/grasp_handle",
                stamp=goal_stamp_ns(grasps, i),
                frame=GOAL_FRAME,
                position=tuple(float(v) for v in position),
                orientation=orientation,
            )
        )
        t = goal_log_ns(grasps, i)
        if grasp.outcome is not None:
            word = topics.success if grasp.outcome else topics.failure
            out.append(
                Msg(t + OUTCOME_DELAY_NS, topics.outcome, "outcome", "/grasp_handle", text=word)
            )
        if grasp.relations is not None:
            out.append(
                Msg(
                    t + ANNOTATION_DELAY_NS,
                    topics.annotation,
                    "annotation",
                    "/annotator",
                    text=json.dumps(list(grasp.relations)),
                )
            )
        if session.images and i in IMAGE_ATTEMPTS:
            seen = t + IMAGE_DELAY_NS
            out.append(
                Msg(
                    seen,
                    IMAGE_TOPIC,
                    "image",
                    "/hsrb/head_rgbd_sensor/camera",
                    stamp=seen - IMAGE_LAG_NS,
                    frame=session.frame(CAMERA_FRAME),
                )
            )
    out.sort(key=lambda m: m.log_time)
    return out


# --------------------------------------------------------------------------------------------
# Messages as rosbags objects
# --------------------------------------------------------------------------------------------

TF_TYPE = "tf2_msgs/msg/TFMessage"
#: ROS 1 Noetic tf2_msgs/TFMessage (rosbags' Noetic store lacks tf2_msgs).
TF_NOETIC = {TF_TYPE: "geometry_msgs/TransformStamped[] transforms\n"}


def ros1_typestore() -> Typestore:
    typestore = F.ros1_typestore()
    types = {}
    for name, text in TF_NOETIC.items():
        types.update(get_types_from_msg(text, name))
    typestore.register(types)
    return typestore


def ros2_typestore() -> Typestore:
    return F.ros2_typestore()


def typename_of(msg: Msg) -> str:
    return {
        "tf": TF_TYPE,
        "detections": F.DETECTIONS_TYPE,
        "goal": F.POSE_TYPE,
        "image": F.IMAGE_TYPE,
    }.get(msg.kind, F.STRING_TYPE)


class Builder:
    """Builds rosbags message objects for ROS 1 (Noetic) or ROS 2 (Humble) and serializes them."""

    def __init__(self, ros_version: int) -> None:
        self.version = ros_version
        self.ts = ros1_typestore() if ros_version == 1 else ros2_typestore()
        self.T = self.ts.types
        self.seq: dict[str, int] = defaultdict(int)  # ROS 1: one counter per publisher
        height, width = IMAGE_SHAPE
        self.image = np.random.default_rng(11).integers(0, 256, height * width * 3, dtype=np.uint8)

    def definition(self, typename: str) -> tuple[str, str]:
        """(message definition text, md5 for ROS 1 / RIHS01 for ROS 2)."""
        own = F.VISION_MSGS_NOETIC if self.version == 1 else F.VISION_MSGS_HUMBLE
        text = F.message_definition(self.ts, typename, self.version, own)
        if self.version == 1:
            return text, self.ts.generate_msgdef(typename, ros_version=1)[1]
        return text, self.ts.hash_rihs01(typename)

    def time(self, ns: int):
        return self.T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    def header(self, key: str, ns: int, frame: str):
        if self.version == 1:
            self.seq[key] += 1
            return self.T["std_msgs/msg/Header"](
                seq=self.seq[key], stamp=self.time(ns), frame_id=frame
            )
        return self.T["std_msgs/msg/Header"](stamp=self.time(ns), frame_id=frame)

    def vector(self, v: Sequence[float], kind: str = "Vector3"):
        return self.T[f"geometry_msgs/msg/{kind}"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quaternion(self, q: Sequence[float]):
        x, y, z, w = (float(v) for v in q)
        return self.T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)

    def pose(self, position: Sequence[float], orientation: Sequence[float]):
        return self.T["geometry_msgs/msg/Pose"](
            position=self.vector(position, "Point"), orientation=self.quaternion(orientation)
        )

    def detection(self, key: str, box: WrittenBox, msg: Msg, k: int):
        return F.detection_3d(
            self.T,
            self.version,
            self.pose(box.centre, box.orientation),
            self.vector(box.size),
            0.91,
            self.header(key, msg.stamp, msg.frame),
            self.header(key + "/cloud", msg.stamp, msg.frame),
            k,
        )

    def build(self, msg: Msg):
        T = self.T
        key = f"{msg.topic}#{msg.callerid}"
        typename = typename_of(msg)
        if msg.kind == "tf":
            transforms = [
                T["geometry_msgs/msg/TransformStamped"](
                    header=self.header(key, tr.stamp, tr.parent),
                    child_frame_id=tr.child,
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=self.vector(tr.translation),
                        rotation=self.quaternion(tr.rotation),
                    ),
                )
                for tr in msg.transforms
            ]
            return T[typename](transforms=transforms)
        if msg.kind == "detections":
            return T[typename](
                header=self.header(key, msg.stamp, msg.frame),
                detections=[self.detection(key, b, msg, k) for k, b in enumerate(msg.boxes)],
            )
        if msg.kind == "goal":
            return T[typename](
                header=self.header(key, msg.stamp, msg.frame),
                pose=self.pose(msg.position, msg.orientation),
            )
        if msg.kind == "image":
            height, width = IMAGE_SHAPE
            return T[typename](
                header=self.header(key, msg.stamp, msg.frame),
                height=height,
                width=width,
                encoding="rgb8",
                is_bigendian=0,
                step=width * 3,
                data=self.image,
            )
        return T[typename](data=msg.text)

    def serialize(self, msg: Msg) -> bytes:
        typename = typename_of(msg)
        message = self.build(msg)
        if self.version == 1:
            return bytes(self.ts.serialize_ros1(message, typename))
        return bytes(self.ts.serialize_cdr(message, typename))


# --------------------------------------------------------------------------------------------
# Writers
# --------------------------------------------------------------------------------------------


def write_bag(path: Path, session: Session = SESSION) -> Path:
    """A ROS 1 bag (v2.0, rosbags ``rosbag1.Writer``), one connection per topic and publisher:
    /tf has two (the base controller and robot_state_publisher), /tf_static is latched."""
    builder = Builder(1)
    with Bag1Writer(path) as writer:
        connections = {}
        for msg in messages(session):
            key = (msg.topic, msg.callerid)
            if key not in connections:
                typename = typename_of(msg)
                text, md5 = builder.definition(typename)
                connections[key] = writer.add_connection(
                    msg.topic,
                    typename,
                    msgdef=text,
                    md5sum=md5,
                    callerid=msg.callerid,
                    latching=1 if msg.latched else None,
                )
            writer.write(connections[key], msg.log_time, builder.serialize(msg))
    return path


def write_rosbag2(
    folder: Path,
    session: Session = SESSION,
    storage: StoragePlugin = StoragePlugin.SQLITE3,
    compression: CompressionMode = CompressionMode.NONE,
    only: Iterable[Msg] | None = None,
) -> Path:
    """A rosbag2 folder (rosbags ``rosbag2.Writer``, metadata version 9), CDR messages.

    ``compression`` FILE: the .db3 zstd-compressed whole (``.db3.zstd``); MESSAGE: each
    message. ``only``: write just these messages, but register every topic of the session (as
    ``ros2 bag record`` registers all known topics in every file of a split bag).
    """
    builder = Builder(2)
    everything = messages(session)
    writer = Bag2Writer(folder, version=9, storage_plugin=storage)
    writer.set_compression(compression, CompressionFormat.ZSTD)
    with writer:
        connections = {}
        for msg in everything:
            if msg.topic not in connections:
                typename = typename_of(msg)
                text, rihs01 = builder.definition(typename)
                connections[msg.topic] = writer.add_connection(
                    msg.topic, typename, msgdef=text, rihs01=rihs01
                )
        for msg in everything if only is None else only:
            writer.write(connections[msg.topic], msg.log_time, builder.serialize(msg))
    return folder


def _yaml_dump(document: dict, path: Path) -> None:
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    stream = StringIO()
    yaml.dump(document, stream)
    path.write_text(stream.getvalue())


def _load_info(folder: Path) -> dict:
    return YAML(typ="safe").load((folder / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]


def split_ns(session: Session = SESSION) -> int:
    """Where the split bag changes file: at goal 4's header stamp.

    Goal 4's detection and the base TF sample before its stamp are in ``_0.db3``; the goal,
    the base TF sample after its stamp and its outcome in ``_1.db3``.
    """
    return goal_query_ns(4)


def write_split_rosbag2(folder: Path, session: Session = SESSION) -> Path:
    """A sqlite3 rosbag2 folder split in two files, as ``ros2 bag record --max-bag-duration``.

    rosbags does not split, so each part is written by rosbags as a bag of its own (every topic
    registered in both, /tf_static's one message in the first only), the parts are named
    ``<folder>_0.db3`` and ``<folder>_1.db3`` and one metadata.yaml lists both, with per-file
    entries and summed topic counts.
    """
    at = split_ns(session)
    everything = messages(session)
    parts = [
        [m for m in everything if m.log_time < at],
        [m for m in everything if m.log_time >= at],
    ]
    staging = folder.parent / f".{folder.name}-parts"
    staging.mkdir()
    folder.mkdir()
    infos = []
    for k, part in enumerate(parts):
        bag = write_rosbag2(staging / f"part{k}", session, only=part)
        name = f"{folder.name}_{k}.db3"
        (bag / f"part{k}.db3").rename(folder / name)
        with sqlite3.connect(folder / name) as db:  # the copy of the metadata each file keeps
            db.execute(
                "UPDATE metadata SET metadata = replace(metadata, ?, ?)", (f"part{k}.db3", name)
            )
        db.close()
        info = _load_info(bag)
        info["files"][0]["path"] = name
        infos.append(info)
    shutil.rmtree(staging)
    merged = dict(infos[0])
    merged["files"] = [info["files"][0] for info in infos]
    merged["relative_file_paths"] = [info["files"][0]["path"] for info in infos]
    merged["message_count"] = sum(info["message_count"] for info in infos)
    start = min(info["starting_time"]["nanoseconds_since_epoch"] for info in infos)
    end = max(
        info["starting_time"]["nanoseconds_since_epoch"] + info["duration"]["nanoseconds"]
        for info in infos
    )
    merged["starting_time"] = {"nanoseconds_since_epoch": start}
    merged["duration"] = {"nanoseconds": end - start}
    counts: dict[str, dict] = {}
    for info in infos:
        for entry in info["topics_with_message_count"]:
            name = entry["topic_metadata"]["name"]
            if name in counts:
                counts[name]["message_count"] += entry["message_count"]
            else:
                counts[name] = dict(entry)
    merged["topics_with_message_count"] = list(counts.values())
    _yaml_dump({"rosbag2_bagfile_information": merged}, folder / "metadata.yaml")
    return folder


def write_humble_rosbag2(folder: Path, session: Session = SESSION) -> Path:
    """A sqlite3 bag as ROS 2 Humble's rosbag2 writes it: no stored message definitions.

    Written by rosbags (schema 4), then brought to Humble's layout with the stdlib sqlite3:
    the ``message_definitions`` table dropped, ``topics`` without ``type_description_hash``,
    ``schema`` version 3 ``humble``, the ``metadata`` table empty, the QoS profiles as YAML
    strings (the same in the file and in metadata.yaml), the file named
    ``<folder>_0.db3``; metadata.yaml version 5 (QoS profiles as a YAML string, no type hashes).
    """
    write_rosbag2(folder, session)
    old, new = folder / f"{folder.name}.db3", folder / f"{folder.name}_0.db3"
    old.rename(new)
    with sqlite3.connect(new) as db:
        db.execute("DROP TABLE message_definitions")
        db.execute("ALTER TABLE topics DROP COLUMN type_description_hash")
        db.execute("UPDATE schema SET schema_version = 3, ros_distro = 'humble'")
        db.execute("DELETE FROM metadata")
        for (name,) in db.execute("SELECT name FROM topics").fetchall():
            db.execute(
                "UPDATE topics SET offered_qos_profiles = ? WHERE name = ?",
                (_humble_qos(name), name),
            )
    db.execute("VACUUM")
    db.close()
    info = _load_info(folder)
    for entry in info["topics_with_message_count"]:
        meta = entry["topic_metadata"]
        meta.pop("type_description_hash", None)
        meta["offered_qos_profiles"] = _humble_qos(meta["name"])
    for key in ("custom_data", "ros_distro"):
        info.pop(key, None)
    info["version"] = 5
    info["relative_file_paths"] = [new.name]
    info["files"][0]["path"] = new.name
    _yaml_dump({"rosbag2_bagfile_information": info}, folder / "metadata.yaml")
    return folder


def _humble_qos(topic: str) -> str:
    """The QoS string Humble writes: reliable, keep-last; transient local for static TF."""
    durability = 1 if topic.endswith("tf_static") else 2
    return (
        f"- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n"
        "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"
        "  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n"
        "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
        "  avoid_ros_namespace_conventions: false"
    )


# ROS bag v2.0 (wiki.ros.org/Bags/Format/2.0): "#ROSBAG V2.0\n", then records of
# <header_len u32><header: fields <len u32>name=value><data_len u32><data>. The first record
# is the bag header (op 0x03: index_pos u64, conn_count u32, chunk_count u32), padded to 4096
# bytes. The index (connection and chunk-info records) starts at index_pos, after the chunks.
ROSBAG_V2 = b"#ROSBAG V2.0\n"


def _fields(data: bytes | bytearray, start: int, length: int) -> dict[bytes, tuple[int, bytes]]:
    """name -> (offset of the value, value) for a record header at ``start``."""
    out, pos, end = {}, start, start + length
    while pos < end:
        (size,) = struct.unpack_from("<I", data, pos)
        pos += 4
        name, _, value = bytes(data[pos : pos + size]).partition(b"=")
        out[name] = (pos + len(name) + 1, value)
        pos += size
    return out


def unindexed_copy(source: Path, target: Path) -> Path:
    """The bag as ``rosbag record`` leaves it when killed: the bag header still as written at
    start (index_pos 0, no connections, no chunks counted) and no index after the chunks.

    (A killed recorder leaves ``NAME.bag.active``; the user renamed it ``.bag``.)
    """
    data = bytearray(source.read_bytes())
    assert data.startswith(ROSBAG_V2)
    (header_len,) = struct.unpack_from("<I", data, len(ROSBAG_V2))
    fields = _fields(data, len(ROSBAG_V2) + 4, header_len)
    assert fields[b"op"][1] == b"\x03", "the first record is not the bag header"
    index_offset, index_value = fields[b"index_pos"]
    (index_pos,) = struct.unpack("<Q", index_value)
    assert 4096 < index_pos < len(data)
    struct.pack_into("<Q", data, index_offset, 0)
    struct.pack_into("<I", data, fields[b"conn_count"][0], 0)
    struct.pack_into("<I", data, fields[b"chunk_count"][0], 0)
    target.write_bytes(bytes(data[:index_pos]))
    return target


def bag_header(path: Path) -> dict[str, int]:
    """index_pos, conn_count and chunk_count of a v2.0 bag's header record."""
    data = path.read_bytes()[: 4096 + len(ROSBAG_V2)]
    (header_len,) = struct.unpack_from("<I", data, len(ROSBAG_V2))
    fields = _fields(data, len(ROSBAG_V2) + 4, header_len)
    return {
        "index_pos": struct.unpack("<Q", fields[b"index_pos"][1])[0],
        "conn_count": struct.unpack("<I", fields[b"conn_count"][1])[0],
        "chunk_count": struct.unpack("<I", fields[b"chunk_count"][1])[0],
    }


def _record(fields: Sequence[tuple[str, bytes]], data: bytes = b"") -> bytes:
    header = b"".join(
        struct.pack("<I", len(name) + 1 + len(value)) + name.encode() + b"=" + value
        for name, value in fields
    )
    return struct.pack("<I", len(header)) + header + struct.pack("<I", len(data)) + data


def write_bag_v12(path: Path, session: Session = SESSION) -> Path:
    """A small ROS bag in the older v1.2 layout (wiki.ros.org/Bags/Format/1.2): version line,
    file header (op 0x03, index_pos) padded to 4096 bytes, a message definition record (op
    0x01), the goal messages (op 0x02: topic, md5, type) and their index (op 0x04, ver 0).
    Hand-written here; no library writes this format any more."""
    builder = Builder(1)
    goals = [m for m in messages(session) if m.kind == "goal"]
    typename = F.POSE_TYPE
    text, md5 = builder.definition(typename)
    ros1_type = b"geometry_msgs/PoseStamped"
    topic = session.topics.goal.encode()
    body = bytearray()
    start = len(b"#ROSBAG V1.2\n") + 4096
    body += _record(
        [
            ("op", b"\x01"),
            ("topic", topic),
            ("md5", md5.encode()),
            ("type", ros1_type),
            ("def", text.encode()),
        ]
    )
    index = []
    for msg in goals:
        index.append((msg.log_time, start + len(body)))
        body += _record(
            [("op", b"\x02"), ("topic", topic), ("md5", md5.encode()), ("type", ros1_type)],
            builder.serialize(msg),
        )
    index_pos = start + len(body)
    entries = b"".join(struct.pack("<IIQ", t // 10**9, t % 10**9, off) for t, off in index)
    body += _record(
        [
            ("op", b"\x04"),
            ("ver", struct.pack("<I", 0)),
            ("topic", topic),
            ("count", struct.pack("<I", len(index))),
        ],
        entries,
    )
    header = _record([("op", b"\x03"), ("index_pos", struct.pack("<Q", index_pos))])
    header_fields = header[:-4]  # the header record without its (empty) data
    padding = 4096 - len(header_fields) - 4
    file_header = header_fields + struct.pack("<I", padding) + b" " * padding
    assert len(file_header) == 4096
    path.write_bytes(b"#ROSBAG V1.2\n" + file_header + bytes(body))
    return path


# --------------------------------------------------------------------------------------------
# The whole set
# --------------------------------------------------------------------------------------------


@dataclass
class FixtureSet:
    root: Path
    paths: dict[str, Path] = field(default_factory=dict)


def clean_cases() -> dict[str, tuple[Session, str]]:
    """name -> (session, episode-id stem) of every fixture that extracts cleanly."""
    return {
        "bag": (SESSION, "hsr_session"),
        "bag_slash": (replace(SESSION, slash=True), "hsr_session_slash"),
        "bag_tf_only": (Session(tf_static_topic=None), "hsr_session_tf_only"),
        "db3": (SESSION, "hsr_session_sqlite"),
        "db3_split": (SESSION, "hsr_session_split"),
        "db3_zstd_file": (SESSION, "hsr_session_zstd_file"),
        "db3_zstd_message": (SESSION, "hsr_session_zstd_message"),
        "db3_humble": (SESSION, "hsr_session_humble"),
        "mcap_folder": (SESSION, "hsr_session_mcap"),
    }


def write_all(root: Path) -> FixtureSet:
    """Every fixture of ``tests/test_robot_bags.py``, under ``root``."""
    fixtures = FixtureSet(root)
    p = fixtures.paths
    p["bag"] = write_bag(root / "hsr_session.bag")
    p["bag_slash"] = write_bag(root / "hsr_session_slash.bag", replace(SESSION, slash=True))
    p["bag_tf_only"] = write_bag(root / "hsr_session_tf_only.bag", Session(tf_static_topic=None))
    p["db3"] = write_rosbag2(root / "hsr_session_sqlite")
    p["db3_split"] = write_split_rosbag2(root / "hsr_session_split")
    p["db3_zstd_file"] = write_rosbag2(
        root / "hsr_session_zstd_file", compression=CompressionMode.FILE
    )
    p["db3_zstd_message"] = write_rosbag2(
        root / "hsr_session_zstd_message", compression=CompressionMode.MESSAGE
    )
    p["db3_humble"] = write_humble_rosbag2(root / "hsr_session_humble")
    p["mcap_folder"] = write_rosbag2(root / "hsr_session_mcap", storage=StoragePlugin.MCAP)
    p["disconnected"] = write_bag(root / "hsr_disconnected.bag", disconnected_session())
    p["past_tolerance"] = write_rosbag2(root / "hsr_past_tolerance", past_tolerance_session())
    p["renamed"] = write_bag(root / "hsr_renamed.bag", renamed_session())
    p["missing_topic"] = write_bag(root / "hsr_missing_goal.bag", missing_topic_session())
    (root / "damaged").mkdir()
    p["unindexed"] = unindexed_copy(p["bag"], root / "damaged" / "hsr_killed.bag")
    p["v12"] = write_bag_v12(root / "damaged" / "hsr_2012.bag")
    (root / "profiles").mkdir()
    p["profile_renamed"] = root / "profiles" / "hsrb_renamed.toml"
    p["profile_renamed"].write_text(renamed_profile_toml())
    p["profile_tolerant"] = root / "profiles" / "tolerant.toml"
    p["profile_tolerant"].write_text(tolerant_profile_toml())
    return fixtures


if __name__ == "__main__":
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    for name, path in write_all(out).paths.items():
        print(f"{name:18} {path}")
