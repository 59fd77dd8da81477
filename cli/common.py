"""Glue shared by the subcommands: experience arrays, option parsing, output tables."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from execmodel.formats.errors import InputError
from execmodel.formats.profile import HSR_HANDLE_GRASP, TopicProfile, read_profile

from . import report
from .parallel import IN_THIS_PROCESS, Workers
from .tasks import correct_in_chunks, diagnose_in_chunks, mapper_of

# numpy, core and the other formats are imported in the functions that use them, so that a
# command whose input is bad says so before it imports them.
if TYPE_CHECKING:
    import numpy as np
    from execmodel.core.batch import FailureBatch
    from execmodel.core.correction import Corrections
    from execmodel.core.diagnosis import Diagnoses
    from execmodel.core.evaluation import Evaluation
    from execmodel.core.model import ExecutionModel
    from execmodel.core.preconditions import PreconditionSet
    from execmodel.core.relations import RelationLibrary
    from execmodel.core.settings import SearchParams
    from execmodel.core.streams import FailureStreams
    from execmodel.formats.experiences import Experiences


@dataclasses.dataclass(frozen=True)
class LoggedFailures:
    """The labelled, non-synthetic failures of the logs: their rows, and the core's batch."""

    failures: Experiences
    batch: FailureBatch

    @property
    def params(self) -> np.ndarray:
        """``(F, 3)`` gripper relative to the box centre, metres."""
        return self.batch.params

    @property
    def half_sizes(self) -> np.ndarray:
        return self.batch.half_sizes

    @property
    def expected(self) -> np.ndarray:
        return self.batch.expected

    def take(self, rows) -> LoggedFailures:
        return LoggedFailures(self.failures.take(rows), self.batch.take(rows))

    def streams(self, seed: int, purpose: str) -> FailureStreams:
        """One random stream per failure, from the seed and its key (:func:`failure_keys`)."""
        from execmodel.core.streams import FailureStreams

        return FailureStreams(seed, failure_keys(self.failures), purpose)


def learned_from(model_file, paths: Sequence[Path]) -> bool:
    """Whether the model's F already counts the experiences of these files, for retraining.

    An exact F keeps its rows and skips the failures among them itself, so the answer does not
    matter and no file is hashed; a sparse F keeps none, and counts them when every file is one
    the model was made from (its SHA-256 in the provenance).
    """
    from execmodel.core.success_model import SparseSuccessModel
    from execmodel.formats.model_file import sha256_of

    if not isinstance(model_file.model.success_model, SparseSuccessModel):
        return True
    known = {entry.get("sha256") for entry in model_file.provenance.get("inputs", [])}
    return all(sha256_of(path) in known for path in paths)


def failure_keys(failures: Experiences) -> tuple[str, ...]:
    """What names each failure for its random stream: its time stamp (ns) and its episode id
    without the recording's start (:func:`~execmodel.formats.logs.name_alone`), as the ids were
    before the start became part of them, so that every failure keeps its draws.

    Not its numbers: the same attempt read from a recording and from a table agrees only to
    rounding.
    """
    from execmodel.formats.logs import name_alone

    stamps = failures.stamp.astype("datetime64[ns]").astype("int64").tolist()
    ids = failures.episode_id.tolist()
    return tuple(f"{stamp}|{name_alone(str(eid))}" for stamp, eid in zip(stamps, ids, strict=True))


def failure_batch(experiences: Experiences, model: ExecutionModel) -> LoggedFailures:
    """The model's action's labelled, non-synthetic failures."""
    from execmodel.core.batch import FailureBatch

    failures = experiences.take(experiences.failed & ~experiences.synthetic)
    params, half = failure_arrays(failures)
    required, expected = precondition_masks(model, failures.mode.tolist(), failures.source)
    batch = FailureBatch(model.library, params, half, model.thresholds, required, expected)
    return LoggedFailures(failures, batch)


