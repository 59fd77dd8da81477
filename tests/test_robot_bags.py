"""``execmodel`` on ROS 1 ``.bag`` files and sqlite3 rosbag2 folders of a moving HSR.

The fixtures (``hsr_fixtures``) are written by rosbags' own writers: a grasp session whose
detections are in the head camera's optical frame and whose goals are in ``odom``, with the TF
tree in the recording. Extraction must transform both into ``base_link`` at each message's
stamp, interpolating every TF edge between its samples; the expected values come from the
analytic motion of the robot, and this module checks them first against the recorded TF with a
lookup of its own (scipy's slerp), and shows that a reader that takes the latest TF sample instead
of interpolating would be caught. Every command is a real CLI process (``cli_runner``); the
independent ones run together, in two stages, once per module.
"""

from __future__ import annotations

import json
import math
import sqlite3
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from cli_runner import bad_input, job, only_json_line, run_all
from execmodel.formats.times import iso_time
from fixtures import hsr_fixtures as H
from fixtures import mcap_fixtures as F
from fixtures.experience_rows import FLOAT_COLUMNS, assert_same_rows, read_rows, write_parquet_rows
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Reader as Bag1Reader
from scipy.spatial.transform import Rotation, Slerp

TOLERANCE = 1e-6  # metres: the extracted values against the analytic motion
FIXTURE_TOLERANCE = 1e-9  # metres: the analytic motion against the recorded TF, interpolated
CLEAN = H.clean_cases()
#: Goal 7 of the past-tolerance session: TF stopped 1 s before it.
LAST = len(H.GRASPS) - 1
DIAGNOSE_OPTIONS = ("--runs", "5", "--samples", "100")

# --------------------------------------------------------------------------------------------
# The fixtures and the runs
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class World:
    root: Path
    paths: dict[str, Path]
    out: Path
    parquet_rows: list[dict]
    runs: dict

    def output(self, name: str) -> Path:
        return self.out / f"{name}.parquet"


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory, fixture_files) -> World:
    root = tmp_path_factory.mktemp("robot_bags")
    paths = fixture_files(H, root)  # H.write_all(root), written in the background (conftest)
    parquet_rows = F.expected_rows(F.JSON_ATTEMPTS, "earlier_day")
    paths["parquet"] = write_parquet_rows(root / "earlier_day.parquet", parquet_rows)
    out = root / "out"
    out.mkdir()
    p = paths

    def extract(name: str, *inputs: Path, profile: str | None = None, salvage: bool = False):
        extra = (("--profile", str(p[profile])) if profile else ()) + (
            ("--salvage",) if salvage else ()
        )
        return job(
            "extract", *map(str, inputs), "-o", str(out / f"{name}.parquet"), *extra, "--json"
        )

    first = {name: extract(name, p[name]) for name in CLEAN}
    first.update(
        disconnected=extract("disconnected", p["disconnected"]),
        disconnected_salvage=extract("disconnected_salvage", p["disconnected"], salvage=True),
        past_tolerance=extract("past_tolerance", p["past_tolerance"]),
        past_tolerance_salvage=extract("past_tolerance_salvage", p["past_tolerance"], salvage=True),
        past_tolerance_tolerant=extract(
            "past_tolerance_tolerant", p["past_tolerance"], profile="profile_tolerant"
        ),
        renamed=extract("renamed", p["renamed"], profile="profile_renamed"),
        unindexed=extract("unindexed", p["unindexed"]),
        missing_topic=extract("missing_topic", p["missing_topic"]),
        v12=extract("v12", p["v12"]),
        mixed=extract("mixed", p["bag"], p["db3"], p["parquet"]),
        learn_bag=job("learn", str(p["bag"]), "-o", str(out / "model_bag.json"), "--json"),
        learn_db3=job("learn", str(p["db3"]), "-o", str(out / "model_db3.json"), "--json"),
    )
    runs = run_all(root, first)
    model = str(out / "model_bag.json")

    def diagnose(name: str, source: Path) -> object:
        return job(
            "diagnose",
            str(source),
            "-m",
            model,
            "-o",
            str(out / f"{name}.parquet"),
            *DIAGNOSE_OPTIONS,
            "--json",
        )

    second = {
        "learn_extracted": job(
            "learn", str(out / "bag.parquet"), "-o", str(out / "model_extracted.json"), "--json"
        ),
        "diagnose_bag": diagnose("diagnose_bag", p["bag"]),
        "diagnose_db3": diagnose("diagnose_db3", p["db3"]),
        "diagnose_extracted": diagnose("diagnose_extracted", out / "bag.parquet"),
    }
    runs.update(run_all(root, second))
    return World(root, paths, out, parquet_rows, runs)


# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------


def extracted(world: World, name: str) -> tuple[dict, list[dict]]:
    summary = only_json_line(world.runs[name])
    return summary, read_rows(world.output(name))


def expected(name: str, **kwargs) -> list[dict]:
    session, stem = CLEAN[name]
    rows, untransformable = H.expected_rows(session, stem, **kwargs)
    assert untransformable == 0
    return rows


def without_prefix(rows: list[dict]) -> list[dict]:
    return [{**row, "episode_id": row["episode_id"].rsplit("-", 1)[1]} for row in rows]


def assert_refused(world: World, name: str, *words: str) -> str:
    """Exit 2 with one line (no traceback) saying ``words``, and no output, not even partial."""
    line = bad_input(world.runs[name])
    for word in words:
        assert word in line, f"the line does not say {word!r}: {line!r}"
    output = world.output(name)
    assert not output.exists(), f"{output} was written on a bad input"
    assert not any(output.parent.glob(f"{output.name}*")), "a partial output remains"
    assert not any(output.parent.glob(f".{output.name}*")), "a temporary output remains"
    return line


# --------------------------------------------------------------------------------------------
# An independent look at the recordings: rosbags' reader and a TF lookup of this module's own
# --------------------------------------------------------------------------------------------


def _rotation(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if not q.any():
        return np.eye(3)
    return Rotation.from_quat(q).as_matrix()


@dataclass
class RecordedEdge:
    parent: str
    static: bool
    stamps: list[int]
    translations: list[np.ndarray]
    quaternions: list[np.ndarray]


class RecordedTf:
    """The recording's TF, looked up three ways: ``interpolate`` (linear translation, slerp,
    the nearest sample within the tolerance outside), ``latest`` (the last sample at or before
    the stamp, as a reader that does not interpolate would) and ``nearest``."""

    def __init__(self, transforms: list[tuple[str, object]], tolerance: float = 0.1) -> None:
        self.edges: dict[str, RecordedEdge] = {}
        self.tolerance = tolerance
        for topic, stamped in transforms:
            parent = stamped.header.frame_id.lstrip("/")
            child = stamped.child_frame_id.lstrip("/")
            stamp = stamped.header.stamp.sec * 10**9 + stamped.header.stamp.nanosec
            t, q = stamped.transform.translation, stamped.transform.rotation
            edge = self.edges.setdefault(
                child, RecordedEdge(parent, topic.endswith("tf_static"), [], [], [])
            )
            assert edge.parent == parent, f"{child} has two parents"
            edge.stamps.append(stamp)
            edge.translations.append(np.array([t.x, t.y, t.z]))
            edge.quaternions.append(np.array([q.x, q.y, q.z, q.w]))
        for edge in self.edges.values():
            order = np.argsort(edge.stamps, kind="stable")
            edge.stamps = [edge.stamps[k] for k in order]
            edge.translations = [edge.translations[k] for k in order]
            edge.quaternions = [edge.quaternions[k] for k in order]

    def edge(self, child: str, stamp: int, mode: str) -> np.ndarray:
        e = self.edges[child]
        m = np.eye(4)
        if e.static:
            m[:3, :3], m[:3, 3] = _rotation(e.quaternions[-1]), e.translations[-1]
            return m
        stamps = e.stamps
        k = int(np.searchsorted(stamps, stamp, side="right"))  # stamps[k-1] <= stamp < stamps[k]
        if mode == "latest":
            j = max(k - 1, 0)
        elif mode == "nearest" or k == 0 or k == len(stamps):
            candidates = [j for j in (k - 1, k) if 0 <= j < len(stamps)]
            j = min(candidates, key=lambda j: abs(stamps[j] - stamp))
            if mode == "interpolate":
                assert abs(stamps[j] - stamp) <= self.tolerance * 1e9, (child, stamp)
        else:
            t0, t1 = stamps[k - 1], stamps[k]
            f = (stamp - t0) / (t1 - t0)
            slerp = Slerp([0.0, 1.0], Rotation.from_quat(e.quaternions[k - 1 : k + 1]))
            m[:3, :3] = slerp([f]).as_matrix()[0]
            m[:3, 3] = (1 - f) * e.translations[k - 1] + f * e.translations[k]
            return m
        m[:3, :3], m[:3, 3] = _rotation(e.quaternions[j]), e.translations[j]
        return m

    def chain(self, frame: str) -> list[str]:
        out = []
        while frame in self.edges:
            out.append(frame)
            frame = self.edges[frame].parent
        return out

    def lookup(self, target: str, source: str, stamp: int, mode: str) -> np.ndarray:
        target, source = target.lstrip("/"), source.lstrip("/")
        common = set(self.chain(source)) & set(self.chain(target))

        def up(frame: str) -> np.ndarray:
            m = np.eye(4)
            for child in self.chain(frame):
                if child in common:
                    break
                m = self.edge(child, stamp, mode) @ m
            return m

        return np.linalg.inv(up(target)) @ up(source)


@dataclass(frozen=True)
class RecordedGrasp:
    goal_log: int
    goal_stamp: int  # the stamp to transform at (the log time where the header stamp is 0)
    goal_frame: str
    goal_position: np.ndarray
    detection_stamp: int
    detection_frame: str
    boxes: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]  # centre, quaternion, size


