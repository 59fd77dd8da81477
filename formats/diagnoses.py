"""Diagnosis tables (Parquet, one row per diagnosed failure)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
from execmodel.core.diagnosis import Diagnoses, SearchParams
from execmodel.core.explain import explain_diagnosis
from execmodel.core.relations import centres_of

from .errors import InputError
from .experiences import Experiences, read_parquet_table
from .inputs import KIND_KEY
from .model_file import ModelFile

FALSIFYING_COLUMNS = ("falsifying_x", "falsifying_y", "falsifying_z")

SCHEMA = pa.schema(
    [
        pa.field("episode_id", pa.string(), nullable=False),
        pa.field("stamp", pa.timestamp("ns", tz="UTC"), nullable=False),
        pa.field("relations", pa.list_(pa.string()), nullable=False),
        pa.field("support", pa.list_(pa.float64()), nullable=False),
        *[pa.field(name, pa.float64(), nullable=False) for name in FALSIFYING_COLUMNS],
        pa.field("expansions", pa.int64(), nullable=False),
        pa.field("exhausted_runs", pa.int64(), nullable=False),
        pa.field("already_violated", pa.list_(pa.string()), nullable=False),
        pa.field("explanation", pa.string(), nullable=False),
        pa.field("model_id", pa.string(), nullable=False),
        pa.field("runs", pa.int64(), nullable=False),
        pa.field("alpha", pa.float64(), nullable=False),
        pa.field("samples", pa.int64(), nullable=False),
        pa.field("sigma_x", pa.float64(), nullable=False),
        pa.field("sigma_y", pa.float64(), nullable=False),
        pa.field("sigma_z", pa.float64(), nullable=False),
        pa.field("expansion", pa.float64(), nullable=False),
        pa.field("max_expansions", pa.int64(), nullable=False),
        pa.field("seed", pa.int64(), nullable=False),
    ],
    metadata={KIND_KEY: "diagnoses"},  # the marker of our own outputs (inputs.output_kind)
)


@dataclass(frozen=True)
class DiagnosisRecords:
    """Diagnoses as read back: ``(F,)`` arrays keyed by episode."""

    episode_id: np.ndarray
    relations: tuple[tuple[str, ...], ...]
    support: tuple[tuple[float, ...], ...]
    falsifying: np.ndarray  # (F, 3) absolute, metres
    source: str
    model_ids: frozenset[str] = frozenset()  # the models the diagnoses were made with


def diagnoses_table(columns: dict[str, list]) -> pa.Table:
    """Build the diagnosis table from column lists in the SCHEMA's names."""
    return pa.table({f.name: pa.array(columns[f.name], f.type) for f in SCHEMA}, schema=SCHEMA)


def read_diagnoses(path: str | Path) -> DiagnosisRecords:
    """The diagnoses of a Parquet table written by ``execmodel diagnose``, validated: episode ids
    are strings, relations lists of names, support lists of numbers, x_f finite numbers."""
    path = Path(path)
    table = read_parquet_table(path, "Parquet diagnoses table")
    for name in ("episode_id", "relations", "support", *FALSIFYING_COLUMNS):
        if name not in table.column_names:
            raise InputError(path, f"column {name!r}: missing (not a diagnoses table?)")
    _check_type(path, table, "episode_id", _is_string, "string")
    _check_type(path, table, "relations", _is_list_of(_is_string), "list<string>")
    _check_type(path, table, "support", _is_list_of(_is_number), "list<double>")
    for name in FALSIFYING_COLUMNS:
        _check_type(path, table, name, _is_number, "double")
    episode = table.column("episode_id")
    if episode.null_count:
        row = int(np.flatnonzero(episode.is_null().to_numpy(zero_copy_only=False))[0])
        raise InputError(path, f"column 'episode_id', row {row}: null in a required column")
    relations = tuple(tuple(r or ()) for r in table.column("relations").to_pylist())
    support = tuple(tuple(s or ()) for s in table.column("support").to_pylist())
    for row, (names, values) in enumerate(zip(relations, support, strict=True)):
        if any(n is None for n in names) or any(v is None for v in values):
            raise InputError(path, f"row {row}: null inside relations or support")
    falsifying = np.column_stack(
        [table.column(n).to_numpy(zero_copy_only=False).astype(float) for n in FALSIFYING_COLUMNS]
    ).reshape(-1, 3)
    if not np.all(np.isfinite(falsifying)):
        row = int(np.flatnonzero(~np.isfinite(falsifying).all(axis=1))[0])
        raise InputError(path, f"falsifying point, row {row}: NaN or infinite value")
    models = table.column("model_id").to_pylist() if "model_id" in table.column_names else []
    return DiagnosisRecords(
        episode_id=np.array(episode.to_pylist(), dtype=object),
        relations=relations,
        support=support,
        falsifying=falsifying,
        source=str(path),
        model_ids=frozenset(str(m) for m in models if m is not None),
    )


