"""The simulator, the sample logs it writes, proposals from a model, and evaluation.

Every command runs as a real ``python -m execmodel.cli.app`` subprocess. The simulated MCAP
recordings are decoded with an independent reader (``rosbags``, from the schemas embedded in the
file) and checked against the Parquet table written by the same run; the ``mcap`` library checks
the profile and encodings. Commands of one stage run concurrently to save import time.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_runner import bad_input, job, only_json_line, run_all
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.formats.model_file import read_model
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

DETECTIONS = "/handle_detector/detections"
GOAL = "/grasp_handle/goal_pose"
OUTCOME = "/grasp_handle/outcome"
ANNOTATION = "/annotations/failure_relations"
#: The hsr-handle-grasp profile (README, "Recordings from a real robot"): topic -> message type.
TOPIC_TYPES = {
    DETECTIONS: "vision_msgs/msg/Detection3DArray",
    GOAL: "geometry_msgs/msg/PoseStamped",
    OUTCOME: "std_msgs/msg/String",
    ANNOTATION: "std_msgs/msg/String",
}
FRAME = "base_link"
BOX_COLUMNS = [f"handle_{end}_{axis}" for end in ("min", "max") for axis in "xyz"]
GRIPPER_COLUMNS = [f"gripper_{axis}" for axis in "xyz"]

#: The ground-truth causes (Table I): cause -> relations; a cause is known by its first relation.
CAUSE_RELATIONS = {
    "too_far": ("far_in_front_of_x",),
    "collision": ("in_front_of_x", "centered_along_x"),
    "too_left": ("behind_y",),
    "too_right": ("in_front_of_y",),
    "too_high": ("above", "centered_along_z"),
    "too_low": ("below", "centered_along_z"),
}
#: The paper's hand-set preconditions for the drawer handle.
PAPER_PRECONDITIONS = (
    "in_front_of_x=1,far_in_front_of_x=0,behind_x=0,in_front_of_y=0,behind_y=0,"
    "above=0,below=0,centered_along_x=0,centered_along_z=1"
)
HANDLES_SEED, POLICY_SEED, CLOSED_LOOP_EPISODES = "23", "24", "300"


# ---------------------------------------------------------------------------------------------
# All the runs of this module, in four concurrent stages
# ---------------------------------------------------------------------------------------------


@dataclass
class Runs:
    folder: Path
    results: dict[str, subprocess.CompletedProcess[str]]

    def path(self, name: str) -> Path:
        return self.folder / name

    def table(self, name: str) -> pa.Table:
        return pq.read_table(self.path(name))

    def ok(self, name: str) -> subprocess.CompletedProcess[str]:
        result = self.results[name]
        assert result.returncode == 0, result.stderr
        return result


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Runs:
    folder = tmp_path_factory.mktemp("simulation")
    for sub in ("one", "two", "other"):
        (folder / sub).mkdir()
    both = ("--episodes", "60", "--json")
    results = run_all(
        folder,
        {
            "sim_one": job(
                "simulate", "-o", "one/a.parquet", "-o", "one/a.mcap", "--seed", "5", *both
            ),
            "sim_two": job(
                "simulate", "-o", "two/a.parquet", "-o", "two/a.mcap", "--seed", "5", *both
            ),
            "sim_other": job(
                "simulate", "-o", "other/a.parquet", "-o", "other/a.mcap", "--seed", "6", *both
            ),
            "sim_200": job(
                "simulate",
                "-o",
                "big.parquet",
                "-o",
                "big.mcap",
                "--episodes",
                "200",
                "--seed",
                "7",
            ),
            "hs_1": job(
                "simulate",
                "-o",
                "hs1.parquet",
                "--episodes",
                "80",
                "--seed",
                "1",
                "--handles-seed",
                "42",
            ),
            "hs_2": job(
                "simulate",
                "-o",
                "hs2.parquet",
                "--episodes",
                "80",
                "--seed",
                "2",
                "--handles-seed",
                "42",
            ),
            "train": job("simulate", "-o", "train.parquet", "--episodes", "300", "--seed", "11"),
            "random": job(
                "simulate",
                "-o",
                "random.parquet",
                "--episodes",
                CLOSED_LOOP_EPISODES,
                "--handles-seed",
                HANDLES_SEED,
                "--seed",
                POLICY_SEED,
                "--json",
            ),
            "session": job(
                "simulate", "-o", "session.parquet", "--episodes", "150", "--seed", "8", "--json"
            ),
        },
    )
    if all(r.returncode == 0 for r in results.values()):
        # Inputs for the later stages, written here with pyarrow.
        big = pq.read_table(folder / "big.parquet")
        handles = big.select(["episode_id", *BOX_COLUMNS])
        handles = handles.append_column("note", pa.array(["kept"] * handles.num_rows))
        pq.write_table(handles, folder / "handles.parquet")
        pq.write_table(handles.drop_columns(["handle_max_z"]), folder / "no_max_z.parquet")
        session = pq.read_table(folder / "session.parquet")
        pq.write_table(session.drop_columns(["failure_relations"]), folder / "unannotated.parquet")
        (folder / "garbage.parquet").write_text("episode_id,relations\nsim-00000,above\n")
    results |= run_all(
        folder,
        {
            "learn": job("learn", "train.parquet", "-o", "model.json"),
            "learn_given": job(
                "learn",
                "session.parquet",
                "-o",
                "given.json",
                "--preconditions",
                PAPER_PRECONDITIONS,
            ),
        },
    )
    results |= run_all(
        folder,
        {
            "sample": job(
                "sample",
                "-m",
                "model.json",
                "--handles",
                "handles.parquet",
                "-o",
                "proposals.parquet",
                "--json",
            ),
            "sample_no_max_z": job(
                "sample",
                "-m",
                "model.json",
                "--handles",
                "no_max_z.parquet",
                "-o",
                "bad_proposals.parquet",
            ),
            "policy": job(
                "simulate",
                "-o",
                "policy.parquet",
                "--policy",
                "model.json",
                "--episodes",
                CLOSED_LOOP_EPISODES,
                "--handles-seed",
                HANDLES_SEED,
                "--seed",
                POLICY_SEED,
                "--json",
            ),
            "diagnose": job(
                "diagnose",
                "session.parquet",
                "-m",
                "given.json",
                "-o",
                "diagnoses.parquet",
                "--runs",
                "10",
                "--seed",
                "3",
            ),
        },
    )
    results |= run_all(
        folder,
        {
            "evaluate": job(
                "evaluate", "diagnoses.parquet", "--truth", "session.parquet", "--json"
            ),
            "evaluate_unannotated": job(
                "evaluate", "diagnoses.parquet", "--truth", "unannotated.parquet", "--json"
            ),
            "evaluate_not_diagnoses": job(
                "evaluate", "session.parquet", "--truth", "session.parquet", "--json"
            ),
            "evaluate_garbage": job(
                "evaluate", "garbage.parquet", "--truth", "session.parquet", "--json"
            ),
        },
    )
    return Runs(folder, results)


# ---------------------------------------------------------------------------------------------
# 1. Determinism
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".parquet", ".mcap"])
def test_same_seed_same_bytes_other_seed_other_bytes(runs: Runs, suffix: str) -> None:
    for name in ("sim_one", "sim_two", "sim_other"):
        runs.ok(name)
    one = runs.path("one/a" + suffix).read_bytes()
    two = runs.path("two/a" + suffix).read_bytes()
    other = runs.path("other/a" + suffix).read_bytes()
    assert len(one) > 1000
    assert one == two
    assert one != other


def test_simulate_summary_matches_the_table(runs: Runs) -> None:
    summary = only_json_line(runs.results["sim_one"])
    table = runs.table("one/a.parquet")
    success = table.column("success").to_pylist()
    assert summary["episodes"] == table.num_rows == 60
    assert summary["failures"] == success.count(False) > 0
    assert summary["successes"] == success.count(True)
    assert summary["no_proposal"] == 0
    assert summary["outputs"] == ["one/a.parquet", "one/a.mcap"]


# ---------------------------------------------------------------------------------------------
# 2. The MCAP recording, read by independent readers, holds the Parquet table's values
# ---------------------------------------------------------------------------------------------


@dataclass
class Attempt:
    """One goal pose, the last detection before it, what follows it until the next goal."""

    goal_time: int
    goal: object
    detection_time: int | None
    detection: object
    outcomes: list[tuple[int, str]] = field(default_factory=list)
    annotations: list[tuple[int, str]] = field(default_factory=list)


def decode(path: Path) -> list[tuple[str, str, int, object]]:
    """(topic, message type, log time, message), in log-time order, decoded by rosbags."""
    out = []
    with AnyReader([path]) as reader:
        for connection, log_time, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            out.append((connection.topic, connection.msgtype, log_time, message))
    out.sort(key=lambda item: item[2])  # stable: ties keep the file's order
    return out


def attempts_of(messages: list[tuple[str, str, int, object]]) -> list[Attempt]:
    """The pairing rule of the README, applied by the test itself."""
    attempts: list[Attempt] = []
    last_detection: tuple[int | None, object] = (None, None)
    for topic, _, log_time, message in messages:
        if topic == DETECTIONS:
            last_detection = (log_time, message)
        elif topic == GOAL:
            attempts.append(Attempt(log_time, message, *last_detection))
        elif topic == OUTCOME:
            assert attempts, "an outcome before any goal"
            attempts[-1].outcomes.append((log_time, message.data))
        elif topic == ANNOTATION:
            assert attempts, "an annotation before any goal"
            attempts[-1].annotations.append((log_time, message.data))
        else:
            pytest.fail(f"unexpected topic {topic}")
    return attempts


def centre_of(detection) -> np.ndarray:
    p = detection.bbox.center.position
    return np.array([p.x, p.y, p.z])


def box_of(detection) -> list[float]:
    centre = centre_of(detection)
    s = detection.bbox.size
    half = np.array([s.x, s.y, s.z]) / 2
    return [*(centre - half), *(centre + half)]


@pytest.mark.parametrize("stem, run", [("one/a", "sim_one"), ("big", "sim_200")])
def test_mcap_decodes_to_the_parquet_values(runs: Runs, stem: str, run: str) -> None:
    runs.ok(run)
    rows = runs.table(stem + ".parquet").to_pylist()
    messages = decode(runs.path(stem + ".mcap"))
    assert {topic for topic, *_ in messages} == set(TOPIC_TYPES)
    for topic, msgtype, _, _ in messages:
        assert msgtype == TOPIC_TYPES[topic]
    assert sum(topic == DETECTIONS for topic, *_ in messages) == len(rows)
    attempts = attempts_of(messages)
    assert len(attempts) == len(rows)
    rows.sort(key=lambda row: row["stamp"])
    for i, (row, attempt) in enumerate(zip(rows, attempts, strict=True)):
        stamp = int(pa.scalar(row["stamp"], pa.timestamp("ns", tz="UTC")).value)
        where = row["episode_id"]
        # The goal is logged at the attempt's stamp; the detection shortly before it, and its
        # first detection is the parquet box.
        assert attempt.goal_time == stamp, where
        detections = attempt.detection.detections
        assert len(detections) >= 1, where
        box = [row[c] for c in BOX_COLUMNS]
        assert box_of(detections[0]) == pytest.approx(box, abs=1e-12), where
        # Goal: after the detection, at the gripper position.
        assert attempt.goal_time > attempt.detection_time, where
        p = attempt.goal.pose.position
        assert [p.x, p.y, p.z] == pytest.approx([row[c] for c in GRIPPER_COLUMNS], abs=1e-12)
        # Outcome: exactly one, after the goal, before the next goal.
        assert len(attempt.outcomes) == 1, where
        outcome_time, outcome = attempt.outcomes[0]
        assert outcome == ("success" if row["success"] else "failure"), where
        assert outcome_time > attempt.goal_time, where
        if i + 1 < len(attempts):
            assert outcome_time < attempts[i + 1].goal_time, where
        # Annotation: failures carry their relations as a JSON list; successes carry none.
        if row["success"]:
            assert row["failure_relations"] is None
            assert attempt.annotations == [], where
        else:
            assert len(attempt.annotations) == 1, where
            assert json.loads(attempt.annotations[0][1]) == row["failure_relations"], where
        # Frames.
        frames = [attempt.detection.header.frame_id, attempt.goal.header.frame_id]
        frames += [d.header.frame_id for d in detections]
        assert set(frames) == {FRAME}, where


def test_mcap_is_a_ros2_cdr_recording(runs: Runs) -> None:
    runs.ok("sim_one")
    with open(runs.path("one/a.mcap"), "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        schemas = summary.schemas
        assert {s.name for s in schemas.values()} == set(TOPIC_TYPES.values())
        assert {s.encoding for s in schemas.values()} == {"ros2msg"}
        topics = {}
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr", channel.topic
            topics[channel.topic] = schemas[channel.schema_id].name
        assert topics == TOPIC_TYPES
        counts = {}
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    table = runs.table("one/a.parquet")
    failures = table.column("success").to_pylist().count(False)
    assert counts == {DETECTIONS: 60, GOAL: 60, OUTCOME: 60, ANNOTATION: failures}


def test_other_handles_in_view_come_after_the_nearest(runs: Runs) -> None:
    runs.ok("sim_200")
    crowded = 0
    for topic, _, _, message in decode(runs.path("big.mcap")):
        if topic != DETECTIONS or len(message.detections) < 2:
            continue
        crowded += 1
        norms = [float(np.linalg.norm(centre_of(d))) for d in message.detections]
        assert norms[0] < min(norms[1:]), norms
    assert crowded > 0, "a 200-attempt session shows some second handle in view"


# ---------------------------------------------------------------------------------------------
# 3. --handles-seed
# ---------------------------------------------------------------------------------------------


def test_handles_seed_fixes_the_handles_alone(runs: Runs) -> None:
    runs.ok("hs_1")
    runs.ok("hs_2")
    one, two = runs.table("hs1.parquet"), runs.table("hs2.parquet")
    assert one.num_rows == two.num_rows == 80
    for column in BOX_COLUMNS:
        assert one.column(column).to_pylist() == two.column(column).to_pylist(), column
    grip_one = np.column_stack([one.column(c).to_numpy() for c in GRIPPER_COLUMNS])
    grip_two = np.column_stack([two.column(c).to_numpy() for c in GRIPPER_COLUMNS])
    assert (grip_one != grip_two).any(axis=1).mean() > 0.9
    assert one.column("success").to_pylist() != two.column("success").to_pylist()


# ---------------------------------------------------------------------------------------------
# 4. The closed loop: random attempts -> learn -> sample / simulate --policy
# ---------------------------------------------------------------------------------------------


def violations(model_path: Path, table: pa.Table) -> tuple[np.ndarray, np.ndarray]:
    """(required mask, rows x relations that break R_q) of the table's grasps under the model."""
    model = read_model(model_path).model
    boxes = np.column_stack([table.column(c).to_numpy() for c in BOX_COLUMNS])
    gripper = np.column_stack([table.column(c).to_numpy() for c in GRIPPER_COLUMNS])
    centre = (boxes[:, :3] + boxes[:, 3:]) / 2
    half = (boxes[:, 3:] - boxes[:, :3]) / 2
    values = HANDLE_GRASP.evaluate(gripper - centre, half, model.thresholds)
    modes = [m or "" for m in table.column("mode").to_pylist()]
    required, expected = model.precondition_masks(modes)
    return required, required & (values != expected)


