"""Experience tables (Parquet, one row per action attempt): schema, validated reading, writing."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from execmodel.core.experiences import Experiences, concatenate_rows

from .atomic import atomic_output
from .errors import InputError, one_line
from .files import check_regular_file
from .output_markers import KIND_KEY
from .value_types import is_string_type

GRIPPER_COLUMNS = ("gripper_x", "gripper_y", "gripper_z")
BOX_COLUMNS = (
    "handle_min_x",
    "handle_min_y",
    "handle_min_z",
    "handle_max_x",
    "handle_max_y",
    "handle_max_z",
)

#: The experience schema, in column order. Extra columns in a file are kept and ignored.
SCHEMA = pa.schema(
    [
        pa.field("episode_id", pa.string(), nullable=False),
        pa.field("stamp", pa.timestamp("ns", tz="UTC"), nullable=False),
        pa.field("action", pa.string(), nullable=False),
        pa.field("object_type", pa.string(), nullable=False),
        *[pa.field(name, pa.float64(), nullable=False) for name in GRIPPER_COLUMNS],
        *[pa.field(name, pa.float64(), nullable=False) for name in BOX_COLUMNS],
        pa.field("success", pa.bool_()),
        pa.field("mode", pa.string()),
        pa.field("failure_relations", pa.list_(pa.string())),
        pa.field("synthetic", pa.bool_(), nullable=False),
        pa.field("source_episode_id", pa.string()),
    ]
)

#: Columns a file may omit; they are read as null (``synthetic`` as false).
OPTIONAL_COLUMNS = ("mode", "failure_relations", "synthetic", "source_episode_id")

#: What the box columns are named after, per action (``<prefix>_min_x`` … ``<prefix>_max_z``):
#: ``handle`` unless listed. The libraries do not declare it (their parameters declare their
#: raw columns, ``Parameter.columns``), so it is kept here.
BOX_PREFIX: Mapping[str, str] = {"grasp_object": "object"}

DEFAULT_BOX_PREFIX = "handle"


def box_columns(prefix: str) -> tuple[str, ...]:
    """The six box columns of ``prefix``: ``<prefix>_min_x`` … ``<prefix>_max_z``."""
    return tuple(f"{prefix}_{end}_{axis}" for end in ("min", "max") for axis in "xyz")


@dataclass(frozen=True)
class TableLayout:
    """The columns of an action's rows beyond the common ones: its six box columns, and the
    raw ``extra`` columns its library's parameters are made of (float64, radians, metres or
    seconds), in the library's order: an object grasp's ``gripper_yaw`` and ``object_yaw``, a
    pull's ``distance`` and ``duration``; none for the handle grasp."""

    box: tuple[str, ...] = BOX_COLUMNS
    extra: tuple[str, ...] = ()
    action: str | None = None

    @property
    def is_default(self) -> bool:
        """The handle grasp's columns (the table as it always was)."""
        return self.box == BOX_COLUMNS and not self.extra


def layout_of(action: str) -> TableLayout:
    """The columns of ``action``'s rows: the box named by :data:`BOX_PREFIX`, the raw columns
    of its registered library's parameters (``Parameter.columns``) and of its mode rule when
    that names a raw column. An action no library is registered for has the handle's box and
    no extra column."""
    from execmodel.core.actions import ACTIONS

    library = ACTIONS.get(action)
    extra: list[str] = []
    if library is not None:
        for parameter in library.parameters:
            extra.extend(parameter.columns)
        rule = library.mode_rule
        if rule is not None and rule.column not in library.parameter_names:
            extra.append(rule.column)
    box = box_columns(BOX_PREFIX.get(action, DEFAULT_BOX_PREFIX))
    return TableLayout(box=box, extra=tuple(dict.fromkeys(extra)), action=action)


