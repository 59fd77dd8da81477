"""`execmodel verify` and `run --verify-against` as a nightly job uses them: the gate refuses a
model retrained on flipped outcomes (exit 3, one line per reason) and promotes one learned from
more clean data (exit 0); logs either model was made from are left out; bad input is exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from cli_runner import ok, run


@pytest.fixture(scope="module")
def night(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("verify")
    for name, seed, episodes in (("monday", 201, 100), ("tuesday", 202, 200), ("held", 203, 400)):
        ok(
            folder,
            "simulate",
            "-o",
            f"{name}.parquet",
            "--episodes",
            str(episodes),
            "--seed",
            str(seed),
        )
    table = pq.read_table(folder / "tuesday.parquet")
    index = table.schema.get_field_index("success")
    flipped = table.set_column(index, "success", pc.invert(table["success"]))
    pq.write_table(flipped, folder / "flipped.parquet")
    ok(folder, "learn", "monday.parquet", "-o", "current.json")
    ok(folder, "learn", "monday.parquet", "tuesday.parquet", "-o", "better.json")
    ok(folder, "learn", "monday.parquet", "flipped.parquet", "-o", "worse.json")
    return folder


def test_a_model_learned_from_more_clean_data_is_promoted(night: Path):
    done = run(night, "verify", "better.json", "-m", "current.json", "held.parquet", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["promote"] is True and summary["reasons"] == []
    assert summary["attempts"] == 400 and summary["left_out"] == {"trained_on": 0}
    assert summary["new"]["auc"] >= summary["current"]["auc"] - 0.02
    assert "Promote" in done.stderr


def test_a_model_retrained_on_flipped_outcomes_is_refused_with_its_reasons(night: Path):
    done = run(night, "verify", "worse.json", "-m", "current.json", "held.parquet", "--json")
    assert done.returncode == 3, done.stderr
    summary = json.loads(done.stdout)
    assert summary["promote"] is False
    assert any(reason.startswith("held-out AUC fell") for reason in summary["reasons"])
    # One line per reason in the report.
    shown = [line for line in done.stderr.splitlines() if line.startswith("  - ")]
    assert len(shown) == len(summary["reasons"])


def test_logs_a_model_was_made_from_are_left_out_and_counted(night: Path):
    done = run(
        night,
        "verify",
        "better.json",
        "-m",
        "current.json",
        "held.parquet",
        "monday.parquet",
        "--json",
    )
    summary = json.loads(done.stdout)
    assert summary["left_out"] == {"trained_on": 100} and summary["attempts"] == 400
    refused = run(night, "verify", "better.json", "-m", "current.json", "monday.parquet")
    assert refused.returncode == 2
    assert "every attempt in the logs is in a file the models were made from" in refused.stderr


def test_models_of_different_actions_are_bad_input(night: Path):
    ok(night, "simulate", "--action", "grasp_object", "-o", "objects.parquet", "--episodes", "200")
    ok(night, "learn", "objects.parquet", "-o", "objects.json")
    done = run(night, "verify", "objects.json", "-m", "current.json", "held.parquet")
    assert done.returncode == 2
    assert "different actions" in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_run_verify_against_names_the_model_by_its_verdict(night: Path):
    args = ("run", "monday.parquet", "-m", "current.json", "--verify-against", "current.json")
    done = ok(night, *args, "-o", "night", "--json")
    summary = json.loads(done.stdout)
    verdict = summary["verification"]
    name = "retrained.promoted.json" if verdict["promote"] else "retrained.refused.json"
    written = sorted(p.name for p in (night / "night").iterdir())
    assert name in written and "retrained.json" not in written
    assert verdict["left_out"]["held_out"] == 20  # a fifth of 100 attempts
    assert (
        str(night / "night" / name) in summary["outputs"] or f"night/{name}" in summary["outputs"]
    )
    report = (night / "night" / "report.md").read_text()
    assert "held-out attempts" in report
    # The other verdict's file from an earlier night does not stay beside it.
    other = "retrained.refused.json" if verdict["promote"] else "retrained.promoted.json"
    (night / "night" / other).write_text("{}")
    ok(night, *args, "-o", "night", "--force")
    assert not (night / "night" / other).exists()


def test_a_night_too_short_to_hold_an_attempt_out_is_refused_before_any_work(night: Path):
    table = pq.read_table(night / "monday.parquet")
    pq.write_table(table.slice(0, 1), night / "one.parquet")
    done = run(
        night,
        "run",
        "one.parquet",
        "-m",
        "current.json",
        "--verify-against",
        "current.json",
        "-o",
        "short",
    )
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert (
        "no attempt fell in the seeded 20% held out to verify on (the logs hold 1)" in done.stderr
    )
    assert not list((night / "short").glob("*"))  # nothing written
