"""Glue shared by the subcommands: experience arrays, option parsing, output tables."""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from execmodel.core.correction import Corrections
from execmodel.core.diagnosis import Diagnoses, SearchParams, diagnose_failures
from execmodel.core.evaluation import Evaluation
from execmodel.core.explain import explain_diagnosis
from execmodel.core.model import ExecutionModel
from execmodel.core.preconditions import DEFAULT_MODE, PreconditionSet
from execmodel.core.relations import RelationLibrary, centres_of, half_sizes_of
from execmodel.core.sampling import sample_parameters
from execmodel.formats.diagnoses import diagnoses_table
from execmodel.formats.errors import InputError
from execmodel.formats.experiences import (
    Experiences,
    experiences_to_table,
    read_handle_table,
    write_parquet,
)
from execmodel.formats.inputs import check_output
from execmodel.formats.logs import read_diagnoses_file, read_logs
from execmodel.formats.mcap_results import (
    AttemptScene,
    write_diagnoses_mcap,
    write_experiences_mcap,
)
from execmodel.formats.mcap_session import write_session_mcap
from execmodel.formats.model_file import ModelFile
from execmodel.formats.profile import HSR_HANDLE_GRASP, TopicProfile, read_profile

from . import report

check_output_path = check_output
read_handles = read_handle_table


@dataclasses.dataclass(frozen=True)
class FailureBatch:
    """The labelled, non-synthetic failures of the logs, as the core functions take them."""

    failures: Experiences
    params: np.ndarray  # (F, 3) gripper relative to the box centre, metres
    half_sizes: np.ndarray  # (F, 3)
    required: np.ndarray  # (F, n_relations) preconditions of each failure's mode
    expected: np.ndarray


def failure_batch(experiences: Experiences, model: ExecutionModel) -> FailureBatch:
    """The model's action's labelled, non-synthetic failures."""
    failures = experiences.take(experiences.failed & ~experiences.synthetic)
    params, half = failure_arrays(failures)
    required, expected = precondition_masks(model, failures.mode.tolist())
    return FailureBatch(failures, params, half, required, expected)


def precondition_masks(
    model: ExecutionModel, modes: Sequence[str]
) -> tuple[np.ndarray, np.ndarray]:
    """The model's R_q for each row's mode; a mode it cannot serve is bad input."""
    try:
        return model.precondition_masks(modes)
    except KeyError as error:
        raise InputError(None, error.args[0]) from None


def of_action(experiences: Experiences, action: str) -> Experiences:
    """The rows of one action; other actions' rows are reported and left out."""
    mine = experiences.action == action
    others = sorted(set(experiences.action[~mine].tolist()))
    if others:
        report.console.print(
            f"[yellow]Left out {int((~mine).sum())} rows of other actions ({', '.join(others)}); "
            f"this model is for {action}"
        )
    return experiences.take(mine)


def run_diagnosis(
    model: ExecutionModel, batch: FailureBatch, search: SearchParams, rng: np.random.Generator
) -> Diagnoses:
    """Algorithm 1 on every failure, with a progress bar on a terminal."""
    with report.progress("Diagnosing", len(batch.failures)) as advance:
        return diagnose_failures(
            model.library, batch.params, batch.half_sizes, model.thresholds,
            batch.required, batch.expected, search, rng, progress=advance,
        )  # fmt: skip


def failure_arrays(experiences: Experiences) -> tuple[np.ndarray, np.ndarray]:
    """``(params, half_sizes)``: gripper relative to the box centre, and half box sizes (N, 3)."""
    return experiences.gripper - centres_of(experiences.boxes), half_sizes_of(experiences.boxes)