def _layout_of_rows(actions: Sequence[str], problem: Callable[[str], Exception]) -> TableLayout:
    """The one layout of rows of these actions; ``problem(words)`` when they need two."""
    layouts: dict[TableLayout, str] = {}
    for action in dict.fromkeys(actions):
        found = layout_of(action)
        key = replace(found, action=None)
        layouts.setdefault(key, action)
    if len(layouts) > 1:
        (a, b) = list(layouts.values())[:2]
        raise problem(
            f"rows of actions {a!r} and {b!r} need different columns; one table per action"
        )
    if not layouts:
        return TableLayout()
    key, action = next(iter(layouts.items()))
    return replace(key, action=action)


def concatenate(parts: Sequence[Experiences]) -> Experiences:
    """Rows of several tables, in order; an episode id seen twice is an error naming its file."""
    merged = concatenate_rows(parts)
    ids, first = np.unique(merged.episode_id, return_index=True)
    if len(ids) != len(merged):
        seen = np.zeros(len(merged), dtype=bool)
        seen[first] = True
        row = int(np.flatnonzero(~seen)[0])
        raise InputError(merged.source[row], f"duplicate episode_id {merged.episode_id[row]!r}")
    return merged


def _fail(path: Path, column: str, row: int | None, problem: str) -> InputError:
    where = f"column {column!r}" + ("" if row is None else f", row {row}")
    return InputError(path, f"{where}: {problem}")


def _column(table: pa.Table, path: Path, name: str) -> pa.ChunkedArray:
    expected = (
        SCHEMA.field(name)
        if name in SCHEMA.names
        else pa.field(name, pa.float64(), nullable=False)  # another action's box column
    )
    if name not in table.column_names:
        raise _fail(path, name, None, "missing")
    column = table.column(name)
    kind = column.type
    if pa.types.is_null(kind) and expected.nullable:
        # An all-null column (JSON rows without the key, pandas' all-None object column).
        column = column.cast(expected.type)
        kind = column.type
    if pa.types.is_dictionary(kind) and is_string_type(kind.value_type):
        # Categorical strings (pandas "category"): the values are what matters.
        column = column.cast(kind.value_type)
        kind = column.type
    ok = {
        "string": is_string_type(kind),
        "timestamp": pa.types.is_timestamp(kind),
        "double": pa.types.is_floating(kind),
        "bool": pa.types.is_boolean(kind) or pa.types.is_null(kind),
    }
    family = (
        "timestamp"
        if pa.types.is_timestamp(expected.type)
        else "string"
        if is_string_type(expected.type)
        else "double"
        if pa.types.is_floating(expected.type)
        else "bool"
        if pa.types.is_boolean(expected.type)
        else "list"
    )
    if family == "list":
        if not (pa.types.is_list(kind) or pa.types.is_large_list(kind) or pa.types.is_null(kind)):
            raise _fail(path, name, None, f"expected list<string>, found {kind}")
        if not pa.types.is_null(kind) and not is_string_type(kind.value_type):
            raise _fail(path, name, None, f"expected list<string>, found {kind}")
        if not pa.types.is_null(kind) and pc.list_flatten(column).null_count:
            raise _fail(path, name, None, "null inside a list of names")
    elif not ok[family]:
        raise _fail(path, name, None, f"expected {expected.type}, found {kind}")
    if not expected.nullable and column.null_count:
        row = int(np.flatnonzero(column.is_null().to_numpy(zero_copy_only=False))[0])
        raise _fail(path, name, row, "null in a required column")
    return column


def _optional(table: pa.Table, path: Path, name: str) -> pa.ChunkedArray | None:
    if name in table.column_names:
        return _column(table, path, name)
    return None


def _finite_floats(table: pa.Table, path: Path, names: Sequence[str]) -> np.ndarray:
    """``(N, len(names))`` float columns; NaN or inf is an error naming column and row."""
    out = np.empty((table.num_rows, len(names)))
    for j, name in enumerate(names):
        out[:, j] = _column(table, path, name).to_numpy(zero_copy_only=False).astype(float)
        bad = ~np.isfinite(out[:, j])
        if bad.any():
            raise _fail(path, name, int(np.flatnonzero(bad)[0]), "NaN or infinite value")
    return out


