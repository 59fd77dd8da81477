"""Every action's results in every format the commands write: a simulated pull recorded as a
ROS 2 MCAP reads back as its table, an object grasp (whose yaw a recorded detection cannot keep
apart from its box) is refused as a recording, diagnoses in MCAP carry each action's own x_f,
and logs of two actions make one table only when --action chooses one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from cli_runner import bad_input, only_json_line, run


def _ok(folder: Path, *args: str):
    done = run(folder, *args)
    assert done.returncode == 0, done.stderr
    return done


def test_a_pull_session_recorded_as_mcap_reads_back_as_its_table(tmp_path: Path) -> None:
    _ok(
        tmp_path,
        "simulate",
        "--action",
        "pull",
        "--episodes",
        "30",
        "-o",
        "s.mcap",
        "-o",
        "s.parquet",
    )
    _ok(tmp_path, "extract", "s.mcap", "-o", "e.parquet")
    table, read = pq.read_table(tmp_path / "s.parquet"), pq.read_table(tmp_path / "e.parquet")
    assert read.column_names == table.column_names and read.num_rows == table.num_rows == 30
    for name in ("action", "success", "failure_relations", "mode", "distance", "duration"):
        assert read[name].to_pylist() == table[name].to_pylist(), name
    for name in ("gripper_x", "gripper_y", "gripper_z", "handle_min_x", "handle_max_z"):
        np.testing.assert_allclose(read[name].to_numpy(), table[name].to_numpy(), atol=1e-12)
    layout = json.loads((tmp_path / "s.layout.json").read_text())
    assert "/pull/goal_pose" in json.dumps(layout) and "/grasp_handle/" not in json.dumps(layout)


def test_an_object_grasp_session_is_refused_as_a_recording_and_nothing_is_written(
    tmp_path: Path,
) -> None:
    args = ("simulate", "--action", "grasp_object", "--episodes", "10")
    message = bad_input(run(tmp_path, *args, "-o", "s.parquet", "-o", "s.mcap"))
    assert message.startswith("execmodel: error: s.mcap: ") and "(.parquet)" in message
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("action", ["grasp_object", "pull"])
def test_diagnoses_in_mcap_correct_as_those_in_parquet(tmp_path: Path, action: str) -> None:
    _ok(
        tmp_path,
        "simulate",
        "--action",
        action,
        "--episodes",
        "40",
        "--seed",
        "17",
        "-o",
        "s.parquet",
    )
    _ok(tmp_path, "learn", "s.parquet", "-o", "m.json")
    for ending in ("parquet", "mcap"):
        _ok(tmp_path, "diagnose", "s.parquet", "-m", "m.json", "-o", f"d.{ending}")
        corrected = ("correct", "s.parquet", "-m", "m.json", "--diagnoses", f"d.{ending}")
        _ok(tmp_path, *corrected, "-o", f"c-{ending}.parquet")
    assert (tmp_path / "c-mcap.parquet").read_bytes() == (
        tmp_path / "c-parquet.parquet"
    ).read_bytes()


def test_logs_of_two_actions_make_one_table_of_the_action_chosen(tmp_path: Path) -> None:
    (tmp_path / "logs").mkdir()
    _ok(tmp_path, "simulate", "--episodes", "10", "--seed", "1", "-o", "logs/h.parquet")
    objects = ("simulate", "--action", "grasp_object", "--episodes", "10", "--seed", "2")
    _ok(tmp_path, *objects, "-o", "logs/o.parquet")
    message = bad_input(run(tmp_path, "extract", "logs", "-o", "e.parquet"))
    assert "grasp_handle, grasp_object" in message and "--action" in message
    assert not (tmp_path / "e.parquet").exists()
    done = _ok(tmp_path, "extract", "logs", "-o", "e.parquet", "--action", "grasp_object", "--json")
    assert only_json_line(done)["left_out"] == {"grasp_handle": 10}
    assert "Left out 10 rows of other actions (grasp_handle)" in done.stderr
    table = pq.read_table(tmp_path / "e.parquet")
    assert set(table["action"].to_pylist()) == {"grasp_object"} and table.num_rows == 10


def test_diagnoses_without_a_row_report_in_every_format(tmp_path: Path) -> None:
    """A session without failures: its diagnoses are empty in every format, and each gives
    the page Parquet gives (the input's name aside)."""
    _ok(tmp_path, "simulate", "--episodes", "40", "--seed", "17", "-o", "s.parquet")
    _ok(tmp_path, "learn", "s.parquet", "-o", "m.json")
    table = pq.read_table(tmp_path / "s.parquet")
    pq.write_table(table.filter(table["success"]), tmp_path / "ok.parquet")
    pages = {}
    for ending in ("parquet", "mcap", "jsonl", "csv"):
        _ok(tmp_path, "diagnose", "ok.parquet", "-m", "m.json", "-o", f"d.{ending}")
        _ok(tmp_path, "report", f"d.{ending}", "-o", f"{ending}.html")
        pages[ending] = (tmp_path / f"{ending}.html").read_text().replace(f"d.{ending}", "D")
    assert "0 failures" in pages["parquet"]
    assert all(page == pages["parquet"] for page in pages.values())
