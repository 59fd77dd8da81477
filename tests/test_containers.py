"""Containers as robots leave them: sqlite3 bags in WAL mode, split ROS 1 bags, logs without
their endings, and episode ids that do not depend on what else is read.

Every recording is written by rosbags, the mcap library or the stdlib sqlite3
(``tests/fixtures/recording_copies.py``, written in the background: its ``write_all``;
``tests/fixtures/hsr_fixtures.py``); expected rows come from the analytic session
(:func:`hsr_fixtures.expected_rows`), starts from the fixtures' first messages. Every command is
checked to leave its inputs as they were: names, bytes and mtimes.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_runner import bad_input, only_json_line, run
from fixtures import hsr_fixtures as H
from fixtures import mcap_fixtures as F
from fixtures import recording_copies as R
from fixtures.experience_rows import assert_same_rows, read_rows
from fixtures.recording_copies import (
    DAY_NS,
    SPLIT_CUTS,
    immutable_count,
    mcap_start,
    snapshot,
    start_stamp,
)
from rosbags.rosbag1 import Reader as Bag1Reader

ROOT = Path(__file__).resolve().parents[1]
TOLERANCE = 1e-6  # metres, as in test_robot_bags
DIAGNOSE = ("--runs", "5", "--samples", "100", "--seed", "4")


@dataclass
class Inputs:
    root: Path
    before: dict[str, tuple[str, int]]

    def path(self, name: str) -> Path:
        return self.root / name

    def extract(self, *logs: str | Path, out: str) -> tuple[dict, list[dict]]:
        result = run(self.root, "extract", *map(str, logs), "-o", f"out/{out}", "--json")
        return only_json_line(result), read_rows(self.root / "out" / out)


def _start() -> str:
    return start_stamp(H.messages(H.SESSION)[0].log_time)


def _expected(name: str) -> list[dict]:
    rows, untransformable = H.expected_rows(H.SESSION, name)
    assert untransformable == 0
    return rows


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory, fixture_files) -> Inputs:
    root = tmp_path_factory.mktemp("containers")
    # WAL bags, split bags, logs without their endings, a name on two days (R.write_all).
    fixture_files(R, root)
    (root / "out").mkdir()
    # A model for diagnoses.
    model = run(
        root,
        "learn",
        str(ROOT / "sample_logs" / "handle_grasps.parquet"),
        "--preconditions",
        str(ROOT / "sample_logs" / "paper_preconditions.toml"),
        "-o",
        "out/model.json",
    )
    assert model.returncode == 0, model.stderr
    return Inputs(root, snapshot(root))


@pytest.fixture(autouse=True)
def inputs_unchanged(inputs: Inputs):
    """After each test, every input file as it was; only ``out/`` may change, and no file
    (an -shm, a checkpointed database) appears or goes anywhere else."""
    yield
    now = {k: v for k, v in snapshot(inputs.root).items() if not k.startswith("out/")}
    was = {k: v for k, v in inputs.before.items() if not k.startswith("out/")}
    assert now == was


# ---------------------------------------------------------------------------------------------
# 1. sqlite3 bags in WAL mode
# ---------------------------------------------------------------------------------------------


def test_the_wal_fixture_holds_its_last_messages_in_the_log_only(inputs: Inputs) -> None:
    """A reader that ignores the log (SQLite ``immutable``) sees only part of the messages."""
    folder = inputs.path("wal_session")
    names = sorted(p.name for p in folder.iterdir())
    assert names == [
        "metadata.yaml",
        "wal_session.db3",
        "wal_session.db3-shm",
        "wal_session.db3-wal",
    ]
    assert (inputs.path("wal_no_shm/wal_session") / "wal_session.db3-shm").exists() is False
    seen = immutable_count(folder / "wal_session.db3")
    everything = len(H.messages(H.SESSION))
    assert 0 < seen < everything
    assert seen == sum(m.log_time < H.split_ns() for m in H.messages(H.SESSION))


@pytest.mark.parametrize("folder", ["wal_session", "wal_no_shm/wal_session", "wal_no_shm"])
def test_a_wal_bag_is_read_in_full_and_left_as_it_was(inputs: Inputs, folder: str) -> None:
    summary, rows = inputs.extract(folder, out=f"{folder.replace('/', '_')}.parquet")
    want = _expected("wal_session")
    assert_same_rows(rows, want, folder, TOLERANCE)
    assert summary["experiences"] == len(want) == 7
    assert all(r["episode_id"].startswith(f"wal_session-{_start()}-") for r in rows)


def test_a_bare_db3_and_its_wal_named_directly(inputs: Inputs) -> None:
    summary, rows = inputs.extract("wal_bare_folder/bare.db3", out="bare.parquet")
    assert_same_rows(rows, _expected("bare"), "bare .db3 + -wal", TOLERANCE)


def test_in_a_folder_the_wal_and_shm_are_no_logs(inputs: Inputs) -> None:
    result = run(inputs.root, "extract", "wal_bare_folder", "-o", "out/scan.parquet", "--json")
    summary = only_json_line(result)
    assert_same_rows(read_rows(inputs.path("out/scan.parquet")), _expected("bare"), "scan", 1e-6)
    assert summary["experiences"] == 7
    assert "-wal" not in result.stderr and "notes.txt" not in result.stderr, result.stderr


def test_the_copy_of_a_wal_bag_lives_while_it_is_read(
    inputs: Inputs, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The database and its log are read from a checkpointed copy in the temporary folder,
    removed when the recording is closed."""
    import tempfile

    from execmodel.formats.logs import group_recordings
    from execmodel.formats.recording import read_recording_experiences

    # A temporary folder of this test's own: other tests, run at the same time in other
    # processes, make copies of their bags in the shared one.
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))

    def copies() -> set[str]:
        return {p.name for p in Path(tempfile.gettempdir()).glob("execmodel-bag-*")}

    before = copies()
    files = [inputs.path("wal_session/wal_session.db3")]
    ((recording, _),) = group_recordings(files, {files[0]: "sqlite3"})
    with recording:
        experiences, _ = read_recording_experiences(recording)
        assert len(experiences) == 7
        assert len(copies() - before) == 1
    assert copies() == before