def _boxes(table: pa.Table, path: Path, columns: Sequence[str] = BOX_COLUMNS) -> np.ndarray:
    """``(N, 6)`` boxes (the handle's, or ``columns``), finite and with min <= max on every
    axis."""
    boxes = _finite_floats(table, path, columns)
    inverted = boxes[:, :3] > boxes[:, 3:]
    if inverted.any():
        row, axis = (int(v[0]) for v in np.nonzero(inverted))
        raise _fail(path, columns[axis], row, f"box min > max along {'xyz'[axis]}")
    return boxes


def _table_layout(table: pa.Table, path: Path) -> TableLayout:
    """The layout of the table's rows, by their actions (a table without rows: the handle's,
    or the first action's whose columns it has); a missing column of a layout other than the
    handle grasp's is an error naming the column and the action."""
    if "action" in table.column_names and table.num_rows:
        actions = _column(table, path, "action").to_numpy(zero_copy_only=False).tolist()
        layout = _layout_of_rows(actions, lambda words: _fail(path, "action", None, words))
    else:
        layout = TableLayout()
        for action in BOX_PREFIX:
            other = layout_of(action)
            if not set(BOX_COLUMNS) <= set(table.column_names) and set(other.box) <= set(
                table.column_names
            ):
                layout = other
                break
    if not layout.is_default:
        for name in (*GRIPPER_COLUMNS, *layout.box, *layout.extra):
            if name not in table.column_names:
                raise _fail(path, name, None, f"missing (a column of action {layout.action!r})")
    return layout


def read_parquet_table(path: str | Path, what: str = "Parquet file") -> pa.Table:
    """A whole Parquet file as an Arrow table, from a regular file only (checked first, see
    ``files.check_regular_file``; pyarrow then opens the path itself, natively).

    A column name that appears twice is InputError naming it; a file pyarrow cannot read is
    InputError ``"not a readable <what> (<pyarrow's reason, on one line>)"``.
    """
    path = Path(path)
    check_regular_file(path)
    try:
        names = pq.read_schema(path).names
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise InputError(path, f"column {twice[0]!r} appears {names.count(twice[0])} times")
        table = pq.read_table(path)
        table.validate(full=True)  # e.g. strings that are not UTF-8, before anything converts them
        return table
    except (pa.ArrowException, OSError, ValueError, TypeError) as error:
        raise InputError(path, f"not a readable {what} ({one_line(error, 200)})") from None


def read_parquet_experiences(path: Path) -> Experiences:
    """Read and validate one Parquet experience table."""
    return experiences_from_table(read_parquet_table(path), path)