def test_sample_proposes_grasps_that_satisfy_the_preconditions(runs: Runs) -> None:
    summary = only_json_line(runs.results["sample"])
    handles = runs.table("handles.parquet")
    proposals = runs.table("proposals.parquet")
    assert summary["handles"] == handles.num_rows == 200
    assert summary["proposals"] == proposals.num_rows
    assert proposals.num_rows >= 0.9 * handles.num_rows
    # Proposals keep the handle rows' ids (in order) and boxes; the outcome is unknown.
    handle_rows = {row["episode_id"]: row for row in handles.to_pylist()}
    ids = proposals.column("episode_id").to_pylist()
    order = list(handle_rows)
    assert [i for i in order if i in set(ids)] == ids
    for row in proposals.to_pylist():
        assert all(row[c] == handle_rows[row["episode_id"]][c] for c in BOX_COLUMNS), row
        assert row["success"] is None
        assert row["synthetic"] is False
    required, broken = violations(runs.path("model.json"), proposals)
    assert required.any(axis=1).all(), "the learned model has preconditions"
    assert not broken.any(), np.argwhere(broken)[:5]


def test_model_policy_beats_random_at_least_twice(runs: Runs) -> None:
    random_summary = only_json_line(runs.results["random"])
    policy_summary = only_json_line(runs.results["policy"])
    episodes = int(CLOSED_LOOP_EPISODES)
    assert random_summary["episodes"] == episodes
    random_table, policy_table = runs.table("random.parquet"), runs.table("policy.parquet")
    random_rate = random_table.column("success").to_pylist().count(True) / episodes
    policy_rate = policy_table.column("success").to_pylist().count(True) / episodes
    assert policy_summary["successes"] == policy_rate * episodes
    assert random_rate > 0
    assert policy_rate >= 2 * random_rate, (policy_rate, random_rate)

    # Same handles seed: the policy saw the same handles as the random run.
    # Ids are "<output stem>-<attempt>": match the two runs' attempts by number.
    def number(episode_id: str) -> str:
        return episode_id.rsplit("-", 1)[1]

    random_boxes = {
        number(r["episode_id"]): [r[c] for c in BOX_COLUMNS] for r in random_table.to_pylist()
    }
    for row in policy_table.to_pylist():
        assert [row[c] for c in BOX_COLUMNS] == random_boxes[number(row["episode_id"])]
    # And it commanded grasps inside the model's preconditions.
    _, broken = violations(runs.path("model.json"), policy_table)
    assert not broken.any()


