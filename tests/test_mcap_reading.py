"""``execmodel extract`` on robot recordings written by other tools (see ``mcap_fixtures``).

Each fixture is a known list of attempts; the extracted Parquet must hold exactly the experiences
they give (floats within 1e-12). Bad recordings must exit 2 with one line naming the file and
write nothing; ``--salvage`` must read what is intact. The commands run once per module, in
this process or as real processes (``tests/cli_runner.py``).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest
from cli_runner import SUBPROCESS, job, run_cli
from fixtures import mcap_fixtures as F
from fixtures.experience_rows import assert_same_rows, read_rows, write_parquet_rows
from mcap.reader import make_reader
from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory
from rosbags.highlevel import AnyReader

CLI = [sys.executable, "-m", "execmodel.cli.app"]
TOLERANCE = 1e-12


# --------------------------------------------------------------------------------------------
# Fixtures and runs
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Run:
    args: tuple[str, ...]
    output: Path
    returncode: int
    stdout: str
    stderr: str

    def summary(self) -> dict:
        assert self.returncode == 0, self.describe()
        return json.loads(self.stdout)

    def rows(self) -> list[dict]:
        assert self.returncode == 0, self.describe()
        return read_rows(self.output)

    def describe(self) -> str:
        return (
            f"execmodel {' '.join(self.args)}\nexit {self.returncode}\n"
            f"stdout: {self.stdout[-2000:]}\nstderr: {self.stderr[-3000:]}"
        )


@dataclass(frozen=True)
class World:
    root: Path
    paths: dict[str, Path]
    parquet_rows: list[dict]
    runs: dict[str, Run]


def _jobs(paths: dict[str, Path], out: Path) -> dict[str, list[str]]:
    def extract(name: str, *inputs: Path | str, extra: tuple[str, ...] = ()) -> list[str]:
        return ["extract", *map(str, inputs), "-o", str(out / f"{name}.parquet"), *extra, "--json"]

    p = paths
    jobs = {
        "rosbag2": extract("rosbag2", p["rosbag2"]),
        "rosbag2_file": extract("rosbag2_file", p["rosbag2"] / f"{p['rosbag2'].name}.mcap"),
        "rosbag2_named_0": extract("rosbag2_named_0", p["rosbag2_named_0"]),
        "rosbag2_split": extract("rosbag2_split", p["rosbag2_split"]),
        "rosbag2_zstd": extract("rosbag2_zstd", p["rosbag2_zstd"]),
        "rosbag2_message_zstd": extract("rosbag2_message_zstd", p["rosbag2_message_zstd"]),
        "json_unchunked": extract("json_unchunked", p["json_unchunked"]),
        "json_reordered": extract("json_reordered", p["json_reordered"]),
        "ros2_mcap": extract("ros2_mcap", p["ros2_mcap"]),
        "ros1": extract("ros1", p["ros1"]),
        "ros1_crc": extract("ros1_crc", p["ros1_crc"]),
        "ros1_misnamed": extract("ros1_misnamed", p["ros1_misnamed"]),
        "json": extract("json", p["json"]),
        "json_foreign": extract("json_foreign", p["json_foreign"]),
        "renamed_table": extract(
            "renamed_table", p["renamed"], extra=("--profile", str(p["profile_table"]))
        ),
        "renamed_top": extract(
            "renamed_top", p["renamed"], extra=("--profile", str(p["profile_top"]))
        ),
        "mixed": extract("mixed", p["robot_day"], p["ros1"]),
        "two_ros2": extract("two_ros2", p["rosbag2"], p["ros2_mcap"]),
        "two_ros1": extract("two_ros1", p["ros1"], p["ros1_quiet"]),
        "two_ros1_reversed": extract("two_ros1_reversed", p["ros1_quiet"], p["ros1"]),
        "goal_in_map": extract("goal_in_map", p["goal_in_map"]),
        "detection_in_odom": extract("detection_in_odom", p["detection_in_odom"]),
        "missing_profile": extract(
            "missing_profile", p["ros1"], extra=("--profile", str(p["root"] / "nope.toml"))
        ),
        "cut_half": extract("cut_half", p["cut_half"]),
        "cut_summary": extract("cut_summary", p["cut_summary"]),
        "corrupt": extract("corrupt", p["corrupt"]),
        "cut_half_in_folder": extract("cut_half_in_folder", p["damaged"]),
        "cut_half_salvage": extract("cut_half_salvage", p["cut_half"], extra=("--salvage",)),
        "cut_summary_salvage": extract(
            "cut_summary_salvage", p["cut_summary"], extra=("--salvage",)
        ),
        "corrupt_salvage": extract("corrupt_salvage", p["corrupt"], extra=("--salvage",)),
        "learn_from_recordings": [
            "learn",
            str(p["robot_day"]),
            str(p["ros1"]),
            "-o",
            str(out / "model.json"),
            "--json",
        ],
    }
    return jobs


def _run(args: list[str], output: Path, cwd: Path) -> Run:
    done = run_cli(cwd, job(*args))  # in this process, or a real one (tests/cli_runner.py)
    return Run(tuple(args), output, done.returncode, done.stdout, done.stderr)


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory, fixture_files) -> World:
    root = tmp_path_factory.mktemp("recordings")
    paths = fixture_files(F, root)  # F.write_all(root), written in the background (conftest)
    paths["root"] = root
    paths["damaged"] = root / "damaged"
    # The same bytes under a name that says nothing: the format is sniffed.
    paths["ros1_misnamed"] = root / "recording.dat"
    shutil.copyfile(paths["ros1"], paths["ros1_misnamed"])
    # No /rosout: its schema ids differ from the other ROS 1 file's.
    paths["ros1_quiet"] = F.write_ros1_mcap(
        root / "noetic_quiet.mcap", F.ROS1_ATTEMPTS, rosout=False
    )
    # A day's folder: a rosbag2 folder, a JSON MCAP and a Parquet table from another tool.
    day = root / "robot_day"
    day.mkdir()
    shutil.copytree(paths["rosbag2"], day / paths["rosbag2"].name)
    shutil.copyfile(paths["json"], day / paths["json"].name)
    parquet_rows = F.expected_rows(F.JSON_ATTEMPTS, "earlier_day")
    write_parquet_rows(day / "earlier_day.parquet", parquet_rows)
    paths["robot_day"] = day
    out = root / "out"
    out.mkdir()
    jobs = _jobs(paths, out)
    with ThreadPoolExecutor(
        max_workers=1 if not SUBPROCESS else max(2, os.cpu_count() or 2)
    ) as pool:
        futures = {
            name: pool.submit(_run, args, Path(args[args.index("-o") + 1]), root)
            for name, args in jobs.items()
        }
        runs = {name: future.result() for name, future in futures.items()}
    return World(root, paths, parquet_rows, runs)


# --------------------------------------------------------------------------------------------
# Comparing tables
# --------------------------------------------------------------------------------------------


def assert_bad_input(run: Run, file: Path, *words: str) -> None:
    """Exit 2, one line on stderr naming the file (and ``words``), no traceback, no output."""
    assert run.returncode == 2, run.describe()
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr:\n{run.describe()}"
    assert "Traceback" not in run.stderr
    assert file.name in lines[0], f"the line does not name {file.name}: {lines[0]!r}"
    for word in words:
        assert word in lines[0], f"the line does not say {word!r}: {lines[0]!r}"
    assert not run.output.exists(), f"{run.output} was written on a bad input"
    assert not any(run.output.parent.glob(f"{run.output.name}*")), "a partial output remains"


# --------------------------------------------------------------------------------------------
# The fixtures themselves, checked with third-party readers
# --------------------------------------------------------------------------------------------


def _goal_positions(decoded: list[tuple[str, object]], topic: str) -> list[tuple[float, ...]]:
    out = []
    for t, message in decoded:
        if t == topic:
            p = message.pose.position
            out.append((p.x, p.y, p.z))
    return out


def test_fixtures_decode_with_third_party_readers(world: World) -> None:
    """The fixtures are what they claim: rosbags, mcap_ros1, mcap_ros2 and json read them back."""
    p = world.paths
    for bag in (
        "rosbag2",
        "rosbag2_named_0",
        "rosbag2_split",
        "rosbag2_zstd",
        "rosbag2_message_zstd",
    ):
        with AnyReader([p[bag]], default_typestore=F.ros2_typestore()) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            assert topics[F.DEFAULT_TOPICS.detections] == F.DETECTIONS_TYPE
            goals = [
                reader.deserialize(raw, c.msgtype).pose.position
                for c, _, raw in reader.messages()
                if c.topic == F.DEFAULT_TOPICS.goal
            ]
        assert [(g.x, g.y, g.z) for g in goals] == [a.gripper for a in F.ROS2_ATTEMPTS], bag
    with AnyReader([p["rosbag2"]], default_typestore=F.ros2_typestore()) as reader:
        images = [c for c in reader.connections if c.topic == F.IMAGE_TOPIC]
        assert images and images[0].msgtype == F.IMAGE_TYPE and images[0].msgcount == 20

    for name, factory, attempts, profile in (
        ("ros1", Ros1DecoderFactory(), F.ROS1_ATTEMPTS, "ros1"),
        ("ros2_mcap", Ros2DecoderFactory(), F.ROS2_ATTEMPTS, "ros2"),
        ("ros1_crc", Ros1DecoderFactory(), F.ROS1_ATTEMPTS, "ros1"),
    ):
        with open(p[name], "rb") as stream:
            reader = make_reader(stream, decoder_factories=[factory], validate_crcs=True)
            assert reader.get_header().profile == profile
            decoded = [(c.topic, m) for _, c, _, m in reader.iter_decoded_messages()]
        assert _goal_positions(decoded, F.DEFAULT_TOPICS.goal) == [a.gripper for a in attempts]
        arrays = [m for t, m in decoded if t == F.DEFAULT_TOPICS.detections]
        sizes = [len(m.detections) for m in arrays]
        written = [len(e.handles) for e in F.timeline(attempts) if e.kind == "detections"]
        assert sizes == written

    for name in ("json", "json_unchunked", "json_reordered", "json_foreign"):
        with open(p[name], "rb") as stream:
            reader = make_reader(stream, validate_crcs=True)
            goals = [
                json.loads(message.data)["pose"]["position"]
                for _, _, message in reader.iter_messages(
                    topics=[F.DEFAULT_TOPICS.goal], log_time_order=True
                )
            ]
        assert [(g["x"], g["y"], g["z"]) for g in goals] == [a.gripper for a in F.JSON_ATTEMPTS]

    # The damaged copies are damaged the way the tests say.
    with open(p["corrupt"], "rb") as stream, pytest.raises(Exception, match="(?i)crc"):
        for _ in make_reader(stream, validate_crcs=True).iter_messages():
            pass
    size = (p["rosbag2"] / f"{p['rosbag2'].name}.mcap").stat().st_size
    assert p["cut_half"].stat().st_size == size // 2
    assert (
        F.summary_start(p["rosbag2"] / f"{p['rosbag2'].name}.mcap")
        < p["cut_summary"].stat().st_size
    )


# --------------------------------------------------------------------------------------------
# Extraction gives exactly the written attempts
# --------------------------------------------------------------------------------------------

CLEAN_CASES = {
    # run: (attempts, episode-id stem)
    "rosbag2": (F.ROS2_ATTEMPTS, "hsr_session_ros2"),
    "rosbag2_file": (F.ROS2_ATTEMPTS, "hsr_session_ros2"),
    "rosbag2_named_0": (F.ROS2_ATTEMPTS, "hsr_session_record"),
    "rosbag2_split": (F.ROS2_ATTEMPTS, "hsr_session_split"),
    "rosbag2_zstd": (F.ROS2_ATTEMPTS, "hsr_session_zstd"),
    "json_unchunked": (F.JSON_ATTEMPTS, "json_unchunked"),
    "json_reordered": (F.JSON_ATTEMPTS, "json_reordered"),
    "ros2_mcap": (F.ROS2_ATTEMPTS, "ros2_standalone"),
    "ros1": (F.ROS1_ATTEMPTS, "noetic_converted"),
    "ros1_crc": (F.ROS1_ATTEMPTS, "ros1_crc"),
    "ros1_misnamed": (F.ROS1_ATTEMPTS, "recording"),
    "json": (F.JSON_ATTEMPTS, "json_session"),
    "json_foreign": (F.JSON_ATTEMPTS, "json_with_protobuf"),
    "renamed_table": (F.ROS1_ATTEMPTS, "renamed_topics"),
    "renamed_top": (F.ROS1_ATTEMPTS, "renamed_topics"),
}


@pytest.mark.parametrize("case", sorted(CLEAN_CASES))
def test_extract_gives_exactly_the_recorded_attempts(world: World, case: str) -> None:
    attempts, stem = CLEAN_CASES[case]
    run = world.runs[case]
    summary = run.summary()
    expected = F.expected_rows(attempts, stem)
    assert_same_rows(run.rows(), expected, case, TOLERANCE)
    assert summary["experiences"] == len(expected), summary
    assert summary["skipped"]["without_outcome"] == F.skipped_without_outcome(attempts), summary


def test_message_compressed_bag_is_read_or_refused_clearly(world: World) -> None:
    """rosbag2 ``compression_mode: message`` (each message zstd'd): exact rows, or exit 2.

    Refused, the line must say it is about compression: the file is not corrupt.
    """
    run = world.runs["rosbag2_message_zstd"]
    if run.returncode == 2:
        assert_bad_input(run, world.paths["rosbag2_message_zstd"])
        assert "compress" in run.stderr.lower(), f"refused, but not said why: {run.stderr}"
        return
    summary = run.summary()
    expected = F.expected_rows(F.ROS2_ATTEMPTS, "hsr_session_msgzstd")
    assert_same_rows(read_rows(run.output), expected, "message-compressed bag", TOLERANCE)
    assert summary["experiences"] == len(expected)


def test_a_bag_split_mid_attempt_pairs_across_files(world: World) -> None:
    """Goal 5 is in ``_0.mcap``, its outcome and annotation in ``_1.mcap``; ids run on."""
    rows = {row["episode_id"]: row for row in world.runs["rosbag2_split"].rows()}
    row = rows.get(F.episode_id("hsr_session_split", F.ROS2_ATTEMPTS, 5))
    assert row is not None, sorted(rows)
    assert row["success"] is False and row["failure_relations"] == ["behind_y"]
    assert F.episode_id("hsr_session_split", F.ROS2_ATTEMPTS, 9) in rows


def test_a_detection_after_the_goal_is_not_used(world: World) -> None:
    """Attempt 7 (ROS 2) and 0 (JSON) see a nearer handle 1 s after the goal: not theirs."""
    for run, stem, attempts, index in (
        ("rosbag2", "hsr_session_ros2", F.ROS2_ATTEMPTS, 7),
        ("json", "json_session", F.JSON_ATTEMPTS, 0),
    ):
        rows = {row["episode_id"]: row for row in world.runs[run].rows()}
        row = rows[F.episode_id(stem, attempts, index)]
        handle = attempts[index].handles[0]
        assert attempts[index].late is not None
        got = [(row[f"handle_min_{a}"] + row[f"handle_max_{a}"]) / 2 for a in "xyz"]
        assert got == pytest.approx(list(handle.centre), abs=TOLERANCE), (run, index)


def test_the_nearer_of_two_handles_is_used_wherever_it_is_listed(world: World) -> None:
    """Attempt 1 lists the nearer handle second, attempt 5 first (ROS 2 bag)."""
    rows = {row["episode_id"]: row for row in world.runs["rosbag2"].rows()}
    for index, listed in ((1, 1), (5, 0)):
        attempt = F.ROS2_ATTEMPTS[index]
        assert F.nearest(attempt.handles) is attempt.handles[listed]
        row = rows[F.episode_id("hsr_session_ros2", F.ROS2_ATTEMPTS, index)]
        centre = [(row[f"handle_min_{a}"] + row[f"handle_max_{a}"]) / 2 for a in "xyz"]
        assert centre == pytest.approx(list(attempt.handles[listed].centre), abs=TOLERANCE)


def test_goal_without_outcome_is_skipped_but_keeps_its_index(world: World) -> None:
    """Goal 3 of the ROS 2 bag has no outcome: no row, counted, and goal 4 is still ``-00004``."""
    run = world.runs["rosbag2"]
    ids = {row["episode_id"] for row in run.rows()}
    assert F.episode_id("hsr_session_ros2", F.ROS2_ATTEMPTS, 3) not in ids
    assert F.episode_id("hsr_session_ros2", F.ROS2_ATTEMPTS, 4) in ids
    assert run.summary()["skipped"]["without_outcome"] == 1


def test_stamp_is_the_goal_log_time_not_the_header_stamp(world: World) -> None:
    rows = world.runs["ros1"].rows()
    assert [row["stamp"] for row in rows] == [
        F.goal_time(i) for i, a in enumerate(F.ROS1_ATTEMPTS) if a.outcome is not None
    ]


def test_mixed_folder_bag_json_and_parquet(world: World) -> None:
    """A folder holding a rosbag2 folder, a JSON MCAP and a Parquet table, plus one more file."""
    run = world.runs["mixed"]
    summary = run.summary()
    expected = (
        F.expected_rows(F.ROS2_ATTEMPTS, "hsr_session_ros2")
        + F.expected_rows(F.JSON_ATTEMPTS, "json_session")
        + world.parquet_rows
        + F.expected_rows(F.ROS1_ATTEMPTS, "noetic_converted")
    )
    assert_same_rows(read_rows(run.output), expected, "mixed inputs", TOLERANCE)
    assert summary["experiences"] == len(expected)
    assert summary["skipped"]["without_outcome"] == 2  # one in the bag, one in the JSON file


@pytest.mark.parametrize(
    ("case", "parts"),
    [
        ("two_ros2", [(F.ROS2_ATTEMPTS, "hsr_session_ros2"), (F.ROS2_ATTEMPTS, "ros2_standalone")]),
        ("two_ros1", [(F.ROS1_ATTEMPTS, "noetic_converted"), (F.ROS1_ATTEMPTS, "noetic_quiet")]),
        (
            "two_ros1_reversed",
            [(F.ROS1_ATTEMPTS, "noetic_quiet"), (F.ROS1_ATTEMPTS, "noetic_converted")],
        ),
    ],
)
def test_recordings_whose_schema_ids_differ_in_one_run(world: World, case: str, parts) -> None:
    """Schema id 3 is PoseStamped in one file and String in the other: each file is its own."""
    run = world.runs[case]
    expected = [row for attempts, stem in parts for row in F.expected_rows(attempts, stem)]
    assert_same_rows(run.rows(), expected, case, TOLERANCE)


def test_other_subcommands_read_recordings(world: World) -> None:
    run = world.runs["learn_from_recordings"]
    assert run.returncode == 0, run.describe()
    assert run.output.exists()


# --------------------------------------------------------------------------------------------
# Bad recordings
# --------------------------------------------------------------------------------------------


def test_goal_in_another_frame_is_an_error_naming_both_frames(world: World) -> None:
    assert_bad_input(world.runs["goal_in_map"], world.paths["goal_in_map"], "map", "base_link")


def test_detection_in_another_frame_is_an_error_naming_both_frames(world: World) -> None:
    run = world.runs["detection_in_odom"]
    assert_bad_input(run, world.paths["detection_in_odom"], "odom", "base_link")


def test_missing_profile_file_is_bad_usage(world: World) -> None:
    assert_bad_input(world.runs["missing_profile"], world.paths["root"] / "nope.toml")


@pytest.mark.parametrize("case", ["cut_half", "cut_summary", "corrupt"])
def test_damaged_recording_exits_2_naming_the_file(world: World, case: str) -> None:
    assert_bad_input(world.runs[case], world.paths[case])


def test_damaged_recording_found_in_a_folder_is_named(world: World) -> None:
    """The folder holds three damaged copies; the one line names one of them."""
    run = world.runs["cut_half_in_folder"]
    assert run.returncode == 2, run.describe()
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.describe()
    names = [world.paths[c].name for c in ("cut_half", "cut_summary", "corrupt")]
    assert any(name in lines[0] for name in names), lines[0]
    assert not run.output.exists()


def _salvaged(run: Run) -> tuple[dict, list[dict]]:
    summary = run.summary()
    return summary, read_rows(run.output)


def test_salvage_of_a_file_cut_in_half_gives_a_prefix(world: World) -> None:
    run = world.runs["cut_half_salvage"]
    summary, rows = _salvaged(run)
    source = world.paths["rosbag2"] / f"{world.paths['rosbag2'].name}.mcap"
    spans = F.chunk_spans(source)
    fewest, most = F.salvage_bounds(F.ROS2_ATTEMPTS, spans, source.stat().st_size // 2)
    assert fewest >= 1
    candidates = {
        n: F.expected_rows(F.ROS2_ATTEMPTS[:n], "cut_half") for n in range(fewest, most + 1)
    }
    matching = [n for n, expected in candidates.items() if len(expected) == len(rows)]
    assert matching, (
        f"salvage gave {len(rows)} rows; the intact chunks hold the first {fewest} attempts "
        f"({len(candidates[fewest])} rows), at most {most} ({len(candidates[most])} rows)"
    )
    assert_same_rows(rows, candidates[matching[0]], "salvaged prefix", TOLERANCE)
    assert summary["experiences"] == len(rows)
    assert "cut_half.mcap" in run.stderr, "salvage does not say what it skipped"


def test_salvage_of_a_file_cut_in_its_summary_gives_everything(world: World) -> None:
    """The data section is whole; only the summary (indexes, footer) is missing."""
    run = world.runs["cut_summary_salvage"]
    summary, rows = _salvaged(run)
    assert_same_rows(
        rows, F.expected_rows(F.ROS2_ATTEMPTS, "cut_summary"), "summary cut", TOLERANCE
    )
    assert summary["skipped"]["without_outcome"] == 1
    assert "cut_summary.mcap" in run.stderr


def _corrupt_expected() -> list[dict]:
    return [
        row
        for row in F.expected_rows(F.ROS1_ATTEMPTS, "corrupt_chunk")
        if row["episode_id"] != F.episode_id("corrupt_chunk", F.ROS1_ATTEMPTS, F.CORRUPTED_ATTEMPT)
    ]


def test_salvage_of_a_corrupt_chunk_returns_no_damaged_values(world: World) -> None:
    """The chunk holding (only) goal 4 fails its CRC; unchecked, goal 4's x reads as -x.

    Whatever salvage returns must be exactly as recorded, and attempt 4 must not be among it.
    """
    run = world.runs["corrupt_salvage"]
    summary, rows = _salvaged(run)
    expected = {row["episode_id"]: row for row in _corrupt_expected()}
    got_ids = [row["episode_id"] for row in rows]
    assert rows, "salvage returned nothing"
    assert set(got_ids) <= set(expected), f"unexpected rows: {set(got_ids) - set(expected)}"
    assert_same_rows(rows, [expected[i] for i in got_ids], "corrupt chunk salvage", TOLERANCE)
    assert summary["experiences"] == len(rows)
    assert "corrupt_chunk.mcap" in run.stderr


def test_salvage_of_a_corrupt_chunk_keeps_the_intact_chunks_after_it(world: World) -> None:
    """The file's summary (chunk index) is whole: the chunks after the bad one are intact.

    "Reads what is intact" then means every attempt but 4, not only the ones before it.
    """
    run = world.runs["corrupt_salvage"]
    _, rows = _salvaged(run)
    assert_same_rows(
        rows, _corrupt_expected(), "corrupt chunk salvage (intact chunks after it)", TOLERANCE
    )
