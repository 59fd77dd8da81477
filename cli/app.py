"""The ``execmodel`` command line.

Each command parses its options, reads its inputs through ``formats``, calls one function of
``core.workflows``, writes the result through ``formats`` and reports it (``cli.report``: the
report on stderr, the ``--json`` summary on stdout). Bad input and settings out of bounds are
exit 2 with one line, mapped in :func:`main` alone.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from execmodel.core.settings import (
    CorrectionParams,
    GateThresholds,
    LearnSettings,
    SearchParams,
    SimulationSettings,
    SweepSettings,
    TuneSettings,
)
from execmodel.formats import summaries, terminal_report
from execmodel.formats.errors import InputError, bad_input_errors, bad_input_line

from . import options as opt
from . import report
from .wiring import (
    begin,
    counts_sources,
    emit_json,
    execution,
    load_logs,
    model_and_logs,
    row_output,
    target,
)

if TYPE_CHECKING:
    from execmodel.formats.logs import LogsRead

app = typer.Typer(
    name="execmodel",
    help="Diagnose failed robot grasps and correct them, from recorded logs.",
    invoke_without_command=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

#: Simulated sessions start at 2026-01-05T09:00:00Z, so the same seed gives the same bytes.
SIMULATION_EPOCH_NS = 1_767_603_600 * 10**9


@app.callback()
def _options(
    context: typer.Context,
    version: Annotated[
        bool,
        typer.Option("--version", is_eager=True, help="Print the version and exit."),
    ] = False,
) -> None:
    """Diagnose failed robot grasps and correct them, from recorded logs.

    The nightly job in one command: execmodel run LOG... -o nightly/ (and execmodel verify
    before a retrained model goes on the robot).
    """
    if version:
        from importlib.metadata import version as installed

        typer.echo(f"execmodel {installed('execmodel')}")
        raise typer.Exit()
    if context.invoked_subcommand is None:  # plain `execmodel`: the help, as help
        typer.echo(context.get_help())
        raise typer.Exit()


def simulate(
    outputs: Annotated[
        list[Path],
        typer.Option(
            "--output", "-o", metavar="FILE", help="Log to write (.parquet or .mcap); may repeat."
        ),
    ],
    episodes: Annotated[int, typer.Option(help="Number of attempts.", metavar="N")] = 100,
    seed: opt.Seed = 0,
    policy: Annotated[
        str,
        typer.Option(
            help="'random' (the paper's experiment 1) or a model file to execute.", metavar="TEXT"
        ),
    ] = "random",
    handles_seed: Annotated[
        int | None,
        typer.Option(
            min=0, help="Seed of the objects alone (same objects, other policy).", metavar="N"
        ),
    ] = None,
    action: opt.ActionOption = None,
    force: opt.ForceFlag = False,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Simulate HSR-like attempts with ground-truth causes of failure. Drawer-handle grasps,
    or object grasps and drawer pulls with --action grasp_object|pull.

    Example: execmodel simulate -o session.parquet -o session.mcap --episodes 100 --seed 1
    """
    begin(quiet)
    SimulationSettings(episodes=episodes)
    model_path = None if policy == "random" else Path(policy)
    for output in outputs:
        target(output, "session", [model_path], force)
    from execmodel.core.actions import DEFAULT_ACTION
    from execmodel.core.workflows import simulated_session
    from execmodel.formats.library_file import action_option
    from execmodel.formats.model_file import read_usable_model
    from execmodel.formats.outputs import write_sessions

    library = action_option(action)
    model = None if model_path is None else read_usable_model(model_path).model
    name = library.action if library else (model.action if model else DEFAULT_ACTION)
    experiences, others = simulated_session(
        name, episodes, seed, handles_seed, model, SIMULATION_EPOCH_NS, outputs[0].stem
    )
    write_sessions(outputs, experiences, others)
    report.show(terminal_report.simulated(experiences, episodes, outputs))
    emit_json(as_json, summaries.simulated(experiences, episodes, outputs))