def test_sample_names_a_missing_handle_column(runs: Runs) -> None:
    runs.ok("learn")
    line = bad_input(runs.results["sample_no_max_z"])
    assert "handle_max_z" in line
    assert not runs.path("bad_proposals.parquet").exists()


# ---------------------------------------------------------------------------------------------
# 5. evaluate: the paper's accounting, recomputed here from the two tables
# ---------------------------------------------------------------------------------------------


def test_evaluate_counts_match_the_tables(runs: Runs) -> None:
    runs.ok("learn_given")
    runs.ok("diagnose")
    summary = only_json_line(runs.results["evaluate"])
    truth = runs.table("session.parquet").to_pylist()
    found = {
        row["episode_id"]: set(row["relations"])
        for row in runs.table("diagnoses.parquet").to_pylist()
    }
    annotated = [r for r in truth if r["success"] is False and r["failure_relations"] is not None]
    assert len(annotated) == sum(r["success"] is False for r in truth) > 50
    ground = correct = false_positive = 0
    fp_by_relation: dict[str, int] = {}
    categories = {
        cause: {"failures": 0, "ground_truth": 0, "correct": 0} for cause in CAUSE_RELATIONS
    }
    for row in annotated:
        expected = set(row["failure_relations"])
        diagnosed = found[row["episode_id"]]
        ground += len(expected)
        correct += len(expected & diagnosed)
        false_positive += len(diagnosed - expected)
        for name in diagnosed - expected:
            fp_by_relation[name] = fp_by_relation.get(name, 0) + 1
        for cause, relations in CAUSE_RELATIONS.items():
            if relations[0] in expected:
                counts = categories[cause]
                counts["failures"] += 1
                counts["ground_truth"] += len(relations)
                counts["correct"] += len(set(relations) & diagnosed)
    assert summary["failures"] == len(annotated)
    assert summary["missing_diagnoses"] == 0
    assert (summary["ground_truth"], summary["correct"], summary["false_positives"]) == (
        ground,
        correct,
        false_positive,
    )
    assert 0 < correct < ground
    assert summary["recall"] == pytest.approx(correct / ground, abs=1e-6)
    assert summary["precision"] == pytest.approx(correct / (correct + false_positive), abs=1e-6)
    assert summary["false_positives_by_relation"] == fp_by_relation
    by_category = summary["by_category"]
    assert set(by_category) == set(CAUSE_RELATIONS)
    for cause, counts in categories.items():
        got = by_category[cause]
        assert {k: got[k] for k in counts} == counts, cause
        assert got["ground_truth"] == got["failures"] * len(CAUSE_RELATIONS[cause])
        if counts["ground_truth"]:
            assert got["recall"] == pytest.approx(got["correct"] / got["ground_truth"], abs=1e-6)
    # In the simulator the causes of one failure never share a relation, so the categories
    # partition the ground truth.
    assert sum(c["ground_truth"] for c in by_category.values()) == ground
    assert sum(c["correct"] for c in by_category.values()) == correct


@pytest.mark.parametrize(
    "run, names",
    [
        ("evaluate_unannotated", "unannotated.parquet"),
        ("evaluate_not_diagnoses", "session.parquet"),
        ("evaluate_garbage", "garbage.parquet"),
    ],
)
def test_evaluate_bad_input_is_one_line(runs: Runs, run: str, names: str) -> None:
    runs.ok("diagnose")
    line = bad_input(runs.results[run])
    assert line.startswith("execmodel: error:")
    assert names in line