def parse_preconditions(
    text: str | None, library: RelationLibrary
) -> dict[str, PreconditionSet] | None:
    """``name=0|1,...`` or a TOML file (``[preconditions]`` table, or ``[preconditions.MODE]``)."""
    if text is None:
        return None
    path = Path(text)
    if text.endswith(".toml") or path.is_file():
        try:
            document = tomllib.loads(path.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
            raise InputError(path, f"cannot read preconditions: {error}") from None
        table = document.get("preconditions", document)
        if table and all(isinstance(v, dict) for v in table.values()):
            modes = {mode: _check(values, library, path) for mode, values in table.items()}
        else:
            modes = {DEFAULT_MODE: _check(table, library, path)}
        return {mode: PreconditionSet(values) for mode, values in modes.items()}
    values: dict[str, object] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or value.strip() not in ("0", "1"):
            raise InputError(None, f"--preconditions: expected name=0|1, found {item!r}")
        values[name.strip()] = value.strip() == "1"
    return {DEFAULT_MODE: PreconditionSet(_check(values, library, None))}


def _check(values: dict, library: RelationLibrary, path: Path | None) -> dict[str, bool]:
    checked = {}
    for name, value in values.items():
        if name not in library.names:
            raise InputError(path, f"--preconditions: unknown relation {name!r}")
        if isinstance(value, bool) or value in (0, 1):
            checked[name] = bool(value)
        else:
            raise InputError(path, f"--preconditions: {name} must be 0 or 1, found {value!r}")
    return checked


def diagnose_table_columns(
    failures: Experiences,
    diagnoses: Diagnoses,
    expected: np.ndarray,
    model_file: ModelFile,
    search: SearchParams,
    seed: int,
) -> dict[str, list]:
    """Columns of the diagnoses table (SPEC), x_f made absolute (robot base frame)."""
    library = model_file.model.library
    names = library.names
    centres = centres_of(failures.boxes)
    absolute = diagnoses.falsifying + centres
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


def write_diagnoses(
    target: Path, columns: dict[str, list], failures: Experiences, frame: str
) -> None:
    """The diagnoses table as Parquet, or as MCAP with one 3D scene per failed attempt."""
    table = diagnoses_table(columns)
    if target.suffix.lower() != ".mcap":
        write_parquet(table, target)
        return
    falsifying = np.column_stack([columns[f"falsifying_{a}"] for a in "xyz"])
    scenes = [
        _scene(failures, i, frame, falsifying[i] if columns["relations"][i] else None, None,
               columns["explanation"][i])  # fmt: skip
        for i in range(len(failures))
    ]
    write_diagnoses_mcap(target, table, scenes)


def _scene(
    failures: Experiences,
    i: int,
    frame: str,
    falsifying: np.ndarray | None,
    corrected: np.ndarray | None,
    label: str,
) -> AttemptScene:
    return AttemptScene(
        episode_id=str(failures.episode_id[i]),
        stamp_ns=int(failures.stamp[i].astype("datetime64[ns]").astype(np.int64)),
        frame=frame,
        box=failures.boxes[i],
        failed=failures.gripper[i],
        falsifying=falsifying,
        corrected=corrected,
        label=label,
    )


def load_diagnoses_for(
    path: Path, failures: Experiences, library: RelationLibrary
) -> tuple[np.ndarray, np.ndarray]:
    """D and x_f (relative to the box centre) of each failure, from a diagnoses file.

    Every failure must have a row; relation names must belong to the library.
    """
    records = read_diagnoses_file(path)
    row_of = {eid: i for i, eid in enumerate(records.episode_id.tolist())}
    diagnosed = np.zeros((len(failures), len(library.relations)), dtype=bool)
    falsifying = np.zeros((len(failures), library.n_parameters))
    centres = centres_of(failures.boxes)
    for i, eid in enumerate(failures.episode_id.tolist()):
        if eid not in row_of:
            raise InputError(path, f"no diagnosis for failed episode {eid!r}")
        row = row_of[eid]
        for name in records.relations[row]:
            if name not in library.names:
                raise InputError(path, f"row {row}: unknown relation {name!r}")
            diagnosed[i, library.index(name)] = True
        falsifying[i] = records.falsifying[row] - centres[i]
    return diagnosed, falsifying


def synthetic_experiences(
    failures: Experiences, corrections: Corrections
) -> tuple[Experiences, np.ndarray]:
    """The corrected experiences (SPEC): success true, synthetic, linked to their failure."""
    ok = corrections.ok
    rows = failures.take(ok)
    centres = centres_of(rows.boxes)
    n = len(rows)
    synthetic = Experiences(
        episode_id=np.array([f"{eid}/corrected" for eid in rows.episode_id], dtype=object),
        stamp=rows.stamp,
        action=rows.action,
        object_type=rows.object_type,
        gripper=corrections.corrected[ok] + centres,
        boxes=rows.boxes,
        success=np.ones(n, dtype=bool),
        labelled=np.ones(n, dtype=bool),
        mode=rows.mode,
        failure_relations=(None,) * n,
        synthetic=np.ones(n, dtype=bool),
        source_episode_id=rows.episode_id.copy(),
        source=rows.source,
    )
    return synthetic, corrections.predicted_success[ok]


def write_synthetic(
    target: Path,
    failures: Experiences,
    corrections: Corrections,
    diagnosed: np.ndarray,
    falsifying: np.ndarray,
    frame: str,
) -> int:
    """Synthetic experiences as Parquet, or as MCAP with a 3D scene per failed attempt.

    ``falsifying`` is x_f relative to the box centre. Returns the number of rows written.
    """
    synthetic, predicted = synthetic_experiences(failures, corrections)
    table = experiences_to_table(synthetic, {"predicted_success": predicted})
    if target.suffix.lower() != ".mcap":
        write_parquet(table, target)
        return len(synthetic)
    centres = centres_of(failures.boxes)
    scenes = []
    for i in range(len(failures)):
        found = bool(np.any(diagnosed[i]))
        ok = corrections.reason[i] == ""
        label = (
            f"corrected: F = {corrections.predicted_success[i]:.2f}"
            if ok
            else f"not corrected: {corrections.reason[i]}"
        )
        scenes.append(
            _scene(failures, i, frame, falsifying[i] + centres[i] if found else None,
                   corrections.corrected[i] + centres[i] if ok else None, label)  # fmt: skip
        )
    write_experiences_mcap(target, table, scenes)
    return len(synthetic)


def simulated_experiences(
    detected_boxes: np.ndarray,
    commanded: np.ndarray,
    success: np.ndarray,
    failure_relations: Sequence[tuple[str, ...]],
    start_ns: int,
    period_ns: int,
    prefix: str = "sim",
) -> Experiences:
    """Experience rows for simulated attempts, one every ``period_ns`` from ``start_ns``."""
    n = len(success)
    return Experiences(
        episode_id=np.array([f"{prefix}-{i:05d}" for i in range(n)], dtype=object),
        stamp=(start_ns + period_ns * np.arange(n, dtype=np.int64)).astype("datetime64[ns]"),
        action=np.full(n, "grasp_handle", dtype=object),
        object_type=np.full(n, "DrawerHandle", dtype=object),
        gripper=np.asarray(commanded, dtype=float),
        boxes=np.asarray(detected_boxes, dtype=float),
        success=np.asarray(success, dtype=bool),
        labelled=np.ones(n, dtype=bool),
        mode=np.full(n, "", dtype=object),
        failure_relations=tuple(
            None if s else tuple(r) for s, r in zip(success, failure_relations, strict=True)
        ),
        synthetic=np.zeros(n, dtype=bool),
        source_episode_id=np.full(n, None, dtype=object),
        source=np.full(n, "", dtype=object),
    )


def propose_grasps(
    model: ExecutionModel,
    boxes: np.ndarray,
    rng: np.random.Generator,
    modes: Sequence[str] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Grasps the model proposes for detected boxes: absolute ``(N, 3)`` and accepted ``(N,)``."""
    half = half_sizes_of(boxes)
    modes = [DEFAULT_MODE] * len(boxes) if modes is None else list(modes)
    required, expected = precondition_masks(model, modes)
    try:
        proposals = sample_parameters(
            model.library, model.success_model, half, model.thresholds, required, expected, rng
        )
    except ValueError as error:
        raise InputError(None, f"cannot sample from the model: {error}") from None
    return proposals.params + centres_of(boxes), proposals.accepted


def proposal_experiences(
    handles: Experiences, commanded: np.ndarray, accepted: np.ndarray
) -> Experiences:
    """Proposed grasps in the experience schema, outcome unknown, one per accepted handle."""
    rows = handles.take(accepted)
    return dataclasses.replace(rows, gripper=commanded[accepted])


def write_experience_log(
    target: Path, experiences: Experiences, other_boxes: list[np.ndarray] | None = None
) -> None:
    """Experiences as Parquet, or as a ROS 2 MCAP recording, by the target's ending."""
    if target.suffix.lower() == ".mcap":
        write_session_mcap(target, experiences, other_boxes)
    else:
        write_parquet(experiences_to_table(experiences), target)


def evaluation_summary(result: Evaluation) -> dict:
    """The ``evaluate --json`` summary."""

    def number(value: float) -> float | None:
        return None if value != value else round(value, 6)  # NaN -> null

    return {
        "failures": result.failures,
        "ground_truth": result.ground_truth,
        "correct": result.correct,
        "false_positives": result.false_positives,
        "recall": number(result.recall),
        "precision": number(result.precision),
        "missing_diagnoses": result.missing,
        "by_category": {
            cause: {
                "failures": c.failures,
                "ground_truth": c.ground_truth,
                "correct": c.correct,
                "recall": number(c.recall),
            }
            for cause, c in result.by_category.items()
        },
        "false_positives_by_relation": dict(result.false_positives_by_relation),
    }


def resolve_profile(profile_path: Path | None) -> TopicProfile:
    """The built-in hsr-handle-grasp profile, or the user's TOML profile."""
    return HSR_HANDLE_GRASP if profile_path is None else read_profile(profile_path)


def load_logs(
    logs: Sequence[Path],
    profile_path: Path | None,
    salvage: bool,
    with_reports: bool = False,
):
    """Experiences from LOG... (Parquet and MCAP) with a profile; reports what was skipped.

    Returns ``(experiences, files)``, plus the per-recording reports when ``with_reports``.
    """
    profile = resolve_profile(profile_path)
    experiences, files, reports = read_logs(logs, profile, salvage)
    report.extraction(reports)
    if with_reports:
        return experiences, files, reports
    return experiences, files
