"""A few commands as real processes: what a shell, a pipeline or cron gets from `execmodel`.

The other command-line tests run in the test process (``tests/cli_runner.py``); these check
the process itself: the console script's exit codes, its streams and its start-up. The whole
suite can run this way with ``EXECMODEL_TEST_SUBPROCESS=1``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from cli_runner import bad_input, job, only_json_line, run_process

pytestmark = pytest.mark.slow

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs"


def test_the_main_job_as_a_process(tmp_path: Path) -> None:
    shutil.copy(SAMPLE / "handle_grasps.parquet", tmp_path / "s.parquet")
    learned = run_process(
        tmp_path,
        job(
            "learn",
            "s.parquet",
            "--preconditions",
            str(SAMPLE / "paper_preconditions.toml"),
            "-o",
            "m.json",
            "--json",
        ),
    )
    assert only_json_line(learned)["successes"] == 14
    diagnosed = run_process(tmp_path, job("diagnose", "s.parquet", "-m", "m.json", "-o", "-"))
    assert diagnosed.returncode == 0
    rows = [json.loads(line) for line in diagnosed.stdout.splitlines()]
    assert len(rows) == 86 and "Diagnoses of 86" in diagnosed.stderr


def test_bad_input_and_bad_usage_as_a_process(tmp_path: Path) -> None:
    missing = run_process(tmp_path, job("extract", "nothing.parquet", "-o", "e.parquet"))
    assert "nothing.parquet" in bad_input(missing)
    usage = run_process(tmp_path, job("diagnose", "x", "-m", "m", "-o", "o", "--runs", "abc"))
    assert "--runs" in bad_input(usage)
    version = run_process(tmp_path, job("--version"))
    assert version.returncode == 0 and version.stdout.startswith("execmodel ")