@dataclass(frozen=True)
class Recording:
    topics: dict[str, str]
    tf: RecordedTf
    grasps: list[RecordedGrasp]
    counts: dict[str, int]
    image_sizes: list[int]


def _ns(stamp) -> int:
    return stamp.sec * 10**9 + stamp.nanosec


def read_recording(
    path: Path, topics: F.Topics = F.DEFAULT_TOPICS, tf_topics=("/tf", "/tf_static")
) -> Recording:
    """Goals, the detection each uses (the last at or before it, by log time) and TF, read by
    rosbags' AnyReader (ROS 2 types it does not find in the bag from the Humble store)."""
    with AnyReader([path], default_typestore=H.ros2_typestore()) as reader:
        all_topics = {c.topic: c.msgtype for c in reader.connections}
        counts: dict[str, int] = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        names = (topics.goal, topics.detections, *tf_topics, H.IMAGE_TOPIC)
        wanted = [c for c in reader.connections if c.topic in names]
        transforms, goals, detections, images = [], [], [], []
        for connection, log_time, raw in reader.messages(connections=wanted):
            if connection.topic == H.IMAGE_TOPIC:
                images.append(len(raw))
                continue
            message = reader.deserialize(raw, connection.msgtype)
            if connection.topic in tf_topics:
                transforms += [(connection.topic, t) for t in message.transforms]
            elif connection.topic == topics.goal:
                goals.append((log_time, message))
            else:
                detections.append((log_time, message))
    grasps = []
    for log_time, goal in goals:
        seen = [m for t, m in detections if t <= log_time][-1]
        p = goal.pose.position
        boxes = tuple(
            (
                np.array(
                    [d.bbox.center.position.x, d.bbox.center.position.y, d.bbox.center.position.z]
                ),
                np.array(
                    [
                        d.bbox.center.orientation.x,
                        d.bbox.center.orientation.y,
                        d.bbox.center.orientation.z,
                        d.bbox.center.orientation.w,
                    ]
                ),
                np.array([d.bbox.size.x, d.bbox.size.y, d.bbox.size.z]),
            )
            for d in seen.detections
        )
        grasps.append(
            RecordedGrasp(
                log_time,
                _ns(goal.header.stamp) or log_time,
                goal.header.frame_id,
                np.array([p.x, p.y, p.z]),
                _ns(seen.header.stamp),
                seen.header.frame_id,
                boxes,
            )
        )
    return Recording(all_topics, RecordedTf(transforms), grasps, counts, images)


def aabb(box, t: np.ndarray) -> np.ndarray:
    centre, quaternion, size = box
    corners = centre + H._corners(size) @ _rotation(quaternion).T
    moved = corners @ t[:3, :3].T + t[:3, 3]
    return np.concatenate([moved.min(axis=0), moved.max(axis=0)])


