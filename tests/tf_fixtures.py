"""HSR sessions whose TF tf2 would not keep as it is, written by rosbags' writers.

The session of :mod:`hsr_fixtures` (the moving HSR, goals in ``odom``, detections in the head
camera's optical frame), with extra TF traffic, each as a ROS 1 ``.bag`` (rosbags'
``rosbag1.Writer``), a sqlite3 rosbag2 folder and an MCAP rosbag2 folder (``rosbag2.Writer``):

- ``two_parents``: a stray static publisher says ``odom -> head_pan_link``, while
  robot_state_publisher says ``torso_lift_link -> head_pan_link`` on ``/tf``;
- ``cycle``: a static publisher closes the loop ``map -> utm -> world -> map``;
- ``bad_samples``: three ``/tf`` samples of ``odom -> base_footprint`` that tf2 ignores (an
  all-zero quaternion, a NaN, a 1e308 translation), each just before a goal's stamp, where it
  would be the sample that brackets the lookup; and a static ``map -> charging_dock`` that no
  chain connects to ``base_link``;
- ``recalibrated``: the head camera is recalibrated between attempts 3 and 4: a second
  ``/tf_static`` message gives ``head_tilt_link -> head_rgbd_sensor_link`` a new value, and
  the detections from then on are seen by the camera where it now is.

Nothing here uses ``execmodel``; expected values come from the analytic motion
(:func:`hsr_fixtures.expected_rows`), with the new calibration where it applies.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import hsr_fixtures as H
import numpy as np
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin

#: The session without camera images (they are not read, and make the files slow to write).
SESSION = replace(H.SESSION, images=False)
STORAGES = ("bag", "db3", "mcap")
IDENTITY = (0.0, 0.0, 0.0, 1.0)

STRAY_PARENT = "odom"
TWO_PARENT_CHILD = "head_pan_link"
CYCLE = (("world", "map"), ("map", "utm"), ("utm", "world"))  # (parent, child)
UNREACHABLE = ("map", "charging_dock")

#: goal index -> (translation, quaternion) of the bad odom -> base_footprint sample before it.
BAD_SAMPLES = {
    0: ((1.2, -0.65, 0.0), (0.0, 0.0, 0.0, 0.0)),  # all zeros: not a rotation
    1: ((math.nan, -0.65, 0.0), IDENTITY),
    4: ((1e308, -0.65, 0.0), IDENTITY),
}
BAD_REASONS = {"quaternion": 1, "not_finite": 1, "far": 1}
#: How long before the goal's stamp the bad sample is stamped (the base samples are 20 ms apart).
BAD_LEAD_NS = 1_000_000

#: The recalibrated edge: its new pose (2 cm and 0.03 rad away from the old one).
CALIBRATED = H.EDGES["head_rgbd_sensor_link"]
NEW_CALIBRATION = H.homogeneous(H.rot_x(0.015) @ H.rot_z(0.03), (-0.0798, 0.042, 0.2152))
#: The attempt from which detections see the new calibration.
FIRST_RECALIBRATED = 4


def recalibration_ns(session=SESSION) -> int:
    """When the new calibration is published: between attempts 3's and 4's detections."""
    before = H.detection_stamp_ns(session.grasps, FIRST_RECALIBRATED - 1)
    after = H.detection_stamp_ns(session.grasps, FIRST_RECALIBRATED)
    return (before + after) // 2


def _tf(log_ns: int, callerid: str, transforms, static: bool) -> H.Msg:
    return H.Msg(
        log_ns,
        "/tf_static" if static else "/tf",
        "tf",
        callerid,
        transforms=tuple(transforms),
        latched=static,
    )


def _transform(parent: str, child: str, stamp: int, translation, rotation) -> H.Transform:
    return H.Transform(parent, child, stamp, tuple(rotation), tuple(translation))


def two_parents_messages(session=SESSION) -> list[H.Msg]:
    stray = _transform(STRAY_PARENT, TWO_PARENT_CHILD, H.STATIC_STAMP_NS, (0.1, 0.0, 1.0), IDENTITY)
    extra = _tf(H.STATIC_LOG_NS + 5_000_000, "/stray_static_publisher", [stray], static=True)
    return sorted([*H.messages(session), extra], key=lambda m: m.log_time)


def cycle_messages(session=SESSION) -> list[H.Msg]:
    loop = [_transform(p, c, H.STATIC_STAMP_NS, (1.0, 0.0, 0.0), IDENTITY) for p, c in CYCLE]
    extra = _tf(H.STATIC_LOG_NS + 5_000_000, "/localization", loop, static=True)
    return sorted([*H.messages(session), extra], key=lambda m: m.log_time)


def bad_sample_stamp(i: int) -> int:
    return H.goal_query_ns(i) - BAD_LEAD_NS


def bad_samples_messages(session=SESSION) -> list[H.Msg]:
    extra = []
    for i, (translation, rotation) in BAD_SAMPLES.items():
        stamp = bad_sample_stamp(i)
        bad = _transform("odom", "base_footprint", stamp, translation, rotation)
        extra.append(_tf(stamp + 1_200_000, "/hsrb/omni_base_controller", [bad], static=False))
    dock = _transform(*UNREACHABLE, H.STATIC_STAMP_NS, (3.0, 1.0, 0.0), IDENTITY)
    extra.append(_tf(H.STATIC_LOG_NS + 5_000_000, "/dock_publisher", [dock], static=True))
    return sorted([*H.messages(session), *extra], key=lambda m: m.log_time)


def base_link_to_camera_recalibrated(stamp_ns: int) -> np.ndarray:
    """T_base_link_camera of the real robot at ``stamp_ns`` with the camera where the new
    calibration puts it (base_link -> torso -> pan -> tilt -> sensor -> optical)."""
    m = np.eye(4)
    frame = H.CAMERA_FRAME
    chain = []
    while frame != "base_link":
        chain.append(H.EDGES[frame])
        frame = H.EDGES[frame].parent
    for edge in reversed(chain):
        m = m @ (NEW_CALIBRATION if edge is CALIBRATED else edge.matrix(stamp_ns))
    return m


def _box_seen_recalibrated(handle: H.HandleBox, stamp_ns: int) -> H.WrittenBox:
    """The detector's box for a handle, seen by the recalibrated camera (as
    :func:`hsr_fixtures.written_box`, with the camera's new pose)."""
    t_camera_bl = H.inverse(base_link_to_camera_recalibrated(stamp_ns))
    centre = H.apply(t_camera_bl, handle.centre)
    if handle.zero_quaternion:
        return H.WrittenBox(centre, (0.0, 0.0, 0.0, 0.0), handle.size)
    r = t_camera_bl[:3, :3] @ H.rot_z(handle.yaw)
    return H.WrittenBox(centre, H.matrix_to_quat(r), handle.size)


