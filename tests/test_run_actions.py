"""``run`` on logs of several actions: one model per action, each in a folder of its own."""

from __future__ import annotations

from pathlib import Path

from cli_runner import bad_input, only_json_line, run


def test_run_learns_one_model_per_action_in_a_folder_each(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    for action, episodes in (("grasp_handle", "80"), ("grasp_object", "100")):
        made = run(
            tmp_path, "simulate", "--action", action, "-o", logs / f"{action}.parquet",
            "--episodes", episodes, "--seed", "3",
        )  # fmt: skip
        assert made.returncode == 0, made.stderr
    summary = only_json_line(run(tmp_path, "run", logs, "-o", tmp_path / "night", "--json"))
    assert set(summary["actions"]) == {"grasp_handle", "grasp_object"}
    for action, night in summary["actions"].items():
        folder = tmp_path / "night" / action
        names = {p.name for p in folder.iterdir()}
        assert names == {
            "model.json",
            "diagnoses.parquet",
            "corrections.parquet",
            "retrained.json",
            "report.md",
            "report.html",
        }, names
        assert night["failures"] > 0 and night["diagnosed"] > 0, night
        assert str(folder / "report.md") in night["outputs"]
    # The object grasp's diagnoses name its own parameters' columns, the yaw among them.
    import pyarrow.parquet as pq

    columns = pq.read_schema(tmp_path / "night" / "grasp_object" / "diagnoses.parquet").names
    assert "falsifying_yaw" in columns and "sigma_yaw" in columns
    refused = run(tmp_path, "run", logs, "-o", tmp_path / "n2", "--plot", tmp_path / "f.png")
    assert "--plot" in bad_input(refused)


def test_each_actions_night_counts_the_skips_of_its_own_recordings(tmp_path: Path) -> None:
    """What one action's recordings skipped is not another's (``run`` reports per action
    what ``LogsRead.of_action`` keeps), and the night's total is every recording's."""
    from dataclasses import replace

    from execmodel.formats.logs import read_logs

    for action in ("grasp_handle", "pull"):
        made = run(
            tmp_path, "simulate", "--action", action, "--episodes", "6", "-o", f"{action}.mcap"
        )
        assert made.returncode == 0, made.stderr
    read = read_logs([tmp_path / "grasp_handle.mcap", tmp_path / "pull.mcap"])
    assert [r.action for r in read.reports] == ["grasp_handle", "pull"]
    handle, pull = read.reports
    read = replace(read, reports=[replace(handle, skipped_unknown_outcome=2), pull])
    assert read.skipped["unknown_outcome"] == 2
    assert read.of_action("grasp_handle").skipped["unknown_outcome"] == 2
    assert read.of_action("pull").skipped["unknown_outcome"] == 0
    assert len(read.of_action("pull").experiences) == 6