def recorded_values(rec: Recording, i: int, frame: str, mode: str) -> np.ndarray:
    """(gripper xyz, box min xyz, max xyz) of goal ``i``, as the recorded TF gives them."""
    g = rec.grasps[i]
    gripper = H.apply(rec.tf.lookup(frame, g.goal_frame, g.goal_stamp, mode), g.goal_position)
    t = rec.tf.lookup(frame, g.detection_frame, g.detection_stamp, mode)
    boxes = [aabb(b, t) for b in g.boxes]
    box = min(boxes, key=lambda b: np.linalg.norm((b[:3] + b[3:]) / 2))
    return np.concatenate([gripper, box])


def row_values(row: dict) -> np.ndarray:
    return np.array([row[name] for name in FLOAT_COLUMNS])


def _index(row: dict) -> int:
    return int(row["episode_id"].rsplit("-", 1)[1])


# --------------------------------------------------------------------------------------------
# The fixtures are what they claim
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", sorted(CLEAN))
def test_fixture_reads_back_and_its_tf_gives_the_expected_values(world: World, case) -> None:
    """rosbags reads every clean fixture; the recorded TF, interpolated by this module, gives
    the fixture's analytic values (so those are what the recording says, to 1e-9 m)."""
    rec = read_recording(world.paths[case])
    assert rec.topics[F.DEFAULT_TOPICS.detections] == F.DETECTIONS_TYPE
    assert rec.topics[F.DEFAULT_TOPICS.goal] == F.POSE_TYPE
    assert rec.topics["/tf"] == H.TF_TYPE
    assert ("/tf_static" in rec.topics) == (case != "bag_tf_only")
    if "/tf_static" in rec.topics:
        assert rec.counts["/tf_static"] == 1  # latched, once at the start
    assert len(rec.image_sizes) == len(H.IMAGE_ATTEMPTS)
    assert min(rec.image_sizes) > 900_000  # the camera frames are there, and large
    assert len(rec.grasps) == len(H.GRASPS)
    for row in expected(case):
        i = _index(row)
        got = recorded_values(rec, i, "base_link", "interpolate")
        assert np.abs(got - row_values(row)).max() < FIXTURE_TOLERANCE, (case, row["episode_id"])
    if case == "bag_slash":
        frames = {g.detection_frame for g in rec.grasps}
        assert frames == {"/" + H.CAMERA_FRAME}


def test_a_reader_that_does_not_interpolate_would_be_caught(world: World) -> None:
    """Negative control: the latest (or nearest) TF sample instead of interpolating gives
    grippers and boxes off by more than 1e-4 m, a hundred times the tolerance of the tests."""
    rec = read_recording(world.paths["bag"])
    rows = expected("bag")
    checked = 0
    for row in rows:
        i = _index(row)
        if i == 0:  # its detection is before the first joint sample: nothing to interpolate
            continue
        want = row_values(row)
        for mode in ("latest", "nearest"):
            got = recorded_values(rec, i, "base_link", mode)
            gripper_off = np.abs(got[:3] - want[:3]).max()
            box_off = np.abs(got[3:] - want[3:]).max()
            assert gripper_off > 1e-4, (mode, row["episode_id"], gripper_off)
            assert box_off > 1e-4, (mode, row["episode_id"], box_off)
            assert gripper_off > 100 * TOLERANCE and box_off > 100 * TOLERANCE
        checked += 1
    assert checked == len(rows) - 1


def test_the_stamps_fall_between_tf_samples() -> None:
    """Every goal and detection stamp is strictly between two samples of each moving edge it
    needs (but detection 0, 31.5 ms before the first joint sample, within the tolerance)."""
    base = H.SESSION.samples(H.EDGES["base_footprint"])
    joints = H.SESSION.samples(H.EDGES["torso_lift_link"])
    for i, grasp in enumerate(H.GRASPS):
        goal = H.goal_query_ns(i)
        assert goal not in set(base.tolist()) and base[0] < goal < base[-1]
        detection = H.detection_stamp_ns(H.GRASPS, i)
        assert detection not in set(joints.tolist())
        if i == 0:
            assert 0 < joints[0] - detection <= 0.1e9
        else:
            assert joints[0] < detection < joints[-1]
        assert H.detection_log_ns(H.GRASPS, i) <= H.goal_log_ns(H.GRASPS, i)
        assert (H.goal_stamp_ns(H.GRASPS, i) == 0) == grasp.zero_goal_stamp
        assert H.goal_log_ns(H.GRASPS, i) != H.goal_stamp_ns(H.GRASPS, i)


