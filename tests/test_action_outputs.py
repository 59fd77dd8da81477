"""Every action's results in every format the commands write: a simulated pull recorded as a
ROS 2 MCAP reads back as its table, an object grasp (whose yaw a recorded detection cannot keep
apart from its box) is refused as a recording, diagnoses in MCAP carry each action's own x_f,
and logs of two actions make one table only when --action chooses one. Results, models and
policies of one action given where another's are expected are bad input that names both."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_runner import bad_input, ok, only_json_line, run


def test_a_pull_session_recorded_as_mcap_reads_back_as_its_table(tmp_path: Path) -> None:
    ok(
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
    ok(tmp_path, "extract", "s.mcap", "-o", "e.parquet")
    table, read = pq.read_table(tmp_path / "s.parquet"), pq.read_table(tmp_path / "e.parquet")
    assert read.column_names == table.column_names and read.num_rows == table.num_rows == 30
    for name in ("action", "success", "failure_relations", "mode", "distance", "duration"):
        assert read[name].to_pylist() == table[name].to_pylist(), name
    for name in ("gripper_x", "gripper_y", "gripper_z", "handle_min_x", "handle_max_z"):
        np.testing.assert_allclose(read[name].to_numpy(), table[name].to_numpy(), atol=1e-12)
    layout = json.loads((tmp_path / "s.layout.json").read_text())
    assert "/pull/goal_pose" in json.dumps(layout) and "/grasp_handle/" not in json.dumps(layout)
    # info reads it as extract does: through the profile of the goal topic it holds.
    (described,) = only_json_line(ok(tmp_path, "info", "s.mcap", "--json"))["files"]
    assert described["attempts"] == 30 and "problem" not in described
    assert described["failures"] == table["success"].to_pylist().count(False)


def test_an_object_grasp_session_is_refused_as_a_recording_and_nothing_is_written(
    tmp_path: Path,
) -> None:
    args = ("simulate", "--action", "grasp_object", "--episodes", "10")
    message = bad_input(run(tmp_path, *args, "-o", "s.parquet", "-o", "s.mcap"))
    assert message.startswith("execmodel: error: s.mcap: ") and "(.parquet)" in message
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("action", ["grasp_object", "pull"])
def test_diagnoses_in_mcap_correct_as_those_in_parquet(tmp_path: Path, action: str) -> None:
    ok(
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
    ok(tmp_path, "learn", "s.parquet", "-o", "m.json")
    for ending in ("parquet", "mcap"):
        ok(tmp_path, "diagnose", "s.parquet", "-m", "m.json", "-o", f"d.{ending}")
        corrected = ("correct", "s.parquet", "-m", "m.json", "--diagnoses", f"d.{ending}")
        ok(tmp_path, *corrected, "-o", f"c-{ending}.parquet")
    assert (tmp_path / "c-mcap.parquet").read_bytes() == (
        tmp_path / "c-parquet.parquet"
    ).read_bytes()


def test_logs_of_two_actions_make_one_table_of_the_action_chosen(tmp_path: Path) -> None:
    (tmp_path / "logs").mkdir()
    ok(tmp_path, "simulate", "--episodes", "10", "--seed", "1", "-o", "logs/h.parquet")
    objects = ("simulate", "--action", "grasp_object", "--episodes", "10", "--seed", "2")
    ok(tmp_path, *objects, "-o", "logs/o.parquet")
    message = bad_input(run(tmp_path, "extract", "logs", "-o", "e.parquet"))
    assert "grasp_handle, grasp_object" in message and "--action" in message
    assert not (tmp_path / "e.parquet").exists()
    done = ok(tmp_path, "extract", "logs", "-o", "e.parquet", "--action", "grasp_object", "--json")
    assert only_json_line(done)["left_out"] == {"grasp_handle": 10}
    assert "Left out 10 rows of other actions (grasp_handle)" in done.stderr
    table = pq.read_table(tmp_path / "e.parquet")
    assert set(table["action"].to_pylist()) == {"grasp_object"} and table.num_rows == 10


def test_diagnoses_without_a_row_report_in_every_format(tmp_path: Path) -> None:
    """A session without failures: its diagnoses are empty in every format, and each gives
    the page Parquet gives (the input's name aside)."""
    ok(tmp_path, "simulate", "--episodes", "40", "--seed", "17", "-o", "s.parquet")
    ok(tmp_path, "learn", "s.parquet", "-o", "m.json")
    table = pq.read_table(tmp_path / "s.parquet")
    pq.write_table(table.filter(table["success"]), tmp_path / "ok.parquet")
    pages = {}
    for ending in ("parquet", "mcap", "jsonl", "csv"):
        ok(tmp_path, "diagnose", "ok.parquet", "-m", "m.json", "-o", f"d.{ending}")
        ok(tmp_path, "report", f"d.{ending}", "-o", f"{ending}.html")
        pages[ending] = (tmp_path / f"{ending}.html").read_text().replace(f"d.{ending}", "D")
    assert "0 failures" in pages["parquet"]
    assert all(page == pages["parquet"] for page in pages.values())


@pytest.fixture(scope="module")
def two_actions(tmp_path_factory) -> Path:
    """A handle session and its model; an object session, its model, diagnoses (Parquet and
    MCAP) and corrections."""
    folder = tmp_path_factory.mktemp("two_actions")
    ok(folder, "simulate", "--episodes", "40", "--seed", "17", "-o", "h.parquet")
    ok(folder, "learn", "h.parquet", "-o", "hm.json")
    objects = ("--action", "grasp_object", "--episodes", "40", "--seed", "17")
    ok(folder, "simulate", *objects, "-o", "o.parquet")
    ok(folder, "learn", "o.parquet", "-o", "om.json")
    for ending in ("parquet", "mcap"):
        ok(folder, "diagnose", "o.parquet", "-m", "om.json", "-o", f"od.{ending}")
    ok(folder, "correct", "o.parquet", "-m", "om.json", "-o", "oc.parquet")
    return folder


@pytest.mark.parametrize("ending", ["parquet", "mcap"])
def test_diagnoses_of_another_action_are_refused(two_actions: Path, ending: str) -> None:
    diagnoses = f"od.{ending}"
    for command in (
        ("evaluate", diagnoses, "--truth", "h.parquet"),
        ("correct", "h.parquet", "-m", "hm.json", "--diagnoses", diagnoses, "-o", "x.parquet"),
    ):
        message = bad_input(run(two_actions, *command))
        assert message.startswith(f"execmodel: error: {diagnoses}: diagnoses of another action")
        assert "falsifying_yaw" in message, command
    assert not (two_actions / "x.parquet").exists()


def test_retrain_with_corrections_of_another_action_names_them(two_actions: Path) -> None:
    retrain = ("retrain", "h.parquet", "oc.parquet", "-m", "hm.json", "-o", "x.json")
    message = bad_input(run(two_actions, *retrain))
    assert message == (
        "execmodel: error: oc.parquet: synthetic experiences of grasp_object, not of "
        "grasp_handle (the model's action)"
    )


def test_a_policy_of_another_action_than_the_world_is_refused(two_actions: Path) -> None:
    handles = ("simulate", "--action", "grasp_handle", "--episodes", "10", "-o", "x.parquet")
    message = bad_input(run(two_actions, *handles, "--policy", "om.json"))
    assert "a model of grasp_object, not of the simulated grasp_handle world" in message
    # A model of an action without a simulated world: the same words as with no policy.
    table = pq.read_table(two_actions / "h.parquet")
    fridge = table.set_column(
        table.schema.get_field_index("action"),
        "action",
        pa.array(["grasp_fridge_handle"] * table.num_rows),
    )
    pq.write_table(fridge, two_actions / "f.parquet")
    ok(two_actions, "learn", "f.parquet", "-o", "fm.json")
    fridge_world = ("simulate", "--episodes", "10", "-o", "x.parquet")
    for policy in (("--policy", "fm.json"), ("--action", "grasp_fridge_handle")):
        message = bad_input(run(two_actions, *fridge_world, *policy))
        assert message.endswith("no simulated world for the grasp_fridge_handle action"), policy


def test_info_describes_every_result_the_commands_write(two_actions: Path) -> None:
    made = {"hd.jsonl": "diagnose", "hd.csv": "diagnose", "hc.jsonl": "correct"}
    made |= {"hc.csv": "correct", "hp.parquet": "predict", "hp.csv": "predict"}
    for output, command in made.items():
        ok(two_actions, command, "h.parquet", "-m", "hm.json", "-o", output)
    ok(two_actions, "simulate", "--episodes", "5", "-o", "s.mcap")
    objects = ("od.parquet", "od.mcap")  # another action's: told by their x_f columns
    described = only_json_line(ok(two_actions, "info", *made, *objects, "s.layout.json", "--json"))
    by_path = {d["path"]: d for d in described["files"]}
    failures = pq.read_table(two_actions / "h.parquet")["success"].to_pylist().count(False)
    for name in ("hd.jsonl", "hd.csv"):
        assert by_path[name]["kind"] == "diagnoses" and by_path[name]["failures"] == failures
    for name in ("hc.jsonl", "hc.csv"):
        assert by_path[name]["kind"] == "synthetic" and by_path[name]["synthetic"] == failures
    for name in ("hp.parquet", "hp.csv"):
        assert by_path[name]["kind"] == "predictions" and by_path[name]["rows"] == 40
    assert by_path["hp.csv"] == {**by_path["hp.parquet"], "path": "hp.csv", "format": "csv"}
    for name in objects:
        assert by_path[name]["kind"] == "diagnoses" and by_path[name]["failures"] > 0
    layout = by_path["s.layout.json"]
    assert layout["kind"] == "layout" and "/grasp_handle/goal_pose" in layout["topics"]


@pytest.mark.parametrize("ending", ["jsonl", "csv"])
def test_diagnoses_for_people_are_refused_as_inputs_saying_what_is_read(
    two_actions: Path, ending: str
) -> None:
    ok(two_actions, "diagnose", "h.parquet", "-m", "hm.json", "-o", f"people.{ending}")
    correct = ("correct", "h.parquet", "-m", "hm.json", "--diagnoses", f"people.{ending}")
    message = bad_input(run(two_actions, *correct, "-o", "x.parquet"))
    assert message == (
        f"execmodel: error: people.{ending}: diagnoses are read from Parquet or MCAP "
        f"(diagnose -o D.parquet or D.mcap), not from .{ending}"
    )


def test_a_page_of_diagnoses_and_corrections_of_two_actions_is_refused(two_actions: Path) -> None:
    ok(two_actions, "diagnose", "h.parquet", "-m", "hm.json", "-o", "hd.parquet")
    message = bad_input(run(two_actions, "report", "hd.parquet", "oc.parquet", "-o", "x.html"))
    assert message == (
        "execmodel: error: hd.parquet: diagnoses of another action than the corrections' "
        "grasp_object (x_f in falsifying_x, falsifying_y, falsifying_z)"
    )
    assert not (two_actions / "x.html").exists()
    ok(two_actions, "report", "od.parquet", "oc.parquet", "-o", "x.html")  # one action: a page


def test_sigma_anchors_are_shown_each_in_its_unit(tmp_path: Path) -> None:
    """A pull's anchors: three positions in mm, the distance in mm, the duration in s."""
    ok(tmp_path, "simulate", "--action", "pull", "--episodes", "60", "-o", "p.parquet")
    learned = ok(tmp_path, "learn", "p.parquet", "-o", "m.json").stderr
    anchors = learned.split("Σ anchor ", 1)[1].split(". Wrote", 1)[0]
    assert [word.split()[-1] for word in anchors.split(", ")] == ["mm"] * 4 + ["s"], anchors
