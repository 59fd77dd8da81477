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
from typing import Annotated

import typer
from execmodel.core.errors import DataError, SchedulerError
from execmodel.core.settings import (
    CorrectionParams,
    SearchParams,
    SettingError,
    SimulationSettings,
    SweepSettings,
    TuneSettings,
)
from execmodel.formats import summaries
from execmodel.formats.errors import InputError

from .options import (
    ActionOption,
    AlphaOption,
    CandidatesOption,
    CorrectionAlphaOption,
    DiagnosesOption,
    ExpansionOption,
    ExperiencesOutput,
    ForceFlag,
    JobsOption,
    JsonFlag,
    KappaOption,
    KernelOption,
    Logs,
    MaxExpansionsOption,
    MethodOption,
    MinSuccessOption,
    ModelOption,
    ModelOutput,
    PlotOption,
    PreconditionsOption,
    ProfileOption,
    ProposalsOutput,
    QuietFlag,
    RowsOutput,
    RunsOption,
    SalvageFlag,
    SamplesOption,
    SchedulerOption,
    Seed,
    SigmaRatioOption,
    TableOutput,
)
from .wiring import (
    action_of,
    begin,
    checked_model,
    execution,
    load_logs,
    profile_of,
    row_output,
    search_options,
    target,
)

app = typer.Typer(
    name="execmodel",
    help="Diagnose failed robot grasps and correct them, from recorded logs.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

#: Simulated sessions start at 2026-01-05T09:00:00Z, so the same seed gives the same bytes.
SIMULATION_EPOCH_NS = 1_767_603_600 * 10**9


def _version(shown: bool) -> None:
    if shown:
        from importlib.metadata import version

        typer.echo(f"execmodel {version('execmodel')}")
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
) -> None:
    """Diagnose failed robot grasps and correct them, from recorded logs.

    A nightly pass: execmodel extract LOG... -o experiences.parquet; execmodel learn
    experiences.parquet -o model.json; execmodel diagnose experiences.parquet -m model.json -o
    diagnoses.parquet; execmodel correct ... -o corrections.parquet; execmodel retrain ... -o
    model2.json.
    """


def _emit_json(enabled: bool, summary: dict) -> None:
    if enabled:
        sys.stdout.write(json.dumps(summary, sort_keys=True) + "\n")


