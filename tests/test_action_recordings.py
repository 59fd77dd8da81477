"""Object grasps and pulls read from robot recordings: ROS 1 ``.bag``, rosbag2 ``.db3`` and MCAP,
written here by rosbags' own writers (messages serialized by rosbags typestores from the
definitions in ``fixtures.mcap_fixtures``), never by execmodel.

The object-grasp session has its goals and detections in ``odom``, the robot turned by THETA
about z in it (``/tf_static``: ``odom -> base_link``), so that the gripper's yaw, the object's
yaw, the positions and the boxes all move into ``base_link``; the expected values are computed
here with plain numpy from the written poses. Each detection holds the object and a far decoy
of another yaw: the yaw must be the chosen (nearest) box's. The pull session carries distances
and durations on ``std_msgs/Float64`` topics beside its goals.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fixtures import hsr_fixtures as H
from fixtures import mcap_fixtures as F
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer

T0_NS = 1_767_700_000 * 10**9
PERIOD_NS = 4 * 10**9
THETA = 0.7  # the robot's heading in odom, radians
BASE_IN_ODOM = (1.5, -0.4, 0.0)

FLOAT64 = "std_msgs/msg/Float64"
TF = "tf2_msgs/msg/TFMessage"

#: Object-grasp attempts: (goal position in odom, goal yaw in odom, object centre in odom,
#: object size, object yaw in odom, outcome).
OBJECT_ATTEMPTS = [
    ((1.9, 0.1, 0.8), 0.9, (2.1, 0.15, 0.78), (0.06, 0.12, 0.2), 0.75, "success"),
    ((2.0, -0.2, 0.7), -2.8, (2.2, -0.1, 0.75), (0.08, 0.08, 0.15), 2.9, "failure"),
    ((1.8, 0.3, 0.9), 3.1, (2.0, 0.35, 0.85), (0.05, 0.1, 0.25), -1.2, "success"),
]
DECOY_OFFSET = (3.0, 2.0, 0.0)  # a second box, farther from the robot, of another yaw
DECOY_YAW = 0.3

#: Pull attempts: (goal in base_link, handle centre, handle size, distance m, duration s, outcome).
PULL_ATTEMPTS = [
    ((0.6, 0.0, 0.8), (0.62, 0.01, 0.8), (0.02, 0.14, 0.03), 0.1, 2.0, "success"),
    ((0.55, 0.05, 0.9), (0.6, 0.0, 0.88), (0.02, 0.14, 0.03), 0.3, 1.0, "failure"),
    ((0.6, -0.05, 0.7), (0.61, -0.04, 0.7), (0.02, 0.14, 0.03), 0.25, 3.5, "success"),
]


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


# ---- writers (rosbags) ------------------------------------------------------------------------


class Messages:
    """rosbags message objects of ROS ``version`` (1: Noetic, 2: Humble), serialized."""

    def __init__(self, version: int) -> None:
        self.version = version
        self.ts = H.ros1_typestore() if version == 1 else H.ros2_typestore()
        self.T = self.ts.types
        self.seq = 0

    def definition(self, typename: str) -> dict:
        own = F.VISION_MSGS_NOETIC if self.version == 1 else F.VISION_MSGS_HUMBLE
        text = F.message_definition(self.ts, typename, self.version, own)
        if self.version == 1:
            return {"msgdef": text, "md5sum": self.ts.generate_msgdef(typename, ros_version=1)[1]}
        return {"msgdef": text, "rihs01": self.ts.hash_rihs01(typename)}

    def header(self, ns: int, frame: str):
        stamp = self.T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        if self.version == 1:
            self.seq += 1
            return self.T["std_msgs/msg/Header"](seq=self.seq, stamp=stamp, frame_id=frame)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vector(self, v, kind: str = "Vector3"):
        return self.T[f"geometry_msgs/msg/{kind}"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def pose(self, position, yaw: float):
        x, y, z, w = yaw_quaternion(yaw)
        return self.T["geometry_msgs/msg/Pose"](
            position=self.vector(position, "Point"),
            orientation=self.T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
        )

    def goal(self, ns: int, frame: str, position, yaw: float):
        pose = self.pose(position, yaw)
        return F.POSE_TYPE, self.T[F.POSE_TYPE](header=self.header(ns, frame), pose=pose)

    def detections(self, ns: int, frame: str, boxes):
        detections = [
            F.detection_3d(
                self.T,
                self.version,
                self.pose(centre, yaw),
                self.vector(size),
                0.9,
                self.header(ns, frame),
                self.header(ns, frame),
                k,
            )
            for k, (centre, size, yaw) in enumerate(boxes)
        ]
        array = self.T[F.DETECTIONS_TYPE](header=self.header(ns, frame), detections=detections)
        return F.DETECTIONS_TYPE, array

    def string(self, text: str):
        return F.STRING_TYPE, self.T[F.STRING_TYPE](data=text)

    def number(self, value: float):
        return FLOAT64, self.T[FLOAT64](data=float(value))

    def tf(self, ns: int, parent: str, child: str, translation, yaw: float):
        x, y, z, w = yaw_quaternion(yaw)
        transform = self.T["geometry_msgs/msg/TransformStamped"](
            header=self.header(ns, parent),
            child_frame_id=child,
            transform=self.T["geometry_msgs/msg/Transform"](
                translation=self.vector(translation),
                rotation=self.T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
            ),
        )
        return TF, self.T[TF](transforms=[transform])

    def serialize(self, typename: str, message) -> bytes:
        if self.version == 1:
            return bytes(self.ts.serialize_ros1(message, typename))
        return bytes(self.ts.serialize_cdr(message, typename))


def object_events(m: Messages) -> list[tuple[str, int, str, object]]:
    """(topic, log time, type, message) of the object-grasp session, in time order."""
    events = [("/tf_static", T0_NS, *m.tf(T0_NS, "odom", "base_link", BASE_IN_ODOM, THETA))]
    for i, (goal, goal_yaw, centre, size, yaw, outcome) in enumerate(OBJECT_ATTEMPTS):
        t = T0_NS + 10**9 + i * PERIOD_NS
        decoy = tuple(c + d for c, d in zip(centre, DECOY_OFFSET, strict=True))
        boxes = [(decoy, size, DECOY_YAW), (centre, size, yaw)]
        events += [
            (
                "/object_detector/detections",
                t - 500_000_000,
                *m.detections(t - 500_000_000, "odom", boxes),
            ),
            ("/grasp_object/goal_pose", t, *m.goal(t, "odom", goal, goal_yaw)),
            ("/grasp_object/outcome", t + 2 * 10**9, *m.string(outcome)),
        ]
    return events


def pull_events(m: Messages) -> list[tuple[str, int, str, object]]:
    events = []
    for i, (goal, centre, size, distance, duration, outcome) in enumerate(PULL_ATTEMPTS):
        t = T0_NS + 10**9 + i * PERIOD_NS
        events += [
            (
                "/handle_detector/detections",
                t - 500_000_000,
                *m.detections(t - 500_000_000, "base_link", [(centre, size, 0.0)]),
            ),
            ("/pull/goal_pose", t, *m.goal(t, "base_link", goal, 0.0)),
            # the quantities just before and just after the goal: nearest to it, either side
            ("/pull/distance", t - 1_000_000, *m.number(distance)),
            ("/pull/duration", t + 2_000_000, *m.number(duration)),
            ("/pull/outcome", t + 3 * 10**9, *m.string(outcome)),
        ]
    return events


def _fix_stamps(events):
    return [(topic, int(time), kind, message) for topic, time, kind, message in events]


def write_bag(path: Path, make) -> Path:
    m = Messages(1)
    with Bag1Writer(path) as writer:
        connections = {}
        for topic, time, typename, message in _fix_stamps(make(m)):
            if topic not in connections:
                latching = 1 if topic == "/tf_static" else None
                connections[topic] = writer.add_connection(
                    topic, typename, **m.definition(typename), latching=latching
                )
            writer.write(connections[topic], time, m.serialize(typename, message))
    return path


def write_rosbag2(folder: Path, make, storage: StoragePlugin) -> Path:
    m = Messages(2)
    writer = Bag2Writer(folder, version=9, storage_plugin=storage)
    with writer:
        connections = {}
        for topic, time, typename, message in _fix_stamps(make(m)):
            if topic not in connections:
                connections[topic] = writer.add_connection(
                    topic, typename, **m.definition(typename)
                )
            writer.write(connections[topic], time, m.serialize(typename, message))
    return folder


def recordings(tmp_path: Path, make, stem: str) -> dict[str, Path]:
    """The session as a ROS 1 bag, a rosbag2 folder of sqlite3 storage, one of MCAP storage,
    and that folder's MCAP file alone."""
    mcap_folder = write_rosbag2(tmp_path / f"{stem}_mcap", make, StoragePlugin.MCAP)
    (mcap_file,) = mcap_folder.glob("*.mcap")
    alone = tmp_path / "alone"
    alone.mkdir(exist_ok=True)
    bare = alone / f"{stem}.mcap"
    bare.write_bytes(mcap_file.read_bytes())
    return {
        "bag": write_bag(tmp_path / f"{stem}.bag", make),
        "db3": write_rosbag2(tmp_path / f"{stem}_db3", make, StoragePlugin.SQLITE3),
        "rosbag2-mcap": mcap_folder,
        "mcap": bare,
    }


