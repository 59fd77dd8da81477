"""The commands' results as files: diagnoses, corrections, predictions, sweeps, the nightly
folder. Each writer takes what a :mod:`execmodel.core.workflows` function returned and writes
it in the format the target's ending asks for (:mod:`.outputs`), atomically.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError

if TYPE_CHECKING:
    from execmodel.core.relations import RelationLibrary
    from execmodel.core.workflows import Corrected, Diagnosed, LoggedFailures, Nightly, Scores

    from .model_file import ModelFile


def write_diagnoses(
    target: Path, rows, failures: LoggedFailures, frame: str, foxglove_base: str | None = None
) -> None:
    """The diagnoses table as Parquet, JSON Lines, CSV or stdout, or as MCAP with one 3D scene
    per failed attempt (the scenes are cheap to build; the output module decides whether they
    are written). ``rows``: the diagnoses' :class:`~.diagnoses.DiagnosisRows`; with
    ``foxglove_base``, a ``foxglove_url`` column (:mod:`.foxglove`)."""
    from .foxglove import with_links
    from .outputs import write_diagnoses_output
    from .scenes import attempt_scenes

    library = failures.batch.library
    falsifying = scene_points(library, rows.falsifying, failures.failures.gripper)
    falsifying[[not found for found in rows.relations]] = np.nan  # no x_f to draw
    scenes = attempt_scenes(failures.failures, frame, list(rows.explanation), falsifying)
    table = with_links(rows.table(), foxglove_base, failures.failures.source.tolist())
    write_diagnoses_output(target, table, scenes, frame)


def write_corrections(
    target: Path, corrected: Corrected, frame: str, foxglove_base: str | None = None
) -> None:
    """The synthetic experiences of the corrections as a table, or as MCAP with a 3D scene per
    failed attempt (its grasp, x_f and the corrected grasp); with ``foxglove_base``, a
    ``foxglove_url`` column (:mod:`.foxglove`)."""
    from execmodel.core.workflows import absolute_points

    from .foxglove import with_links
    from .outputs import write_synthetic_output
    from .scenes import attempt_scenes

    failures = corrected.failures.failures
    library = corrected.failures.batch.library
    ok = corrected.corrections.ok
    table = with_links(corrections_table(corrected), foxglove_base, failures.source[ok].tolist())
    words, corrections = corrected.words, corrected.corrections
    gripper, _ = library.raw_of(corrections.corrected, failures)
    labels = [
        word if made else f"not corrected: {why}"
        for word, made, why in zip(words, ok, corrections.reason, strict=True)
    ]
    found = np.asarray(corrected.diagnosed, dtype=bool).any(axis=1)
    falsifying = absolute_points(library, corrected.falsifying, failures)
    points = scene_points(library, np.where(found[:, None], falsifying, np.nan), failures.gripper)
    scenes = attempt_scenes(failures, frame, labels, points, gripper)
    write_synthetic_output(target, table, scenes, frame)


def diagnosis_rows_of(found: Diagnosed, model_file: ModelFile, seed: int):
    """The diagnoses table of what ``diagnose`` found (:class:`~.diagnoses.DiagnosisRows`),
    each row naming the model file and the search settings and seed it was made with."""
    from .diagnoses import diagnosis_rows

    failures = found.failures
    return diagnosis_rows(
        failures.failures, found.diagnoses, failures.expected, model_file, found.search, seed
    )


def write_diagnosis_outputs(
    output: Path,
    plot: Path | None,
    found: Diagnosed,
    model_file: ModelFile,
    seed: int,
    frame: str,
    foxglove_base: str | None = None,
):
    """``diagnose``'s table (and with ``plot`` its figure, drawn first: a figure that cannot
    be drawn leaves no table); returns the rows written."""
    rows = diagnosis_rows_of(found, model_file, seed)
    if plot is not None:
        draw_failures(plot, found.failures, rows.relations, model_file.model.library)
    write_diagnoses(output, rows, found.failures, frame, foxglove_base)
    return rows


def write_correction_outputs(
    output: Path, plot: Path | None, done: Corrected, frame: str, foxglove_base: str | None = None
) -> None:
    """``correct``'s synthetic experiences (and with ``plot`` the figure of the failures and
    their corrections, drawn first)."""
    if plot is not None:
        from execmodel.core.workflows import relation_names

        library = done.failures.batch.library
        names = relation_names(library, done.diagnosed)
        draw_failures(plot, done.failures, names, library, done.corrections.corrected)
    write_corrections(output, done, frame, foxglove_base)


def diagnoses_file_reader(
    path: Path | None, model_file: ModelFile, force: bool
) -> Callable[[LoggedFailures], tuple[np.ndarray, np.ndarray]] | None:
    """``--diagnoses``: D and x_f of the failures to correct, read from the file when the
    correction asks (:func:`diagnoses_for`); None without a file (the failures are diagnosed)."""
    if path is None:
        return None
    library, model_id = model_file.model.library, model_file.model_id
    return lambda failures: diagnoses_for(path, failures, library, model_id, force)


def write_tuned_model(output: Path, model, tuned, failures: int, inputs: Sequence[Path]) -> None:
    """``tune``'s model; its provenance holds the settings chosen and their cross-validated
    counts on the ``failures`` annotated failures."""
    from .model_file import provenance, write_model
    from .summaries import tuning

    origin = provenance(inputs, "tune")
    origin["tuning"] = tuning(tuned, failures)
    write_model(output, model, origin)


def corrections_table(corrected: Corrected):
    """The corrections as synthetic experiences, one row per corrected failure, with what the
    reports need beside them: ``predicted_success``, ``correction`` (how it was found),
    ``explanation`` (what moved), and per action parameter ``failed_<name>`` and
    ``corrected_<name>``: the failed and the corrected value relative to the object's box
    (positions in metres from the box centre, angles in radians, scalars in their unit)."""
    from .experiences import experiences_to_table, synthetic_experiences

    failures, corrections = corrected.failures.failures, corrected.corrections
    library, ok = corrected.failures.batch.library, corrections.ok
    gripper, extra = library.raw_of(corrections.corrected, failures)
    synthetic = synthetic_experiences(failures, gripper, ok, extra or None)
    failed, _ = library.parameters_of(failures)
    columns = {
        "predicted_success": corrections.predicted_success[ok],
        "correction": np.array(corrections.how, dtype=object)[ok],
        "explanation": np.array(corrected.words, dtype=object)[ok],
    }
    for p, name in enumerate(library.parameter_names):
        columns[f"failed_{name}"] = failed[ok, p]
        columns[f"corrected_{name}"] = np.asarray(corrections.corrected, dtype=float)[ok, p]
    return experiences_to_table(synthetic, columns, kind="synthetic")


def positions_of(library: RelationLibrary) -> list[int]:
    """The columns of the parameters that are positions: what a 3D scene draws."""
    return [p for p, parameter in enumerate(library.parameters) if parameter.kind == "position"]


def scene_points(library: RelationLibrary, points: np.ndarray, gripper: np.ndarray) -> np.ndarray:
    """``(N, 3)`` what a 3D scene draws of ``(N, P)`` absolute parameter values: the attempt's
    ``(N, 3)`` gripper with each position parameter's axis set to its value (NaN, nothing
    drawn, for a library without positions or a row of NaN)."""
    points = np.asarray(points, dtype=float)
    positions = positions_of(library)
    if not positions:
        return np.full((len(points), 3), np.nan)
    drawn = np.array(gripper, dtype=float)
    for p in positions:
        drawn[:, library.parameters[p].axis] = points[:, p]
    drawn[np.isnan(points[:, positions]).any(axis=1)] = np.nan
    return drawn


def write_predictions(target: Path, scores: Scores) -> None:
    """One row per experience: its id, F, F's predictive std, whether R holds, its outcome."""
    import pyarrow as pa

    from .experiences import with_kind
    from .outputs import write_rows

    e = scores.experiences
    labels = [bool(s) if known else None for s, known in zip(e.success, e.labelled, strict=True)]
    table = pa.table(
        {
            "episode_id": pa.array(e.episode_id.tolist(), pa.string()),
            "predicted_success": pa.array(scores.success, pa.float64()),
            "predicted_std": pa.array(scores.spread, pa.float64()),
            "preconditions_hold": pa.array(scores.holds, pa.bool_()),
            "success": pa.array(labels, pa.bool_()),
        }
    )
    write_rows(target, with_kind(table, "predictions"))