def simulate(
    outputs: Annotated[
        list[Path],
        typer.Option(
            "--output", "-o", metavar="FILE", help="Log to write (.parquet or .mcap); may repeat."
        ),
    ],
    episodes: Annotated[int, typer.Option(help="Number of attempts.", metavar="N")] = 100,
    seed: Seed = 0,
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
    action: ActionOption = None,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Simulate HSR-like attempts with ground-truth causes of failure: drawer-handle grasps,
    or object grasps and drawer pulls with --action grasp_object|pull.

    Example: execmodel simulate -o session.parquet -o session.mcap --episodes 100 --seed 1
    """
    begin(quiet)
    SimulationSettings(episodes=episodes)
    model_path = None if policy == "random" else Path(policy)
    for output in outputs:
        target(output, "session", [model_path] if model_path else [], force)
    from execmodel.core.workflows import simulated_session
    from execmodel.formats.outputs import write_sessions

    from . import report

    library = action_of(action)
    model = None if model_path is None else checked_model(model_path).model
    name = library.action if library else (model.action if model else "grasp_handle")
    experiences, others = simulated_session(
        name, episodes, seed, handles_seed, model, SIMULATION_EPOCH_NS, outputs[0].stem
    )
    write_sessions(outputs, experiences, others)
    report.simulated(experiences, episodes, outputs)
    _emit_json(as_json, summaries.simulated(experiences, episodes, outputs))


def sample(
    model_path: ModelOption,
    handles_path: Annotated[
        Path,
        typer.Option("--handles", help="Experiences or detected handles (any log).", metavar="LOG"),
    ],
    output: ProposalsOutput,
    seed: Seed = 0,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Propose grasps for detected handles from a model: draws around its successful
    experiences, with the success model's predictive spread, kept once the preconditions hold.

    Example: execmodel sample -m model.json --handles detected.parquet -o proposals.parquet
    """
    begin(quiet)
    model = checked_model(model_path).model
    target(output, "proposals", [model_path, handles_path], force)
    import numpy as np
    from execmodel.core.workflows import propose_grasps
    from execmodel.formats.experiences import proposal_experiences, read_handle_table
    from execmodel.formats.outputs import write_experiences

    from . import report

    handles = read_handle_table(handles_path)
    rng = np.random.default_rng(seed)
    commanded, accepted = propose_grasps(model, handles.boxes, rng, modes=handles.mode)
    write_experiences(output, proposal_experiences(handles, commanded, accepted), "proposals")
    report.sampled(len(handles), int(accepted.sum()), output)
    _emit_json(as_json, summaries.sampled(len(handles), int(accepted.sum()), output))


def predict(
    logs: Logs,
    model_path: ModelOption,
    output: RowsOutput,
    profile: ProfileOption = None,
    salvage: SalvageFlag = False,
    jobs: JobsOption = 1,
    scheduler: SchedulerOption = None,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Score grasps (planned or recorded) with the model: F, its predictive std, and whether
    the preconditions hold, one row per experience.

    Example: execmodel predict planned_grasps.parquet -m model.json -o - | jq .predicted_success
    """
    begin(quiet)
    where = execution(jobs, scheduler)
    model = checked_model(model_path).model
    loaded = load_logs(logs, profile, salvage, where)
    row_output(output, [*loaded.files, model_path], as_json, force=force)
    from execmodel.core.workflows import score
    from execmodel.formats.results import write_predictions

    from . import report

    scores = score(model, loaded.experiences, where)
    report.left_out(scores.left_out, model.action)
    write_predictions(output, scores)
    report.predicted(scores, output)
    _emit_json(as_json, summaries.predicted(scores, output, loaded.skipped))


def evaluate(
    diagnoses_path: Annotated[Path, typer.Argument(metavar="DIAGNOSES", help="Diagnoses file.")],
    truth: Annotated[
        list[Path],
        typer.Option("--truth", help="Logs with the ground-truth annotations.", metavar="FILE"),
    ],
    profile: ProfileOption = None,
    salvage: SalvageFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """The paper's accounting: ground-truth relations, correctly identified, false positives.

    Example: execmodel evaluate diagnoses.parquet --truth session.parquet
    """
    begin(quiet)
    loaded = load_logs(truth, profile, salvage)
    from execmodel.core.evaluation import evaluate_diagnoses
    from execmodel.core.workflows import annotations_of, library_of
    from execmodel.formats.logs import read_diagnoses_file

    from . import report

    library = library_of(loaded.experiences)
    records = read_diagnoses_file(diagnoses_path, library)
    annotated = annotations_of(loaded.experiences)
    if not annotated:
        raise InputError(truth[0], "no annotated failures (failure_relations) in the truth logs")
    found = dict(zip(records.episode_id.tolist(), records.relations, strict=True))
    result = evaluate_diagnoses(annotated, found, library)
    report.evaluated(result)
    _emit_json(as_json, summaries.evaluated(result, loaded.skipped))


def extract(
    logs: Logs,
    output: ExperiencesOutput,
    profile: ProfileOption = None,
    action: ActionOption = None,
    salvage: SalvageFlag = False,
    jobs: JobsOption = 1,
    scheduler: SchedulerOption = None,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Robot logs (MCAP, ROS 1 .bag, rosbag2 folders, Parquet) to one experience table.

    Example: execmodel extract /data/hsr/2026-12-13/ -o experiences.parquet
    """
    begin(quiet)
    library = action_of(action)
    name = library.action if library else None
    loaded = load_logs(logs, profile, salvage, execution(jobs, scheduler), name)
    row_output(output, loaded.files, as_json, mcap=False, force=force)
    from execmodel.formats.outputs import write_experiences

    from . import report

    write_experiences(output, loaded.experiences, "experiences")
    report.extracted(len(loaded.experiences), output)
    e, files, reports = loaded.experiences, loaded.files, loaded.reports
    _emit_json(as_json, summaries.extracted(e, files, reports, loaded.skipped, output))


def learn(
    logs: Logs,
    output: ModelOutput,
    preconditions: PreconditionsOption = None,
    profile: ProfileOption = None,
    action: ActionOption = None,
    kernel: KernelOption = "ard",
    salvage: SalvageFlag = False,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Learn an execution model (preconditions + success model) from labelled experiences.

    Example: execmodel learn experiences.parquet --preconditions paper.toml -o model.json
    """
    begin(quiet)
    if kernel not in ("ard", "paper"):  # core.success_model.KERNELS, without importing it
        raise SettingError("kernel", f"must be 'ard' or 'paper', not {kernel!r}")
    chosen = action_of(action)
    loaded = load_logs(logs, profile, salvage, action=chosen.action if chosen else None)
    target(output, "model", loaded.files, force)
    from execmodel.core.workflows import learn as learn_model
    from execmodel.core.workflows import library_of
    from execmodel.formats.model_file import provenance, write_model
    from execmodel.formats.preconditions_file import parse_preconditions_option

    from . import report

    library = chosen or library_of(loaded.experiences)
    given = parse_preconditions_option(preconditions, library)
    learned = learn_model(loaded.experiences, library, given, execution(), kernel=kernel)
    report.left_out(learned.left_out, library.action)
    write_model(output, learned.model, provenance(loaded.files, "learn"))
    report.learned(learned, output, given is not None)
    _emit_json(as_json, summaries.learned(learned, output, loaded.skipped))


def diagnose(
    logs: Logs,
    model_path: ModelOption,
    output: RowsOutput,
    runs: RunsOption = SearchParams.runs,
    alpha: AlphaOption = None,
    samples: SamplesOption = SearchParams.samples,
    sigma_ratio: SigmaRatioOption = None,
    expansion: ExpansionOption = SearchParams.expansion,
    max_expansions: MaxExpansionsOption = SearchParams.max_expansions,
    seed: Seed = 0,
    profile: ProfileOption = None,
    salvage: SalvageFlag = False,
    plot: PlotOption = None,
    jobs: JobsOption = 1,
    scheduler: SchedulerOption = None,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Diagnose every failed attempt in the logs (Algorithm 1, n runs, threshold α).

    Example: execmodel diagnose experiences.parquet -m model.json -o diagnoses.parquet
    """
    begin(quiet)
    where = execution(jobs, scheduler)
    from execmodel.formats.model_file import read_model

    model_file = read_model(model_path)
    loaded = load_logs(logs, profile, salvage, where)
    row_output(output, [*loaded.files, model_path], as_json, force=force)
    if plot is not None:
        target(plot, "figure", [], force)
    options = search_options(runs, alpha, samples, sigma_ratio, expansion, max_expansions)
    from execmodel.core.workflows import diagnose as diagnose_logs
    from execmodel.formats.diagnoses import diagnosis_rows
    from execmodel.formats.results import draw_failures, write_diagnoses

    from . import report

    model = model_file.model
    found = diagnose_logs(model, loaded.experiences, options, seed, where)
    report.left_out(found.left_out, model.action)
    failures = found.failures
    rows = diagnosis_rows(
        failures.failures, found.diagnoses, failures.expected, model_file, found.search, seed
    )
    if plot is not None:  # first: a figure that cannot be drawn leaves no result
        draw_failures(plot, failures, rows.relations, model.library)
    write_diagnoses(output, rows, failures, profile_of(profile).frame)
    report.diagnosed(found, rows, model.library, output)
    summary = summaries.diagnosed(found, rows, model.library, output, loaded.skipped)
    _emit_json(as_json, summary)


def correct(
    logs: Logs,
    model_path: ModelOption,
    output: RowsOutput,
    diagnoses_path: DiagnosesOption = None,
    method: MethodOption = CorrectionParams.method,
    min_success: MinSuccessOption = CorrectionParams.min_success,
    kappa: KappaOption = CorrectionParams.kappa,
    candidates: CandidatesOption = CorrectionParams.candidates,
    alpha: CorrectionAlphaOption = None,
    seed: Seed = 0,
    profile: ProfileOption = None,
    salvage: SalvageFlag = False,
    plot: PlotOption = None,
    jobs: JobsOption = 1,
    scheduler: SchedulerOption = None,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Propose corrected grasps for failed attempts (Algorithm 2, or aimed at R's middle).

    Example: execmodel correct experiences.parquet -m model.json -o corrections.parquet
    """
    begin(quiet)
    model_file = checked_model(model_path)
    where = execution(jobs, scheduler)
    loaded = load_logs(logs, profile, salvage, where)
    inputs = [*loaded.files, model_path, *([diagnoses_path] if diagnoses_path else [])]
    row_output(output, inputs, as_json, force=force)
    if plot is not None:
        target(plot, "figure", [], force)
    correction = CorrectionParams(kappa, candidates, method, min_success)
    from execmodel.core.workflows import correct as correct_logs
    from execmodel.core.workflows import relation_names
    from execmodel.formats.results import diagnoses_for, draw_failures, write_corrections

    from . import report

    model = model_file.model
    given = None
    if diagnoses_path is not None:

        def given(failures):
            return diagnoses_for(
                diagnoses_path, failures, model.library, model_file.model_id, force
            )

    done = correct_logs(model, loaded.experiences, correction, seed, given, alpha, where)
    report.left_out(done.left_out, model.action)
    if plot is not None:
        names = relation_names(model.library, done.diagnosed)
        draw_failures(plot, done.failures, names, model.library, done.corrections.corrected)
    write_corrections(output, done, profile_of(profile).frame)
    report.corrected(done, output)
    _emit_json(as_json, summaries.corrected(done, output, loaded.skipped))


def sweep(
    logs: Logs,
    model_path: ModelOption,
    parameter: Annotated[
        str, typer.Option(help="What to vary: sigma-ratio, expansion or samples.", metavar="TEXT")
    ],
    values: Annotated[
        str,
        typer.Option(help="Values: a,b,c or start:stop:count (e.g. 0.05:2:100).", metavar="TEXT"),
    ],
    output: TableOutput,
    repeats: Annotated[
        int, typer.Option(help="Diagnoses per value, seeds S, S+1, ...", metavar="N")
    ] = SweepSettings.repeats,
    plot: Annotated[
        Path | None,
        typer.Option(help="Also draw the paper's Fig. 3 into this PNG.", metavar="FILE"),
    ] = None,
    runs: RunsOption = SearchParams.runs,
    alpha: AlphaOption = None,
    samples: SamplesOption = SearchParams.samples,
    sigma_ratio: SigmaRatioOption = None,
    expansion: ExpansionOption = SearchParams.expansion,
    max_expansions: MaxExpansionsOption = SearchParams.max_expansions,
    seed: Seed = 0,
    profile: ProfileOption = None,
    salvage: SalvageFlag = False,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """The paper's Fig. 3: diagnose the annotated failures for each value and count correct and
    false-positive relations against the annotations.

    Example: execmodel sweep session.parquet -m model.json --parameter sigma-ratio --values
    0.05:2:100 -o sweep.parquet --plot fig3a.png
    """
    begin(quiet)
    from execmodel.formats.model_file import read_model

    model = read_model(model_path).model
    loaded = load_logs(logs, profile, salvage)
    target(output, "table", [*loaded.files, model_path], force)
    if plot is not None:
        target(plot, "figure", [*loaded.files, model_path], force)
    SweepSettings(repeats=repeats)
    from execmodel.core.search_tuning import parse_values

    chosen = parse_values(values)
    options = search_options(runs, alpha, samples, sigma_ratio, expansion, max_expansions)
    from execmodel.core.workflows import sweep as sweep_logs
    from execmodel.formats.results import write_sweep

    from . import report

    swept = sweep_logs(
        model, loaded.experiences, options, parameter, chosen, repeats, seed, execution()
    )
    write_sweep(output, plot, swept, parameter, repeats)
    report.swept(parameter, swept, output, plot)
    summary = summaries.swept(parameter, swept, repeats, output, plot, loaded.skipped)
    _emit_json(as_json, summary)


def tune(
    logs: Logs,
    model_path: ModelOption,
    output: ModelOutput,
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
    runs: RunsOption = SearchParams.runs,
    samples: SamplesOption = SearchParams.samples,
    expansion: ExpansionOption = SearchParams.expansion,
    max_expansions: MaxExpansionsOption = SearchParams.max_expansions,
    seed: Seed = 0,
    profile: ProfileOption = None,
    salvage: SalvageFlag = False,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Choose Σ per parameter and α from annotated failures by cross-validation, and store them
    in the model: `diagnose` uses them unless --sigma-ratio or --alpha say otherwise.

    Example: execmodel tune annotated.parquet -m model.json -o tuned.json
    """
    begin(quiet)
    from execmodel.formats.model_file import provenance, read_model, write_model

    model_file = read_model(model_path)
    loaded = load_logs(logs, profile, salvage)
    target(output, "model", [*loaded.files, model_path], force)
    settings = TuneSettings(objective, min_precision, folds, per_parameter)
    options = search_options(runs, None, samples, 1.0, expansion, max_expansions)
    from execmodel.core.workflows import tune as tune_search

    from . import report

    data, tuned, model = tune_search(
        model_file.model,
        loaded.experiences,
        options,
        seed,
        settings.min_precision,
        settings.folds,
        settings.per_parameter,
        execution(),
    )
    origin = provenance([*loaded.files, model_path], "tune")
    origin["tuning"] = summaries.tuning(tuned, len(data.failures))
    write_model(output, model, origin)
    report.tuned(tuned, model, len(data.failures), output)
    _emit_json(as_json, summaries.tuned(tuned, len(data.failures), output, loaded.skipped))


def retrain(
    logs: Logs,
    model_path: ModelOption,
    output: ModelOutput,
    only_corrections: Annotated[
        bool, typer.Option(help="Learn F only from failures and their corrections.")
    ] = False,
    profile: ProfileOption = None,
    salvage: SalvageFlag = False,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Refit the success model: failed attempts as 0, synthetic corrections as 1.

    Example: execmodel retrain experiences.parquet corrections.parquet -m model.json -o model2.json
    """
    begin(quiet)
    from execmodel.formats.model_file import learned_from, provenance, read_model, write_model

    model_file = read_model(model_path)
    loaded = load_logs(logs, profile, salvage)
    target(output, "model", [*loaded.files, model_path], force)
    from execmodel.core.workflows import retrain as retrain_model

    from . import report

    done = retrain_model(
        model_file.model,
        loaded.experiences,
        only_corrections,
        lambda sources: learned_from(model_file, [Path(s) for s in sources]),
        execution(),
    )
    command = "retrain --only-corrections" if only_corrections else "retrain"
    write_model(output, done.model, provenance([*loaded.files, model_path], command))
    report.retrained(done, output)
    _emit_json(as_json, summaries.retrained(done, output, loaded.skipped))


def info(
    paths: Annotated[
        list[Path], typer.Argument(metavar="PATH...", help="Logs, models or results.")
    ],
    profile: ProfileOption = None,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """What a log, a recording, a model or a result file holds (like `mcap info`), on stdout;
    with --json, stdout is the JSON alone (the description goes to stderr). A path that cannot
    be read is described too, and named on stderr: then the exit code is 2.

    Example: execmodel info sample_logs/handle_grasps.mcap model.json diagnoses.parquet
    """
    begin(quiet)
    chosen = profile_of(profile)
    from execmodel.formats.info import describe, unreadable

    from . import report

    described = [describe(path, chosen) for path in paths]
    report.described(described, to_stdout=not as_json)
    _emit_json(as_json, {"files": described})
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
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """The built-in actions (relation libraries): their parameters, relations and causes;
    `actions show NAME` prints one as TOML, to edit into a library of your own (--action
    FILE.toml).

    Example: execmodel actions show grasp_object > my_grasp.toml
    """
    begin(quiet)
    from execmodel.core.actions import ACTIONS, UnknownAction, action_library

    from . import report

    if show:
        if len(show) != 2 or show[0] != "show":
            raise InputError(None, "usage: execmodel actions [show NAME]")
        from execmodel.formats.library_file import write_library_toml

        try:
            library = action_library(show[1])
        except UnknownAction as error:
            raise InputError(None, str(error)) from None
        sys.stdout.write(write_library_toml(library))
        return
    report.actions(ACTIONS.values(), to_stdout=not as_json)
    _emit_json(as_json, summaries.actions(ACTIONS.values()))


#: What ``run`` writes into its folder, the model only when it learned one.
NIGHTLY_OUTPUTS = ("model.json", "diagnoses.parquet", "corrections.parquet", "retrained.json")


def run(
    logs: Logs,
    output_dir: Annotated[
        Path,
        typer.Option(
            "--output", "-o", metavar="FOLDER", help="Folder for the results (made if missing)."
        ),
    ],
    preconditions: PreconditionsOption = None,
    model_path: Annotated[
        Path | None,
        typer.Option("--model", "-m", metavar="MODEL", help="Use this model; do not learn one."),
    ] = None,
    seed: Seed = 0,
    plot: PlotOption = None,
    force: Annotated[bool, typer.Option(help="Replace results already in the folder.")] = False,
    profile: ProfileOption = None,
    salvage: SalvageFlag = False,
    jobs: JobsOption = 1,
    scheduler: SchedulerOption = None,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """The nightly job in one pass over the logs: learn (or use --model), diagnose, correct,
    retrain; writes model.json, diagnoses.parquet, corrections.parquet, retrained.json and
    report.md into the folder, all or none of them.

    Example: execmodel run /data/hsr/2026-12-13/ --preconditions paper.toml -o nightly/
    """
    begin(quiet)
    if model_path is not None and preconditions is not None:
        raise InputError(None, "--model and --preconditions: give one (a model has its own)")
    where = execution(jobs, scheduler)
    loaded = load_logs(logs, profile, salvage, where)
    actions = sorted(set(loaded.experiences.action.tolist()))
    if model_path is not None or len(actions) < 2:
        night = _Night(output_dir, preconditions, model_path, seed, plot, force, profile, where)
        _emit_json(as_json, night.run(loaded, night.checked(loaded)))
        return
    # Logs of several actions: one model per action, each in a folder named after it.
    if plot is not None:
        raise InputError(None, "--plot draws one action's failures: run each action on its own")
    from dataclasses import replace

    from execmodel.core.workflows import of_action

    nights = {}
    for action in actions:  # every folder's outputs checked before any work
        night = _Night(output_dir / action, preconditions, None, seed, None, force, profile, where)
        rows = replace(loaded, experiences=of_action(loaded.experiences, action).rows)
        nights[action] = (night, rows, night.checked(rows))
    done = {action: night.run(rows, targets) for action, (night, rows, targets) in nights.items()}
    _emit_json(as_json, {"actions": done, "skipped": loaded.skipped})


@dataclass(frozen=True)
class _Night:
    """``run``'s options, for one folder of results."""

    folder: Path
    preconditions: str | None
    model_path: Path | None
    seed: int
    plot: Path | None
    force: bool
    profile: Path | None
    where: object

    def checked(self, loaded) -> dict[str, Path]:
        """The folder's outputs by name, checked before any work (and the folder made)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        names = NIGHTLY_OUTPUTS[self.model_path is not None :] + ("report.md",)
        targets = {name: self.folder / name for name in names}
        if self.plot is not None:
            targets["plot"] = self.plot
        for path in targets.values():
            target(path, Path(path).suffix.lower(), self._inputs(loaded), self.force)
        return targets

    def _inputs(self, loaded) -> list[Path]:
        return [*loaded.files, *([self.model_path] if self.model_path else [])]

    def run(self, loaded, targets: dict[str, Path]) -> dict:
        """Learn (or read the model), diagnose, correct, retrain; write; report; the summary."""
        from execmodel.core.workflows import library_of, nightly
        from execmodel.formats.model_file import ModelFile, learned_from, provenance
        from execmodel.formats.preconditions_file import parse_preconditions_option
        from execmodel.formats.results import write_nightly

        from . import report

        given = None if self.model_path is None else checked_model(self.model_path)
        library = given.model.library if given else library_of(loaded.experiences)
        chosen = None if given else parse_preconditions_option(self.preconditions, library)
        done = nightly(
            loaded.experiences,
            library,
            given.model if given else None,
            chosen,
            self.seed,
            lambda sources: learned_from(given, [Path(s) for s in sources]) if given else True,
            self.where,
        )
        report.left_out(done.diagnosed.left_out, done.model.action)
        model_file = given or ModelFile(done.model, provenance(loaded.files, "run"))
        summary = summaries.nightly(done, len(loaded.experiences), loaded.skipped, targets)
        origin = provenance(self._inputs(loaded), "run")
        frame = profile_of(self.profile).frame
        write_nightly(targets, done, model_file, origin, frame, self.seed, summary, loaded)
        report.ran(summary, self.folder, dict(library.cause_phrases))
        return summary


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
    predict,
    tune,
    sweep,
    run,
    simulate,
    sample,
):
    app.command()(_command)


#: The settings' fields and the options that set them (an error names the option).
OPTION_OF_FIELD = {
    "sigma": "--sigma-ratio",
    "samples": "--samples",
    "expansion": "--expansion",
    "max_expansions": "--max-expansions",
    "runs": "--runs",
    "alpha": "--alpha",
    "kappa": "--kappa",
    "candidates": "--candidates",
    "method": "--method",
    "kernel": "--kernel",
    "min_success": "--min-success",
    "episodes": "--episodes",
    "repeats": "--repeats",
    "objective": "--objective",
    "min_precision": "--min-precision",
    "folds": "--folds",
    "parameter": "--parameter",
    "values": "--values",
}


def bad_input_line(error: Exception) -> str:
    """The one line of bad input: a file and its problem, or an option and what it allows."""
    if isinstance(error, SettingError):
        option = OPTION_OF_FIELD.get(error.field)
        return f"{option}: {error}" if option else str(error)
    if isinstance(error, DataError):
        return str(InputError(error.source, error.problem))
    if isinstance(error, SchedulerError):
        return f"--scheduler {error}"
    return str(error)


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
    except (InputError, SettingError, DataError, SchedulerError) as error:
        _fail(bad_input_line(error), 2)
    except OSError as error:  # the machine's answer about a file: full disk, permissions
        where = f"{error.filename}: " if error.filename else ""
        _fail(f"{where}{error.strerror or error}", 2)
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
