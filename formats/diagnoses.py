"""Diagnosis tables (Parquet, one row per diagnosed failure).

The columns that hold one value per action parameter are named after the parameters of the
model's relation library: ``falsifying_<name>`` (x_f, absolute) and ``sigma_<name>`` (Σ); for
the handle grasp, ``falsifying_x``, ``falsifying_y``, ``falsifying_z`` and ``sigma_x`` ... .
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
from execmodel.core.actions import DEFAULT_ACTION, action_library
from execmodel.core.diagnosis import Diagnoses, SearchParams
from execmodel.core.explain import explain_diagnosis
from execmodel.core.relations import RelationLibrary

from .errors import InputError
from .experiences import Experiences, read_parquet_table
from .model_file import ModelFile
from .output_markers import KIND_KEY
from .value_types import is_number_type, is_string_type


def falsifying_columns(parameter_names: Sequence[str]) -> tuple[str, ...]:
    """The x_f columns: ``falsifying_<name>`` for each parameter, in order."""
    return tuple(f"falsifying_{name}" for name in parameter_names)


def sigma_columns(parameter_names: Sequence[str]) -> tuple[str, ...]:
    """The Σ columns: ``sigma_<name>`` for each parameter, in order."""
    return tuple(f"sigma_{name}" for name in parameter_names)


def diagnoses_schema(parameter_names: Sequence[str]) -> pa.Schema:
    """The table's schema for an action with these parameters (``library.parameter_names``)."""
    return pa.schema(
        [
            pa.field("episode_id", pa.string(), nullable=False),
            pa.field("stamp", pa.timestamp("ns", tz="UTC"), nullable=False),
            pa.field("relations", pa.list_(pa.string()), nullable=False),
            pa.field("support", pa.list_(pa.float64()), nullable=False),
            *[
                pa.field(name, pa.float64(), nullable=False)
                for name in falsifying_columns(parameter_names)
            ],
            pa.field("expansions", pa.int64(), nullable=False),
            pa.field("exhausted_runs", pa.int64(), nullable=False),
            pa.field("already_violated", pa.list_(pa.string()), nullable=False),
            pa.field("explanation", pa.string(), nullable=False),
            pa.field("model_id", pa.string(), nullable=False),
            pa.field("runs", pa.int64(), nullable=False),
            pa.field("alpha", pa.float64(), nullable=False),
            pa.field("samples", pa.int64(), nullable=False),
            *[
                pa.field(name, pa.float64(), nullable=False)
                for name in sigma_columns(parameter_names)
            ],
            pa.field("expansion", pa.float64(), nullable=False),
            pa.field("max_expansions", pa.int64(), nullable=False),
            pa.field("seed", pa.int64(), nullable=False),
        ],
        metadata={KIND_KEY: "diagnoses"},  # the marker of our own outputs (inputs.output_kind)
    )


def _default_parameters() -> tuple[str, ...]:
    return action_library(DEFAULT_ACTION).parameter_names


#: The schema and x_f columns of the default action's tables (what readers that are not told
#: the action expect).
SCHEMA = diagnoses_schema(_default_parameters())
FALSIFYING_COLUMNS = falsifying_columns(_default_parameters())


@dataclass(frozen=True)
class DiagnosisRecords:
    """Diagnoses as read back: ``(F,)`` arrays keyed by episode."""

    episode_id: np.ndarray
    relations: tuple[tuple[str, ...], ...]
    support: tuple[tuple[float, ...], ...]
    falsifying: np.ndarray  # (F, P) absolute, metres
    source: str
    model_ids: frozenset[str] = frozenset()  # the models the diagnoses were made with


def diagnoses_table(
    columns: DiagnosisRows | Mapping[str, Sequence], library: RelationLibrary | None = None
) -> pa.Table:
    """The diagnosis table of :class:`DiagnosisRows`, or of column lists in the schema's names
    (the schema of ``library``'s parameters; None: of the default action's)."""
    if isinstance(columns, DiagnosisRows):
        return columns.table()
    schema = SCHEMA if library is None else diagnoses_schema(library.parameter_names)
    return pa.table({f.name: pa.array(columns[f.name], f.type) for f in schema}, schema=schema)