def experiences_from_table(table: pa.Table, path: Path) -> Experiences:
    """Validate an Arrow table in the experience schema and turn it into :class:`Experiences`."""
    n = table.num_rows
    episode_id = _column(table, path, "episode_id").to_numpy(zero_copy_only=False).astype(object)
    stamp = stamps_of(table, path)
    action = _column(table, path, "action").to_numpy(zero_copy_only=False).astype(object)
    object_type = _column(table, path, "object_type").to_numpy(zero_copy_only=False).astype(object)

    layout = _table_layout(table, path)
    gripper = _finite_floats(table, path, GRIPPER_COLUMNS)
    boxes = _boxes(table, path, layout.box)
    extra = _extra_columns(table, path, layout.extra)

    success_column = _column(table, path, "success")
    labelled = ~success_column.is_null().to_numpy(zero_copy_only=False)
    success = pc.fill_null(pc.cast(success_column, pa.bool_()), False).to_numpy(
        zero_copy_only=False
    )

    mode_column = _optional(table, path, "mode")
    mode = (
        np.full(n, "", dtype=object)
        if mode_column is None
        else np.array([m or "" for m in mode_column.to_pylist()], dtype=object)
    )
    relations_column = _optional(table, path, "failure_relations")
    relations: tuple[tuple[str, ...] | None, ...] = (
        (None,) * n
        if relations_column is None
        else tuple(None if r is None else tuple(r) for r in relations_column.to_pylist())
    )
    synthetic_column = _optional(table, path, "synthetic")
    synthetic = (
        np.zeros(n, dtype=bool)
        if synthetic_column is None
        else pc.fill_null(pc.cast(synthetic_column, pa.bool_()), False).to_numpy(
            zero_copy_only=False
        )
    )
    source_column = _optional(table, path, "source_episode_id")
    source_episode = (
        np.full(n, None, dtype=object)
        if source_column is None
        else np.array(source_column.to_pylist(), dtype=object)
    )
    return concatenate(
        [
            Experiences(
                episode_id=episode_id,
                stamp=stamp,
                action=action,
                object_type=object_type,
                gripper=gripper,
                boxes=boxes,
                success=np.asarray(success, dtype=bool),
                labelled=labelled,
                mode=mode,
                failure_relations=relations,
                synthetic=np.asarray(synthetic, dtype=bool),
                source_episode_id=source_episode,
                source=np.full(n, str(path), dtype=object),
                extra=extra,
            )
        ]
    )


def _extra_columns(table: pa.Table, path: Path, names: Sequence[str]) -> dict[str, np.ndarray]:
    """The raw columns of an action's parameters: float64, finite, no null."""
    if not names:
        return {}
    values = np.empty((table.num_rows, len(names)))
    for j, name in enumerate(names):
        column = table.column(name)
        if not pa.types.is_floating(column.type) and not pa.types.is_integer(column.type):
            raise _fail(path, name, None, f"expected double, found {column.type}")
        if column.null_count:
            row = int(np.flatnonzero(column.is_null().to_numpy(zero_copy_only=False))[0])
            raise _fail(path, name, row, "null in a required column")
        values[:, j] = column.to_numpy(zero_copy_only=False).astype(float)
        bad = ~np.isfinite(values[:, j])
        if bad.any():
            raise _fail(path, name, int(np.flatnonzero(bad)[0]), "NaN or infinite value")
    return {name: values[:, j].copy() for j, name in enumerate(names)}


def experiences_to_table(
    experiences: Experiences, extra: dict[str, np.ndarray] | None = None, kind: str | None = None
) -> pa.Table:
    """An Arrow table in the experience schema, plus ``extra`` columns: float64 from numbers
    (``predicted_success``), string from strings (``correction``). ``kind`` marks the table as
    one of our outputs (``output_markers.OUTPUT_KINDS``), in its schema metadata.

    The box columns are named after the rows' action (:func:`layout_of`: ``object_*`` for an
    object grasp) and the experiences' own ``extra`` columns follow the standard ones (the
    action's, in its library's order, then any other), before ``extra``: for the handle grasp,
    the table as it always was.
    """
    e = experiences
    layout = _layout_of_rows(e.action.tolist(), ValueError)
    own = dict(e.extra)
    missing = [name for name in layout.extra if name not in own]
    if missing:
        raise ValueError(f"experiences of action {layout.action!r} lack column {missing[0]!r}")
    ordered = [*layout.extra, *(name for name in own if name not in layout.extra)]
    columns = {
        "episode_id": pa.array(e.episode_id.tolist(), pa.string()),
        "stamp": pa.array(e.stamp.astype("datetime64[ns]"), pa.timestamp("ns", tz="UTC")),
        "action": pa.array(e.action.tolist(), pa.string()),
        "object_type": pa.array(e.object_type.tolist(), pa.string()),
        **{n: pa.array(e.gripper[:, j], pa.float64()) for j, n in enumerate(GRIPPER_COLUMNS)},
        **{n: pa.array(e.boxes[:, j], pa.float64()) for j, n in enumerate(layout.box)},
        "success": pa.array(
            [bool(s) if lab else None for s, lab in zip(e.success, e.labelled, strict=True)],
            pa.bool_(),
        ),
        "mode": pa.array([m or None for m in e.mode.tolist()], pa.string()),
        "failure_relations": pa.array(
            [None if r is None else list(r) for r in e.failure_relations], pa.list_(pa.string())
        ),
        "synthetic": pa.array(e.synthetic.tolist(), pa.bool_()),
        "source_episode_id": pa.array(e.source_episode_id.tolist(), pa.string()),
    }
    fields = list(SCHEMA if layout.box == BOX_COLUMNS else schema_of(replace(layout, extra=())))
    for name in ordered:
        columns[name] = pa.array(np.asarray(own[name], dtype=float), pa.float64())
        fields.append(pa.field(name, pa.float64(), nullable=False))
    for name, values in (extra or {}).items():
        values = np.asarray(values)
        arrow_type = pa.string() if values.dtype.kind in "OUS" else pa.float64()
        converted = values.tolist() if arrow_type == pa.string() else values.astype(float)
        columns[name] = pa.array(converted, arrow_type)
        fields.append(pa.field(name, arrow_type))
    table = pa.table(columns, schema=pa.schema(fields))
    return table if kind is None else with_kind(table, kind)