# ---- expected values (plain numpy) -------------------------------------------------------------


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def odom_to_base(point) -> np.ndarray:
    """A point of odom in base_link: base_link's pose in odom is (BASE_IN_ODOM, Rz(THETA))."""
    return rot_z(THETA).T @ (np.asarray(point, dtype=float) - np.asarray(BASE_IN_ODOM))


def yaw_in_base(yaw_in_odom: float) -> float:
    r = rot_z(THETA).T @ rot_z(yaw_in_odom)
    return math.atan2(r[1, 0], r[0, 0])


def box_in_base(centre, size, yaw: float) -> np.ndarray:
    half = np.asarray(size) / 2
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], dtype=float)
    corners = np.asarray(centre) + (rot_z(yaw) @ (signs * half).T).T
    moved = np.array([odom_to_base(c) for c in corners])
    return np.concatenate([moved.min(axis=0), moved.max(axis=0)])


# ---- tests -------------------------------------------------------------------------------------


def test_the_built_in_profiles_name_their_actions_and_are_picked_by_goal_topic() -> None:
    from execmodel.core.actions import ACTIONS
    from execmodel.formats.profile import HSR_HANDLE_GRASP, PROFILES, profile_for_topics

    assert set(PROFILES) == {
        "hsr-handle-grasp",
        "hsr-object-grasp",
        "hsr-pull",
        "hsr-fridge-handle-grasp",
    }
    for name, profile in PROFILES.items():
        assert profile.name == name and profile.action in ACTIONS
        assert profile_for_topics({profile.goal_topic: F.POSE_TYPE, "/tf": TF}) is profile
    assert PROFILES["hsr-handle-grasp"] is HSR_HANDLE_GRASP
    assert len({p.goal_topic for p in PROFILES.values()}) == len(PROFILES)
    assert profile_for_topics({"/somewhere/else": F.POSE_TYPE}) is None
    assert dict(PROFILES["hsr-pull"].quantity_topics) == {
        "distance": "/pull/distance",
        "duration": "/pull/duration",
    }