def draw_failures(
    plot: Path,
    failures: LoggedFailures,
    relations: Sequence[Sequence[str]],
    library: RelationLibrary,
    corrected: np.ndarray | None = None,
) -> None:
    """``--plot``: the failures around the box in mm by diagnosed cause, every cause counted as
    the diagnoses table counts it, and the corrections (``(N, P)``, relative) where given."""
    from .plots import write_diagnosis_figure

    write_diagnosis_figure(
        plot,
        library,
        failures.params,
        failures.half_sizes,
        relations,
        corrected,
        title=f"{len(failures):,} failed {library.action} attempts, by diagnosed cause",
    )


def write_sweep(output: Path, plot: Path | None, swept, parameter: str, repeats: int) -> None:
    """A sweep's table and, with ``plot``, the paper's Fig. 3: both or neither.
    ``swept``: what :func:`execmodel.core.workflows.sweep` returned."""
    from .atomic import atomic_outputs
    from .plots import write_sweep_figure
    from .tables import sweep_table, write_table

    data, chosen, rows = swept
    targets = [output] if plot is None else [output, plot]
    with atomic_outputs(targets) as temporary:
        write_table(temporary[0], sweep_table(rows), like=output)
        if plot is not None:
            correct = np.array([r.counts.correct for r in rows]).reshape(len(chosen), repeats)
            wrong = np.array([r.counts.false_positives for r in rows]).reshape(len(chosen), -1)
            write_sweep_figure(
                temporary[1],
                parameter,
                chosen,
                correct,
                wrong,
                int(data.truth.sum()),
                title=f"{len(data.failures)} annotated failures",
            )