def schema_of(layout: TableLayout) -> pa.Schema:
    """The experience schema with ``layout``'s box columns, then its extra columns (float64)."""
    fields = [
        pa.field(layout.box[BOX_COLUMNS.index(f.name)], f.type, f.nullable)
        if f.name in BOX_COLUMNS
        else f
        for f in SCHEMA
    ]
    fields += [pa.field(name, pa.float64(), nullable=False) for name in layout.extra]
    return pa.schema(fields)


def with_kind(table: pa.Table, kind: str) -> pa.Table:
    """``table`` marked as an output of ours of this kind (``execmodel.kind`` metadata)."""
    return table.replace_schema_metadata({**(table.schema.metadata or {}), KIND_KEY: kind})


def write_parquet(table: pa.Table, target: str | Path, kind: str | None = None) -> None:
    """Write an Arrow table to Parquet atomically (temporary file beside it, then rename).

    ``kind`` (``output_markers.OUTPUT_KINDS``) is written as the file's ``execmodel.kind`` key-value
    metadata; without it, a marker already in the table's schema metadata is kept.
    """
    if kind is not None:
        table = with_kind(table, kind)
    with atomic_output(target) as temporary:
        pq.write_table(table, temporary)


def read_handle_table(path: str | Path) -> Experiences:
    """Detected handles from any Parquet table with the six ``handle_*`` columns.

    ``episode_id``, ``stamp``, ``mode``, ``action`` and ``object_type`` are used when present;
    rows get ids ``handle-<row>`` otherwise. The gripper is left at zero and nothing is labelled.
    """
    path = Path(path)
    table = read_parquet_table(path)
    n = table.num_rows
    boxes = _boxes(table, path)

    def strings(name: str, default: str) -> np.ndarray:
        if name not in table.column_names:
            return np.array([default.format(i=i) for i in range(n)], dtype=object)
        values = _column(table, path, name).to_pylist()
        return np.array(
            [default.format(i=i) if v is None else v for i, v in enumerate(values)], dtype=object
        )

    if "stamp" in table.column_names:
        stamp = stamps_of(table, path)
    else:
        stamp = np.zeros(n, dtype="datetime64[ns]")
    return concatenate(
        [
            Experiences(
                episode_id=strings("episode_id", "handle-{i}"),
                stamp=stamp,
                action=strings("action", "grasp_handle"),
                object_type=strings("object_type", "DrawerHandle"),
                gripper=np.zeros((n, 3)),
                boxes=boxes,
                success=np.zeros(n, dtype=bool),
                labelled=np.zeros(n, dtype=bool),
                mode=strings("mode", ""),
                failure_relations=(None,) * n,
                synthetic=np.zeros(n, dtype=bool),
                source_episode_id=np.full(n, None, dtype=object),
                source=np.full(n, str(path), dtype=object),
            )
        ]
    )