def sample(
    model_path: opt.ModelOption,
    handles_path: Annotated[
        Path,
        typer.Option("--handles", help="Experiences or detected handles (any log).", metavar="LOG"),
    ],
    output: opt.ProposalsOutput,
    seed: opt.Seed = 0,
    force: opt.ForceFlag = False,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Propose grasps for detected handles from a model. It draws around its successful
    experiences, with the success model's predictive spread, kept once the preconditions hold.

    Example: execmodel sample -m model.json --handles detected.parquet -o proposals.parquet
    """
    begin(quiet)
    from execmodel.formats.model_file import read_usable_model

    model = read_usable_model(model_path).model
    target(output, "proposals", [model_path, handles_path], force)
    from execmodel.core.workflows import sample as propose
    from execmodel.formats.experiences import proposal_experiences
    from execmodel.formats.logs import read_handles
    from execmodel.formats.outputs import write_experiences

    handles = read_handles(handles_path)
    commanded, extra, accepted = propose(model, handles, seed)
    rows = proposal_experiences(handles, commanded, accepted, extra)
    write_experiences(output, rows, "proposals")
    report.show(terminal_report.sampled(len(handles), len(rows), output))
    emit_json(as_json, summaries.sampled(len(handles), len(rows), output))


def predict(
    logs: opt.Logs,
    model_path: opt.ModelOption,
    output: opt.RowsOutput,
    profile: opt.ProfileOption = None,
    salvage: opt.SalvageFlag = False,
    jobs: opt.JobsOption = 1,
    scheduler: opt.SchedulerOption = None,
    force: opt.ForceFlag = False,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Score planned or recorded grasps with the model. F, its predictive std, and whether
    the preconditions hold, one row per experience.

    Example: execmodel predict planned_grasps.parquet -m model.json -o - | jq .predicted_success
    """
    begin(quiet)
    where = execution(jobs, scheduler)
    model_file, loaded = model_and_logs(model_path, logs, profile, salvage, where, usable=True)
    row_output(output, [*loaded.files, model_path], as_json, force=force)
    from execmodel.core.workflows import score
    from execmodel.formats.results import write_predictions

    model = model_file.model
    scores = score(model, loaded.experiences, where)
    report.show(terminal_report.left_out(scores.left_out, model.action))
    write_predictions(output, scores)
    report.show(terminal_report.predicted(scores, output))
    emit_json(as_json, summaries.predicted(scores, output, loaded.skipped))


def evaluate(
    diagnoses_path: Annotated[Path, typer.Argument(metavar="DIAGNOSES", help="Diagnoses file.")],
    truth: Annotated[
        list[Path],
        typer.Option("--truth", help="Logs with the ground-truth annotations.", metavar="FILE"),
    ],
    profile: opt.ProfileOption = None,
    salvage: opt.SalvageFlag = False,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Count diagnosed relations against the annotated ones. The paper's accounting, by
    relation (a failure may have several): ground truth, correctly identified, false positives.

    Example: execmodel evaluate diagnoses.parquet --truth session.parquet
    """
    begin(quiet)
    loaded = load_logs(truth, profile, salvage)
    from execmodel.core.workflows import evaluate as evaluate_logged
    from execmodel.core.workflows import library_of
    from execmodel.formats.logs import read_diagnoses_file

    library = library_of(loaded.experiences)
    records = read_diagnoses_file(diagnoses_path, library)
    ids = records.episode_id.tolist()
    result = evaluate_logged(loaded.experiences, library, ids, records.relations)
    report.show(terminal_report.evaluated(result, dict(library.cause_phrases)))
    emit_json(as_json, summaries.evaluated(result, loaded.skipped))


def extract(
    logs: opt.Logs,
    output: opt.ExperiencesOutput,
    profile: opt.ProfileOption = None,
    action: opt.ActionOption = None,
    salvage: opt.SalvageFlag = False,
    jobs: opt.JobsOption = 1,
    scheduler: opt.SchedulerOption = None,
    force: opt.ForceFlag = False,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Read robot logs into one experience table. MCAP, ROS 1 .bag, rosbag2 folders, Parquet.

    Example: execmodel extract /data/hsr/2026-12-13/ -o experiences.parquet
    """
    begin(quiet)
    from execmodel.formats.library_file import action_option

    library = action_option(action)
    name = library.action if library else None
    loaded = load_logs(logs, profile, salvage, execution(jobs, scheduler), name)
    row_output(output, loaded.files, as_json, force=force, kind="experiences")
    from execmodel.core.workflows import one_action
    from execmodel.formats.outputs import write_experiences

    kept = one_action(loaded.experiences, name)
    write_experiences(output, kept.rows, "experiences")
    report.show(terminal_report.extracted(kept, output))
    emit_json(as_json, summaries.extracted(kept, loaded, output))


def learn(
    logs: opt.Logs,
    output: opt.ModelOutput,
    preconditions: opt.PreconditionsOption = None,
    profile: opt.ProfileOption = None,
    action: opt.ActionOption = None,
    kernel: opt.KernelOption = LearnSettings.kernel,
    salvage: opt.SalvageFlag = False,
    force: opt.ForceFlag = False,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Learn an execution model from labelled experiences. Its preconditions and F.

    Example: execmodel learn experiences.parquet --preconditions paper.toml -o model.json
    """
    begin(quiet)
    LearnSettings(kernel=kernel)
    from execmodel.formats.library_file import action_option

    chosen = action_option(action)
    loaded = load_logs(logs, profile, salvage, action=chosen.action if chosen else None)
    target(output, "model", loaded.files, force)
    from execmodel.core.workflows import learn as learn_model
    from execmodel.core.workflows import library_of
    from execmodel.formats.model_file import provenance, write_model
    from execmodel.formats.preconditions_file import parse_preconditions_option

    library = chosen or library_of(loaded.experiences)
    given = parse_preconditions_option(preconditions, library)
    learned = learn_model(loaded.experiences, library, given, execution(), kernel=kernel)
    report.show(terminal_report.left_out(learned.left_out, library.action))
    write_model(output, learned.model, provenance(loaded.files, "learn"))
    report.show(terminal_report.learned(learned, output, given is not None))
    emit_json(as_json, summaries.learned(learned, output, loaded.skipped))


def diagnose(
    logs: opt.Logs,
    model_path: opt.ModelOption,
    output: opt.RowsOutput,
    runs: opt.RunsOption = SearchParams.runs,
    alpha: opt.AlphaOption = None,
    samples: opt.SamplesOption = SearchParams.samples,
    sigma_ratio: opt.SigmaRatioOption = None,
    expansion: opt.ExpansionOption = SearchParams.expansion,
    max_expansions: opt.MaxExpansionsOption = SearchParams.max_expansions,
    seed: opt.Seed = 0,
    profile: opt.ProfileOption = None,
    salvage: opt.SalvageFlag = False,
    plot: opt.PlotOption = None,
    jobs: opt.JobsOption = 1,
    scheduler: opt.SchedulerOption = None,
    force: opt.ForceFlag = False,
    foxglove_base: opt.FoxgloveOption = None,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Diagnose every failed attempt in the logs. Algorithm 1: n runs, threshold α.

    Example: execmodel diagnose experiences.parquet -m model.json -o diagnoses.parquet
    """
    begin(quiet)
    where = execution(jobs, scheduler)
    model_file, loaded = model_and_logs(model_path, logs, profile, salvage, where)
    row_output(output, [*loaded.files, model_path], as_json, plot, force)
    from execmodel.core.workflows import SearchOptions
    from execmodel.core.workflows import diagnose as diagnose_logs
    from execmodel.formats.profile import chosen_profile
    from execmodel.formats.results import write_diagnosis_outputs

    options = SearchOptions(runs, alpha, samples, sigma_ratio, expansion, max_expansions)
    model = model_file.model
    found = diagnose_logs(model, loaded.experiences, options, seed, where)
    report.show(terminal_report.left_out(found.left_out, model.action))
    frame = chosen_profile(profile).frame
    rows = write_diagnosis_outputs(output, plot, found, model_file, seed, frame, foxglove_base)
    report.show(terminal_report.diagnosed(found, rows, model.library, output))
    emit_json(as_json, summaries.diagnosed(found, rows, model.library, output, loaded.skipped))


def correct(
    logs: opt.Logs,
    model_path: opt.ModelOption,
    output: opt.RowsOutput,
    diagnoses_path: opt.DiagnosesOption = None,
    method: opt.MethodOption = CorrectionParams.method,
    min_success: opt.MinSuccessOption = CorrectionParams.min_success,
    kappa: opt.KappaOption = CorrectionParams.kappa,
    candidates: opt.CandidatesOption = CorrectionParams.candidates,
    alpha: opt.CorrectionAlphaOption = None,
    seed: opt.Seed = 0,
    profile: opt.ProfileOption = None,
    salvage: opt.SalvageFlag = False,
    plot: opt.PlotOption = None,
    jobs: opt.JobsOption = 1,
    scheduler: opt.SchedulerOption = None,
    force: opt.ForceFlag = False,
    foxglove_base: opt.FoxgloveOption = None,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Propose corrected grasps for failed attempts. Aimed at the middle of the region where
    the preconditions hold, or Algorithm 2 (--method paper).

    Example: execmodel correct experiences.parquet -m model.json -o corrections.parquet
    """
    begin(quiet)
    where = execution(jobs, scheduler)
    model_file, loaded = model_and_logs(model_path, logs, profile, salvage, where, usable=True)
    inputs = [*loaded.files, model_path, diagnoses_path]
    row_output(output, inputs, as_json, plot, force)
    correction = CorrectionParams(kappa, candidates, method, min_success)
    from execmodel.core.workflows import correct as correct_logs
    from execmodel.formats.profile import chosen_profile
    from execmodel.formats.results import diagnoses_file_reader, write_correction_outputs

    model = model_file.model
    given = diagnoses_file_reader(diagnoses_path, model_file, force)
    done = correct_logs(model, loaded.experiences, correction, seed, given, alpha, where)
    report.show(terminal_report.left_out(done.left_out, model.action))
    write_correction_outputs(output, plot, done, chosen_profile(profile).frame, foxglove_base)
    report.show(terminal_report.corrected(done, output))
    emit_json(as_json, summaries.corrected(done, output, loaded.skipped))


def sweep(
    logs: opt.Logs,
    model_path: opt.ModelOption,
    parameter: Annotated[
        str, typer.Option(help="What to vary: sigma-ratio, expansion or samples.", metavar="TEXT")
    ],
    values: Annotated[
        str,
        typer.Option(help="Values: a,b,c or start:stop:count (e.g. 0.05:2:100).", metavar="TEXT"),
    ],
    output: opt.TableOutput,
    repeats: Annotated[
        int, typer.Option(help="Diagnoses per value, seeds S, S+1, ...", metavar="N")
    ] = SweepSettings.repeats,
    plot: Annotated[
        Path | None,
        typer.Option(help="Also draw the paper's Fig. 3 into this PNG.", metavar="FILE"),
    ] = None,
    runs: opt.RunsOption = SearchParams.runs,
    alpha: opt.AlphaOption = None,
    samples: opt.SamplesOption = SearchParams.samples,
    sigma_ratio: opt.SigmaRatioOption = None,
    expansion: opt.ExpansionOption = SearchParams.expansion,
    max_expansions: opt.MaxExpansionsOption = SearchParams.max_expansions,
    seed: opt.Seed = 0,
    profile: opt.ProfileOption = None,
    salvage: opt.SalvageFlag = False,
    force: opt.ForceFlag = False,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Sweep a search setting over annotated failures. Figure 3 of the paper: for each value,
    diagnose them and count correct and false-positive relations.

    Example: execmodel sweep session.parquet -m model.json --parameter sigma-ratio --values
    0.05:2:100 -o sweep.parquet --plot fig3a.png
    """
    begin(quiet)
    model_file, loaded = model_and_logs(model_path, logs, profile, salvage)
    inputs = [*loaded.files, model_path]
    target(output, "table", inputs, force)
    if plot is not None:
        target(plot, "figure", inputs, force)
    SweepSettings(repeats=repeats)
    from execmodel.core.search_tuning import parse_values
    from execmodel.core.workflows import sweep as sweep_logs
    from execmodel.formats.results import write_sweep

    chosen = parse_values(values)
    from execmodel.core.workflows import SearchOptions

    options = SearchOptions(runs, alpha, samples, sigma_ratio, expansion, max_expansions)
    swept = sweep_logs(
        model_file.model, loaded.experiences, options, parameter, chosen, repeats, seed, execution()
    )
    write_sweep(output, plot, swept, parameter, repeats)
    report.show(terminal_report.swept(parameter, swept, output, plot))
    emit_json(as_json, summaries.swept(parameter, swept, repeats, output, plot, loaded.skipped))


def tune(
    logs: opt.Logs,
    model_path: opt.ModelOption,
    output: opt.ModelOutput,
    objective: Annotated[
        str, typer.Option(help="What to maximise: f1 (of relations).", metavar="TEXT")
    ] = TuneSettings.objective,
    min_precision: Annotated[
        float | None,
        typer.Option(
            help="Instead: the most recall whose precision is at least this.", metavar="FLOAT"
        ),
    ] = None,
    folds: Annotated[
        int, typer.Option(help="K of the K-fold cross-validation.", metavar="N")
    ] = TuneSettings.folds,
    per_parameter: Annotated[
        bool, typer.Option(help="Tune each parameter's Σ on its own (a grid of 125 settings).")
    ] = False,
    runs: opt.RunsOption = SearchParams.runs,
    samples: opt.SamplesOption = SearchParams.samples,
    expansion: opt.ExpansionOption = SearchParams.expansion,
    max_expansions: opt.MaxExpansionsOption = SearchParams.max_expansions,
    seed: opt.Seed = 0,
    profile: opt.ProfileOption = None,
    salvage: opt.SalvageFlag = False,
    force: opt.ForceFlag = False,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Tune Σ and α on annotated failures and store them in the model. Cross-validated;
    `diagnose` uses them unless --sigma-ratio or --alpha say otherwise.

    Example: execmodel tune annotated.parquet -m model.json -o tuned.json
    """
    begin(quiet)
    model_file, loaded = model_and_logs(model_path, logs, profile, salvage)
    inputs = [*loaded.files, model_path]
    target(output, "model", inputs, force)
    settings = TuneSettings(objective, min_precision, folds, per_parameter)
    from execmodel.core.workflows import SearchOptions
    from execmodel.core.workflows import tune as tune_search
    from execmodel.formats.results import write_tuned_model

    options = SearchOptions(runs, None, samples, 1.0, expansion, max_expansions)
    tuning = (settings.min_precision, settings.folds, settings.per_parameter)
    data, tuned, model = tune_search(
        model_file.model, loaded.experiences, options, seed, *tuning, execution()
    )
    failures = len(data.failures)
    write_tuned_model(output, model, tuned, failures, inputs)
    report.show(terminal_report.tuned(tuned, model, failures, output))
    emit_json(as_json, summaries.tuned(tuned, failures, output, loaded.skipped))


def retrain(
    logs: opt.Logs,
    model_path: opt.ModelOption,
    output: opt.ModelOutput,
    only_corrections: Annotated[
        bool, typer.Option(help="Learn F only from failures and their corrections.")
    ] = False,
    profile: opt.ProfileOption = None,
    salvage: opt.SalvageFlag = False,
    force: opt.ForceFlag = False,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Refit the success model on failures and their corrections. Failed attempts count as 0,
    synthetic corrections as 1.

    Example: execmodel retrain experiences.parquet corrections.parquet -m model.json -o model2.json
    """
    begin(quiet)
    model_file, loaded = model_and_logs(model_path, logs, profile, salvage)
    inputs = [*loaded.files, model_path]
    target(output, "model", inputs, force)
    from execmodel.core.workflows import retrain as retrain_model
    from execmodel.formats.model_file import provenance, write_model

    counted = counts_sources(model_file)
    done = retrain_model(
        model_file.model, loaded.experiences, only_corrections, counted, execution()
    )
    command = "retrain --only-corrections" if only_corrections else "retrain"
    write_model(output, done.model, provenance(inputs, command))
    report.show(terminal_report.retrained(done, output))
    emit_json(as_json, summaries.retrained(done, output, loaded.skipped))


def info(
    paths: Annotated[
        list[Path], typer.Argument(metavar="PATH...", help="Logs, models or results.")
    ],
    profile: opt.ProfileOption = None,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Describe what a log, a recording, a model or a result holds. Like `mcap info`, on
    stdout; with --json, stdout is the JSON alone (the description goes to stderr). A path
    that cannot be read is described too, and named on stderr: then the exit code is 2.

    Example: execmodel info sample_logs/handle_grasps.mcap model.json diagnoses.parquet
    """
    begin(quiet)
    from execmodel.formats.info import describe, unreadable
    from execmodel.formats.profile import recording_profile

    described = [describe(path, recording_profile(profile, None)) for path in paths]
    report.show(terminal_report.described(described), to_stdout=not as_json)
    emit_json(as_json, {"files": described})
    failed = unreadable(described)
    for path, problem in failed:
        typer.echo(f"execmodel: error: {InputError(path, problem)}", err=True)
    if failed:
        raise typer.Exit(2)


def actions(
    show: Annotated[
        list[str] | None,
        typer.Argument(metavar="[show NAME]", help="Print one library as TOML."),
    ] = None,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """List the built-in actions (relation libraries). Their parameters, relations and causes;
    `actions show NAME` prints one as TOML, to edit into a library of your own (--action
    FILE.toml).

    Example: execmodel actions show grasp_object > my_grasp.toml
    """
    begin(quiet)
    from execmodel.core.actions import ACTIONS

    if show:
        if len(show) != 2 or show[0] != "show":
            raise InputError(None, "usage: execmodel actions [show NAME]")
        from execmodel.formats.library_file import built_in_toml

        sys.stdout.write(built_in_toml(show[1]))
        return
    report.show(terminal_report.actions(ACTIONS.values()), to_stdout=not as_json)
    emit_json(as_json, summaries.actions(ACTIONS.values()))


def run(
    logs: opt.Logs,
    output_dir: Annotated[
        Path,
        typer.Option(
            "--output", "-o", metavar="FOLDER", help="Folder for the results (made if missing)."
        ),
    ],
    preconditions: opt.PreconditionsOption = None,
    model_path: Annotated[
        Path | None,
        typer.Option("--model", "-m", metavar="MODEL", help="Use this model; do not learn one."),
    ] = None,
    seed: opt.Seed = 0,
    plot: opt.PlotOption = None,
    force: Annotated[bool, typer.Option(help="Replace results already in the folder.")] = False,
    profile: opt.ProfileOption = None,
    salvage: opt.SalvageFlag = False,
    jobs: opt.JobsOption = 1,
    scheduler: opt.SchedulerOption = None,
    foxglove_base: opt.FoxgloveOption = None,
    verify_against: Annotated[
        Path | None,
        typer.Option(
            metavar="CURRENT",
            help="Hold a fifth of the night out of learning and retraining and verify the "
            "retrained model against this one on it; written as retrained.promoted.json or "
            "retrained.refused.json.",
        ),
    ] = None,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """The nightly job: learn, diagnose, correct, retrain, report. Learns unless --model; writes
    model.json, diagnoses.parquet, corrections.parquet, retrained.json, report.md and
    report.html into the folder, all or none of them.

    Example: execmodel run /data/hsr/2026-12-13/ --preconditions paper.toml -o nightly/
    """
    begin(quiet)
    if model_path is not None and preconditions is not None:
        raise InputError(None, "--model and --preconditions: give one (a model has its own)")
    where = execution(jobs, scheduler)
    loaded = load_logs(logs, profile, salvage, where)
    night = _Night(
        preconditions, model_path, seed, force, profile, where, foxglove_base, verify_against
    )
    actions = sorted(set(loaded.experiences.action.tolist()))
    if model_path is not None or len(actions) < 2:
        targets = night.checked(output_dir, loaded, plot)
        emit_json(as_json, night.run(output_dir, loaded, targets))
        return
    # Logs of several actions: one model per action, each in a folder named after it.
    if plot is not None:
        raise InputError(None, "--plot draws one action's failures: run each action on its own")
    logs_of = {action: loaded.of_action(action) for action in actions}
    # Every folder's outputs are checked before any work.
    targets = {a: night.checked(output_dir / a, rows, None) for a, rows in logs_of.items()}
    done = {a: night.run(output_dir / a, rows, targets[a]) for a, rows in logs_of.items()}
    emit_json(as_json, {"actions": done, "skipped": loaded.skipped})


@dataclass(frozen=True)
class _Night:
    """``run``'s options, for any folder of results."""

    preconditions: str | None
    model_path: Path | None
    seed: int
    force: bool
    profile: Path | None
    where: object
    foxglove_base: str | None = None
    verify_against: Path | None = None

    def checked(self, folder: Path, loaded: LogsRead, plot: Path | None) -> dict[str, Path]:
        """The folder's outputs by name, checked before any work (and the folder made)."""
        from execmodel.formats.results import nightly_targets

        folder.mkdir(parents=True, exist_ok=True)
        verifying = self.verify_against is not None
        targets = nightly_targets(folder, self.model_path is None, plot, verifying)
        for path in targets.values():
            target(path, path.suffix.lower(), self._inputs(loaded), self.force)
        return targets

    def _inputs(self, loaded: LogsRead) -> list[Path]:
        models = [m for m in (self.model_path, self.verify_against) if m is not None]
        return [*loaded.files, *models]

    def run(self, folder: Path, loaded: LogsRead, targets: dict[str, Path]) -> dict:
        """Learn (or read the model), diagnose, correct, retrain; write; report; the summary."""
        from execmodel.core.workflows import library_of, nightly
        from execmodel.formats.model_file import ModelFile, provenance, read_usable_model
        from execmodel.formats.preconditions_file import parse_preconditions_option
        from execmodel.formats.profile import chosen_profile
        from execmodel.formats.results import verified_targets, write_nightly

        given = None if self.model_path is None else read_usable_model(self.model_path)
        current = self.verify_against and read_usable_model(self.verify_against).model
        library = given.model.library if given else library_of(loaded.experiences)
        chosen = None if given else parse_preconditions_option(self.preconditions, library)
        model = given.model if given else None
        counted = counts_sources(given)
        done = nightly(
            loaded.experiences, library, model, chosen, self.seed, counted, self.where, current
        )
        targets = verified_targets(targets, done)
        report.show(terminal_report.left_out(done.diagnosed.left_out, done.model.action))
        model_file = given or ModelFile(done.model, provenance(loaded.files, "run"))
        summary = summaries.nightly(done, len(loaded.experiences), loaded.skipped, targets)
        origin = provenance(self._inputs(loaded), "run")
        frame = chosen_profile(self.profile).frame
        write_nightly(
            targets, done, model_file, origin, frame, self.seed, summary, loaded, self.foxglove_base
        )
        report.show(terminal_report.ran(summary, folder, dict(library.cause_phrases)))
        return summary


def report_command(
    diagnoses: Annotated[
        Path, typer.Argument(metavar="DIAGNOSES", help="Diagnoses as diagnose or run wrote them.")
    ],
    output: Annotated[
        Path, typer.Option("--output", "-o", metavar="REPORT.html", help="The page (.html).")
    ],
    corrections: Annotated[
        Path | None,
        typer.Argument(metavar="[CORRECTIONS]", help="Corrections as correct or run wrote them."),
    ] = None,
    foxglove_base: opt.FoxgloveOption = None,
    seed: opt.Seed = 0,
    force: opt.ForceFlag = False,
    quiet: opt.QuietFlag = False,
) -> None:
    """Write the HTML report of any results. Diagnoses (and corrections) in Parquet, MCAP,
    JSON Lines or CSV, as diagnose, correct or run wrote them.

    Example: execmodel report nightly/diagnoses.parquet nightly/corrections.parquet -o report.html
    """
    begin(quiet)
    from execmodel.formats.html_report import results_page, write_page

    target(output, "report", [diagnoses, corrections], force)
    write_page(output, results_page(diagnoses, corrections, seed, foxglove_base))
    report.show([f"Wrote {output}"])


def _share(help: str):
    return Annotated[float, typer.Option(metavar="SHARE", help=help)]


def verify(
    new_path: Annotated[Path, typer.Argument(metavar="NEW", help="The model to promote (JSON).")],
    model_path: Annotated[
        Path, typer.Option("--model", "-m", metavar="CURRENT", help="The model on the robot.")
    ],
    logs: opt.Logs,
    auc_drop: _share("Refuse when the held-out AUC falls by more.") = GateThresholds.auc_drop,
    calibration_rise: _share(
        "Refuse when the calibration error rises by more."
    ) = GateThresholds.calibration_rise,
    max_rejected: _share(
        "Refuse when more of the recorded successes are newly rejected."
    ) = GateThresholds.max_rejected,
    closed_loop_drop: _share(
        "With --world: refuse when the simulated success falls by more."
    ) = GateThresholds.closed_loop_drop,
    world: Annotated[
        int | None,
        typer.Option(metavar="SEED", help="Also run both models in the simulated world."),
    ] = None,
    profile: opt.ProfileOption = None,
    salvage: opt.SalvageFlag = False,
    quiet: opt.QuietFlag = False,
    as_json: opt.JsonFlag = False,
) -> None:
    """Check a retrained model against the current one. Both are scored on held-out logs
    (attempts in files either model was made from are left out). Exit 0: promote; exit 3: do
    not, with one line per reason.

    Example: execmodel verify nightly/retrained.json -m current.json /data/hsr/2026-12-14/
    """
    begin(quiet)
    limits = GateThresholds(auc_drop, calibration_rise, max_rejected, closed_loop_drop)
    from execmodel.core.workflows import verify as verify_models
    from execmodel.formats.model_file import held_out, read_usable_model

    new_file = read_usable_model(new_path)
    current_file, loaded = model_and_logs(model_path, logs, profile, salvage, usable=True)
    rows, left_out = held_out(loaded.experiences, loaded.files, [new_file, current_file])
    verdict = verify_models(new_file.model, current_file.model, rows, limits, world)
    report.show(terminal_report.verified(verdict, left_out))
    emit_json(as_json, summaries.verified(verdict, {"trained_on": left_out}, loaded.skipped))
    if not verdict.promote:
        raise typer.Exit(3)


#: The commands, in the order of the work: recordings -> model -> diagnoses -> corrections.
for _command in (
    actions,
    info,
    extract,
    learn,
    diagnose,
    evaluate,
    correct,
    retrain,
    verify,
    predict,
    tune,
    sweep,
    run,
    simulate,
    sample,
):
    app.command(help=terminal_report.help_text(_command.__doc__))(_command)
app.command("report", help=terminal_report.help_text(report_command.__doc__))(report_command)


def main() -> None:
    """Console entry point: bad usage or input exits 2 with one line; a bug exits 1.

    With ``--json`` an error is also one JSON object with ``error`` on stdout, so a script that
    reads stdout can tell a failure from silence.
    """
    try:
        code = app(standalone_mode=False)  # returns the code of --help and typer.Exit
        sys.exit(code if isinstance(code, int) else 0)
    except typer.Abort:
        _fail("aborted", 130)
    except typer.TyperException as error:  # usage errors: bad option values, unknown options
        # The parser's own message, on one line ("Invalid value for '--seed': ..."), no box.
        _fail(error.format_message(), getattr(error, "exit_code", 2))
    except bad_input_errors() as error:
        _fail(bad_input_line(error, opt.option_of), 2)
    except Exception as error:  # noqa: BLE001 - the one place that turns bugs into exit 1
        _fail(f"internal error: {type(error).__name__}: {error}", 1, internal=True)


def _fail(message: str, code: int, internal: bool = False) -> None:
    line = " ".join(message.split())  # one line, whatever the message held
    typer.echo(f"execmodel: {'' if internal else 'error: '}{line}", err=True)
    if "--json" in sys.argv[1:]:
        sys.stdout.write(json.dumps({"error": line, "exit_code": code}) + "\n")
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    main()
