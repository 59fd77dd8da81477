"""The same attempts in two files (a session as a Parquet table and as its recording) are read
once and reported; the same attempt with other values is bad input naming both files."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from inprocess import run

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs"
PARQUET = SAMPLES / "handle_grasps.parquet"
MCAP = SAMPLES / "handle_grasps.mcap"


def _experiences(folder: Path, *logs: Path) -> tuple[int, str]:
    """Attempts ``extract`` reads from the logs, and its stderr."""
    done = run(folder, "extract", *map(str, logs), "-o", "out.parquet", "--json", "--force")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)["experiences"], done.stderr


def test_a_table_and_its_recording_are_read_once(tmp_path: Path):
    alone, _ = _experiences(tmp_path, MCAP)
    both, said = _experiences(tmp_path, MCAP, PARQUET)
    assert both == alone == 100
    assert f"{PARQUET}: 100 attempts also in {MCAP} (the same values), read once" in said
    # A folder holding both, as a newcomer's sample_logs/: the same.
    folder = tmp_path / "logs"
    folder.mkdir()
    for log in (MCAP, PARQUET):
        shutil.copy(log, folder)
    assert _experiences(tmp_path, folder)[0] == 100


def test_part_of_a_session_in_another_file_is_read_once(tmp_path: Path):
    table = pq.read_table(PARQUET)
    pq.write_table(table.slice(0, 30), tmp_path / "first.parquet")
    pq.write_table(table.slice(20, 80), tmp_path / "rest.parquet")
    count, said = _experiences(tmp_path, tmp_path / "first.parquet", tmp_path / "rest.parquet")
    assert count == 100
    assert "rest.parquet: 10 attempts also in" in said


def test_the_same_attempt_with_other_values_names_both_files(tmp_path: Path):
    table = pq.read_table(PARQUET)
    moved = pc.add(table["gripper_x"], pa.array([0.001] + [0.0] * (table.num_rows - 1)))
    changed = table.set_column(table.schema.get_field_index("gripper_x"), "gripper_x", moved)
    pq.write_table(changed, tmp_path / "moved.parquet")
    done = run(tmp_path, "extract", str(MCAP), "moved.parquet", "-o", "out.parquet")
    assert done.returncode == 2
    line = done.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    assert "moved.parquet" in line and str(MCAP) in line
    assert "'handle_grasps-00000' at 2026-01-05T09:00:00.000000000Z" in line
    assert "other values" in line
    assert not (tmp_path / "out.parquet").exists()


@pytest.mark.parametrize("flip", ["success"])
def test_another_outcome_is_another_value(tmp_path: Path, flip: str):
    table = pq.read_table(PARQUET)
    index = table.schema.get_field_index(flip)
    flipped = pc.invert(table[flip])
    pq.write_table(table.set_column(index, flip, flipped), tmp_path / "flipped.parquet")
    done = run(tmp_path, "extract", str(PARQUET), "flipped.parquet", "-o", "out.parquet")
    assert done.returncode == 2
    assert "flipped.parquet" in done.stderr and "other values" in done.stderr