@pytest.fixture(scope="module")
def object_recordings(tmp_path_factory) -> dict[str, Path]:
    return recordings(tmp_path_factory.mktemp("objects"), object_events, "objects")


@pytest.fixture(scope="module")
def pull_recordings(tmp_path_factory) -> dict[str, Path]:
    return recordings(tmp_path_factory.mktemp("pulls"), pull_events, "pulls")


@pytest.mark.parametrize("container", ["bag", "db3", "rosbag2-mcap", "mcap"])
def test_an_object_grasp_recording_gives_yaws_and_boxes_in_the_profile_frame(
    object_recordings, container
) -> None:
    from execmodel.formats.logs import read_logs

    read = read_logs([object_recordings[container]])  # no profile: chosen by the goal topic
    e = read.experiences
    n = len(OBJECT_ATTEMPTS)
    assert len(e) == n and list(e.action) == ["grasp_object"] * n
    assert list(e.object_type) == ["Box"] * n
    assert list(e.extra) == ["gripper_yaw", "object_yaw"]
    for i, (goal, goal_yaw, centre, size, yaw, outcome) in enumerate(OBJECT_ATTEMPTS):
        np.testing.assert_allclose(e.gripper[i], odom_to_base(goal), atol=1e-9)
        np.testing.assert_allclose(e.boxes[i], box_in_base(centre, size, yaw), atol=1e-9)
        assert e.extra["gripper_yaw"][i] == pytest.approx(yaw_in_base(goal_yaw), abs=1e-9)
        assert e.extra["object_yaw"][i] == pytest.approx(yaw_in_base(yaw), abs=1e-9)
        assert bool(e.success[i]) == (outcome == "success")
    # The yaws wrapped through ±π: the second goal (-2.8 - 0.7) and the third (3.1 - 0.7).
    assert e.extra["gripper_yaw"][1] == pytest.approx(-2.8 - THETA + 2 * math.pi, abs=1e-9)
    # The library makes the parameters of them: yaw = wrap(gripper - object), period π.
    from execmodel.core.actions import action_library

    params, _ = action_library("grasp_object").parameters_of(e)
    delta = np.array([yaw_in_base(g) - yaw_in_base(o) for _, g, _, _, o, _ in OBJECT_ATTEMPTS])
    expected = (delta + math.pi / 2) % math.pi - math.pi / 2
    np.testing.assert_allclose(params[:, 3], expected, atol=1e-9)