def recalibrated_messages(session=SESSION, zero_stamp: bool = False) -> list[H.Msg]:
    """The session, with the new calibration on /tf_static at :func:`recalibration_ns` (its
    header stamp, or with ``zero_stamp`` a zero header stamp and that log time) and the
    detections from :data:`FIRST_RECALIBRATED` on seen by the recalibrated camera."""
    at = recalibration_ns(session)
    r, t = NEW_CALIBRATION[:3, :3], NEW_CALIBRATION[:3, 3]
    calibration = _transform(
        CALIBRATED.parent, CALIBRATED.child, 0 if zero_stamp else at, t, H.matrix_to_quat(r)
    )
    out = [_tf(at if zero_stamp else at + 700_000, "/camera_calibration", [calibration], True)]
    detections = {H.detection_log_ns(session.grasps, i): i for i in range(len(session.grasps))}
    for msg in H.messages(session):
        i = detections.get(msg.log_time) if msg.kind == "detections" else None
        if i is not None and i >= FIRST_RECALIBRATED:
            grasp, stamp = session.grasps[i], H.detection_stamp_ns(session.grasps, i)
            boxes = tuple(_box_seen_recalibrated(h, stamp) for h in grasp.handles)
            msg = replace(msg, boxes=boxes)
        out.append(msg)
    return sorted(out, key=lambda m: m.log_time)


def write_bag_of(path: Path, msgs: list[H.Msg]) -> Path:
    """A ROS 1 bag of these messages, as :func:`hsr_fixtures.write_bag` writes a session."""
    builder = H.Builder(1)
    with Bag1Writer(path) as writer:
        connections = {}
        for msg in msgs:
            key = (msg.topic, msg.callerid)
            if key not in connections:
                typename = H.typename_of(msg)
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


def write(storage: str, folder: Path, name: str, msgs: list[H.Msg], session=SESSION) -> Path:
    """The messages as a recording in ``storage`` (``bag``, ``db3`` or ``mcap``) in ``folder``:
    ``NAME.bag`` or the rosbag2 folder ``NAME``."""
    if storage == "bag":
        return write_bag_of(folder / f"{name}.bag", msgs)
    plugin = StoragePlugin.SQLITE3 if storage == "db3" else StoragePlugin.MCAP
    return H.write_rosbag2(folder / name, session, storage=plugin, only=msgs)