def library_of_points(names: Sequence[str]) -> RelationLibrary:
    """The registered library whose x_f columns are the ``falsifying_*`` ones among ``names``
    (the first, in the registry's order: the handle grasp before its fridge twin); the default
    action's when none is."""
    from execmodel.core.actions import ACTIONS

    found = {str(n) for n in names if str(n).startswith("falsifying_")}
    for library in ACTIONS.values():
        if found == set(falsifying_columns(library.parameter_names)):
            return library
    return action_library(DEFAULT_ACTION)


def check_point_columns(path: Path, names: Sequence[str], point_columns: Sequence[str]) -> None:
    """Diagnoses with x_f columns (``names`` that start ``falsifying_``) beyond
    ``point_columns`` are another action's: an InputError naming them (a missing one is the
    caller's to name)."""
    found = [n for n in names if n.startswith("falsifying_")]
    if set(found) - set(point_columns):
        raise InputError(
            path,
            f"diagnoses of another action (x_f in {', '.join(found) or 'no column'}; this "
            f"action's is in {', '.join(point_columns)})",
        )


def read_diagnoses(path: str | Path, library: RelationLibrary | None = None) -> DiagnosisRecords:
    """The diagnoses of a Parquet table written by ``execmodel diagnose``, validated: episode ids
    are strings, relations lists of names, support lists of numbers, x_f finite numbers (one
    column per parameter of ``library``; None: of the library its columns name,
    :func:`library_of_points`)."""
    path = Path(path)
    table = read_parquet_table(path, "Parquet diagnoses table")
    library = library or library_of_points(table.column_names)
    point_columns = falsifying_columns(library.parameter_names)
    check_point_columns(path, table.column_names, point_columns)
    for name in ("episode_id", "relations", "support", *point_columns):
        if name not in table.column_names:
            raise InputError(path, f"column {name!r}: missing (not a diagnoses table?)")
    _check_type(path, table, "episode_id", is_string_type, "string")
    _check_type(path, table, "relations", _is_list_of(is_string_type), "list<string>")
    _check_type(path, table, "support", _is_list_of(is_number_type), "list<double>")
    for name in point_columns:
        _check_type(path, table, name, is_number_type, "double")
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
        [table.column(n).to_numpy(zero_copy_only=False).astype(float) for n in point_columns]
    ).reshape(-1, len(point_columns))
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


