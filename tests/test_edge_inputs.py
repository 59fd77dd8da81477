"""Edge inputs found in review: each test pins a fixed behaviour of the command line.

- MCAP messages with wrong values (NaN, a missing field, a non-numeric coordinate, a negative
  box size) are bad input naming the file, the topic and the log time, not a crash.
- Recordings with the same file name in two daily folders get distinct episode ids.
- Rows of another action are left out (and said so), not learned from.
- Outputs that cannot be written, out-of-range options, a mode the model has no preconditions
  for and a model with an empty training set exit 2 with one line, not 1 (a negative seed is a
  usage error: exit 2, one line).
- ``learn`` refuses data without a success, or whose boxes are flat along an axis (Σ anchor 0).
- Zero corrections written as MCAP read back as zero corrections.
- A file named twice (in two spellings) is read once; diagnoses written into a log folder are
  not read back as logs.
- ``retrain`` does not add the model's own training failures a second time.

Every command is a real ``python -m execmodel.cli.app`` process (see ``cli_runner``); the
independent ones of a stage run together.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_runner import bad_input, job, only_json_line, run_all
from execmodel.formats.times import iso_time
from fixtures.recording_copies import mcap_start, shifted_mcap, start_stamp
from mcap.writer import Writer as McapWriter

SEED = "3"
EPISODES = 40
RUNS = "5"  # diagnosis runs where the diagnoses themselves do not matter

# ---------------------------------------------------------------------------------------------
# A JSON-encoded MCAP recording, written here with the mcap library
# ---------------------------------------------------------------------------------------------

DETECTIONS = "/handle_detector/detections"
GOAL = "/grasp_handle/goal_pose"
OUTCOME = "/grasp_handle/outcome"
FRAME = "base_link"
T0_NS = 1_767_700_000 * 10**9
PERIOD_NS = 10 * 10**9
DETECTION_LEAD_NS = 500_000_000
OUTCOME_DELAY_NS = 6_000_000_000

_NUMBER = {"type": "number"}
_VECTOR = {"type": "object", "properties": {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER}}
_POSE = {
    "type": "object",
    "properties": {
        "position": _VECTOR,
        "orientation": {
            "type": "object",
            "properties": {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER, "w": _NUMBER},
        },
    },
}
_HEADER = {"type": "object", "properties": {"frame_id": {"type": "string"}}}
SCHEMAS = {
    DETECTIONS: (
        "vision_msgs/msg/Detection3DArray",
        {
            "type": "object",
            "properties": {
                "header": _HEADER,
                "detections": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "properties": {
                            "bbox": {
                                "type": "object",
                                "properties": {"center": _POSE, "size": _VECTOR},
                            }
                        },
                    },
                },
            },
        },
    ),
    GOAL: (
        "geometry_msgs/msg/PoseStamped",
        {"type": "object", "properties": {"header": _HEADER, "pose": _POSE}},
    ),
    OUTCOME: (
        "std_msgs/msg/String",
        {"type": "object", "properties": {"data": {"type": "string"}}},
    ),
}

#: (handle centre, handle size, gripper position, outcome) of the recorded attempts.
ATTEMPTS = (
    ((0.712, 0.031, 0.548), (0.021, 0.135, 0.027), (0.7031, 0.0287, 0.5512), "success"),
    ((0.688, 0.112, 0.433), (0.018, 0.121, 0.031), (0.5902, 0.1093, 0.4355), "failure"),
    ((0.745, -0.058, 0.612), (0.022, 0.140, 0.025), (0.7360, -0.0571, 0.6650), "failure"),
)
BROKEN = 1  # the attempt whose message a defect changes


def _xyz(values: tuple[float, float, float]) -> dict:
    return dict(zip("xyz", values, strict=True))


def _pose(position: tuple[float, float, float]) -> dict:
    return {"position": _xyz(position), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def goal_time(index: int) -> int:
    return T0_NS + index * PERIOD_NS


def detection_time(index: int) -> int:
    return goal_time(index) - DETECTION_LEAD_NS


def _messages() -> list[tuple[str, int, dict]]:
    """(topic, log time, message) of every attempt, in log-time order."""
    messages = []
    for i, (centre, size, gripper, outcome) in enumerate(ATTEMPTS):
        header = {"frame_id": FRAME}
        detection = {"bbox": {"center": _pose(centre), "size": _xyz(size)}}
        messages += [
            (DETECTIONS, detection_time(i), {"header": header, "detections": [detection]}),
            (GOAL, goal_time(i), {"header": header, "pose": _pose(gripper)}),
            (OUTCOME, goal_time(i) + OUTCOME_DELAY_NS, {"data": outcome}),
        ]
    return messages


def _nan_goal(messages: list[tuple[str, int, dict]]) -> tuple[str, int]:
    message = _find(messages, GOAL, goal_time(BROKEN))
    message["pose"]["position"]["y"] = math.nan
    return GOAL, goal_time(BROKEN)


def _goal_without_pose(messages: list[tuple[str, int, dict]]) -> tuple[str, int]:
    del _find(messages, GOAL, goal_time(BROKEN))["pose"]
    return GOAL, goal_time(BROKEN)


def _string_coordinate(messages: list[tuple[str, int, dict]]) -> tuple[str, int]:
    _find(messages, GOAL, goal_time(BROKEN))["pose"]["position"]["z"] = "high"
    return GOAL, goal_time(BROKEN)


def _negative_size(messages: list[tuple[str, int, dict]]) -> tuple[str, int]:
    message = _find(messages, DETECTIONS, detection_time(BROKEN))
    message["detections"][0]["bbox"]["size"]["x"] = -0.018
    return DETECTIONS, detection_time(BROKEN)


def _find(messages: list[tuple[str, int, dict]], topic: str, time: int) -> dict:
    (found,) = [m for t, at, m in messages if (t, at) == (topic, time)]
    return found


#: Each defect changes one message and returns the (topic, log time) the error must name.
DEFECTS: dict[str, Callable[[list[tuple[str, int, dict]]], tuple[str, int]]] = {
    "nan-coordinate": _nan_goal,
    "goal-without-pose": _goal_without_pose,
    "string-coordinate": _string_coordinate,
    "negative-box-size": _negative_size,
}


def write_json_mcap(path: Path, messages: list[tuple[str, int, dict]]) -> None:
    """JSON messages (``json.dumps`` writes NaN as ``NaN``) with JSON Schemas."""
    with open(path, "wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile="", library="execmodel-tests")
        channels = {}
        for topic, (name, schema) in SCHEMAS.items():
            schema_id = writer.register_schema(name, "jsonschema", json.dumps(schema).encode())
            channels[topic] = writer.register_channel(topic, "json", schema_id)
        for sequence, (topic, time, message) in enumerate(messages):
            data = json.dumps(message).encode()
            writer.add_message(channels[topic], time, data, time, sequence)
        writer.finish()


# ---------------------------------------------------------------------------------------------
# Tables rewritten from a simulated session
# ---------------------------------------------------------------------------------------------


def _set(table: pa.Table, name: str, values: list) -> pa.Table:
    index = table.schema.get_field_index(name)
    field = table.schema.field(name)
    return table.set_column(index, field, pa.array(values, field.type))


def _constant(table: pa.Table, name: str, value: object) -> pa.Table:
    return _set(table, name, [value] * table.num_rows)


def _renamed(table: pa.Table, prefix: str) -> pa.Table:
    return _set(table, "episode_id", [prefix + i for i in table.column("episode_id").to_pylist()])


def _place_object(table: pa.Table) -> pa.Table:
    return _renamed(_constant(table, "action", "place_object"), "place-")


def _two_modes(table: pa.Table) -> pa.Table:
    return _set(table, "mode", ["ab"[i % 2] for i in range(table.num_rows)])


def _flat_along_y(table: pa.Table) -> pa.Table:
    return _set(table, "handle_max_y", table.column("handle_min_y").to_pylist())


def _empty_training_set(model: dict) -> None:
    model["success_model"]["train_params"] = []
    model["success_model"]["train_success"] = []


# ---------------------------------------------------------------------------------------------
# The runs: one folder, stages of concurrent commands
# ---------------------------------------------------------------------------------------------


@dataclass
class Runs:
    folder: Path
    results: dict[str, subprocess.CompletedProcess[str]]
    errors: dict[str, tuple[str, int]]  # MCAP defect -> (topic, log time) it changed
    outputs: dict[str, bytes]  # outputs of the first of two identical runs

    def path(self, name: str) -> Path:
        return self.folder / name

    def summary(self, name: str) -> dict:
        return only_json_line(self.results[name])

    def error(self, name: str) -> str:
        return bad_input(self.results[name])

    def table(self, name: str) -> pa.Table:
        return pq.read_table(self.path(name))

    def model(self, name: str) -> dict:
        return json.loads(self.path(name).read_text())


def _check(results: dict[str, subprocess.CompletedProcess[str]], *names: str) -> None:
    for name in names:
        assert results[name].returncode == 0, (name, results[name].stderr)


ROOT = os.geteuid() == 0  # root writes into read-only folders: that case cannot be made here
TOO_LONG = "g" * 300 + ".parquet"  # longer than a file name may be (255 bytes)
#: Folders holding a log and, after the first diagnose, that run's diagnoses: by output format.
DIAGNOSED_FOLDERS = {"parquet": "diagnosed_parquet", "mcap": "diagnosed_mcap"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Runs:
    folder = tmp_path_factory.mktemp("edge")
    for sub in ("logs/day1", "logs/day2", "sub", "read_only", *DIAGNOSED_FOLDERS.values()):
        (folder / sub).mkdir(parents=True)

    # MCAP recordings: one intact, one per defect.
    write_json_mcap(folder / "intact.mcap", _messages())
    errors = {}
    for name, defect in DEFECTS.items():
        messages = _messages()
        errors[name] = defect(messages)
        write_json_mcap(folder / f"{name}.mcap", messages)

    results = run_all(
        folder,
        {
            "simulate": job(
                "simulate", "-o", "s.parquet", "--episodes", str(EPISODES), "--seed", SEED, "--json"
            ),
            "day1": job(
                "simulate", "-o", "logs/day1/grasps.mcap", "--episodes", "5", "--seed", "1"
            ),
            "day2": job(
                "simulate", "-o", "day2_as_simulated.mcap", "--episodes", "5", "--seed", "2"
            ),
        },
    )
    _check(results, "simulate", "day1", "day2")
    # Day 2 recorded a day later (simulate starts every recording at one time).
    shifted_mcap(
        folder / "day2_as_simulated.mcap", folder / "logs/day2/grasps.mcap", 86_400 * 10**9
    )

    simulated = pq.read_table(folder / "s.parquet")
    rewritten = {
        "place.parquet": _place_object(simulated),
        "modes.parquet": _two_modes(simulated),
        "mode_c.parquet": _constant(simulated, "mode", "c"),
        "all_failed.parquet": _constant(simulated, "success", False),
        "flat_y.parquet": _flat_along_y(simulated),
        "successes.parquet": simulated.filter(simulated.column("success")),
    }
    for name, table in rewritten.items():
        pq.write_table(table, folder / name)
    for sub in DIAGNOSED_FOLDERS.values():
        pq.write_table(simulated, folder / sub / "s.parquet")
    (folder / "file.parquet").write_bytes(b"a file, not a folder")
    (folder / "read_only").chmod(0o500)

    learn = ("learn", "--json")
    stage = {
        "learn": job(*learn, "s.parquet", "-o", "m.json"),
        "learn_modes": job(*learn, "modes.parquet", "-o", "modes.json"),
        "learn_place": job(*learn, "place.parquet", "-o", "place.json"),
        "learn_mixed": job(
            *learn, "s.parquet", "place.parquet", "--action", "grasp_handle", "-o", "mixed.json"
        ),
        "learn_mixed_unchosen": job(*learn, "s.parquet", "place.parquet", "-o", "unchosen.json"),
        "learn_all_failed": job(*learn, "all_failed.parquet", "-o", "all_failed.json"),
        "learn_flat_y": job(*learn, "flat_y.parquet", "-o", "flat_y.json"),
        "learn_twice": job(*learn, "s.parquet", "./sub/../s.parquet", "-o", "twice.json"),
        "extract_intact": job("extract", "intact.mcap", "-o", "intact.parquet", "--json"),
        "extract_days": job("extract", "logs", "-o", "days.parquet", "--json"),
        "output_parent_is_file": job("simulate", "-o", "file.parquet/out.parquet", "--json"),
        "output_name_too_long": job("simulate", "-o", TOO_LONG, "--json"),
    }
    if not ROOT:
        stage["output_read_only"] = job("simulate", "-o", "read_only/out.parquet", "--json")
    for name in DEFECTS:
        stage[f"extract_{name}"] = job("extract", f"{name}.mcap", "-o", f"{name}.parquet")
    results |= run_all(folder, stage)
    _check(results, "learn", "learn_modes")

    model = json.loads((folder / "m.json").read_text())
    _empty_training_set(model)
    (folder / "empty_train.json").write_text(json.dumps(model))

    diagnose = ("diagnose", "s.parquet", "-m", "m.json", "--json")
    mixed = ("diagnose", "s.parquet", "place.parquet", "--json")
    stage = {
        "runs_too_many": job(*diagnose, "-o", "d1.parquet", "--runs", "1000000"),
        "expansions_too_many": job(*diagnose, "-o", "d2.parquet", "--max-expansions", "100000000"),
        "expansion_too_large": job(*diagnose, "-o", "d3.parquet", "--expansion", "1e308"),
        "seed_negative": job(*diagnose, "-o", "d4.parquet", "--seed", "-1"),
        "unknown_mode": job(
            "diagnose", "mode_c.parquet", "-m", "modes.json", "-o", "d5.parquet", "--json"
        ),
        "empty_training_set": job(
            "diagnose", "s.parquet", "-m", "empty_train.json", "-o", "d6.parquet", "--json"
        ),
        "diagnose_mixed": job(*mixed, "-m", "m.json", "-o", "mixed_d.parquet", "--runs", RUNS),
        "correct_none": job(
            "correct", "successes.parquet", "-m", "m.json", "-o", "c_none.mcap", "--json"
        ),
        "correct": job("correct", "s.parquet", "-m", "m.json", "-o", "c.parquet", "--json"),
    }
    into_folder = ("diagnose", "-m", "m.json", "--runs", RUNS, "--json")
    for suffix, sub in DIAGNOSED_FOLDERS.items():
        stage[f"{sub}_first"] = job(*into_folder, f"{sub}/", "-o", f"{sub}/d.{suffix}")
    results |= run_all(folder, stage)
    _check(results, "correct_none", "correct", *(f"{s}_first" for s in DIAGNOSED_FOLDERS.values()))
    first = {sub: (folder / sub / f"d.{x}").read_bytes() for x, sub in DIAGNOSED_FOLDERS.items()}

    retrain = ("retrain", "-m", "m.json", "--json")
    stage = {
        "retrain_none": job(*retrain, "successes.parquet", "c_none.mcap", "-o", "r_none.json"),
        "retrain": job(*retrain, "s.parquet", "c.parquet", "-o", "r.json"),
    }
    for suffix, sub in DIAGNOSED_FOLDERS.items():
        # The same output again: --force, since an existing output is otherwise kept.
        stage[f"{sub}_again"] = job(*into_folder, f"{sub}/", "-o", f"{sub}/d.{suffix}", "--force")
    results |= run_all(folder, stage)
    return Runs(folder, results, errors, first)


# ---------------------------------------------------------------------------------------------
# 1. MCAP messages with wrong values
# ---------------------------------------------------------------------------------------------


def test_intact_recording_extracts(runs: Runs) -> None:
    """The recording the defects start from is read as written (so the writer is right)."""
    summary = runs.summary("extract_intact")
    assert (summary["experiences"], summary["failures"]) == (len(ATTEMPTS), 2)
    rows = runs.table("intact.parquet").to_pylist()
    for row, (centre, size, gripper, outcome) in zip(rows, ATTEMPTS, strict=True):
        assert row["success"] == (outcome == "success")
        got = tuple(row[f"gripper_{axis}"] for axis in "xyz")
        assert got == pytest.approx(gripper)
        for k, axis in enumerate("xyz"):
            assert row[f"handle_min_{axis}"] == pytest.approx(centre[k] - size[k] / 2)
            assert row[f"handle_max_{axis}"] == pytest.approx(centre[k] + size[k] / 2)


@pytest.mark.parametrize("defect", list(DEFECTS))
def test_wrong_value_in_mcap_names_file_topic_and_log_time(runs: Runs, defect: str) -> None:
    line = runs.error(f"extract_{defect}")
    topic, log_time = runs.errors[defect]
    assert line.startswith("execmodel: error: "), line
    # The time as ISO 8601, as `info` and the tables show it (not raw nanoseconds).
    for part in (f"{defect}.mcap", topic, f"at {iso_time(log_time)}"):
        assert part in line, (part, line)
    assert not runs.path(f"{defect}.parquet").exists()


# ---------------------------------------------------------------------------------------------
# 2. The same file name in two folders
# ---------------------------------------------------------------------------------------------


def test_same_named_recordings_get_distinct_episode_ids(runs: Runs) -> None:
    summary = runs.summary("extract_days")
    assert summary["experiences"] == 10
    ids = runs.table("days.parquet").column("episode_id").to_pylist()
    assert len(set(ids)) == 10
    # The same name in two folders: told apart by their starts (as ``mcap info`` shows them),
    # not their folders, so ids depend neither on how the inputs were named nor on what else
    # is read.
    for day in ("day1", "day2"):
        start = start_stamp(mcap_start(runs.path(f"logs/{day}/grasps.mcap")))
        assert sum(i.startswith(f"grasps-{start}-") for i in ids) == 5, ids


# ---------------------------------------------------------------------------------------------
# 3. Rows of another action
# ---------------------------------------------------------------------------------------------


def test_learn_on_other_action_only_has_nothing_to_learn(runs: Runs) -> None:
    result = runs.results["learn_place"]
    assert result.returncode == 2, result.stderr
    line = bad_input(result)  # one line: the action's name and what the logs hold instead
    assert line.startswith("execmodel: error: place.parquet: "), result.stderr
    # The logs' own action has no relation library: the line names it and the known ones.
    assert "place_object" in line and "grasp_handle" in line, line
    assert not runs.path("place.json").exists()


def test_learn_on_several_actions_asks_which(runs: Runs) -> None:
    line = runs.error("learn_mixed_unchosen")
    assert "grasp_handle, place_object" in line and "--action" in line, line


def test_learn_and_diagnose_leave_other_actions_out(runs: Runs) -> None:
    learned = runs.results["learn_mixed"]
    assert runs.summary("learn_mixed")["experiences"] == EPISODES
    assert "place_object" in learned.stderr
    assert f"left out {EPISODES} rows" in learned.stderr.lower(), learned.stderr
    train = runs.model("mixed.json")["success_model"]["train_success"]
    assert len(train) == EPISODES
    diagnosed = runs.summary("diagnose_mixed")
    assert diagnosed["failures"] == runs.summary("simulate")["failures"]
    assert "place_object" in runs.results["diagnose_mixed"].stderr


# ---------------------------------------------------------------------------------------------
# 4. Exit 2, one line: outputs that cannot be written, out-of-range options, modes, models
# ---------------------------------------------------------------------------------------------


def test_output_whose_folder_is_a_file(runs: Runs) -> None:
    line = runs.error("output_parent_is_file")
    assert "file.parquet" in line, line
    assert runs.path("file.parquet").read_bytes() == b"a file, not a folder"


def test_output_the_file_system_refuses(runs: Runs) -> None:
    """The OS refuses the name (ENAMETOOLONG): bad input, not an internal error."""
    line = runs.error("output_name_too_long")
    assert TOO_LONG in line and "internal error" not in line, line


@pytest.mark.skipif(ROOT, reason="root writes into a 0o500 folder")
def test_output_into_read_only_folder(runs: Runs) -> None:
    line = runs.error("output_read_only")
    assert "read_only" in line, line
    assert not runs.path("read_only/out.parquet").exists()


@pytest.mark.parametrize(
    "name, option",
    [
        ("runs_too_many", "--runs"),
        ("expansions_too_many", "--max-expansions"),
        ("expansion_too_large", "--expansion"),
    ],
)
def test_oversized_search_is_refused(runs: Runs, name: str, option: str) -> None:
    line = runs.error(name)
    assert option in line, line


def test_negative_seed_is_a_usage_error(runs: Runs) -> None:
    result = runs.results["seed_negative"]
    line = bad_input(result)  # one line, not typer's box
    assert "--seed" in line and "internal error" not in line
    assert not runs.path("d4.parquet").exists()


def test_mode_the_model_does_not_know(runs: Runs) -> None:
    assert set(runs.model("modes.json")["preconditions"]) == {"a", "b"}
    line = runs.error("unknown_mode")
    assert "mode 'c'" in line, line
    assert not runs.path("d5.parquet").exists()


def test_model_with_empty_training_set(runs: Runs) -> None:
    line = runs.error("empty_training_set")
    assert "empty_train.json" in line and "train_" in line, line


# ---------------------------------------------------------------------------------------------
# 5. Data learn cannot learn from
# ---------------------------------------------------------------------------------------------


def test_learn_without_a_success(runs: Runs) -> None:
    line = runs.error("learn_all_failed")
    assert "all_failed.parquet" in line and "no successful experience" in line, line
    assert not runs.path("all_failed.json").exists()


def test_learn_on_boxes_flat_along_y(runs: Runs) -> None:
    line = runs.error("learn_flat_y")
    assert "flat_y.parquet" in line and "Σ anchor" in line and "along y" in line, line
    assert not runs.path("flat_y.json").exists()


# ---------------------------------------------------------------------------------------------
# 6. No failures, no corrections
# ---------------------------------------------------------------------------------------------


def test_zero_corrections_as_mcap_read_back(runs: Runs) -> None:
    summary = runs.summary("correct_none")
    assert (summary["failures"], summary["corrected"]) == (0, 0)
    assert runs.path("c_none.mcap").is_file()
    line = runs.error("retrain_none")
    assert "no synthetic experiences" in line, line
    assert not runs.path("r_none.json").exists()


# ---------------------------------------------------------------------------------------------
# 7, 8. Inputs read once; diagnoses inside a log folder are not logs
# ---------------------------------------------------------------------------------------------


def test_one_file_named_twice_is_read_once(runs: Runs) -> None:
    assert runs.summary("learn_twice")["experiences"] == EPISODES
    assert len(runs.model("twice.json")["success_model"]["train_success"]) == EPISODES


@pytest.mark.parametrize("suffix", list(DIAGNOSED_FOLDERS))
def test_diagnoses_written_into_the_log_folder_are_passed_over(runs: Runs, suffix: str) -> None:
    sub = DIAGNOSED_FOLDERS[suffix]
    first, again = runs.summary(f"{sub}_first"), runs.summary(f"{sub}_again")
    failures = runs.summary("simulate")["failures"]
    assert first["failures"] == again["failures"] == failures
    assert first["diagnosed"] == again["diagnosed"]
    # The same log, model and seed: the second run rewrote the first one's bytes.
    assert runs.path(f"{sub}/d.{suffix}").read_bytes() == runs.outputs[sub]


# ---------------------------------------------------------------------------------------------
# 9. retrain on the model's own training logs
# ---------------------------------------------------------------------------------------------


def test_retrain_does_not_add_known_failures_twice(runs: Runs) -> None:
    old = runs.model("m.json")["success_model"]["train_success"]
    synthetic = runs.table("c.parquet").num_rows
    assert synthetic > 0
    summary = runs.summary("retrain")
    assert summary["synthetic"] == synthetic
    assert summary["training_experiences"] == len(old) + synthetic
    new = runs.model("r.json")["success_model"]["train_success"]
    assert len(new) == len(old) + synthetic
    assert new.count(0.0) == old.count(0.0)
    assert new.count(1.0) == old.count(1.0) + synthetic


# ---------------------------------------------------------------------------------------------
# Every run
# ---------------------------------------------------------------------------------------------


def test_no_run_was_an_internal_error_or_left_a_temporary_file(runs: Runs) -> None:
    for name, result in runs.results.items():
        assert result.returncode in (0, 2), (name, result.stderr)
        assert "Traceback" not in result.stderr, name
    assert not [p for p in runs.folder.rglob(".*") if p.is_file()], "temporary file left behind"