@pytest.mark.parametrize("container", ["bag", "db3", "rosbag2-mcap", "mcap"])
def test_a_pull_recording_gives_distances_durations_and_modes(pull_recordings, container) -> None:
    from execmodel.formats.logs import read_logs

    e = read_logs([pull_recordings[container]]).experiences
    assert list(e.action) == ["pull"] * len(PULL_ATTEMPTS)
    assert list(e.extra) == ["distance", "duration"]
    for i, (goal, centre, size, distance, duration, outcome) in enumerate(PULL_ATTEMPTS):
        np.testing.assert_allclose(e.gripper[i], goal, atol=1e-12)
        half = np.asarray(size) / 2
        np.testing.assert_allclose(e.boxes[i], np.concatenate([centre - half, centre + half]))
        assert e.extra["distance"][i] == distance and e.extra["duration"][i] == duration
        assert e.mode[i] == ("short" if distance < 0.15 else "long")
        assert bool(e.success[i]) == (outcome == "success")


def test_a_recording_read_as_a_table_and_back_keeps_its_quantities(
    object_recordings, pull_recordings, tmp_path
) -> None:
    from execmodel.formats.experiences import (
        experiences_to_table,
        read_parquet_experiences,
        write_parquet,
    )
    from execmodel.formats.logs import read_logs

    for name, path in (("o", object_recordings["db3"]), ("p", pull_recordings["bag"])):
        e = read_logs([path]).experiences
        write_parquet(experiences_to_table(e, kind="experiences"), tmp_path / f"{name}.parquet")
        back = read_parquet_experiences(tmp_path / f"{name}.parquet")
        assert list(back.extra) == list(e.extra)
        for column in e.extra:
            np.testing.assert_array_equal(back.extra[column], e.extra[column])
        np.testing.assert_array_equal(back.boxes, e.boxes)
        np.testing.assert_array_equal(back.mode, e.mode)


def test_a_profile_given_is_used_for_every_recording(object_recordings) -> None:
    from execmodel.formats.errors import InputError
    from execmodel.formats.logs import read_logs
    from execmodel.formats.profile import HSR_HANDLE_GRASP

    with pytest.raises(InputError, match="/grasp_handle/goal_pose"):
        read_logs([object_recordings["bag"]], HSR_HANDLE_GRASP)


def test_a_pull_recording_without_its_duration_topic_names_it(tmp_path) -> None:
    from execmodel.formats.errors import InputError
    from execmodel.formats.logs import read_logs

    def without_duration(m: Messages):
        return [event for event in pull_events(m) if event[0] != "/pull/duration"]

    path = write_bag(tmp_path / "pulls.bag", without_duration)
    with pytest.raises(InputError, match=r"duration topic /pull/duration .*quantity_topics"):
        read_logs([path])


def test_a_pull_goal_without_a_quantity_near_it_is_skipped_and_counted(tmp_path) -> None:
    from execmodel.formats.logs import read_logs

    def first_distance_missing(m: Messages):
        events = pull_events(m)
        first = next(i for i, e in enumerate(events) if e[0] == "/pull/distance")
        return events[:first] + events[first + 1 :]

    read = read_logs([write_bag(tmp_path / "pulls.bag", first_distance_missing)])
    # the first goal's distance is gone; the second goal's, just before it, is nearer to it
    assert len(read.experiences) == len(PULL_ATTEMPTS) - 1
    (report,) = read.reports
    assert report.skipped()["without_quantity"] == 1


def test_a_user_profile_of_an_action_starts_from_its_built_in_profile(tmp_path) -> None:
    from execmodel.formats.errors import InputError
    from execmodel.formats.profile import HSR_PULL, read_profile

    path = tmp_path / "pull.toml"
    path.write_text(
        'action = "pull"\noutcome_topic = "/my/outcome"\n'
        '[quantity_topics]\ndistance = "/my/distance"\nduration = "/my/duration"\n'
    )
    profile = read_profile(path)
    assert profile.goal_topic == HSR_PULL.goal_topic and profile.outcome_topic == "/my/outcome"
    assert profile.quantity_topic == {"distance": "/my/distance", "duration": "/my/duration"}
    path.write_text('quantity_topics = ["/a"]\n')
    with pytest.raises(InputError, match="quantity_topics"):
        read_profile(path)


@pytest.mark.parametrize(
    ("quaternion", "yaw"),
    [((0, 0, -1, 0), math.pi), ((0, 0, 1, 0), math.pi), ((0, 0, 0, 1), 0.0), ((0, 0, 0, -1), 0.0)],
)
def test_a_yaw_is_read_in_the_half_open_turn(quaternion, yaw) -> None:
    """Half a turn is π whichever way the quaternion says it: yaws are in (-π, π]."""
    from execmodel.formats.recording import rotation_about
    from scipy.spatial.transform import Rotation

    read = rotation_about(Rotation.from_quat([quaternion]), 2)
    assert read.tolist() == [yaw]
