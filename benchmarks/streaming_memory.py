"""Peak memory of `execmodel extract` on a ~1 GB ROS 2 recording dominated by camera images.

    python benchmarks/streaming_memory.py [--frames 170] [--width 1920] [--height 1080]
                                          [--attempts 200] [--tmpdir DIR]

Writes (into a temporary folder, deleted afterwards) a rosbag2 folder with MCAP storage, written
by rosbags (the independent writer of tests/mcap_fixtures.py): --frames sensor_msgs/Image frames
(rgb8, 1920x1080 = 6.2 MB each by default) on /camera/image_raw, interleaved in time with a
grasp session of --attempts attempts on the hsr-handle-grasp topics. Then runs
`execmodel extract` on it and prints the peak resident memory of that process (its own rusage,
from os.wait4), its wall time and the number of experiences. A reader that streams chunk by
chunk stays far below the file size; the target is < 300 MB.

For scale, the same is printed for `execmodel extract` on a small recording (the import cost).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import mcap_fixtures as F  # noqa: E402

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


def recording_events(attempts: tuple[F.Attempt, ...], frames: int) -> list[F.Event]:
    events = F.timeline(attempts)
    span = len(attempts) * F.PERIOD_NS
    step = span // max(frames, 1)
    start = F.T0_NS - F.DETECTION_LEAD_NS + 1
    images = [
        F.Event(start + k * step + 7, "image", F.IMAGE_TOPIC, "head_rgbd") for k in range(frames)
    ]
    return sorted(events + images, key=lambda e: e.log_time)


def measured(args: list[str], log: Path) -> tuple[int, float, float, str]:
    """Run ``execmodel ARGS``; ``(exit code, peak RSS MB, wall s, stdout)``."""
    with open(log, "w+b") as out, open(log.with_suffix(".err"), "w+b") as err:
        started = time.perf_counter()
        process = subprocess.Popen(
            [sys.executable, "-m", "execmodel.cli.app", *args], stdout=out, stderr=err
        )
        _, status, usage = os.wait4(process.pid, 0)
        wall = time.perf_counter() - started
        process.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read().decode(), err.read().decode()
    if process.returncode != 0:
        print(stderr, file=sys.stderr)
    return process.returncode, usage.ru_maxrss / 1024, wall, stdout  # ru_maxrss: KiB on Linux


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=170)
    parser.add_argument("--width", type=int, default=1920)
    parser.add_argument("--height", type=int, default=1080)
    parser.add_argument("--attempts", type=int, default=200)
    parser.add_argument("--tmpdir", default=None, help="where to write the recording")
    args = parser.parse_args()

    attempts = session(args.attempts)
    expected = len(F.expected_rows(attempts, "x"))
    with tempfile.TemporaryDirectory(dir=args.tmpdir, prefix="execmodel-stream-") as folder:
        work = Path(folder)
        bag = work / "camera_session"
        started = time.perf_counter()
        F.write_rosbag2(
            bag,
            attempts,
            events=recording_events(attempts, args.frames),
            image_shape=(args.height, args.width),
        )
        written = time.perf_counter() - started
        size = sum(p.stat().st_size for p in bag.iterdir())
        print(
            f"recording: {size / 1e9:.2f} GB, {args.frames} frames of {args.width}x{args.height} "
            f"rgb8 ({args.width * args.height * 3 / 1e6:.1f} MB), {args.attempts} attempts; "
            f"written in {written:.1f} s"
        )

        small = F.write_ros1_mcap(work / "small.mcap", F.ROS1_ATTEMPTS)
        code, base_rss, base_wall, _ = measured(
            ["extract", str(small), "-o", str(work / "small.parquet"), "--json"], work / "s.log"
        )
        print(f"baseline (small recording): exit {code}, peak RSS {base_rss:.0f} MB, "
              f"{base_wall:.2f} s")  # fmt: skip

        code, rss, wall, stdout = measured(
            ["extract", str(bag), "-o", str(work / "big.parquet"), "--json"], work / "b.log"
        )
        if code != 0:
            print(f"execmodel extract failed with exit {code}")
            sys.exit(1)
        summary = json.loads(stdout)
        verdict = "OK" if rss < TARGET_MB else "OVER TARGET"
        print(
            f"extract: peak RSS {rss:.0f} MB (target < {TARGET_MB} MB: {verdict}), "
            f"wall {wall:.2f} s ({size / 1e6 / wall:.0f} MB/s), "
            f"{summary['experiences']} experiences (expected {expected}), "
            f"skipped_without_outcome {summary.get('skipped_without_outcome')}"
        )
        if summary["experiences"] != expected:
            print("MISMATCH: wrong number of experiences")
            sys.exit(1)


if __name__ == "__main__":
    main()
