"""Experience tables as plain rows, written and read with pyarrow alone, for the tests of
``extract`` on recordings (``test_mcap_reading``, ``test_robot_bags``).

The schema is stated here independently of ``execmodel.formats`` so that a change to the
package's schema shows up as a failing test, not as a silently changed expectation.
"""

from __future__ import annotations

import math
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

FLOAT_COLUMNS = (
    "gripper_x",
    "gripper_y",
    "gripper_z",
    "handle_min_x",
    "handle_min_y",
    "handle_min_z",
    "handle_max_x",
    "handle_max_y",
    "handle_max_z",
)
SCHEMA_TYPES = {
    "episode_id": pa.string(),
    "stamp": pa.timestamp("ns", tz="UTC"),
    "action": pa.string(),
    "object_type": pa.string(),
    **{name: pa.float64() for name in FLOAT_COLUMNS},
    "success": pa.bool_(),
    "mode": pa.string(),
    "failure_relations": pa.list_(pa.string()),
    "synthetic": pa.bool_(),
    "source_episode_id": pa.string(),
}


def write_parquet_rows(path: Path, rows: list[dict]) -> Path:
    """An experience table as another tool writes it: pyarrow, the experience schema."""
    schema = pa.schema([pa.field(name, kind) for name, kind in SCHEMA_TYPES.items()])
    columns = {name: [row[name] for row in rows] for name in SCHEMA_TYPES}
    columns["stamp"] = pa.array(columns["stamp"], pa.int64()).cast(SCHEMA_TYPES["stamp"])
    pq.write_table(pa.table(columns, schema=schema), path)
    return path


def read_rows(path: Path) -> list[dict]:
    """The schema columns of an experience table, stamps as int ns, sorted by episode id.

    Every schema column must be there with the schema's type."""
    table = pq.read_table(path)
    missing = [name for name in SCHEMA_TYPES if name not in table.column_names]
    assert not missing, f"{path.name}: missing columns {missing}"
    wrong = {
        name: str(table.schema.field(name).type)
        for name, kind in SCHEMA_TYPES.items()
        if not table.schema.field(name).type.equals(kind)
    }
    assert not wrong, f"{path.name}: column types differ from the schema: {wrong}"
    columns = {name: table.column(name).to_pylist() for name in SCHEMA_TYPES if name != "stamp"}
    columns["stamp"] = table.column("stamp").cast(pa.int64()).to_pylist()
    rows = [{name: columns[name][i] for name in SCHEMA_TYPES} for i in range(table.num_rows)]
    return sorted(rows, key=lambda row: row["episode_id"])


def assert_same_rows(actual: list[dict], expected: list[dict], what: str, tol: float) -> None:
    """The same episodes with the same values: floats finite and within ``tol`` (metres), the
    other columns equal. ``actual`` is sorted by episode id (as ``read_rows`` returns it)."""
    expected = sorted(expected, key=lambda row: row["episode_id"])
    actual_ids = [row["episode_id"] for row in actual]
    expected_ids = [row["episode_id"] for row in expected]
    assert actual_ids == expected_ids, f"{what}: episode ids {actual_ids} != {expected_ids}"
    problems = []
    for got, want in zip(actual, expected, strict=True):
        for name in SCHEMA_TYPES:
            a, b = got[name], want[name]
            if name in FLOAT_COLUMNS:
                same = a is not None and math.isfinite(a) and abs(a - b) <= tol
            else:
                same = a == b
            if not same:
                problems.append(f"{want['episode_id']}.{name}: got {a!r}, expected {b!r}")
    assert not problems, f"{what}: {len(problems)} differences:\n" + "\n".join(problems[:40])