def test_the_handle_must_be_chosen_after_the_transform() -> None:
    """In the camera frame the farther handle is the nearer one, in every array: a reader that
    picks the box before transforming (or ignores the transform) picks the wrong handle."""
    for i, grasp in enumerate(H.GRASPS):
        stamp = H.detection_stamp_ns(H.GRASPS, i)
        in_camera = [
            np.linalg.norm(H.written_box(h, H.CAMERA_FRAME, stamp).centre) for h in grasp.handles
        ]
        in_base = [np.linalg.norm(h.centre) for h in grasp.handles]
        assert int(np.argmin(in_base)) == H.nearest_index(grasp)
        assert int(np.argmin(in_camera)) != H.nearest_index(grasp), i
    assert [H.nearest_index(g) for g in H.GRASPS] == [0, 1, 0, 0, 1, 0, 0, 0]


def test_box_orientation_matters() -> None:
    """The yawed handle's axis-aligned box is wider than its size, the all-zero quaternion's box
    is the camera-aligned one, and every box is rotated in the camera frame."""
    rows = {_index(r): r for r in expected("bag")}
    yawed = H.GRASPS[4].handles[1]
    width = rows[4]["handle_max_x"] - rows[4]["handle_min_x"]
    expected_width = yawed.size[0] * math.cos(yawed.yaw) + yawed.size[1] * math.sin(yawed.yaw)
    assert width == pytest.approx(expected_width, abs=1e-12)
    assert width > yawed.size[0] + 0.01
    zero = H.GRASPS[2].handles[0]
    assert zero.zero_quaternion
    box = np.array([rows[2][f"handle_{e}_{a}"] for e in ("min", "max") for a in "xyz"])
    base_aligned = np.concatenate(
        [
            np.subtract(zero.centre, np.divide(zero.size, 2)),
            np.add(zero.centre, np.divide(zero.size, 2)),
        ]
    )
    assert np.abs(box - base_aligned).max() > 0.01  # it is the camera-aligned box
    # A reader that ignored the box orientations would be off by centimetres.
    for row in expected("bag"):
        i = _index(row)
        grasp = H.GRASPS[i]
        stamp = H.detection_stamp_ns(H.GRASPS, i)
        handle = grasp.handles[H.nearest_index(grasp)]
        written = H.written_box(handle, H.CAMERA_FRAME, stamp)
        t = H.lookup(H.SESSION, "base_link", H.CAMERA_FRAME, stamp, H.DEFAULT_TF_TOLERANCE)
        unrotated = H.box_in(replace(written, orientation=(0.0, 0.0, 0.0, 1.0)), t)
        assert np.abs(np.array(H.box_in(written, t)) - row_values(row)[3:]).max() < 1e-12
        if not handle.zero_quaternion:
            assert np.abs(np.array(unrotated) - row_values(row)[3:]).max() > 0.01, i
    for i, grasp in enumerate(H.GRASPS):
        stamp = H.detection_stamp_ns(H.GRASPS, i)
        for h in grasp.handles:
            q = H.written_box(h, H.CAMERA_FRAME, stamp).orientation
            assert h.zero_quaternion or abs(abs(q[3]) - 1) > 0.1, (i, q)


