"""Experience tables per action (``formats.experiences``): the object grasp's ``object_*`` box
and yaw columns, the pull's distance and duration, written here with pyarrow alone and read
into ``Experiences.extra``; written back after the standard columns; the handle grasp's table
as it always was; a table that does not fit its action names the column and the action."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from execmodel.formats.errors import InputError
from execmodel.formats.experiences import (
    BOX_COLUMNS,
    SCHEMA,
    experiences_to_table,
    layout_of,
    read_parquet_experiences,
    synthetic_experiences,
)

STAMP = pa.timestamp("ns", tz="UTC")


def _common(action: str, n: int, object_type: str) -> dict[str, pa.Array]:
    return {
        "episode_id": pa.array([f"{action}-{i}" for i in range(n)]),
        "stamp": pa.array([1_767_700_000 * 10**9 + i for i in range(n)], STAMP),
        "action": pa.array([action] * n),
        "object_type": pa.array([object_type] * n),
        "gripper_x": pa.array([0.5 + 0.01 * i for i in range(n)]),
        "gripper_y": pa.array([0.0] * n),
        "gripper_z": pa.array([0.8] * n),
    }


def _box(prefix: str, n: int) -> dict[str, pa.Array]:
    low, high = (0.55, -0.05, 0.75), (0.6, 0.05, 0.85)
    columns = {}
    for end, values in (("min", low), ("max", high)):
        for axis, value in zip("xyz", values, strict=True):
            columns[f"{prefix}_{end}_{axis}"] = pa.array([value] * n)
    return columns


def object_table(n: int = 3) -> pa.Table:
    return pa.table(
        {
            **_common("grasp_object", n, "Box"),
            **_box("object", n),
            "success": pa.array([True, False, None][:n]),
            "gripper_yaw": pa.array([0.1, -3.0, 1.5][:n]),
            "object_yaw": pa.array([0.0, 3.0, -1.5][:n]),
        }
    )


def pull_table(n: int = 3) -> pa.Table:
    return pa.table(
        {
            **_common("pull", n, "DrawerHandle"),
            **_box("handle", n),
            "success": pa.array([True, False, True][:n]),
            "mode": pa.array(["short", "long", "long"][:n]),
            "distance": pa.array([0.1, 0.3, 0.2][:n]),
            "duration": pa.array([2.0, 1.0, 3.0][:n]),
        }
    )


def test_the_layouts_come_from_the_libraries() -> None:
    assert layout_of("grasp_handle").is_default
    assert layout_of("grasp_fridge_handle").is_default
    assert layout_of("no_such_action").is_default
    found = layout_of("grasp_object")
    assert found.box[0] == "object_min_x" and found.box[-1] == "object_max_z"
    assert found.extra == ("gripper_yaw", "object_yaw")
    assert layout_of("pull").box == BOX_COLUMNS
    assert layout_of("pull").extra == ("distance", "duration")


def test_an_object_grasp_table_reads_its_box_and_yaws(tmp_path) -> None:
    pq.write_table(object_table(), tmp_path / "o.parquet")
    e = read_parquet_experiences(tmp_path / "o.parquet")
    np.testing.assert_array_equal(e.boxes[0], [0.55, -0.05, 0.75, 0.6, 0.05, 0.85])
    assert list(e.extra) == ["gripper_yaw", "object_yaw"]
    np.testing.assert_array_equal(e.extra["gripper_yaw"], [0.1, -3.0, 1.5])
    np.testing.assert_array_equal(e.extra["object_yaw"], [0.0, 3.0, -1.5])
    assert list(e.labelled) == [True, True, False]
    from execmodel.core.actions import action_library

    params, _ = action_library("grasp_object").parameters_of(e)
    np.testing.assert_allclose(params[:, 3], [0.1, -6.0 + 2 * np.pi, 3.0 - np.pi], atol=1e-12)


def test_a_pull_table_reads_its_distance_duration_and_mode(tmp_path) -> None:
    pq.write_table(pull_table(), tmp_path / "p.parquet")
    e = read_parquet_experiences(tmp_path / "p.parquet")
    assert list(e.extra) == ["distance", "duration"]
    np.testing.assert_array_equal(e.extra["distance"], [0.1, 0.3, 0.2])
    np.testing.assert_array_equal(e.extra["duration"], [2.0, 1.0, 3.0])
    assert list(e.mode) == ["short", "long", "long"]


@pytest.mark.parametrize("make", [object_table, pull_table])
def test_written_back_the_extra_columns_follow_the_standard_ones(make, tmp_path) -> None:
    pq.write_table(make(), tmp_path / "in.parquet")
    e = read_parquet_experiences(tmp_path / "in.parquet")
    table = experiences_to_table(e, {"predicted_success": np.ones(len(e))})
    layout = layout_of(e.action[0])
    standard = [layout.box[BOX_COLUMNS.index(n)] if n in BOX_COLUMNS else n for n in SCHEMA.names]
    assert table.column_names == [*standard, *layout.extra, "predicted_success"]
    pq.write_table(table, tmp_path / "out.parquet")
    back = read_parquet_experiences(tmp_path / "out.parquet")
    for column in layout.extra:
        np.testing.assert_array_equal(back.extra[column], e.extra[column])
    np.testing.assert_array_equal(back.boxes, e.boxes)


def test_the_handle_grasp_table_is_as_it_always_was(tmp_path) -> None:
    table = pa.table({**_common("grasp_handle", 2, "DrawerHandle"), **_box("handle", 2)})
    table = table.append_column("success", pa.array([True, False]))
    pq.write_table(table, tmp_path / "h.parquet")
    e = read_parquet_experiences(tmp_path / "h.parquet")
    assert dict(e.extra) == {}
    written = experiences_to_table(e)
    assert written.schema == SCHEMA  # the same columns, types and order: the same bytes


@pytest.mark.parametrize(
    ("make", "drop", "action"),
    [
        (object_table, "object_yaw", "grasp_object"),
        (object_table, "object_min_x", "grasp_object"),
        (pull_table, "duration", "pull"),
        (pull_table, "distance", "pull"),
    ],
)
def test_a_missing_column_names_itself_and_the_action(make, drop, action, tmp_path) -> None:
    table = make()
    table = table.drop_columns([drop])
    pq.write_table(table, tmp_path / "t.parquet")
    with pytest.raises(InputError) as caught:
        read_parquet_experiences(tmp_path / "t.parquet")
    assert str(caught.value) == (
        f"{tmp_path / 't.parquet'}: column {drop!r}: missing (a column of action {action!r})"
    )


def test_an_object_table_with_handle_columns_names_the_object_column(tmp_path) -> None:
    table = object_table()
    renamed = [n.replace("object_m", "handle_m") for n in table.column_names]
    pq.write_table(table.rename_columns(renamed), tmp_path / "t.parquet")
    with pytest.raises(InputError, match="column 'object_min_x': missing .*'grasp_object'"):
        read_parquet_experiences(tmp_path / "t.parquet")


def test_bad_values_in_an_extra_column_name_the_column_and_row(tmp_path) -> None:
    table = pull_table()
    index = table.column_names.index("duration")
    bad = table.set_column(index, "duration", pa.array([2.0, float("nan"), 3.0]))
    pq.write_table(bad, tmp_path / "nan.parquet")
    with pytest.raises(InputError, match="column 'duration', row 1: NaN or infinite value"):
        read_parquet_experiences(tmp_path / "nan.parquet")
    text = table.set_column(index, "duration", pa.array(["2", "1", "3"]))
    pq.write_table(text, tmp_path / "text.parquet")
    with pytest.raises(InputError, match="column 'duration': expected double, found string"):
        read_parquet_experiences(tmp_path / "text.parquet")
    null = table.set_column(index, "duration", pa.array([2.0, None, 3.0]))
    pq.write_table(null, tmp_path / "null.parquet")
    with pytest.raises(InputError, match="column 'duration', row 1: null in a required column"):
        read_parquet_experiences(tmp_path / "null.parquet")


def test_rows_of_actions_with_other_columns_are_refused_in_one_table(tmp_path) -> None:
    table = pull_table()
    index = table.column_names.index("action")
    mixed = table.set_column(index, "action", pa.array(["pull", "grasp_handle", "pull"]))
    pq.write_table(mixed, tmp_path / "mixed.parquet")
    with pytest.raises(InputError, match="actions 'pull' and 'grasp_handle' need different"):
        read_parquet_experiences(tmp_path / "mixed.parquet")


def test_corrections_keep_the_extra_columns_with_their_corrected_values(tmp_path) -> None:
    pq.write_table(pull_table(), tmp_path / "p.parquet")
    e = read_parquet_experiences(tmp_path / "p.parquet")
    ok = np.array([False, True, True])
    synthetic = synthetic_experiences(e, e.gripper, ok, {"duration": np.array([9.0, 8.0, 7.0])})
    np.testing.assert_array_equal(synthetic.extra["duration"], [8.0, 7.0])
    np.testing.assert_array_equal(synthetic.extra["distance"], [0.3, 0.2])
    table = experiences_to_table(synthetic, kind="synthetic")
    assert table.column_names[-2:] == ["distance", "duration"]
