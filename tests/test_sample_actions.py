"""`sample` for every action: proposals for object grasps (a yaw) and pulls (a distance and a
duration) are written in their action's table, and the model's own preconditions hold for each
of them (read back by `predict`)."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from cli_runner import ok


@pytest.mark.parametrize(
    ("action", "columns"), [("grasp_object", {"gripper_yaw"}), ("pull", {"distance", "duration"})]
)
def test_proposals_of_other_actions_hold_their_preconditions(tmp_path: Path, action, columns):
    ok(
        tmp_path,
        "simulate",
        "--action",
        action,
        "-o",
        "s.parquet",
        "--episodes",
        "200",
        "--seed",
        "4",
    )
    ok(tmp_path, "learn", "s.parquet", "-o", "m.json")
    # Proposals for other objects than those learned from (each costs F on 1,000 candidates).
    handles = ("-o", "h.parquet", "--episodes", "60", "--seed", "5")
    ok(tmp_path, "simulate", "--action", action, *handles)
    summary = json.loads(
        ok(
            tmp_path,
            "sample",
            "-m",
            "m.json",
            "--handles",
            "h.parquet",
            "-o",
            "p.parquet",
            "--json",
        ).stdout
    )
    assert summary["proposals"] > 0.9 * summary["handles"]
    table = pq.read_table(tmp_path / "p.parquet")
    assert columns <= set(table.column_names) and table.num_rows == summary["proposals"]
    assert set(table["action"].to_pylist()) == {action}
    assert table["success"].null_count == table.num_rows  # outcome unknown
    scored = json.loads(
        ok(
            tmp_path, "predict", "p.parquet", "-m", "m.json", "-o", "scores.parquet", "--json"
        ).stdout
    )
    assert scored["preconditions_hold"] == table.num_rows


def test_an_object_grasp_model_drives_the_simulated_world(tmp_path: Path):
    """`simulate --policy MODEL` for object grasps: the model's proposals (a yaw included)
    succeed far more often than the random policy on the same objects."""
    ok(tmp_path, "simulate", "--action", "grasp_object", "-o", "s.parquet", "--episodes", "300")
    ok(tmp_path, "learn", "s.parquet", "-o", "m.json")
    counts = {}
    for policy in ("random", "m.json"):
        args = ("simulate", "--action", "grasp_object", "--episodes", "300", "--seed", "9")
        done = ok(tmp_path, *args, "--policy", policy, "-o", f"{policy}.parquet", "--json")
        summary = json.loads(done.stdout)
        counts[policy] = summary["successes"] / summary["episodes"]
    assert counts["m.json"] > counts["random"] + 0.2, counts