def test_the_damaged_and_odd_fixtures_are_as_described(world: World) -> None:
    p = world.paths
    # Unindexed: the header as a killed recorder leaves it; rosbags' own reader refuses it.
    assert H.bag_header(p["bag"])["index_pos"] > 4096
    assert H.bag_header(p["unindexed"]) == {"index_pos": 0, "conn_count": 0, "chunk_count": 0}
    assert p["unindexed"].stat().st_size == H.bag_header(p["bag"])["index_pos"]
    with pytest.raises(Exception, match="(?i)index"), Bag1Reader(p["unindexed"]):
        pass
    # v1.2: the version line and a 4096-byte file header.
    data = p["v12"].read_bytes()
    assert data.startswith(b"#ROSBAG V1.2\n") and len(data) > 4096 + 13
    # Split: two .db3 files; /tf_static's one message in the first; goal 4 in the second and
    # the base TF samples around its stamp one in each.
    folder = p["db3_split"]
    files = sorted(folder.glob("*.db3"))
    assert [f.name for f in files] == [f"{folder.name}_0.db3", f"{folder.name}_1.db3"]
    per_file = []
    for f in files:
        with sqlite3.connect(f) as db:
            per_file.append(
                dict(
                    db.execute(
                        "SELECT topics.name, count(messages.id) FROM topics "
                        "LEFT JOIN messages ON messages.topic_id = topics.id GROUP BY topics.id"
                    ).fetchall()
                )
            )
        db.close()
    assert per_file[0]["/tf_static"] == 1 and per_file[1]["/tf_static"] == 0
    assert set(per_file[0]) == set(per_file[1])
    goal_stamp = H.goal_query_ns(4)
    assert H.split_ns() == goal_stamp
    base = H.SESSION.samples(H.EDGES["base_footprint"])
    before, after = base[base < goal_stamp][-1], base[base > goal_stamp][0]
    logs = {
        m.transforms[0].stamp: m.log_time
        for m in H.messages(H.SESSION)
        if m.kind == "tf" and m.transforms[0].child == "base_footprint"
    }
    assert logs[int(before)] < H.split_ns() <= logs[int(after)]
    assert H.detection_log_ns(H.GRASPS, 4) < H.split_ns() <= H.goal_log_ns(H.GRASPS, 4)
    # Humble: no stored definitions, schema 3, metadata version 5.
    (db3,) = p["db3_humble"].glob("*.db3")
    with sqlite3.connect(db3) as db:
        tables = {name for (name,) in db.execute("SELECT name FROM sqlite_master")}
        schema = db.execute("SELECT schema_version, ros_distro FROM schema").fetchone()
    db.close()
    assert "message_definitions" not in tables and schema == (3, "humble")
    assert "version: 5" in (p["db3_humble"] / "metadata.yaml").read_text()
    # Compression: file mode (.db3.zstd) and message mode.
    assert [f.suffix for f in p["db3_zstd_file"].iterdir() if f.name != "metadata.yaml"] == [
        ".zstd"
    ]
    assert "compression_mode: message" in (p["db3_zstd_message"] / "metadata.yaml").read_text()
    # The ROS 1 bag: two publishers on /tf, /tf_static latched, Noetic type names.
    with Bag1Reader(p["bag"]) as bag:
        tf = [c for c in bag.connections if c.topic == "/tf"]
        static = [c for c in bag.connections if c.topic == "/tf_static"]
        assert len(tf) == 2 and {c.ext.callerid for c in tf} == {
            "/hsrb/omni_base_controller",
            "/robot_state_publisher",
        }
        assert static[0].ext.latching == 1
        assert static[0].digest == "94810edda583a504dfda3829e70d7eec"  # tf2_msgs/TFMessage
    # Renamed: the decoy /tf and /tf_static are there beside /hsrb/tf*.
    rec = read_recording(p["renamed"], F.RENAMED_TOPICS, H.RENAMED_TF_TOPICS)
    assert {"/tf", "/tf_static", *H.RENAMED_TF_TOPICS} <= set(rec.topics)
    # Disconnected: one detection in a frame no transform mentions.
    rec = read_recording(p["disconnected"])
    assert rec.grasps[H.DISCONNECTED_ATTEMPT].detection_frame == H.DISCONNECTED_FRAME
    assert H.DISCONNECTED_FRAME not in rec.tf.edges
    assert all(e.parent != H.DISCONNECTED_FRAME for e in rec.tf.edges.values())
    # Past tolerance: TF stops 1 s before the last goal.
    rec = read_recording(p["past_tolerance"])
    last_base = rec.tf.edges["base_footprint"].stamps[-1]
    assert rec.grasps[LAST].goal_stamp - last_base >= 0.99e9
    assert rec.tf.edges["torso_lift_link"].stamps[-1] > rec.grasps[LAST].detection_stamp


