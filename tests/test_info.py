"""``execmodel info``: the description on stdout, unreadable paths named on stderr with exit 2,
and for a recording its span, topic rates and transform tree.

The recordings are the moving HSR's session (``hsr_fixtures``, ``tf_fixtures``) written by
rosbags' writers; what ``info`` must say is computed here from the messages written.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path

import pytest
from cli_runner import only_json_line, run
from fixtures import hsr_fixtures as H
from fixtures import tf_fixtures as T

STATIC_EDGES = [e for e in H.HSR_TREE if e.publisher == "static"]


@pytest.fixture(scope="module")
def recordings(
    tmp_path_factory: pytest.TempPathFactory, fixture_files
) -> dict[tuple[str, str], Path]:
    """(case, storage) -> the recordings of ``T.write_all`` (written in the background): the
    clean session, the bad samples and the recalibration (with its header stamp) in every
    storage, a frame with two parents and a cycle as ROS 1 bags."""
    paths = fixture_files(T, tmp_path_factory.mktemp("info"))
    made = {(c, s): paths[f"{c}_{s}"] for c in ("clean", "bad_samples") for s in T.STORAGES}
    for storage in T.STORAGES:
        name = "recalibrated_stamped_db3" if storage == "db3" else f"recalibrated_{storage}"
        made["recalibrated", storage] = paths[name]
    made["two_parents", "bag"] = paths["two_parents_bag"]
    made["cycle", "bag"] = paths["cycle_bag"]
    return made


def iso(ns: int) -> str:
    """ISO 8601 UTC to the millisecond, as ``info`` writes stamps."""
    when = datetime.fromtimestamp(ns // 10**6 / 1000, tz=UTC)
    return when.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def described(cwd: Path, path: Path) -> dict:
    (description,) = only_json_line(run(cwd, "info", path, "--json"))["files"]
    return description


def test_the_description_is_the_output_on_stdout(recordings, tmp_path) -> None:
    """``info x.bag | grep goal`` works: whole plain lines on stdout, nothing on stderr; with
    --json, stdout is the JSON alone and the description goes to stderr."""
    path = recordings["clean", "bag"]
    plain = run(tmp_path, "info", path)
    assert plain.returncode == 0 and plain.stderr == "", plain.stderr
    assert "\x1b" not in plain.stdout
    lines = plain.stdout.splitlines()
    assert lines[0] == f"{path}: recording (ROS 1 bag)"
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines if "|" in line]
    goal = [row for row in rows if row[0] == "/grasp_handle/goal_pose"]
    assert [row[1:3] for row in goal] == [["geometry_msgs/msg/PoseStamped", "8"]]
    assert "  frames on /grasp_handle/goal_pose: odom" in lines
    with_json = run(tmp_path, "info", path, "--json")
    assert json.loads(with_json.stdout)["files"][0]["path"] == str(path)
    assert with_json.stdout.count("\n") == 1
    assert f"{path}: recording (ROS 1 bag)" in with_json.stderr


def test_unreadable_paths_are_named_on_stderr_and_exit_2_after_the_others(
    recordings, tmp_path
) -> None:
    good = recordings["clean", "bag"]
    truncated = tmp_path / "truncated.bag"
    truncated.write_bytes(good.read_bytes()[:30_000])
    empty = tmp_path / "empty"
    empty.mkdir()
    fifo = tmp_path / "pipe.bag"
    os.mkfifo(fifo)
    missing = tmp_path / "missing.bag"
    bad = [truncated, empty, fifo, missing]
    result = run(tmp_path, "info", truncated, good, empty, fifo, missing)
    assert result.returncode == 2
    assert f"{good}: recording (ROS 1 bag)" in result.stdout
    assert "7 attempts, 4 failures" in result.stdout
    errors = result.stderr.splitlines()
    assert len(errors) == len(bad), result.stderr
    for line, path in zip(errors, bad, strict=True):
        assert line.startswith(f"execmodel: error: {path}: ") and len(line) > len(str(path)) + 20
        assert f"{path}: unreadable" in result.stdout
    assert "no such file or folder" in errors[3] and "not a regular file" in errors[2]
    assert "Traceback" not in result.stderr
    as_json = run(tmp_path, "info", truncated, good, empty, fifo, missing, "--json")
    assert as_json.returncode == 2 and as_json.stdout.count("\n") == 1
    files = json.loads(as_json.stdout)["files"]
    assert [f["path"] for f in files] == [str(p) for p in (truncated, good, empty, fifo, missing)]
    assert [f["kind"] for f in files] == ["unreadable", "recording", *["unreadable"] * 3]
    assert len(as_json.stderr.splitlines()) >= len(bad)
    assert all(f"execmodel: error: {p}: " in as_json.stderr for p in bad)


def test_a_folder_with_an_unreadable_file_exits_2_naming_the_file(recordings, tmp_path) -> None:
    folder = tmp_path / "day"
    folder.mkdir()
    (folder / "good.bag").write_bytes(recordings["clean", "bag"].read_bytes())
    (folder / "cut.bag").write_bytes(recordings["clean", "bag"].read_bytes()[:30_000])
    result = run(tmp_path, "info", folder)
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        line for line in result.stderr.splitlines() if line.startswith("execmodel: error: ")
    ]
    (line,) = result.stderr.splitlines()
    assert line.startswith(f"execmodel: error: {folder / 'cut.bag'}: ")


@pytest.mark.parametrize("storage", T.STORAGES)
def test_span_and_topic_rates_of_a_recording(recordings, tmp_path, storage) -> None:
    """Start, end and duration from the log times written; per topic its type, count and rate
    (messages per second over the recording), as ``ros2 bag info`` and ``rosbag info`` give."""
    msgs = H.messages(T.SESSION)
    d = described(tmp_path, recordings["clean", storage])
    start, end = min(m.log_time for m in msgs), max(m.log_time for m in msgs)
    assert d["time_range"] == {"start": iso(start), "end": iso(end)}
    assert d["duration_s"] == pytest.approx((end - start) / 1e9, abs=1e-10)  # to the ns
    counts = Counter(m.topic for m in msgs)
    topics = {t["topic"]: t for t in d["topics"]}
    assert {name: t["messages"] for name, t in topics.items() if t["messages"]} == dict(counts)
    for name, count in counts.items():
        assert topics[name]["rate_hz"] == pytest.approx(count / ((end - start) / 1e9), abs=1e-4)
    assert topics["/tf"]["type"] == "tf2_msgs/msg/TFMessage"
    plain = run(tmp_path, "info", recordings["clean", storage]).stdout
    assert f"  {iso(start)} to {iso(end)} ({(end - start) / 1e9:.3f} s)" in plain.splitlines()


@pytest.mark.parametrize("storage", T.STORAGES)
def test_the_transform_tree_of_a_recording(recordings, tmp_path, storage) -> None:
    """Each frame's parent, static or moving, its sample count and span, and whether it reaches
    base_link; a frame no chain connects to base_link; samples dropped and why."""
    d = described(tmp_path, recordings["bad_samples", storage])
    tf = d["transforms"]
    assert tf["profile_frame"] == "base_link" and tf["problem"] is None
    links = {(f["frame"], f["parent"]): f for f in tf["frames"]}
    expected = {(e.child, e.parent) for e in H.HSR_TREE} | {("odom", None)}
    expected |= {(T.UNREACHABLE[1], T.UNREACHABLE[0]), (T.UNREACHABLE[0], None)}
    assert set(links) == expected
    for edge in H.HSR_TREE:
        link = links[edge.child, edge.parent]
        assert link["kind"] == ("static" if edge.publisher == "static" else "moving")
        assert link["reaches_profile_frame"] is True
        if edge.publisher == "static":
            assert link["samples"] == 1
            assert link["first"] == link["last"] == iso(H.STATIC_STAMP_NS)
        else:
            stamps = T.SESSION.samples(edge)
            assert link["samples"] == len(stamps)  # the bad ones are not counted
            assert (link["first"], link["last"]) == (iso(stamps[0]), iso(stamps[-1]))
    assert links["odom", None]["kind"] == "root"
    assert links[T.UNREACHABLE[1], T.UNREACHABLE[0]]["reaches_profile_frame"] is False
    assert links[T.UNREACHABLE[0], None]["reaches_profile_frame"] is False
    assert tf["dropped"]["samples"] == 3 and tf["dropped"]["reasons"] == T.BAD_REASONS
    assert tf["static_changes"] == []
    plain = run(tmp_path, "info", recordings["bad_samples", storage]).stdout
    assert "transform tree (/tf, /tf_static)" in plain
    assert "  3 TF samples dropped, as tf2 would: " in plain
    row = next(line for line in plain.splitlines() if line.startswith("| charging_dock "))
    assert [c.strip() for c in row.strip("|").split("|")] == ["charging_dock", "map", "static"] + [
        "1",
        "no",
    ]


@pytest.mark.parametrize("storage", T.STORAGES)
def test_a_static_transform_that_changed_is_shown_with_its_times(
    recordings, tmp_path, storage
) -> None:
    d = described(tmp_path, recordings["recalibrated", storage])
    assert d["transforms"]["static_changes"] == [
        {
            "parent": T.CALIBRATED.parent,
            "child": T.CALIBRATED.child,
            "from": [iso(H.STATIC_STAMP_NS), iso(T.recalibration_ns())],
        }
    ]
    assert "problem" not in d and d["attempts"] == 7
    plain = run(tmp_path, "info", recordings["recalibrated", storage]).stdout
    assert (
        f"  static {T.CALIBRATED.parent} -> {T.CALIBRATED.child} changed at "
        f"{iso(T.recalibration_ns())} (first published {iso(H.STATIC_STAMP_NS)})"
    ) in plain.splitlines()


@pytest.mark.parametrize(
    ("case", "words"),
    [
        ("two_parents", "frame 'head_pan_link' has two parents: 'odom' (static"),
        ("cycle", "cycle: 'map' -> 'utm' -> 'world' -> 'map'"),
    ],
)
def test_a_tree_tf2_would_not_keep_is_the_recordings_problem(
    recordings, tmp_path, case, words
) -> None:
    """The recording is described, its problem said, the frames listed; since extraction
    refuses it, ``info`` exits 2 naming it, as for a path it cannot read."""
    path = recordings[case, "bag"]
    result = run(tmp_path, "info", path, "--json")
    assert result.returncode == 2, result.stderr
    (d,) = json.loads(result.stdout)["files"]
    assert str(path) in result.stderr.splitlines()[-1] and words in result.stderr
    assert words in d["problem"] and words in d["transforms"]["problem"]
    assert d["attempts"] is None  # extraction refuses it
    frames = [f["frame"] for f in d["transforms"]["frames"]]
    if case == "two_parents":
        assert frames.count("head_pan_link") == 2
    else:
        assert {"map", "utm", "world"} <= set(frames)
    plain = run(tmp_path, "info", path)
    assert plain.returncode == 2 and words in plain.stdout
