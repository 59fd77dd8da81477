"""Reports as a pipe or a cron job sees them: whole lines, no colour, --quiet, --version.

The commands run in-process with stderr captured (not a terminal), as in a pipeline.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from cli_runner import run

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs"
ANSI = re.compile(r"\x1b\[")
RELATIONS = {
    "in_front_of_x",
    "far_in_front_of_x",
    "behind_x",
    "in_front_of_y",
    "behind_y",
    "above",
    "below",
    "centered_along_x",
    "centered_along_y",
    "centered_along_z",
}


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("reports")
    # A long folder name: a report that wraps at 80 columns would break this path.
    deep = folder / ("nightly_logs_of_the_kitchen_robot_" * 3)
    deep.mkdir()
    shutil.copy(SAMPLE / "handle_grasps.parquet", deep / "handle_grasps.parquet")
    result = run(
        folder,
        "learn",
        deep / "handle_grasps.parquet",
        "--preconditions",
        SAMPLE / "paper_preconditions.toml",
        "-o",
        deep / "model.json",
    )
    assert result.returncode == 0, result.stderr
    return deep


def commands(work: Path) -> dict[str, list]:
    log, model = work / "handle_grasps.parquet", work / "model.json"
    return {
        "learn": [
            "learn",
            log,
            "--preconditions",
            SAMPLE / "paper_preconditions.toml",
            "-o",
            work / "m2.json",
        ],
        "diagnose": [
            "diagnose",
            log,
            "-m",
            model,
            "-o",
            work / "d.parquet",
            "--runs",
            "5",
            "--force",
        ],
        "correct": ["correct", log, "-m", model, "-o", work / "c.parquet", "--force"],
        "extract": ["extract", log, "-o", work / "e.parquet", "--force"],
    }


@pytest.mark.parametrize("name", ["learn", "diagnose", "correct", "extract"])
def test_reports_in_a_pipe_are_plain_whole_lines(work: Path, name: str) -> None:
    result = run(work, *commands(work)[name])
    assert result.returncode == 0, result.stderr
    lines = result.stderr.splitlines()
    assert not ANSI.search(result.stderr)
    assert all(line == line.rstrip() for line in lines), "trailing spaces"
    # Every path printed is whole on its line, and "Wrote" never ends a line.
    assert any(str(work) in line for line in lines)
    assert not any(line.endswith("Wrote") for line in lines)
    assert not any(set(line) & set("┏┃━╇│└") for line in lines), "box drawing in a pipe"


def test_quiet_prints_nothing_on_success_but_still_reports_errors(work: Path) -> None:
    quiet = run(work, *commands(work)["diagnose"], "--quiet")
    assert quiet.returncode == 0 and quiet.stderr == "" and quiet.stdout == ""
    summary = run(work, *commands(work)["diagnose"], "--quiet", "--json")
    assert summary.stderr == "" and json.loads(summary.stdout)["failures"] == 86
    failed = run(
        work,
        "diagnose",
        work / "missing.parquet",
        "-m",
        work / "model.json",
        "-o",
        work / "x.parquet",
        "--quiet",
    )
    assert failed.returncode == 2 and "missing.parquet" in failed.stderr


def test_version_and_usage_errors_are_one_line(work: Path) -> None:
    version = run(work, "--version")
    assert version.returncode == 0 and re.fullmatch(r"execmodel \S+\n", version.stdout)
    for args in (["diagnose", "x", "-m", "m", "-o", "o", "--runs", "abc"], ["nosuch"]):
        result = run(work, *args)
        assert result.returncode == 2
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_json_error_is_one_object_on_stdout(work: Path) -> None:
    result = run(
        work,
        "diagnose",
        work / "missing.parquet",
        "-m",
        work / "model.json",
        "-o",
        work / "x.parquet",
        "--json",
    )
    assert result.returncode == 2
    error = json.loads(result.stdout)
    assert error["exit_code"] == 2 and "missing.parquet" in error["error"]


def test_rows_as_json_lines_on_stdout_and_in_files_and_csv(work: Path) -> None:
    import csv

    log, model = work / "handle_grasps.parquet", work / "model.json"
    piped = run(work, "diagnose", log, "-m", model, "-o", "-", "--runs", "5")
    assert piped.returncode == 0, piped.stderr
    rows = [json.loads(line) for line in piped.stdout.splitlines()]
    assert len(rows) == 86 and all(isinstance(r["relations"], list) for r in rows)
    assert rows[0]["stamp"].endswith("Z")
    assert run(work, "correct", log, "-m", model, "-o", work / "c.jsonl", "--force").returncode == 0
    corrected = [json.loads(line) for line in (work / "c.jsonl").read_text().splitlines()]
    assert {r["correction"] for r in corrected} <= {"local", "from_violation"}
    assert (
        run(work, "diagnose", log, "-m", model, "-o", work / "d.csv", "--runs", "5").returncode == 0
    )
    with open(work / "d.csv", newline="") as stream:
        table = list(csv.DictReader(stream))
    assert [r["episode_id"] for r in table] == [r["episode_id"] for r in rows]
    assert all(set(r["relations"].split(";")) <= RELATIONS for r in table if r["relations"])
    both = run(work, "diagnose", log, "-m", model, "-o", "-", "--json")
    assert both.returncode == 2 and "stdout" in both.stderr


def test_diagnose_json_counts_relations_and_causes(work: Path) -> None:
    result = run(work, *commands(work)["diagnose"], "--json")
    summary = json.loads(result.stdout)
    table = pq.read_table(work / "d.parquet").to_pydict()
    for name, count in summary["relations"].items():
        assert count == sum(name in r for r in table["relations"])
    assert summary["causes"]["too_far"] == summary["relations"]["far_in_front_of_x"]


def test_info_on_each_kind_of_file(work: Path) -> None:
    log, model = work / "handle_grasps.parquet", work / "model.json"
    assert run(work, *commands(work)["diagnose"]).returncode == 0
    assert run(work, *commands(work)["correct"]).returncode == 0
    paths = [SAMPLE / "handle_grasps.mcap", log, model, work / "d.parquet", work / "c.parquet"]
    result = run(work, "info", *paths, "--json")
    assert result.returncode == 0, result.stderr
    recording, table, described_model, diagnoses, synthetic = json.loads(result.stdout)["files"]
    assert recording["kind"] == "recording" and recording["attempts"] == 100
    counts = {t["topic"]: t["messages"] for t in recording["topics"]}
    assert counts["/grasp_handle/goal_pose"] == 100
    assert recording["frames"]["/grasp_handle/goal_pose"] == {"base_link": 100}
    assert table["kind"] == "experiences" and table["failures"] == 86
    assert described_model["kind"] == "model"
    assert described_model["preconditions"]["(default)"]["far_in_front_of_x"] == 0
    assert described_model["training"] == {"experiences": 100, "successes": 14}
    assert diagnoses["kind"] == "diagnoses" and diagnoses["failures"] == 86
    assert diagnoses["made_with"]["runs"] == [5]
    assert synthetic["kind"] == "synthetic" and synthetic["synthetic"] == synthetic["rows"] == 86
    plain = run(work, "info", *paths)  # the description is the output: on stdout
    assert plain.returncode == 0 and plain.stderr == "", plain.stderr
    assert "100 attempts, 86 failures" in plain.stdout and "/grasp_handle/goal_pose" in plain.stdout


def test_run_is_the_nightly_pipeline_in_one_pass(work: Path) -> None:
    out = work / "nightly"
    args = [
        "run",
        work / "handle_grasps.parquet",
        "--preconditions",
        SAMPLE / "paper_preconditions.toml",
        "-o",
        out,
    ]
    result = run(work, *args, "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    names = {
        "model.json",
        "diagnoses.parquet",
        "corrections.parquet",
        "retrained.json",
        "report.md",
        "report.html",
    }
    assert {p.name for p in out.iterdir()} == names
    # The same diagnoses as `diagnose` with the model `run` learned (same seed).
    alone = run(
        work,
        "diagnose",
        work / "handle_grasps.parquet",
        "-m",
        out / "model.json",
        "-o",
        work / "alone.parquet",
    )
    assert alone.returncode == 0, alone.stderr
    ran = pq.read_table(out / "diagnoses.parquet").to_pydict()
    assert ran["relations"] == pq.read_table(work / "alone.parquet").to_pydict()["relations"]
    assert summary["corrected"] == pq.read_table(out / "corrections.parquet").num_rows
    report = (out / "report.md").read_text()
    assert "## Failures by cause" in report and str(summary["failures"]) in report
    # A second run does not replace the results without --force.
    again = run(work, *args)
    assert again.returncode == 2 and "--force" in again.stderr
    assert run(work, *args, "--force").returncode == 0


def test_plots_of_diagnoses_and_corrections_are_png(work: Path) -> None:
    log, model = work / "handle_grasps.parquet", work / "model.json"
    for command, out in (("diagnose", "dp.parquet"), ("correct", "cp.parquet")):
        result = run(
            work,
            command,
            log,
            "-m",
            model,
            "-o",
            work / out,
            "--plot",
            work / f"{command}.png",
            "--force",
        )
        assert result.returncode == 0, result.stderr
        assert (work / f"{command}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    refused = run(
        work, "diagnose", log, "-m", model, "-o", work / "dq.parquet", "--plot", work / "wrong.jpg"
    )
    assert refused.returncode == 2 and not (work / "dq.parquet").exists()


def test_explanations_give_causes_in_words_with_distances() -> None:
    import numpy as np
    from execmodel.core.explain import explain_correction, explain_diagnosis
    from execmodel.core.handle_grasp import HANDLE_GRASP, PAPER_PRECONDITIONS
    from execmodel.core.preconditions import PreconditionSet

    names = HANDLE_GRASP.names
    _, expected = PreconditionSet(PAPER_PRECONDITIONS).masks(HANDLE_GRASP)

    def flags(*chosen):
        out = np.zeros(len(names), dtype=bool)
        out[[names.index(n) for n in chosen]] = True
        return out

    half = np.array([0.01, 0.06, 0.012])  # box: x ±10 mm, y ±60 mm, z ±12 mm
    # 12 mm left of the left end (y = 72 mm), 8 mm above the top edge (z = 20 mm): as commanded.
    sentence = explain_diagnosis(
        HANDLE_GRASP,
        flags("behind_y", "above", "centered_along_z"),
        expected,
        flags("behind_y", "above", "centered_along_z"),
        0,
        params=np.array([-0.03, 0.072, 0.020]),
        half_sizes=half,
        thresholds={"eps": 0.05},
    )
    assert sentence == (
        "The gripper was too far left: 12 mm left of the handle's left end, and too high: "
        "8.0 mm above the handle's top edge."
    )
    for name in names:  # relation names stay in their column ("above" is also English)
        assert "_" not in name or name not in sentence
    # 14 cm in front of the front face: 9 cm beyond the 5 cm the fingers reach.
    far = explain_diagnosis(
        HANDLE_GRASP,
        flags("far_in_front_of_x"),
        expected,
        flags("far_in_front_of_x"),
        0,
        params=np.array([-0.15, 0.0, 0.0]),
        half_sizes=half,
        thresholds={"eps": 0.05},
    )
    assert far == (
        "The gripper was too far in front of the handle: 90 mm beyond the fingers' reach."
    )
    assert explain_correction(np.array([-0.014, 0.0, -0.006]), 0.82) == (
        "moved 14 mm back and 6.0 mm down; predicted success 0.82"
    )


def test_our_results_in_a_log_folder_are_passed_over_and_refused_by_name(work: Path) -> None:
    folder = work / "day"
    folder.mkdir(exist_ok=True)
    shutil.copy(work / "handle_grasps.parquet", folder / "handle_grasps.parquet")
    model = work / "model.json"
    for args in (
        ["diagnose", folder, "-m", model, "-o", folder / "d.parquet", "--runs", "5"],
        ["correct", folder, "-m", model, "-o", folder / "c.parquet"],
        [
            "sweep",
            folder,
            "-m",
            model,
            "--parameter",
            "expansion",
            "--values",
            "0.05",
            "--repeats",
            "1",
            "--runs",
            "5",
            "-o",
            folder / "s.parquet",
        ],
    ):
        assert run(work, *args, "--force").returncode == 0
    result = run(work, "extract", folder, "-o", work / "day.parquet", "--json", "--force")
    summary = json.loads(result.stdout)
    assert summary["experiences"] == 100
    assert summary["files"] == [str(folder / "handle_grasps.parquet")]
    for name in ("c.parquet", "d.parquet", "s.parquet"):
        assert f"{folder / name}: passed over" in result.stderr
    named = run(work, "extract", folder / "d.parquet", "-o", work / "x.parquet")
    assert named.returncode == 2 and "diagnoses" in named.stderr
    # Synthetic experiences named directly are read: retrain needs them.
    retrained = run(
        work,
        "retrain",
        folder,
        folder / "c.parquet",
        "-m",
        model,
        "-o",
        work / "r.json",
        "--force",
        "--json",
    )
    assert json.loads(retrained.stdout)["synthetic"] == 86


def test_predict_scores_each_experience_with_the_model(work: Path) -> None:
    import numpy as np
    from execmodel.formats.model_file import read_model

    fresh = work / "fresh.parquet"
    made = run(work, "simulate", "-o", fresh, "--episodes", "200", "--seed", "9", "--force")
    assert made.returncode == 0, made.stderr
    result = run(work, "predict", fresh, "-m", work / "model.json", "-o", "-")
    assert result.returncode == 0, result.stderr
    rows = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(rows) == 200
    table = pq.read_table(fresh).to_pydict()
    grippers = np.column_stack([table[f"gripper_{a}"] for a in "xyz"])
    boxes = np.column_stack([table[f"handle_{e}_{a}"] for e in ("min", "max") for a in "xyz"])
    params = grippers - (boxes[:, :3] + boxes[:, 3:]) / 2
    halves = (boxes[:, 3:] - boxes[:, :3]) / 2  # F measures the grasp from the box
    model = read_model(work / "model.json").model
    np.testing.assert_allclose(
        [r["predicted_success"] for r in rows],
        model.success_model.predict(params, halves),
        atol=1e-12,
    )
    assert all(0 <= r["predicted_std"] for r in rows)
    assert [r["success"] for r in rows] == table["success"]
    summary = json.loads(
        run(
            work,
            "predict",
            fresh,
            "-m",
            work / "model.json",
            "-o",
            work / "p.parquet",
            "--json",
            "--force",
        ).stdout
    )
    assert 0.5 < summary["auc"] < 1.0  # held-out outcomes: better than chance, not perfect