def precondition_masks(
    model: ExecutionModel, modes: Sequence[str], sources: Sequence[str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The model's R_q for each row's mode; a mode it cannot serve is bad input in that row's
    file."""
    modes = list(modes)
    for mode in dict.fromkeys(modes):
        try:
            model.preconditions_for(mode)
        except KeyError as error:
            where = None if sources is None else sources[modes.index(mode)]
            raise InputError(where, error.args[0]) from None
    return model.precondition_masks(modes)


def of_action(experiences: Experiences, action: str) -> Experiences:
    """The rows of one action; other actions' rows are reported and left out."""
    mine = experiences.action == action
    others = sorted(set(experiences.action[~mine].tolist()))
    if others and not mine.any():
        raise InputError(
            experiences.source[0], f"no {action} attempts (the logs hold {', '.join(others)})"
        )
    if others:
        report.console.print(
            f"[yellow]Left out {int((~mine).sum())} rows of other actions ({', '.join(others)}); "
            f"this model is for {action}"
        )
    return experiences.take(mine)


def run_diagnosis(
    model: ExecutionModel,
    logged: LoggedFailures,
    search: SearchParams,
    seed: int,
    workers: Workers = IN_THIS_PROCESS,
) -> Diagnoses:
    """Algorithm 1 on every failure, each from its own stream of ``seed``, where ``workers``
    run, with a progress bar on a terminal."""
    streams = logged.streams(seed, "diagnosis")
    with report.progress("Diagnosing", len(logged.failures)) as advance:
        return diagnose_in_chunks(workers, logged.batch, search, streams, advance)


def failure_arrays(experiences: Experiences) -> tuple[np.ndarray, np.ndarray]:
    """``(params, half_sizes)``: gripper relative to the box centre, and half box sizes (N, 3)."""
    from execmodel.core.relations import centres_of, half_sizes_of

    return experiences.gripper - centres_of(experiences.boxes), half_sizes_of(experiences.boxes)


def parse_preconditions(
    text: str | None, library: RelationLibrary
) -> dict[str, PreconditionSet] | None:
    """``--preconditions``: ``name=0|1,...``, or a TOML file (see formats.preconditions_file)."""
    if text is None:
        return None
    from execmodel.core.preconditions import DEFAULT_MODE, PreconditionSet
    from execmodel.formats.preconditions_file import checked_preconditions, read_preconditions_toml

    path = Path(text)
    if text.endswith(".toml") or path.is_file():
        return read_preconditions_toml(path, library)
    values: dict[str, object] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or value.strip() not in ("0", "1"):
            raise InputError(None, f"--preconditions: expected name=0|1, found {item!r}")
        values[name.strip()] = value.strip() == "1"
    return {DEFAULT_MODE: PreconditionSet(checked_preconditions(values, library, None))}


def write_diagnoses(
    target: Path, columns: dict[str, list], failures: Experiences, frame: str
) -> None:
    """The diagnoses table as Parquet, or as MCAP with one 3D scene per failed attempt (the
    scenes are cheap to build, and the output module decides whether they are written)."""
    import numpy as np
    from execmodel.formats.diagnoses import diagnoses_table
    from execmodel.formats.outputs import write_diagnoses_output
    from execmodel.formats.scenes import attempt_scenes

    table = diagnoses_table(columns)
    falsifying = np.column_stack([columns[f"falsifying_{a}"] for a in "xyz"])
    falsifying[[not found for found in columns["relations"]]] = np.nan  # no x_f to draw
    scenes = attempt_scenes(failures, frame, columns["explanation"], falsifying)
    write_diagnoses_output(target, table, scenes)


def load_diagnoses_for(
    path: Path,
    failures: Experiences,
    library: RelationLibrary,
    model_id: str | None = None,
    force: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """D and x_f (relative to the box centre) of each failure, from a diagnoses file.

    Every failure must have a row; relation names must belong to the library. Diagnoses made
    with another model than ``model_id`` are bad input unless ``force``.
    """
    import numpy as np
    from execmodel.core.relations import centres_of
    from execmodel.formats.logs import read_diagnoses_file

    records = read_diagnoses_file(path)
    others = sorted(records.model_ids - {model_id}) if model_id else []
    if others and not force:
        raise InputError(
            path,
            f"made with model {others[0]}, not with this model ({model_id}); --force uses them "
            "anyway",
        )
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


def correction_words(failures: Experiences, corrections: Corrections) -> list[str]:
    """Per failure: "moved 14 mm back and 6 mm down; predicted success 0.82", or ""."""
    from execmodel.core.explain import explain_correction
    from execmodel.core.relations import centres_of

    params = failures.gripper - centres_of(failures.boxes)
    return [
        explain_correction(corrections.corrected[i] - params[i], corrections.predicted_success[i])
        if ok
        else ""
        for i, ok in enumerate(corrections.ok)
    ]


def write_synthetic(
    target: Path,
    failures: Experiences,
    corrections: Corrections,
    diagnosed: np.ndarray,
    falsifying: np.ndarray,
    frame: str,
) -> None:
    """Synthetic experiences as Parquet, or as MCAP with a 3D scene per failed attempt.

    ``falsifying`` is x_f relative to the box centre.
    """
    import numpy as np
    from execmodel.core.relations import centres_of
    from execmodel.formats.experiences import experiences_to_table, synthetic_experiences
    from execmodel.formats.outputs import write_synthetic_output
    from execmodel.formats.scenes import attempt_scenes

    centres = centres_of(failures.boxes)
    ok = corrections.ok
    synthetic = synthetic_experiences(failures, corrections.corrected + centres, ok)
    words = correction_words(failures, corrections)
    table = experiences_to_table(
        synthetic,
        {
            "predicted_success": corrections.predicted_success[ok],
            "correction": np.array(corrections.how, dtype=object)[ok],
            "explanation": np.array(words, dtype=object)[ok],
        },
        kind="synthetic",
    )
    labels = [
        word if made else f"not corrected: {why}"
        for word, made, why in zip(words, ok, corrections.reason, strict=True)
    ]
    found = np.asarray(diagnosed, dtype=bool).any(axis=1)
    points = np.where(found[:, None], falsifying + centres, np.nan)
    scenes = attempt_scenes(failures, frame, labels, points, corrections.corrected + centres)
    write_synthetic_output(target, table, scenes)


def propose_grasps(
    model: ExecutionModel,
    boxes: np.ndarray,
    rng: np.random.Generator,
    modes: Sequence[str] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Grasps the model proposes for detected boxes: absolute ``(N, 3)`` and accepted ``(N,)``."""
    from execmodel.core.preconditions import DEFAULT_MODE
    from execmodel.core.relations import centres_of, half_sizes_of
    from execmodel.core.sampling import sample_parameters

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


@dataclasses.dataclass(frozen=True)
class LoadedLogs:
    """What LOG... gave: the experiences, every file read, and per recording what was read and
    skipped (``skipped``: attempts per reason, summed, for every ``--json`` summary)."""

    experiences: Experiences
    files: list[Path]
    reports: list
    skipped: dict[str, int]


def load_logs(
    logs: Sequence[Path],
    profile_path: Path | None,
    salvage: bool,
    workers: Workers = IN_THIS_PROCESS,
) -> LoadedLogs:
    """Experiences from LOG... (Parquet and recordings) with a profile; reports what was
    skipped, on stderr."""
    profile = resolve_profile(profile_path)
    _check_named_files(logs)
    from execmodel.formats.logs import read_logs  # pyarrow, mcap, scipy: once the names pass

    if workers.scheduler is not None:  # cluster workers open the files from their own folder
        logs = [Path(log).absolute() for log in logs]
    read = read_logs(logs, profile, salvage, mapper_of(workers))
    report.extraction(read.reports)
    report.copies(read.copies)
    report.passed_over(read.passed_over)
    from execmodel.formats.recording import skipped_attempts

    return LoadedLogs(read.experiences, read.files, read.reports, skipped_attempts(read.reports))


def _check_named_files(logs: Sequence[Path]) -> None:
    """When LOG... names only files: the first error ``read_logs`` would report about them (a
    missing file, a result of ours that is no log, a pipe, a device, a file that is no log),
    found with ``formats.inputs`` alone, the same checks in the same order. Folders are left to
    ``read_logs``."""
    from execmodel.formats.inputs import expand_inputs, sniff_format

    if any(Path(log).is_dir() for log in logs):
        return
    for path in expand_inputs(logs):
        sniff_format(path)


def annotated_failures(
    batch: LoggedFailures, library: RelationLibrary
) -> tuple[LoggedFailures, np.ndarray]:
    """The failures that carry a ground-truth annotation, and ``(F, n_relations)`` bool truth.

    No annotated failure, or a relation name outside the library, is bad input naming the file
    and the first offending row (its index in that file and its episode id).
    """
    import numpy as np

    failures = batch.failures
    annotated = np.array([r is not None for r in failures.failure_relations], dtype=bool)
    if not annotated.any():
        where = failures.source[0] if len(failures) else None
        raise InputError(where, "no annotated failures (failure_relations) to score against")
    truth = np.zeros((len(failures), len(library.names)), dtype=bool)
    row_in_file: dict[str, int] = {}
    for i, relations in enumerate(failures.failure_relations):
        source = str(failures.source[i])
        row_in_file[source] = row_in_file.get(source, -1) + 1
        for name in relations or ():
            if name not in library.names:
                raise InputError(
                    source,
                    f"failure {failures.episode_id[i]!r} (failure {row_in_file[source]} of the "
                    f"file): unknown relation {name!r} in failure_relations",
                )
            truth[i, library.index(name)] = True
    rows = np.flatnonzero(annotated)
    return batch.take(rows), truth[rows]


def parse_values(text: str) -> list[float]:
    """``--values``: a list ``0.1,0.5,1`` or a range ``start:stop:count`` (inclusive, linear)."""
    import numpy as np

    try:
        if ":" in text:
            start, stop, count = text.split(":")
            n = int(count)
            if n < 1 or n > 100_000:
                raise ValueError
            values = np.linspace(float(start), float(stop), n).tolist()
        else:
            values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(
            None, f"--values: expected numbers a,b,c or start:stop:count, found {text!r}"
        ) from None
    if not values or not all(np.isfinite(values)):
        raise InputError(None, f"--values: no finite values in {text!r}")
    return values


def tuning_summary(tuned, failures: int) -> dict:
    """What ``tune`` chose and how well, for ``--json`` and the model's provenance."""

    def counts(c) -> dict:
        def number(value: float) -> float | None:
            return None if value != value else round(value, 6)

        return {
            "correct": c.correct,
            "false_positives": c.false_positives,
            "ground_truth": c.ground_truth,
            "recall": number(c.recall),
            "precision": number(c.precision),
            "f1": number(c.f1),
        }

    return {
        "objective": tuned.objective,
        "sigma_ratios": list(tuned.ratios),
        "alpha": tuned.alpha,
        "failures": failures,
        "folds": tuned.folds,
        "cross_validated": counts(tuned.cross_validated),
        "on_all_failures": counts(tuned.chosen),
    }


def usable_success_model(model: ExecutionModel, path: Path) -> None:
    """F of a model file can be evaluated; otherwise bad input naming the file."""
    try:
        model.success_model.check()
    except ValueError as error:
        raise InputError(path, f"unusable success model: {error}") from None


def learn_from(experiences: Experiences, files: Sequence[Path], given):
    """An execution model of the handle grasp from the logs' labelled real experiences, and
    those experiences; data that cannot make one is bad input naming the first file."""
    from execmodel.core.handle_grasp import HANDLE_GRASP
    from execmodel.core.model import learn_model
    from execmodel.core.success_model import fit_work

    experiences = of_action(experiences, HANDLE_GRASP.action)
    labelled = experiences.take(experiences.labelled & ~experiences.synthetic)
    params, half = failure_arrays(labelled)
    with report.progress("Fitting the success model", fit_work(len(labelled))) as advance:
        try:
            model = learn_model(
                HANDLE_GRASP,
                params,
                half,
                labelled.success,
                labelled.mode.tolist(),
                preconditions=given,
                progress=advance,
            )
        except ValueError as error:  # the data cannot make a model: say so of the logs
            raise InputError(files[0], str(error)) from None
    return model, labelled


def draw_failures(plot: Path, batch: LoggedFailures, relations, corrected=None) -> None:
    """``--plot``: the failed grasps around the normalised handle box, by diagnosed cause."""
    from execmodel.core.evaluation import causes_of
    from execmodel.core.handle_grasp import CAUSE_PHRASES
    from execmodel.formats.plots import write_diagnosis_figure

    causes = [(causes_of(names) or [""])[0] for names in relations]
    write_diagnosis_figure(
        plot,
        batch.params,
        batch.half_sizes,
        causes,
        CAUSE_PHRASES,
        corrected,
        title=f"{len(batch.failures)} failed grasps, by diagnosed cause",
    )


def correct_logged(
    model,
    logged: LoggedFailures,
    diagnosed,
    falsifying,
    correction,
    seed: int,
    workers: Workers = IN_THIS_PROCESS,
):
    """Corrections of the logged failures with the model's F (``correction`` None: defaults),
    each from its own stream of ``seed``, where ``workers`` run."""
    import numpy as np
    from execmodel.core.correction import CorrectionParams

    f = model.success_model
    return correct_in_chunks(
        workers,
        logged.batch,
        np.asarray(diagnosed, dtype=bool),
        np.asarray(falsifying, dtype=float),
        f,
        correction or CorrectionParams(),
        logged.streams(seed, "correction"),
        f.successes,
    )