@dataclass(frozen=True)
class DiagnosisRows:
    """The rows of a diagnoses table, by column group: F failures, P parameters.

    ``table()`` is the Parquet table; ``columns()`` the column lists by name, and
    ``rows["relations"]`` one of them (the form the diagnoses once had: a dict of columns).

    Attributes
    ----------
    parameter_names : tuple[str, ...]
        the action's parameters, which name the ``falsifying_*`` and ``sigma_*`` columns.
    episode_id : tuple[str, ...]
        ``(F,)`` the failures.
    stamp : ndarray
        ``(F,)`` datetime64[ns], UTC.
    relations, already_violated : tuple[tuple[str, ...], ...]
        per failure, D (the accepted relations), and the preconditions the grasp violated as
        commanded, by name in library order.
    support : tuple[tuple[float, ...], ...]
        per failure, the fraction of runs that found each relation of D.
    falsifying : ndarray
        ``(F, P)`` x_f, absolute (robot base frame), metres.
    expansions, exhausted_runs : ndarray
        ``(F,)`` int: the search-region growths a failure needed, its runs that found nothing.
    explanation : tuple[str, ...]
        ``(F,)`` one sentence per failure.
    model_id : str
        the model's id (16 hex digits of its file's SHA-256).
    runs, alpha, samples, sigma, expansion, max_expansions : SearchParams' fields
        n, α, k_max, Σ (``(P,)``), r and the most growths: the search, the same on every row.
    seed : int
        the diagnosis seed.
    """

    parameter_names: tuple[str, ...]
    episode_id: tuple[str, ...]
    stamp: np.ndarray
    relations: tuple[tuple[str, ...], ...]
    support: tuple[tuple[float, ...], ...]
    falsifying: np.ndarray
    expansions: np.ndarray
    exhausted_runs: np.ndarray
    already_violated: tuple[tuple[str, ...], ...]
    explanation: tuple[str, ...]
    model_id: str
    runs: int
    alpha: float
    samples: int
    sigma: tuple[float, ...]
    expansion: float
    max_expansions: int
    seed: int

    def __len__(self) -> int:
        return len(self.episode_id)

    @property
    def schema(self) -> pa.Schema:
        return diagnoses_schema(self.parameter_names)

    def column(self, name: str) -> list:
        """One column as a list, by its name in the schema (``falsifying_x``, ``sigma_x``)."""
        n = len(self)
        for k, column in enumerate(falsifying_columns(self.parameter_names)):
            if name == column:
                return self.falsifying[:, k].tolist()
        for k, column in enumerate(sigma_columns(self.parameter_names)):
            if name == column:
                return [self.sigma[k]] * n
        if name in ("episode_id", "explanation"):
            return list(getattr(self, name))
        if name == "stamp":
            return self.stamp
        if name in ("relations", "support", "already_violated"):
            return [list(values) for values in getattr(self, name)]
        if name in ("expansions", "exhausted_runs"):
            return getattr(self, name).tolist()
        if name in ("model_id", "runs", "alpha", "samples", "expansion", "max_expansions", "seed"):
            return [getattr(self, name)] * n
        raise KeyError(name)

    def columns(self) -> dict[str, list]:
        """Column name -> its values, in the schema's order."""
        return {name: self.column(name) for name in self.schema.names}

    def __getitem__(self, name: str) -> list:
        # The old dict form: a column by its name.
        return self.column(name)

    def table(self) -> pa.Table:
        """The diagnoses table (its schema named after the parameters)."""
        schema = self.schema
        return pa.table(
            {f.name: pa.array(self.column(f.name), f.type) for f in schema}, schema=schema
        )


def diagnosis_rows(
    failures: Experiences,
    diagnoses: Diagnoses,
    expected: np.ndarray,
    model_file: ModelFile,
    search: SearchParams,
    seed: int,
) -> DiagnosisRows:
    """The rows of the diagnoses table, x_f made absolute (robot base frame).

    ``failures`` are the F failed experiences, ``diagnoses`` their diagnoses by the model of
    ``model_file``, ``expected`` ``(F, n_relations)`` the precondition values of their modes.
    """
    library = model_file.model.library
    names = library.names
    from execmodel.core.workflows import absolute_points

    absolute = absolute_points(library, diagnoses.falsifying, failures)
    params, half_sizes = library.parameters_of(failures)
    relations, support, standing, explanation = [], [], [], []
    for i in range(len(failures)):
        picked = np.flatnonzero(diagnoses.relations[i])
        relations.append(tuple(names[j] for j in picked))
        support.append(tuple(float(diagnoses.support[i, j]) for j in picked))
        standing.append(tuple(names[j] for j in np.flatnonzero(diagnoses.already_violated[i])))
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
    return DiagnosisRows(
        parameter_names=library.parameter_names,
        episode_id=tuple(failures.episode_id.tolist()),
        stamp=failures.stamp,
        relations=tuple(relations),
        support=tuple(support),
        falsifying=absolute,
        expansions=diagnoses.expansions,
        exhausted_runs=diagnoses.exhausted_runs,
        already_violated=tuple(standing),
        explanation=tuple(explanation),
        model_id=model_file.model_id,
        runs=search.runs,
        alpha=search.alpha,
        samples=search.samples,
        sigma=tuple(search.sigma),
        expansion=search.expansion,
        max_expansions=search.max_expansions,
        seed=seed,
    )