def _plain(kind: pa.DataType) -> pa.DataType:
    return kind.value_type if pa.types.is_dictionary(kind) else kind


def _is_string(kind: pa.DataType) -> bool:
    kind = _plain(kind)
    return pa.types.is_string(kind) or pa.types.is_large_string(kind)


def _is_number(kind: pa.DataType) -> bool:
    kind = _plain(kind)
    return pa.types.is_floating(kind) or pa.types.is_integer(kind) or pa.types.is_null(kind)


def _is_list_of(item):
    def check(kind: pa.DataType) -> bool:
        if pa.types.is_null(kind):
            return True
        if not (pa.types.is_list(kind) or pa.types.is_large_list(kind)):
            return False
        return pa.types.is_null(kind.value_type) or item(kind.value_type)

    return check


def _check_type(path: Path, table: pa.Table, name: str, ok, expected: str) -> None:
    kind = table.schema.field(name).type
    if not ok(kind):
        raise InputError(path, f"column {name!r}: expected {expected}, found {kind}")


def diagnosis_columns(
    failures: Experiences,
    diagnoses: Diagnoses,
    expected: np.ndarray,
    model_file: ModelFile,
    search: SearchParams,
    seed: int,
) -> dict[str, list]:
    """Columns of the diagnoses table, x_f made absolute (robot base frame)."""
    library = model_file.model.library
    names = library.names
    centres = centres_of(failures.boxes)
    absolute = diagnoses.falsifying + centres
    params = failures.gripper - centres
    half_sizes = (failures.boxes[:, 3:] - failures.boxes[:, :3]) / 2
    n = len(failures)
    relations, support, standing, explanation = [], [], [], []
    for i in range(n):
        picked = np.flatnonzero(diagnoses.relations[i])
        relations.append([names[j] for j in picked])
        support.append([float(diagnoses.support[i, j]) for j in picked])
        standing.append([names[j] for j in np.flatnonzero(diagnoses.already_violated[i])])
        explanation.append(
            explain_diagnosis(
                library,
                diagnoses.relations[i],
                expected[i],
                diagnoses.already_violated[i],
                int(diagnoses.expansions[i]),
                diagnoses.support[i],
                search.alpha,
                params=params[i],
                half_sizes=half_sizes[i],
                thresholds=model_file.model.thresholds,
            )
        )
    constant = {
        "model_id": model_file.model_id,
        "runs": search.runs,
        "alpha": search.alpha,
        "samples": search.samples,
        "sigma_x": search.sigma[0],
        "sigma_y": search.sigma[1],
        "sigma_z": search.sigma[2],
        "expansion": search.expansion,
        "max_expansions": search.max_expansions,
        "seed": seed,
    }
    return {
        "episode_id": failures.episode_id.tolist(),
        "stamp": failures.stamp,
        "relations": relations,
        "support": support,
        "falsifying_x": absolute[:, 0].tolist(),
        "falsifying_y": absolute[:, 1].tolist(),
        "falsifying_z": absolute[:, 2].tolist(),
        "expansions": diagnoses.expansions.tolist(),
        "exhausted_runs": diagnoses.exhausted_runs.tolist(),
        "already_violated": standing,
        "explanation": explanation,
        **{name: [value] * n for name, value in constant.items()},
    }