def diagnoses_for(
    path: Path,
    failures: LoggedFailures,
    library: RelationLibrary,
    model_id: str | None = None,
    force: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """D and x_f (relative to the box centre) of each failure, from a diagnoses file.

    Every failure must have a row; relation names must belong to the library. Diagnoses made
    with another model than ``model_id`` are bad input unless ``force``.
    """
    from .logs import read_diagnoses_file

    records = read_diagnoses_file(path, library)
    others = sorted(records.model_ids - {model_id}) if model_id else []
    if others and not force:
        raise InputError(
            path,
            f"made with model {others[0]}, not with this model ({model_id}); --force uses them "
            "anyway",
        )
    from execmodel.core.workflows import relative_points

    rows = failures.failures
    row_of = {eid: i for i, eid in enumerate(records.episode_id.tolist())}
    diagnosed = np.zeros((len(rows), len(library.relations)), dtype=bool)
    points = np.zeros((len(rows), library.n_parameters))
    for i, eid in enumerate(rows.episode_id.tolist()):
        if eid not in row_of:
            raise InputError(path, f"no diagnosis for failed episode {eid!r}")
        row = row_of[eid]
        for name in records.relations[row]:
            if name not in library.names:
                raise InputError(path, f"row {row}: unknown relation {name!r}")
            diagnosed[i, library.index(name)] = True
        points[i] = records.falsifying[row]
    return diagnosed, relative_points(library, points, rows)


#: What ``run`` writes into its folder besides report.md, the model only when it learned one.
NIGHTLY_OUTPUTS = ("model.json", "diagnoses.parquet", "corrections.parquet", "retrained.json")


#: The names of a verified retrained model (``run --verify-against``): whether it passed.
VERIFIED_NAMES = {True: "retrained.promoted.json", False: "retrained.refused.json"}


def nightly_targets(
    folder: Path, learned: bool, plot: Path | None, verifying: bool = False
) -> dict[str, Path]:
    """``run``'s outputs by name (the keys :func:`write_nightly` takes): the files of
    :data:`NIGHTLY_OUTPUTS` in ``folder`` (the model only when ``learned``), report.md,
    report.html, and ``plot`` when given; ``verifying``: both of :data:`VERIFIED_NAMES` in
    place of retrained.json (checked before any work; :func:`verified_targets` keeps one)."""
    names = NIGHTLY_OUTPUTS[0 if learned else 1 :] + ("report.md", "report.html")
    targets = {name: folder / name for name in names}
    if verifying:
        del targets["retrained.json"]
        targets.update({name: folder / name for name in VERIFIED_NAMES.values()})
    if plot is not None:
        targets["plot"] = plot
    return targets


def verified_targets(targets: Mapping[str, Path], nightly: Nightly) -> dict[str, Path]:
    """The outputs to write once the gate has spoken: the retrained model under the name of
    its verdict (the key stays ``retrained.json``)."""
    if nightly.verdict is None:
        return dict(targets)
    kept = {k: v for k, v in targets.items() if k not in VERIFIED_NAMES.values()}
    kept["retrained.json"] = targets[VERIFIED_NAMES[nightly.verdict.promote]]
    return kept


def write_nightly(
    targets: Mapping[str, Path],
    nightly: Nightly,
    model_file: ModelFile,
    provenance: dict,
    frame: str,
    seed: int,
    summary: dict,
    logs,
    foxglove_base: str | None = None,
) -> ModelFile:
    """Every output of ``run``, or none of them: ``targets`` maps ``model.json`` (when the
    model was learned), ``diagnoses.parquet``, ``corrections.parquet``, ``retrained.json``,
    ``report.md``, ``report.html`` and ``plot`` (optional) to their paths; ``logs`` has the
    ``files`` and extraction ``reports`` the reports name; ``foxglove_base`` adds the
    ``foxglove_url`` column to the tables and links to the page. Returns the model file (with
    its id when it was written here, which the diagnoses carry)."""
    from .atomic import atomic_outputs
    from .foxglove import with_links
    from .html_report import night_line, night_of_run, nightly_page
    from .model_file import ModelFile, write_model
    from .nightly_report import nightly_markdown

    failures = nightly.diagnosed.failures
    library = nightly.model.library
    with atomic_outputs(list(targets.values())) as temporary:
        written = dict(zip(targets, temporary, strict=True))
        if "model.json" in written:
            sha = write_model(written["model.json"], model_file.model, model_file.provenance)
            model_file = ModelFile(model_file.model, model_file.provenance, sha)
        rows = diagnosis_rows_of(nightly.diagnosed, model_file, seed)
        write_diagnoses(written["diagnoses.parquet"], rows, failures, frame, foxglove_base)
        write_corrections(written["corrections.parquet"], nightly.corrected, frame, foxglove_base)
        write_model(written["retrained.json"], nightly.retrained, provenance)
        phrases = dict(library.cause_phrases)
        night = night_of_run(summary, logs)
        figure = None
        if "plot" in targets:  # the link from the report's folder to the figure
            folder = Path(targets["report.md"]).absolute().parent
            figure = Path(os.path.relpath(Path(targets["plot"]).absolute(), folder)).as_posix()
        markdown = nightly_markdown(
            summary, rows, logs.files, logs.reports, phrases, figure, night_line(night)
        )
        written["report.md"].write_text(markdown)
        if "report.html" in written:
            sources = failures.failures.source.tolist()
            ok = nightly.corrected.corrections.ok
            page = nightly_page(
                with_links(rows.table(), foxglove_base, sources),
                with_links(
                    corrections_table(nightly.corrected),
                    foxglove_base,
                    failures.failures.source[ok].tolist(),
                ),
                library,
                night,
                seed,
            )
            written["report.html"].write_text(page, encoding="utf-8")
        if "plot" in written:
            corrected = nightly.corrected.corrections.corrected
            draw_failures(written["plot"], failures, rows.relations, library, corrected)
    if nightly.verdict is not None:  # last night's model of the other verdict must not stay
        folder = Path(targets["retrained.json"]).parent
        (folder / VERIFIED_NAMES[not nightly.verdict.promote]).unlink(missing_ok=True)
    return model_file
