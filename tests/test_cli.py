"""End-to-end tests of the ``execmodel`` command line: exit codes, stdout and stderr as a shell
or a cron job sees them.

Commands run through ``tests/cli_runner.py``: in this process by default, each as a real
``python -m execmodel.cli.app ...`` process with ``EXECMODEL_TEST_SUBPROCESS=1``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from cli_runner import Job, job, only_json_line, run_all, run_cli
from execmodel.formats.experiences import read_parquet_experiences

#: The handle grasp's relations (as the paper defines them), written out here so
#: the tests do not take the product's word for it.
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
GIVEN = {
    "in_front_of_x": 1,
    "far_in_front_of_x": 0,
    "behind_x": 0,
    "in_front_of_y": 0,
    "behind_y": 0,
    "above": 0,
    "below": 0,
    "centered_along_x": 0,
    "centered_along_z": 1,
}
GIVEN_OPTION = ",".join(f"{name}={value}" for name, value in GIVEN.items())
SEED = "3"
RUNS = "10"
ALPHA = 0.8  # the default of --alpha
SOURCE_DATE_EPOCH = "1767603600"


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# ---------------------------------------------------------------------------------------------
# The pipeline: simulate -> learn -> diagnose / correct -> correct --diagnoses / retrain
# ---------------------------------------------------------------------------------------------


@dataclass
class Pipeline:
    folder: Path
    results: dict[str, subprocess.CompletedProcess[str]]

    def path(self, name: str) -> Path:
        return self.folder / name

    def summary(self, name: str) -> dict:
        return only_json_line(self.results[name])

    def table(self, name: str) -> pa.Table:
        return pq.read_table(self.path(name))

    def model(self, name: str) -> dict:
        return json.loads(self.path(name).read_text())


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory: pytest.TempPathFactory) -> Pipeline:
    folder = tmp_path_factory.mktemp("pipeline")
    results = run_all(
        folder,
        {
            "simulate": job(
                "simulate", "-o", "s.parquet", "--episodes", "100", "--seed", SEED, "--json"
            )
        },
    )
    assert results["simulate"].returncode == 0, results["simulate"].stderr
    (folder / "given.toml").write_text(
        "[preconditions]\n"
        + "".join(f"{name} = {'true' if v else 'false'}\n" for name, v in GIVEN.items())
    )
    sde = {"SOURCE_DATE_EPOCH": SOURCE_DATE_EPOCH}
    results |= run_all(
        folder,
        {
            "learn": job("learn", "s.parquet", "-o", "m.json", "--json", **sde),
            "learn_given": job(
                "learn", "s.parquet", "-o", "given.json", "--preconditions", GIVEN_OPTION, "--json"
            ),
            "learn_toml": job(
                "learn", "s.parquet", "-o", "toml.json", "--preconditions", "given.toml", "--json"
            ),
            "learn_again": job("learn", "s.parquet", "-o", "m_again.json", "--json", **sde),
        },
    )
    assert results["learn"].returncode == 0, results["learn"].stderr
    diagnose = ("diagnose", "s.parquet", "-m", "m.json", "--runs", RUNS, "--json")
    correct = ("correct", "s.parquet", "-m", "m.json", "--seed", SEED, "--json")
    results |= run_all(
        folder,
        {
            "diagnose": job(*diagnose, "-o", "d.parquet", "--seed", SEED),
            # Same inputs and seed, with the progress bar forced on (as on a terminal).
            "diagnose_again": job(
                *diagnose, "-o", "d_again.parquet", "--seed", SEED, FORCE_COLOR="1"
            ),
            "diagnose_seed_4": job(*diagnose, "-o", "d_seed_4.parquet", "--seed", "4"),
            "correct": job(*correct, "-o", "c.parquet"),
            "correct_again": job(*correct, "-o", "c_again.parquet"),
        },
    )
    assert results["diagnose"].returncode == 0, results["diagnose"].stderr
    assert results["correct"].returncode == 0, results["correct"].stderr
    retrain = ("retrain", "s.parquet", "c.parquet", "-m", "m.json", "--json")
    results |= run_all(
        folder,
        {
            "correct_diagnosed": job(*correct, "--diagnoses", "d.parquet", "-o", "cd.parquet"),
            "retrain": job(*retrain, "-o", "r.json", **sde),
            "retrain_again": job(*retrain, "-o", "r_again.json", **sde),
            "retrain_only": job(*retrain, "--only-corrections", "-o", "r_only.json"),
        },
    )
    return Pipeline(folder, results)


def _experiences(pipeline: Pipeline) -> pa.Table:
    return pipeline.table("s.parquet")


def _failed_ids(pipeline: Pipeline) -> list[str]:
    table = _experiences(pipeline)
    failed = pc.and_(pc.invert(table.column("success")), pc.invert(table.column("synthetic")))
    return table.filter(failed).column("episode_id").to_pylist()


def test_simulate_writes_the_requested_table(pipeline: Pipeline) -> None:
    summary = pipeline.summary("simulate")
    table = _experiences(pipeline)
    assert table.num_rows == summary["episodes"] == 100
    assert summary["failures"] == len(_failed_ids(pipeline)) > 0
    assert table.schema.field("stamp").type == pa.timestamp("ns", tz="UTC")


def test_learn_reports_learned_preconditions(pipeline: Pipeline) -> None:
    summary = pipeline.summary("learn")
    assert summary["experiences"] == 100
    assert summary["successes"] == 100 - len(_failed_ids(pipeline))
    learned = summary["preconditions"]
    assert learned, "100 experiences with successes give some preconditions"
    assert set(learned) <= RELATIONS
    assert all(type(value) is int and value in (0, 1) for value in learned.values())
    document = pipeline.model("m.json")
    assert document["format"] == "execmodel-model"
    assert {k: int(v) for k, v in document["preconditions"][""].items()} == learned
    assert len(document["success_model"]["train_success"]) == 100


@pytest.mark.parametrize("run, model", [("learn_given", "given.json"), ("learn_toml", "toml.json")])
def test_learn_with_given_preconditions(pipeline: Pipeline, run: str, model: str) -> None:
    summary = pipeline.summary(run)
    assert summary["preconditions"] == GIVEN
    stored = pipeline.model(model)["preconditions"]
    assert stored == {"": {name: bool(value) for name, value in GIVEN.items()}}


DIAGNOSES_TYPES = {
    "episode_id": pa.string(),
    "relations": pa.list_(pa.string()),
    "support": pa.list_(pa.float64()),
    "falsifying_x": pa.float64(),
    "falsifying_y": pa.float64(),
    "falsifying_z": pa.float64(),
    "already_violated": pa.list_(pa.string()),
    "explanation": pa.string(),
    "model_id": pa.string(),
    "seed": pa.int64(),
    "runs": pa.int64(),
    "alpha": pa.float64(),
    "samples": pa.int64(),
    "expansion": pa.float64(),
}


def test_diagnose_writes_one_row_per_failure(pipeline: Pipeline) -> None:
    summary = pipeline.summary("diagnose")
    failed = _failed_ids(pipeline)
    assert summary["failures"] == len(failed)
    assert 0 < summary["diagnosed"] <= summary["failures"]
    table = pipeline.table("d.parquet")
    for name, kind in DIAGNOSES_TYPES.items():
        assert table.schema.field(name).type == kind, name
    assert pa.types.is_integer(table.schema.field("expansions").type)
    rows = table.to_pylist()
    assert sorted(row["episode_id"] for row in rows) == sorted(failed)
    assert len(rows) == len(set(failed))
    assert sum(bool(row["relations"]) for row in rows) == summary["diagnosed"]
    model_id = digest(pipeline.path("m.json"))[:16]
    for row in rows:
        assert set(row["relations"]) <= RELATIONS
        assert len(set(row["relations"])) == len(row["relations"])
        assert set(row["already_violated"]) <= RELATIONS
        assert len(row["support"]) == len(row["relations"])
        assert all(ALPHA < s <= 1.0 for s in row["support"]), row
        assert all(math.isfinite(row[f"falsifying_{axis}"]) for axis in "xyz"), row
        assert row["expansions"] >= 0
        assert isinstance(row["explanation"], str) and row["explanation"].strip()
        assert row["model_id"] == model_id
        assert (row["seed"], row["runs"], row["alpha"]) == (int(SEED), int(RUNS), ALPHA)


def _check_synthetic(pipeline: Pipeline, name: str, allowed_sources: set[str]) -> list[dict]:
    experiences = {row["episode_id"]: row for row in _experiences(pipeline).to_pylist()}
    table = pipeline.table(name)
    assert table.schema.field("predicted_success").type == pa.float64()
    rows = table.to_pylist()
    assert rows, "at least one failure is corrected"
    sources = [row["source_episode_id"] for row in rows]
    assert len(set(sources)) == len(sources)
    assert set(sources) <= allowed_sources
    ids = [row["episode_id"] for row in rows]
    assert len(set(ids)) == len(ids) and not set(ids) & set(experiences)
    for row in rows:
        failure = experiences[row["source_episode_id"]]
        assert row["success"] is True and row["synthetic"] is True
        assert 0.0 <= row["predicted_success"] <= 1.0
        box = [c for c in row if c.startswith("handle_")]
        assert len(box) == 6 and all(row[c] == failure[c] for c in box)
        moved = [row[f"gripper_{a}"] != failure[f"gripper_{a}"] for a in "xyz"]
        assert any(moved), "a correction changes the grasp"
    # The output is a valid experience table for the next command.
    assert len(read_parquet_experiences(pipeline.path(name))) == len(rows)
    return rows


def test_correct_without_diagnoses(pipeline: Pipeline) -> None:
    summary = pipeline.summary("correct")
    failed = _failed_ids(pipeline)
    assert summary["failures"] == len(failed)
    rows = _check_synthetic(pipeline, "c.parquet", set(failed))
    assert summary["corrected"] == len(rows)


def test_correct_with_diagnoses_corrects_only_diagnosed_failures(pipeline: Pipeline) -> None:
    summary = pipeline.summary("correct_diagnosed")
    diagnosed = {
        row["episode_id"] for row in pipeline.table("d.parquet").to_pylist() if row["relations"]
    }
    assert summary["failures"] == len(_failed_ids(pipeline))
    rows = _check_synthetic(pipeline, "cd.parquet", diagnosed)
    assert summary["corrected"] == len(rows)


def test_retrain_training_set_sizes(pipeline: Pipeline) -> None:
    corrections = pipeline.table("c.parquet")
    synthetic = corrections.num_rows
    failed = len(set(corrections.column("source_episode_id").to_pylist()))
    old = pipeline.model("m.json")
    old_size = len(old["success_model"]["train_success"])

    full = pipeline.summary("retrain")
    only = pipeline.summary("retrain_only")
    for summary in (full, only):
        assert (summary["failed"], summary["synthetic"]) == (failed, synthetic)
    assert only["training_experiences"] == failed + synthetic
    # The corrected failures come from the model's own training logs: they are already in its
    # training set (labelled 0) and are not added a second time.
    assert full["training_experiences"] == old_size + synthetic
    assert sum(1 for y in pipeline.model("r.json")["success_model"]["train_success"] if y) == (
        sum(1 for y in old["success_model"]["train_success"] if y) + synthetic
    )

    only_labels = pipeline.model("r_only.json")["success_model"]["train_success"]
    assert sorted(only_labels) == [0.0] * failed + [1.0] * synthetic
    full_model = pipeline.model("r.json")
    assert len(full_model["success_model"]["train_success"]) == full["training_experiences"]
    for new in (full_model, pipeline.model("r_only.json")):
        for key in ("preconditions", "thresholds", "sigma_anchor", "action"):
            assert new[key] == old[key], key
        assert new["provenance"]["command"].startswith("retrain")


# ---------------------------------------------------------------------------------------------
# Reproducibility
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "first, second",
    [
        ("d.parquet", "d_again.parquet"),
        ("c.parquet", "c_again.parquet"),
    ],
)
def test_same_inputs_and_seed_give_identical_bytes(
    pipeline: Pipeline, first: str, second: str
) -> None:
    assert pipeline.path(first).read_bytes() == pipeline.path(second).read_bytes()


def test_another_seed_gives_other_diagnoses(pipeline: Pipeline) -> None:
    pipeline.summary("diagnose_seed_4")
    assert pipeline.path("d.parquet").read_bytes() != pipeline.path("d_seed_4.parquet").read_bytes()
    # Not only the recorded seed: the searched falsifying points differ.
    one, other = pipeline.table("d.parquet"), pipeline.table("d_seed_4.parquet")
    assert one.column("episode_id").equals(other.column("episode_id"))
    assert any(
        not one.column(f"falsifying_{axis}").equals(other.column(f"falsifying_{axis}"))
        for axis in "xyz"
    )


@pytest.mark.parametrize("first, second", [("m.json", "m_again.json"), ("r.json", "r_again.json")])
def test_model_files_are_identical_under_source_date_epoch(
    pipeline: Pipeline, first: str, second: str
) -> None:
    one = pipeline.path(first).read_bytes()
    assert one == pipeline.path(second).read_bytes()
    assert json.loads(one)["provenance"]["created"] == "2026-01-05T09:00:00Z"


def test_model_provenance_hashes_the_inputs(pipeline: Pipeline) -> None:
    inputs = pipeline.model("r.json")["provenance"]["inputs"]
    assert [item["name"] for item in inputs] == ["s.parquet", "c.parquet", "m.json"]
    for item in inputs:
        assert item["sha256"] == digest(pipeline.path(item["name"]))


# ---------------------------------------------------------------------------------------------
# stdout is for the JSON summary only
# ---------------------------------------------------------------------------------------------


def test_every_json_run_prints_exactly_one_line(pipeline: Pipeline) -> None:
    for name in pipeline.results:
        summary = pipeline.summary(name)
        assert {"output", "outputs", "model"} & set(summary), name


def test_progress_bar_goes_to_stderr_not_stdout(pipeline: Pipeline) -> None:
    result = pipeline.results["diagnose_again"]  # FORCE_COLOR=1: rich draws the progress bar
    summary = only_json_line(result)
    assert summary["output"] == "d_again.parquet"
    assert "Diagnosing" in result.stderr
    assert "\x1b[" not in result.stdout and "Diagnosing" not in result.stdout


# ---------------------------------------------------------------------------------------------
# Bad input: exit 2, one line on stderr naming the file, nothing written
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    args: tuple[str, ...]
    named: tuple[str, ...]  # each must appear in the one error line
    output: str | None  # the output path, which must not exist afterwards


def _rewrite(source: Path, target: Path, change: Callable[[pa.Table], pa.Table]) -> None:
    pq.write_table(change(pq.read_table(source)), target)


def _replace(table: pa.Table, name: str, row: int, value: object) -> pa.Table:
    values = table.column(name).to_pylist()
    values[row] = value
    index = table.schema.get_field_index(name)
    return table.set_column(index, table.schema.field(name), pa.array(values, table[name].type))


def _model_with(folder: Path, change: Callable[[dict], None]) -> None:
    document = json.loads((folder / "m.json").read_text())
    change(document)
    (folder / "bad.json").write_text(json.dumps(document))


def _case_nonexistent(folder: Path) -> Case:
    return Case(("learn", "missing.parquet", "-o", "out.json"), ("missing.parquet",), "out.json")


def _case_json_as_log(folder: Path) -> Case:
    return Case(("learn", "m.json", "-o", "out.json"), ("m.json",), "out.json")


def _case_text_named_parquet(folder: Path) -> Case:
    (folder / "notes.parquet").write_text("episode_id,gripper_x\nsim-1,0.1\n")
    args = ("diagnose", "notes.parquet", "-m", "m.json", "-o", "out.parquet")
    return Case(args, ("notes.parquet",), "out.parquet")


def _bad_log(folder: Path, change: Callable[[pa.Table], pa.Table]) -> None:
    _rewrite(folder / "s.parquet", folder / "bad.parquet", change)


def _case_missing_column(folder: Path) -> Case:
    _bad_log(folder, lambda t: t.drop(["gripper_x"]))
    args = ("learn", "bad.parquet", "-o", "out.json")
    return Case(args, ("bad.parquet", "gripper_x"), "out.json")


def _case_nan_coordinate(folder: Path) -> Case:
    _bad_log(folder, lambda t: _replace(t, "gripper_y", 5, math.nan))
    args = ("diagnose", "bad.parquet", "-m", "m.json", "-o", "out.parquet")
    return Case(args, ("bad.parquet", "gripper_y", "row 5"), "out.parquet")


def _case_box_inverted(folder: Path) -> Case:
    _bad_log(folder, lambda t: _replace(t, "handle_min_z", 7, 10.0))
    args = ("correct", "bad.parquet", "-m", "m.json", "-o", "out.parquet")
    return Case(args, ("bad.parquet", "handle_min_z", "row 7"), "out.parquet")


def _case_duplicate_in_file(folder: Path) -> Case:
    _bad_log(folder, lambda t: _replace(t, "episode_id", 9, "s-00002"))
    args = ("learn", "bad.parquet", "-o", "out.json")
    return Case(args, ("bad.parquet", "s-00002"), "out.json")


def _moved_gripper(table):
    """The same attempts with the gripper 1 cm further along x: other values."""
    import pyarrow.compute as pc

    column = table.schema.get_field_index("gripper_x")
    return table.set_column(column, "gripper_x", pc.add(table["gripper_x"], 0.01))


def _case_duplicate_across_files(folder: Path) -> Case:
    # The same attempts with the same values would be read once; with other values they clash.
    _rewrite(
        folder / "s.parquet", folder / "again.parquet", lambda t: _moved_gripper(t.slice(40, 5))
    )
    args = ("learn", "s.parquet", "again.parquet", "-o", "out.json")
    return Case(args, ("again.parquet", "s-00040"), "out.json")


def _case_model_not_json(folder: Path) -> Case:
    (folder / "bad.json").write_bytes(b"\x80\x04K\x01.")
    args = ("diagnose", "s.parquet", "-m", "bad.json", "-o", "out.parquet")
    return Case(args, ("bad.json",), "out.parquet")


def _case_model_wrong_format(folder: Path) -> Case:
    _model_with(folder, lambda d: d.update(format="someone-elses-model"))
    args = ("correct", "s.parquet", "-m", "bad.json", "-o", "out.parquet")
    return Case(args, ("bad.json", "format"), "out.parquet")


def _case_model_wrong_type(folder: Path) -> Case:
    _model_with(folder, lambda d: d["success_model"].update(constant="1.0"))
    args = ("retrain", "s.parquet", "c.parquet", "-m", "bad.json", "-o", "new.json")
    return Case(args, ("bad.json", "constant"), "new.json")


def _case_output_is_input_log(folder: Path) -> Case:
    (folder / "sub").mkdir()
    args = ("diagnose", "s.parquet", "-m", "m.json", "-o", "sub/../s.parquet")
    return Case(args, ("s.parquet",), None)


def _case_output_is_input_model(folder: Path) -> Case:
    args = ("retrain", "s.parquet", "c.parquet", "-m", "m.json", "-o", "m.json")
    return Case(args, ("m.json",), None)


def _case_alpha_out_of_range(folder: Path) -> Case:
    args = ("diagnose", "s.parquet", "-m", "m.json", "-o", "out.parquet", "--alpha", "2")
    return Case(args, ("alpha",), "out.parquet")


def _case_unknown_relation(folder: Path) -> Case:
    args = ("learn", "s.parquet", "-o", "out.json", "--preconditions", "above=0,floating=1")
    return Case(args, ("floating",), "out.json")


def _case_unknown_relation_in_toml(folder: Path) -> Case:
    (folder / "given.toml").write_text("[preconditions]\nabove = false\nfloating = true\n")
    args = ("learn", "s.parquet", "-o", "out.json", "--preconditions", "given.toml")
    return Case(args, ("given.toml", "floating"), "out.json")


CASES: dict[str, Callable[[Path], Case]] = {
    "nonexistent-input": _case_nonexistent,
    "json-file-as-log": _case_json_as_log,
    "text-file-named-parquet": _case_text_named_parquet,
    "missing-column": _case_missing_column,
    "nan-coordinate": _case_nan_coordinate,
    "box-min-above-max": _case_box_inverted,
    "duplicate-episode-in-file": _case_duplicate_in_file,
    "duplicate-episode-across-files": _case_duplicate_across_files,
    "model-not-json": _case_model_not_json,
    "model-wrong-format": _case_model_wrong_format,
    "model-wrong-type": _case_model_wrong_type,
    "output-is-input-log": _case_output_is_input_log,
    "output-is-input-model": _case_output_is_input_model,
    "alpha-out-of-range": _case_alpha_out_of_range,
    "unknown-relation": _case_unknown_relation,
    "unknown-relation-in-toml": _case_unknown_relation_in_toml,
}


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


@dataclass
class BadRun:
    folder: Path
    case: Case
    before: dict[str, bytes]
    result: subprocess.CompletedProcess[str]


@pytest.fixture(scope="module")
def bad_runs(pipeline: Pipeline, tmp_path_factory: pytest.TempPathFactory) -> dict[str, BadRun]:
    root = tmp_path_factory.mktemp("bad")
    prepared = {}
    for name, build in CASES.items():
        folder = root / name
        folder.mkdir()
        for shared in ("s.parquet", "m.json", "c.parquet"):
            shutil.copy(pipeline.path(shared), folder / shared)
        case = build(folder)
        prepared[name] = (folder, case, _snapshot(folder))
    with ThreadPoolExecutor(max_workers=min(8, max(2, os.cpu_count() or 2))) as pool:
        futures = {
            name: pool.submit(run_cli, folder, Job((*case.args, "--json")))
            for name, (folder, case, _) in prepared.items()
        }
        return {
            name: BadRun(folder, case, before, futures[name].result())
            for name, (folder, case, before) in prepared.items()
        }


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    bad_runs: dict[str, BadRun], name: str
) -> None:
    run = bad_runs[name]
    result = run.result
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    line = lines[0]
    assert line.startswith("execmodel: error: "), line
    for part in run.case.named:
        assert part in line, (part, line)
    assert "Traceback" not in result.stderr
    # With --json, stdout holds one JSON error object (so a script can tell failure from
    # silence), never a summary.
    if "--json" in result.args:
        assert json.loads(result.stdout) == {
            "error": line.removeprefix("execmodel: error: "),
            "exit_code": 2,
        }
    else:
        assert result.stdout == "", "no JSON summary for a failed command"
    if run.case.output is not None:
        assert not (run.folder / run.case.output).exists()
    assert not list(run.folder.rglob(".*.tmp")), "temporary file left behind"
    assert _snapshot(run.folder) == run.before, "files were created, changed or removed"


def test_missing_required_option_is_a_usage_error(tmp_path: Path, pipeline: Pipeline) -> None:
    shutil.copy(pipeline.path("s.parquet"), tmp_path / "s.parquet")
    before = _snapshot(tmp_path)
    result = run_cli(tmp_path, job("diagnose", "s.parquet", "-o", "out.parquet"))  # no -m
    assert result.returncode == 2
    assert "Missing option" in result.stderr and "--model" in result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""
    assert _snapshot(tmp_path) == before
