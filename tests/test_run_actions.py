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