def stamps_of(table: pa.Table, path: Path) -> np.ndarray:
    """The ``stamp`` column as datetime64[ns] UTC, validated."""
    column = _column(table, path, "stamp")
    if column.type.tz is None:
        raise _fail(path, "stamp", None, "timestamps must carry a time zone (UTC)")
    try:
        stamp = pc.cast(column, pa.timestamp("ns", tz="UTC")).to_numpy(zero_copy_only=False)
    except (pa.ArrowInvalid, OverflowError):
        row = _first_out_of_range(column)
        raise _fail(path, "stamp", row, _OUT_OF_RANGE) from None
    return stamp.astype("datetime64[ns]")


_OUT_OF_RANGE = "time out of the range of nanosecond timestamps (years 1678 to 2262)"
_PER_UNIT = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}


def _first_out_of_range(column: pa.ChunkedArray) -> int | None:
    """The first row whose time has no nanosecond timestamp (int64 ns overflows)."""
    factor = _PER_UNIT[column.type.unit]
    values = pc.cast(column, pa.int64()).to_numpy(zero_copy_only=False)
    low, high = -(2**63) // factor, (2**63 - 1) // factor
    bad = np.flatnonzero((values < low) | (values > high))
    return int(bad[0]) if len(bad) else None


def synthetic_experiences(
    failures: Experiences,
    corrected: np.ndarray,
    ok: np.ndarray,
    corrected_extra: Mapping[str, np.ndarray] | None = None,
) -> Experiences:
    """The corrected experiences: success true, synthetic, linked to their failure.

    ``corrected`` is ``(F, 3)`` absolute corrected grippers; ``ok`` marks the failures that have
    a correction. The failures' ``extra`` columns are kept, each replaced by
    ``corrected_extra``'s ``(F,)`` column of that name where given (a corrected yaw or duration:
    ``RelationLibrary.raw_of``).
    """
    rows = failures.take(ok)
    extra = dict(rows.extra)
    for name, values in (corrected_extra or {}).items():
        extra[name] = np.asarray(values, dtype=float)[ok]
    n = len(rows)
    synthetic = Experiences(
        episode_id=np.array([f"{eid}/corrected" for eid in rows.episode_id], dtype=object),
        stamp=rows.stamp,
        action=rows.action,
        object_type=rows.object_type,
        gripper=np.asarray(corrected)[ok],
        boxes=rows.boxes,
        success=np.ones(n, dtype=bool),
        labelled=np.ones(n, dtype=bool),
        mode=rows.mode,
        failure_relations=(None,) * n,
        synthetic=np.ones(n, dtype=bool),
        source_episode_id=rows.episode_id.copy(),
        source=rows.source,
        extra=extra,
    )
    return synthetic


def proposal_experiences(
    handles: Experiences,
    commanded: np.ndarray,
    accepted: np.ndarray,
    extra: Mapping[str, np.ndarray] | None = None,
) -> Experiences:
    """Proposed grasps in the experience schema, outcome unknown, one per accepted handle;
    ``extra``: the action's proposed columns besides the gripper (an object grasp's
    ``gripper_yaw``, a pull's ``distance`` and ``duration``)."""
    rows = handles.take(accepted)
    n = len(rows)
    unknown = np.zeros(n, dtype=bool)
    proposed = {name: np.asarray(column)[accepted] for name, column in (extra or {}).items()}
    return replace(
        rows,
        gripper=commanded[accepted],
        extra={**rows.extra, **proposed},
        success=unknown,
        labelled=unknown,
        failure_relations=(None,) * n,
    )