# ---------------------------------------------------------------------------------------------
# 2. Split ROS 1 bags
# ---------------------------------------------------------------------------------------------


def _split_files(inputs: Inputs) -> list[Path]:
    return [inputs.path(f"split/handle_grasps_{k}.bag") for k in range(len(SPLIT_CUTS) + 1)]


def test_the_split_fixture_has_tf_static_in_its_first_file_only(inputs: Inputs) -> None:
    files = _split_files(inputs)
    assert sorted(p.name for p in inputs.path("split").iterdir()) == sorted(p.name for p in files)
    with_static = []
    for path in files:
        with Bag1Reader(path) as reader:
            if any(c.topic == "/tf_static" for c in reader.connections):
                with_static.append(path.name)
    assert with_static == ["handle_grasps_0.bag"]


def test_a_split_bag_is_one_recording_named_after_its_base(inputs: Inputs) -> None:
    """In a folder: the 12 files are one recording, attempts across files intact, ids
    ``handle_grasps-<first file's start>-<goal>``; /tf_static of the first file moves the
    detections of the later ones."""
    summary, rows = inputs.extract("split", out="split.parquet")
    assert_same_rows(rows, _expected("handle_grasps"), "split bag", TOLERANCE)
    assert summary["skipped"]["without_outcome"] == 1
    assert rows[0]["episode_id"] == f"handle_grasps-{_start()}-00000"


def test_split_files_named_in_any_order_are_read_in_their_order(inputs: Inputs) -> None:
    files = _split_files(inputs)
    shuffled = files[:]
    random.Random(3).shuffle(shuffled)
    _, rows = inputs.extract(*shuffled, out="split_named.parquet")
    assert_same_rows(rows, _expected("handle_grasps"), "split bag, named", TOLERANCE)


def test_split_files_are_ordered_by_their_number() -> None:
    from execmodel.formats.logs import group_recordings

    files = [Path(f"/logs/handle_grasps_{k}.bag") for k in (10, 2, 0, 11, 1, 9)]
    ((recording, group),) = group_recordings(files, dict.fromkeys(files, "rosbag1"))
    assert [p.name for p in group] == [f"handle_grasps_{k}.bag" for k in (0, 1, 2, 9, 10, 11)]
    assert recording.name == "handle_grasps"


def test_a_lone_first_file_is_the_recording_of_its_base_name(inputs: Inputs) -> None:
    """``NAME_0.bag`` alone is still the recording NAME: its ids are those it has among all."""
    _, alone = inputs.extract("split/handle_grasps_0.bag", out="first.parquet")
    _, everything = inputs.extract("split", out="split_again.parquet")
    assert alone, "no attempt complete in the first file"
    by_id = {row["episode_id"]: row for row in everything}
    for row in alone:
        assert row["episode_id"].startswith(f"handle_grasps-{_start()}-")
    assert_same_rows(alone, [by_id[row["episode_id"]] for row in alone], "lone _0", TOLERANCE)


# ---------------------------------------------------------------------------------------------
# 3. Formats by their bytes only
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "log, stem, kind",
    [
        ("renamed/hsr", "hsr", "session"),
        ("hsr.dat", "hsr", "session"),
        ("renamed/sqlite_session.dat", "sqlite_session", "session"),
        ("renamed/ros2_session", "ros2_session", "ros2"),
    ],
)
def test_a_log_without_its_ending_is_read_by_its_bytes(
    inputs: Inputs, log: str, stem: str, kind: str
) -> None:
    _, rows = inputs.extract(log, out=f"{log.replace('/', '_')}_named.parquet")
    if kind == "ros2":
        want = F.expected_rows(F.ROS2_ATTEMPTS, stem)
    else:
        want = _expected(stem)
    assert_same_rows(rows, want, log, TOLERANCE)


