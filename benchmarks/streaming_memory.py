"""Peak memory of `execmodel extract` on ~1 GB robot recordings dominated by camera images.

    python benchmarks/streaming_memory.py [--frames 170] [--width 1920] [--height 1080]
                                          [--attempts 200] [--tf-rate 50] [--tmpdir DIR]
                                          [--formats mcap,bag,db3]

Writes (into a temporary folder, deleted afterwards) the same session three ways, each by
rosbags (the independent writer of tests/fixtures/mcap_fixtures.py): a rosbag2 folder with
MCAP storage, a ROS 1 .bag, and a rosbag2 folder with sqlite3 storage. Each holds --frames
sensor_msgs/Image frames (rgb8, 1920x1080 = 6.2 MB each by default) on /camera/image_raw,
interleaved in time with
a grasp session of --attempts attempts on the hsr-handle-grasp topics, whose goals are in `odom`
and whose detections are in a camera frame, so every attempt goes through the transform tree:
/tf carries odom -> base_link at --tf-rate Hz, /tf_static base_link -> camera once. Then runs
`execmodel extract` on each and prints the peak resident memory of that process (its own
rusage, from os.wait4), its wall time and the number of experiences. A reader that streams
stays far below the file size; the target is < 300 MB.

For scale, the same is printed for `execmodel extract` on a small recording (the import cost).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).parent))

from _cli import measured as execmodel_measured  # noqa: E402
from fixtures import mcap_fixtures as F  # noqa: E402
from rosbags.rosbag1 import Writer as Ros1Writer  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.typesys import get_types_from_msg  # noqa: E402

TARGET_MB = 300


def session(attempts: int, seed: int = 11) -> tuple[F.Attempt, ...]:
    """``attempts`` grasps, every 7th without an outcome, failures with annotations."""
    import numpy as np

    rng = np.random.default_rng(seed)
    out = []
    for i in range(attempts):
        centre = (
            float(rng.uniform(0.6, 0.8)),
            float(rng.uniform(-0.1, 0.1)),
            float(rng.uniform(0.4, 0.7)),
        )
        other = (float(rng.uniform(1.0, 1.5)), float(rng.uniform(-0.5, 0.5)), centre[2])
        gripper = tuple(c + float(rng.normal(0, 0.02)) for c in centre)
        outcome = None if i % 7 == 6 else bool(rng.random() < 0.4)
        out.append(
            F.Attempt(
                handles=(F.Handle(other, (0.02, 0.13, 0.03)), F.Handle(centre, (0.02, 0.13, 0.03))),
                gripper=gripper,
                outcome=outcome,
                relations=("far_in_front_of_x",) if outcome is False else None,
            )
        )
    return tuple(out)


CAMERA_FRAME = "head_rgbd_sensor_rgb_frame"
#: The camera in base_link (translation only, so the session's boxes stay axis-aligned).
CAMERA_IN_BASE = (0.05, 0.0, 1.0)
TF_TYPE = "tf2_msgs/msg/TFMessage"
TF_DEFINITION = "geometry_msgs/TransformStamped[] transforms\n"


def recording_events(attempts: tuple[F.Attempt, ...], frames: int, tf_rate: int) -> list[F.Event]:
    """The session's messages, camera images, and the transform tree (kind ``tf``)."""
    in_frames = tuple(replace(a, goal_frame="odom", detection_frame=CAMERA_FRAME) for a in attempts)
    events = F.timeline(in_frames)
    span = len(attempts) * F.PERIOD_NS
    step = span // max(frames, 1)
    start = F.T0_NS - F.DETECTION_LEAD_NS + 1
    images = [
        F.Event(start + k * step + 7, "image", F.IMAGE_TOPIC, "head_rgbd") for k in range(frames)
    ]
    first, last = events[0].log_time - 10**9, events[-1].log_time + 10**9
    tf = [F.Event(first, "tf_static", "/tf_static")]
    tf += [F.Event(t, "tf", "/tf") for t in range(first, last, 10**9 // tf_rate)]
    return sorted(events + images + tf, key=lambda e: e.log_time)


def tf_message(messages: F.RosMessages, event: F.Event):
    """odom -> base_link (the base drifting slowly) on /tf, base_link -> camera on /tf_static."""
    T = messages.T
    if event.kind == "tf_static":
        parent, child, where = "base_link", CAMERA_FRAME, CAMERA_IN_BASE
    else:
        seconds = (event.log_time - F.T0_NS) / 1e9
        parent, child, where = "odom", "base_link", (0.001 * seconds, 0.0, 0.0)
    transform = T["geometry_msgs/msg/TransformStamped"](
        header=messages.header(event.log_time, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=where[0], y=where[1], z=where[2]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    return TF_TYPE, T[TF_TYPE](transforms=[transform])


def write_recording(kind: str, path: Path, events: list[F.Event], image_shape) -> Path:
    """The events as a rosbag2 folder with MCAP (``mcap``) or sqlite3 (``db3``) storage, or a
    ROS 1 bag (``bag``), written by rosbags."""
    ros1 = kind == "bag"
    typestore = F.ros1_typestore() if ros1 else F.ros2_typestore()
    if TF_TYPE not in typestore.types:  # rosbags' Noetic store has no tf2_msgs
        typestore.register(get_types_from_msg(TF_DEFINITION, TF_TYPE))
    messages = F.RosMessages(typestore, 1 if ros1 else 2, image_shape=image_shape)
    if ros1:
        writer = Ros1Writer(path)
        writer.set_compression(Ros1Writer.CompressionFormat.LZ4)
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = F.Rosbag2Writer(path, version=9, storage_plugin=plugin)
    vision = F.VISION_MSGS_NOETIC if ros1 else F.VISION_MSGS_HUMBLE
    with writer:
        connections = {}
        for event in events:
            if event.kind in ("tf", "tf_static"):
                typename, message = tf_message(messages, event)
            else:
                typename, message = messages.build(event)
            if event.topic not in connections:
                msgdef = F.message_definition(typestore, typename, 1 if ros1 else 2, vision)
                digest = (
                    typestore.generate_msgdef(typename)[1]
                    if ros1
                    else typestore.hash_rihs01(typename)
                )
                key = "md5sum" if ros1 else "rihs01"
                connections[event.topic] = writer.add_connection(
                    event.topic, typename, msgdef=msgdef, **{key: digest}
                )
            writer.write(
                connections[event.topic], event.log_time, messages.serialize(message, typename)
            )
    return path


def size_of(path: Path) -> int:
    return path.stat().st_size if path.is_file() else sum(p.stat().st_size for p in path.iterdir())


def measured(args: list[str], log: Path) -> tuple[int, float, float, str]:
    """Run ``execmodel ARGS``; ``(exit code, peak RSS MB, wall s, stdout)``."""
    with open(log, "w+b") as out, open(log.with_suffix(".err"), "w+b") as err:
        code, wall, peak = execmodel_measured(*args, stdout=out, stderr=err)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(), err.read().decode()
    if code != 0:
        print(stderr, file=sys.stderr)
    return code, peak, wall, stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=170)
    parser.add_argument("--width", type=int, default=1920)
    parser.add_argument("--height", type=int, default=1080)
    parser.add_argument("--attempts", type=int, default=200)
    parser.add_argument("--tf-rate", type=int, default=50, help="odom -> base_link, Hz")
    parser.add_argument("--formats", default="mcap,bag,db3")
    parser.add_argument("--tmpdir", default=None, help="where to write the recordings")
    args = parser.parse_args()

    attempts = session(args.attempts)
    expected = len(F.expected_rows(attempts, "x"))
    events = recording_events(attempts, args.frames, args.tf_rate)
    with tempfile.TemporaryDirectory(dir=args.tmpdir, prefix="execmodel-stream-") as folder:
        work = Path(folder)
        small = F.write_ros1_mcap(work / "small.mcap", F.ROS1_ATTEMPTS)
        code, base_rss, base_wall, _ = measured(
            ["extract", str(small), "-o", str(work / "small.parquet"), "--json"], work / "s.log"
        )
        print(
            f"baseline (small recording): exit {code}, peak RSS {base_rss:.0f} MB, "
            f"{base_wall:.2f} s"
        )
        failed = False
        for kind in args.formats.split(","):
            path = work / ("camera_session.bag" if kind == "bag" else f"camera_session_{kind}")
            started = time.perf_counter()
            write_recording(kind, path, events, (args.height, args.width))
            written = time.perf_counter() - started
            size = size_of(path)
            print(
                f"{kind}: {size / 1e9:.2f} GB, {args.frames} frames of {args.width}x"
                f"{args.height} rgb8, {args.attempts} attempts, /tf at {args.tf_rate} Hz; "
                f"written in {written:.1f} s"
            )
            code, rss, wall, stdout = measured(
                ["extract", str(path), "-o", str(work / f"{kind}.parquet"), "--json"],
                work / f"{kind}.log",
            )
            if code != 0:
                print(f"  execmodel extract failed with exit {code}")
                failed = True
                continue
            summary = json.loads(stdout)
            verdict = "OK" if rss < TARGET_MB else "OVER TARGET"
            print(
                f"  extract: peak RSS {rss:.0f} MB (target < {TARGET_MB} MB: {verdict}), "
                f"wall {wall:.2f} s ({size / 1e6 / wall:.0f} MB/s), "
                f"{summary['experiences']} experiences (expected {expected})"
            )
            if summary["experiences"] != expected:
                print("  MISMATCH: wrong number of experiences")
                failed = True
            shutil.rmtree(path) if path.is_dir() else path.unlink()
        if failed:
            sys.exit(1)


if __name__ == "__main__":
    main()