# --------------------------------------------------------------------------------------------
# Extraction
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", sorted(CLEAN))
def test_extract_gives_the_base_link_values_of_the_moving_robot(world: World, case) -> None:
    """Grippers and boxes in base_link within 1e-6 m, the nearer handle, labels, relations."""
    summary, rows = extracted(world, case)
    want = expected(case)
    assert_same_rows(rows, want, case, TOLERANCE)
    assert summary["experiences"] == len(want)
    assert summary["skipped"]["without_outcome"] == H.skipped_without_outcome(H.SESSION) == 1
    assert summary["skipped"]["untransformable"] == 0


def test_bag_db3_and_mcap_folders_give_identical_experiences(world: World) -> None:
    """The same session as a .bag, a sqlite3 folder and an MCAP folder: the same rows, bit for
    bit, apart from the episode-id prefix."""
    tables = {
        case: without_prefix(extracted(world, case)[1]) for case in ("bag", "db3", "mcap_folder")
    }
    assert tables["bag"] == tables["db3"] == tables["mcap_folder"]
    # <name>-<start>-<goal>: the start is the UTC second of the recording's first message.
    first = H.messages(H.SESSION)[0].log_time
    start = time.strftime("%Y%m%dT%H%M%S", time.gmtime(first // 10**9))
    assert [r["episode_id"] for r in extracted(world, "bag")[1]][:2] == [
        f"hsr_session-{start}-00000",
        f"hsr_session-{start}-00001",
    ]
    assert extracted(world, "db3")[1][0]["episode_id"] == f"hsr_session_sqlite-{start}-00000"


def test_a_bag_a_db3_folder_and_a_parquet_in_one_call(world: World) -> None:
    summary, rows = extracted(world, "mixed")
    want = expected("bag") + expected("db3") + world.parquet_rows
    assert_same_rows(rows, want, "mixed", TOLERANCE)
    assert summary["experiences"] == len(want)


def test_tolerance_from_the_profile_uses_the_nearest_sample(world: World) -> None:
    """``tf_tolerance = 1.5``: the last goal, 1 s past the last TF sample, uses that sample."""
    summary, rows = extracted(world, "past_tolerance_tolerant")
    session = H.past_tolerance_session()
    want, untransformable = H.expected_rows(
        session, "hsr_past_tolerance", tolerance=H.TOLERANT_TOLERANCE
    )
    assert untransformable == 0
    assert_same_rows(rows, want, "tolerant profile", TOLERANCE)
    last = {_index(r): r for r in want}[LAST]
    truth = np.array(H.GRASPS[LAST].gripper)
    assert np.abs(row_values(last)[:3] - truth).max() > 0.05  # the base moved on meanwhile
    assert summary["experiences"] == len(want)


def test_renamed_topics_with_their_own_tf_topics(world: World) -> None:
    """A profile naming every topic, ``tf_topics = ["/hsrb/tf", "/hsrb/tf_static"]`` and the
    frame ``base_footprint``; wrong transforms on /tf and /tf_static must not be used."""
    summary, rows = extracted(world, "renamed")
    want, untransformable = H.expected_rows(H.renamed_session(), "hsr_renamed")
    assert untransformable == 0
    assert_same_rows(rows, want, "renamed profile", TOLERANCE)
    in_base_link = {_index(r): row_values(r) for r in expected("bag")}
    for row in want:  # base_footprint is not base_link: the frame is the profile's
        assert np.abs(row_values(row) - in_base_link[_index(row)]).max() > 0.01
    assert summary["experiences"] == len(want)


# --------------------------------------------------------------------------------------------
# learn and diagnose read the recordings directly
# --------------------------------------------------------------------------------------------


def _model(world: World, name: str) -> dict:
    document = json.loads((world.out / f"{name}.json").read_text())
    document.pop("provenance")
    return document


def test_learn_reads_a_bag_and_a_db3_folder(world: World) -> None:
    for name in ("learn_bag", "learn_db3", "learn_extracted"):
        summary = only_json_line(world.runs[name])
        assert summary["experiences"] == len(expected("bag")), name
        assert summary["successes"] == sum(g.outcome is True for g in H.GRASPS), name
    bag, db3, parquet = (_model(world, n) for n in ("model_bag", "model_db3", "model_extracted"))
    assert bag["preconditions"] == parquet["preconditions"] == db3["preconditions"]
    for other in (parquet, db3):
        assert bag["sigma_anchor"] == pytest.approx(other["sigma_anchor"], abs=1e-9)
        f, g = bag["success_model"], other["success_model"]
        assert np.allclose(f["train_params"], g["train_params"], atol=1e-9)
        assert f["train_success"] == g["train_success"]
        assert f["length_scale"] == pytest.approx(g["length_scale"], rel=1e-6)


def test_diagnose_reads_a_bag_and_a_db3_folder(world: World) -> None:
    failures = [r["episode_id"] for r in expected("bag") if not r["success"]]
    for name, stem in (
        ("diagnose_bag", "hsr_session"),
        ("diagnose_db3", "hsr_session_sqlite"),
        ("diagnose_extracted", "hsr_session"),
    ):
        summary = only_json_line(world.runs[name])
        assert summary["failures"] == len(failures), name
        table = pq.read_table(world.out / f"{name}.parquet")
        ids = sorted(table.column("episode_id").to_pylist())
        assert ids == sorted(f.replace("hsr_session", stem, 1) for f in failures), name
    from_bag = pq.read_table(world.out / "diagnose_bag.parquet").to_pylist()
    from_parquet = pq.read_table(world.out / "diagnose_extracted.parquet").to_pylist()
    assert from_bag == from_parquet


# --------------------------------------------------------------------------------------------
# Transforms that cannot be made
# --------------------------------------------------------------------------------------------


def test_a_frame_with_no_path_to_base_link_is_an_error(world: World) -> None:
    stamp = H.detection_stamp_ns(H.GRASPS, H.DISCONNECTED_ATTEMPT)
    assert_refused(
        world,
        "disconnected",
        world.paths["disconnected"].name,
        H.DISCONNECTED_FRAME,
        "base_link",
        iso_time(stamp),  # errors give times as info and the tables do
    )


def test_a_stamp_past_the_tolerance_is_an_error(world: World) -> None:
    stamp = H.goal_query_ns(LAST)
    assert_refused(
        world,
        "past_tolerance",
        world.paths["past_tolerance"].name,
        "odom",
        "base_link",
        iso_time(stamp),  # errors give times as info and the tables do
    )


@pytest.mark.parametrize(
    ("case", "session", "stem"),
    [
        ("disconnected_salvage", H.disconnected_session(), "hsr_disconnected"),
        ("past_tolerance_salvage", H.past_tolerance_session(), "hsr_past_tolerance"),
    ],
)
def test_salvage_skips_and_counts_untransformable_attempts(world, case, session, stem) -> None:
    summary, rows = extracted(world, case)
    want, untransformable = H.expected_rows(session, stem)
    assert untransformable == 1
    assert_same_rows(rows, want, case, TOLERANCE)
    assert summary["skipped"]["untransformable"] == 1
    assert summary["experiences"] == len(want) == len(expected("bag")) - 1
    assert summary["skipped"]["without_outcome"] == 1


# --------------------------------------------------------------------------------------------
# Bags that cannot be read
# --------------------------------------------------------------------------------------------


def test_an_unindexed_bag_says_to_reindex(world: World) -> None:
    assert_refused(world, "unindexed", world.paths["unindexed"].name, "rosbag reindex")


def test_a_missing_topic_lists_the_topics_the_bag_has(world: World) -> None:
    line = assert_refused(
        world, "missing_topic", world.paths["missing_topic"].name, F.DEFAULT_TOPICS.goal
    )
    session = H.missing_topic_session()
    present = {m.topic: H.typename_of(m) for m in H.messages(session)}
    assert H.MISSING_GOAL_TOPIC in present and F.DEFAULT_TOPICS.goal not in present
    for topic, typename in present.items():
        assert topic in line, f"{topic} not listed: {line!r}"
        assert typename.rsplit("/", 1)[1] in line, f"{typename} not listed: {line!r}"


def test_a_version_1_2_bag_says_so(world: World) -> None:
    assert_refused(world, "v12", world.paths["v12"].name, "1.2")