def test_a_folder_scan_finds_logs_by_their_bytes_and_passes_over_the_rest(
    inputs: Inputs,
) -> None:
    result = run(inputs.root, "extract", "renamed", "-o", "out/renamed.parquet", "--json")
    summary = only_json_line(result)
    want = _expected("hsr") + _expected("sqlite_session")
    want += F.expected_rows(F.ROS2_ATTEMPTS, "ros2_session")
    assert_same_rows(read_rows(inputs.path("out/renamed.parquet")), want, "scan", TOLERANCE)
    assert summary["experiences"] == len(want)
    for other in ("README", "camera.jpg.part"):
        assert other not in result.stderr, result.stderr


def test_a_damaged_file_with_a_log_ending_in_a_folder_is_still_an_error(tmp_path: Path) -> None:
    (tmp_path / "logs").mkdir()
    H.write_bag(tmp_path / "logs" / "hsr.bag")
    (tmp_path / "logs" / "notes").write_text("not a log, no log ending: passed over\n")
    (tmp_path / "logs" / "broken.mcap").write_text("not a log, but named like one\n")
    line = bad_input(run(tmp_path, "extract", "logs", "-o", "out.parquet"))
    assert "broken.mcap" in line and "unknown leading bytes" in line, line


def test_the_format_table_drives_sniffing(tmp_path: Path) -> None:
    from execmodel.formats.errors import InputError
    from execmodel.formats.log_formats import LOG_FORMATS, LOG_SUFFIXES, MAGIC, log_format

    assert [f.kind for f in LOG_FORMATS] == ["parquet", "mcap", "rosbag1", "sqlite3", "zstd"]
    assert set(LOG_SUFFIXES) == {".parquet", ".mcap", ".bag", ".db3", ".zstd"}
    for fmt in LOG_FORMATS:
        path = tmp_path / f"{fmt.kind}.anything"
        path.write_bytes(fmt.magic + bytes(32))
        if fmt.bag_folder_only:
            with pytest.raises(InputError, match="unknown leading bytes"):
                log_format(path)
        else:
            assert log_format(path) is fmt and MAGIC[fmt.kind] == fmt.magic


# ---------------------------------------------------------------------------------------------
# 4. Episode ids that never depend on what else is read
# ---------------------------------------------------------------------------------------------


def test_a_recording_has_the_same_ids_alone_and_with_another_of_its_name(inputs: Inputs) -> None:
    _, alone = inputs.extract("day3/run.mcap", out="day3.parquet")
    _, both = inputs.extract("day1", "day3/run.mcap", out="days.parquet")
    start = start_stamp(mcap_start(inputs.path("day3/run.mcap")))
    assert start == start_stamp(F.timeline(F.ROS2_ATTEMPTS)[0].log_time + 2 * DAY_NS)
    ids = [row["episode_id"] for row in alone]
    assert ids and all(i.startswith(f"run-{start}-") for i in ids)
    assert [row for row in both if row["episode_id"] in set(ids)] == alone
    assert len(both) == 2 * len(alone)


def test_name_alone_keys_an_id_as_versions_before_the_start_did() -> None:
    from execmodel.formats.logs import name_alone

    assert name_alone("handle_grasps-20260210T140014-00000") == "handle_grasps-00000"
    assert name_alone("grasps-1a2b3c4d-00012") == "grasps-00012"  # an older clash digest
    assert name_alone("run_2-20260210T140014-00003") == "run_2-00003"
    for unchanged in ("handle_grasps-00000", "sim-7", "ep-20260210T140014", "a-b-00001"):
        assert name_alone(unchanged) == unchanged


def test_diagnoses_of_a_recording_are_those_of_its_table_with_the_old_ids(
    inputs: Inputs,
) -> None:
    """A failure's random stream is keyed by its id without the start: the split bag, and a
    table of its experiences whose ids are ``<name>-<goal>`` (as before ids carried the
    start), give the same diagnoses."""
    root = inputs.root
    model = ("-m", "out/model.json", *DIAGNOSE)
    result = run(root, "diagnose", "split", *model, "-o", "out/d_split.parquet")
    assert result.returncode == 0, result.stderr
    inputs.extract("split", out="split_for_old.parquet")
    table = pq.read_table(root / "out" / "split_for_old.parquet")
    start = f"-{_start()}-"
    old = [i.replace(start, "-") for i in table.column("episode_id").to_pylist()]
    column = table.schema.get_field_index("episode_id")
    table = table.set_column(column, "episode_id", pa.array(old, pa.string()))
    pq.write_table(table, root / "out" / "old.parquet")
    result = run(root, "diagnose", "out/old.parquet", *model, "-o", "out/d_old.parquet")
    assert result.returncode == 0, result.stderr
    new_rows = pq.read_table(root / "out" / "d_split.parquet").to_pylist()
    old_rows = pq.read_table(root / "out" / "d_old.parquet").to_pylist()
    assert len(new_rows) == len(old_rows) > 0
    for new, was in zip(new_rows, old_rows, strict=True):
        assert new["episode_id"].replace(start, "-") == was["episode_id"]
        assert {k: v for k, v in new.items() if k != "episode_id"} == {
            k: v for k, v in was.items() if k != "episode_id"
        }
