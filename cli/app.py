"""The ``execmodel`` command line: parse, call formats -> core -> formats, report."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Annotated

import typer
from execmodel.core.settings import CorrectionParams, SearchParams, SettingError
from execmodel.formats.errors import InputError


def _plain_argument_types() -> None:
    """Help shows an argument as its metavar alone (``LOG...``), not with typer's Python type
    beside it (``<list[Path]>``): typer has no option for it, so its display hook is narrowed
    to arguments without a metavar."""
    from typer.core import TyperArgument

    shown = TyperArgument.display_type_rich

    def display_type_rich(self, ctx):
        return None if self.metavar else shown(self, ctx)

    TyperArgument.display_type_rich = display_type_rich


_plain_argument_types()

app = typer.Typer(
    name="execmodel",
    help="Diagnose failed robot grasps and correct them, from recorded logs.",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

Logs = Annotated[
    list[Path],
    typer.Argument(
        metavar="LOG...",
        help="Logs: Parquet tables, MCAP files, ROS 1 .bag files, rosbag2 folders, or folders "
        "holding them.",
    ),
]
ModelOption = Annotated[
    Path, typer.Option("--model", "-m", metavar="MODEL", help="Model file (JSON).")
]
JsonFlag = Annotated[bool, typer.Option("--json", help="Print a JSON summary on stdout.")]
ForceFlag = Annotated[
    bool, typer.Option("--force", help="Replace an existing output (its permissions are kept).")
]
PlotOption = Annotated[
    Path | None,
    typer.Option(metavar="FIG.png", help="Also draw the failures around the handle box (PNG)."),
]
QuietFlag = Annotated[
    bool, typer.Option("--quiet", "-q", help="Print no report (errors still go to stderr).")
]


def _seed(value: int) -> int:
    if not 0 <= value < 2**63:
        raise typer.BadParameter("must be a whole number in [0, 2^63)")
    return value


Seed = Annotated[
    int, typer.Option(metavar="SEED", callback=_seed, help="Seed of the random generator.")
]
ProfileOption = Annotated[
    Path | None,
    typer.Option(
        "--profile",
        metavar="PROFILE.toml",
        help="Topic profile (TOML) for robot recordings; default hsr-handle-grasp.",
    ),
]
SalvageFlag = Annotated[
    bool,
    typer.Option(
        "--salvage",
        help="Read what is intact in damaged MCAP files; skip attempts without a transform.",
    ),
]


def _jobs(value: int) -> int:
    if not 0 <= value <= MAX_JOBS:
        raise typer.BadParameter(f"must be a whole number in [0, {MAX_JOBS}] (0: one per core)")
    return value


#: The most local processes --jobs may start.
MAX_JOBS = 256
JobsOption = Annotated[
    int,
    typer.Option(
        "--jobs",
        "-j",
        metavar="N",
        callback=_jobs,
        help="Local processes to run on (0: one per core); the output is the same for every N.",
    ),
]
SchedulerOption = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        metavar="ADDRESS",
        help="Run on this Dask distributed scheduler (tcp://host:8786); the same output.",
    ),
]


def _workers(jobs: int, scheduler: str | None):
    from .parallel import Workers

    return Workers(jobs=jobs, scheduler=scheduler)


RunsOption = Annotated[
    int, typer.Option(metavar="N", help="n: repetitions of the search per failure.")
]
AlphaOption = Annotated[
    float | None,
    typer.Option(
        help="α: keep relations found in more than this fraction of the runs "
        "(default: the model's tuned α, else 0.8).",
        metavar="FLOAT",
    ),
]
SamplesOption = Annotated[int, typer.Option(metavar="N", help="k_max: samples per search region.")]
SigmaRatioOption = Annotated[
    float | None,
    typer.Option(
        help="Σ as a multiple of the Σ anchor (default: the model's tuned Σ, else 1.0).",
        metavar="FLOAT",
    ),
]
ExpansionOption = Annotated[
    float, typer.Option(metavar="FLOAT", help="r: search-region growth ratio.")
]
MaxExpansionsOption = Annotated[int, typer.Option(metavar="N", help="Bound on region growths.")]

#: Simulated sessions start at 2026-01-05T09:00:00Z, so the same seed gives the same bytes.
SIMULATION_EPOCH_NS = 1_767_603_600 * 10**9


#: The settings' fields and the options that set them (an error names the field).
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
    "min_success": "--min-success",
}


def _settings(kind, **values):
    """A settings object (SearchParams, CorrectionParams); a field out of bounds is bad input
    naming the option that set it."""
    try:
        return kind(**values)
    except SettingError as error:
        option = OPTION_OF_FIELD.get(error.field)
        raise InputError(None, f"{option}: {error}" if option else str(error)) from None


#: The paper's search settings, as the command line's defaults (SearchParams' own).
PAPER_SEARCH = {
    "runs": SearchParams.runs,
    "samples": SearchParams.samples,
    "expansion": SearchParams.expansion,
    "max_expansions": SearchParams.max_expansions,
}


def _search_params(model, runs, alpha, samples, sigma_ratio, expansion, max_expansions):
    """SearchParams from the options; Σ and α not given come from the model's tuned settings,
    or else Σ = the anchor and SearchParams' α (the paper's 0.8)."""
    tuned = model.search
    if sigma_ratio is not None:
        sigma = tuple(sigma_ratio * s for s in model.sigma_anchor)
    else:
        sigma = tuple(model.sigma_anchor) if tuned is None else tuned.sigma
    if alpha is None:
        alpha = SearchParams.alpha if tuned is None else tuned.alpha
    return _settings(
        SearchParams,
        sigma=sigma,
        samples=samples,
        expansion=expansion,
        max_expansions=max_expansions,
        runs=runs,
        alpha=alpha,
    )


def _paper_search(model, alpha):
    """The paper's search settings, Σ (and α, unless given) as the model has them."""
    p = PAPER_SEARCH
    return _search_params(
        model, p["runs"], alpha, p["samples"], None, p["expansion"], p["max_expansions"]
    )


def row_output(
    output: Path, inputs: list[Path], as_json: bool, mcap: bool = True, force: bool = False
) -> None:
    """Check a row result's target: ``-`` (JSON Lines on stdout) or a file of a known ending."""
    from execmodel.formats.inputs import check_output
    from execmodel.formats.outputs import ROW_SUFFIXES, STDOUT

    if str(output) == STDOUT:
        if as_json:
            raise InputError(None, "-o - and --json both write to stdout: choose one")
        return
    check_output(output, inputs, [s for s in ROW_SUFFIXES if mcap or s != ".mcap"], force=force)


def _set_quiet(quiet: bool) -> None:
    """``--quiet``: the report prints nothing (errors are not the report's: they still show)."""
    from . import report

    report.console.quiet = quiet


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
    episodes: Annotated[int, typer.Option(help="Number of grasp attempts.", metavar="N")] = 100,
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
            min=0, help="Seed of the handles alone (same handles, other policy).", metavar="N"
        ),
    ] = None,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Simulate HSR-like drawer-handle grasps, with ground-truth causes of failure.

    Example: execmodel simulate -o session.parquet -o session.mcap --episodes 100 --seed 1
    """
    _set_quiet(quiet)
    from execmodel.core import world
    from execmodel.formats.inputs import check_output

    from . import report
    from .common import propose_grasps, usable_success_model

    if not 1 <= episodes <= world.MAX_EPISODES:
        raise InputError(None, f"--episodes must be in [1, {world.MAX_EPISODES}]")
    model_path = None if policy == "random" else Path(policy)
    inputs = [] if model_path is None else [model_path]
    for output in outputs:
        check_output(output, inputs, (".parquet", ".mcap"), force=force)
    from execmodel.formats.atomic import atomic_outputs
    from execmodel.formats.experiences import simulated_experiences
    from execmodel.formats.model_file import read_model
    from execmodel.formats.outputs import write_session_output

    model = None if model_path is None else read_model(model_path).model
    if model is not None:
        usable_success_model(model, model_path)
    policy_of = None if model is None else (lambda boxes, rng: propose_grasps(model, boxes, rng))
    session = world.simulate_session(episodes, seed, handles_seed, policy_of)
    sampled = session.proposed
    experiences = simulated_experiences(
        session.handles.detected_boxes,
        session.commanded,
        session.outcomes.success,
        session.outcomes.failure_relations,
        start_ns=SIMULATION_EPOCH_NS,
        period_ns=30 * 10**9,
        prefix=outputs[0].stem,
    ).take(sampled)
    others = [o for o, kept in zip(session.others, sampled, strict=True) if kept]
    with atomic_outputs(outputs) as temporaries:  # every output, or none
        for output, temporary in zip(outputs, temporaries, strict=True):
            write_session_output(temporary, experiences, others, like=output)
    n = len(experiences)
    failures = int((~experiences.success).sum())
    report.simulated(n, failures, episodes - n, outputs)
    _emit_json(
        as_json,
        {
            "episodes": n,
            "failures": failures,
            "successes": n - failures,
            "no_proposal": episodes - n,
            "outputs": [str(o) for o in outputs],
        },
    )


def sample(
    model_path: ModelOption,
    handles_path: Annotated[
        Path, typer.Option("--handles", help="Table with the six handle_* columns.", metavar="FILE")
    ],
    output: Annotated[
        Path, typer.Option("--output", "-o", metavar="FILE", help="Proposals to write.")
    ],
    seed: Seed = 0,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Propose grasps for detected handles from a model: draws around its successful
    experiences, with the success model's predictive spread, kept once the preconditions hold.

    Example: execmodel sample -m model.json --handles detected.parquet -o proposals.parquet
    """
    _set_quiet(quiet)
    import numpy as np
    from execmodel.formats.inputs import check_output
    from execmodel.formats.model_file import read_model

    from . import report
    from .common import propose_grasps, usable_success_model

    model = read_model(model_path).model
    usable_success_model(model, model_path)
    check_output(output, [model_path, handles_path], (".parquet",), force=force)
    from execmodel.formats.experiences import (
        experiences_to_table,
        proposal_experiences,
        read_handle_table,
        write_parquet,
    )

    handles = read_handle_table(handles_path)
    commanded, accepted = propose_grasps(
        model, handles.boxes, np.random.default_rng(seed), modes=handles.mode
    )
    proposals = proposal_experiences(handles, commanded, accepted)
    write_parquet(experiences_to_table(proposals, kind="proposals"), output)
    report.sampled(len(handles), int(accepted.sum()), output)
    _emit_json(
        as_json, {"handles": len(handles), "proposals": int(accepted.sum()), "output": str(output)}
    )


def predict(
    logs: Logs,
    model_path: ModelOption,
    output: Annotated[
        Path, typer.Option("--output", "-o", metavar="FILE", help="Predictions to write.")
    ],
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
    _set_quiet(quiet)
    import numpy as np
    from execmodel.formats.model_file import read_model

    from . import report
    from .common import (
        failure_arrays,
        load_logs,
        of_action,
        precondition_masks,
        usable_success_model,
    )
    from .tasks import predict_in_chunks

    workers = _workers(jobs, scheduler)
    model = read_model(model_path).model
    usable_success_model(model, model_path)
    loaded = load_logs(logs, profile, salvage, workers=workers)
    experiences, files = loaded.experiences, loaded.files
    row_output(output, [*files, model_path], as_json, force=force)
    import pyarrow as pa
    from execmodel.formats.experiences import with_kind
    from execmodel.formats.outputs import write_rows

    experiences = of_action(experiences, model.action)
    params, half = failure_arrays(experiences)
    required, expected = precondition_masks(model, experiences.mode.tolist(), experiences.source)
    values = model.library.evaluate(params, half, model.thresholds)
    holds = ~np.any(required & (values != expected), axis=1)
    with report.status(f"Scoring {len(experiences)} experiences"):
        success, spread = predict_in_chunks(workers, model.success_model, params)
    labels = [
        bool(s) if known else None
        for s, known in zip(experiences.success, experiences.labelled, strict=True)
    ]
    table = pa.table(
        {
            "episode_id": pa.array(experiences.episode_id.tolist(), pa.string()),
            "predicted_success": pa.array(success, pa.float64()),
            "predicted_std": pa.array(spread, pa.float64()),
            "preconditions_hold": pa.array(holds, pa.bool_()),
            "success": pa.array(labels, pa.bool_()),
        }
    )
    write_rows(output, with_kind(table, "predictions"))
    auc = _auc(success, experiences)
    report.predicted(len(experiences), int(holds.sum()), auc, output)
    _emit_json(
        as_json,
        {
            "experiences": len(experiences),
            "preconditions_hold": int(holds.sum()),
            "mean_predicted_success": round(float(success.mean()), 6) if len(success) else None,
            "auc": None if auc is None else round(auc, 6),
            "skipped": loaded.skipped,
            "output": str(output),
        },
    )


def _auc(scores, experiences) -> float | None:
    """Area under the ROC curve of F against the known outcomes (None without both)."""
    import numpy as np

    known = experiences.labelled & ~experiences.synthetic
    labels = experiences.success[known]
    if len(np.unique(labels)) < 2:
        return None
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(labels, np.asarray(scores)[known]))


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
    _set_quiet(quiet)
    from . import report
    from .common import evaluation_summary, load_logs

    loaded = load_logs(truth, profile, salvage)
    experiences = loaded.experiences
    from execmodel.core.evaluation import evaluate_diagnoses
    from execmodel.formats.logs import read_diagnoses_file

    records = read_diagnoses_file(diagnoses_path)
    annotated = {
        eid: rels
        for eid, rels, failed in zip(
            experiences.episode_id, experiences.failure_relations, experiences.failed, strict=True
        )
        if failed and rels is not None
    }
    if not annotated:
        raise InputError(truth[0], "no annotated failures (failure_relations) in the truth logs")
    found = dict(zip(records.episode_id.tolist(), records.relations, strict=True))
    result = evaluate_diagnoses(annotated, found)
    report.evaluated(result)
    _emit_json(as_json, {**evaluation_summary(result), "skipped": loaded.skipped})


def extract(
    logs: Logs,
    output: Annotated[
        Path, typer.Option("--output", "-o", metavar="FILE", help="Experience table to write.")
    ],
    profile: ProfileOption = None,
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
    _set_quiet(quiet)
    from . import report
    from .common import load_logs

    workers = _workers(jobs, scheduler)
    loaded = load_logs(logs, profile, salvage, workers=workers)
    experiences, files, reports = loaded.experiences, loaded.files, loaded.reports
    row_output(output, files, as_json, mcap=False, force=force)
    from execmodel.formats.experiences import experiences_to_table
    from execmodel.formats.outputs import write_rows

    write_rows(output, experiences_to_table(experiences, kind="experiences"))
    report.extracted(len(experiences), output)
    _emit_json(
        as_json,
        {
            "experiences": len(experiences),
            "failures": int(experiences.failed.sum()),
            "skipped": loaded.skipped,
            "salvaged": [r.salvage for r in reports if r.salvage],
            "files": [str(f) for f in files],
            "output": str(output),
        },
    )


def learn(
    logs: Logs,
    output: Annotated[
        Path, typer.Option("--output", "-o", metavar="FILE", help="Model file to write.")
    ],
    preconditions: Annotated[
        str | None,
        typer.Option(
            help="Replace the learned preconditions: name=0|1,... or a TOML file.", metavar="TEXT"
        ),
    ] = None,
    profile: ProfileOption = None,
    salvage: SalvageFlag = False,
    force: ForceFlag = False,
    quiet: QuietFlag = False,
    as_json: JsonFlag = False,
) -> None:
    """Learn an execution model (preconditions + success model) from labelled experiences.

    Example: execmodel learn experiences.parquet --preconditions paper.toml -o model.json
    """
    _set_quiet(quiet)
    from execmodel.formats.inputs import check_output

    from . import report
    from .common import learn_from, load_logs, parse_preconditions

    loaded = load_logs(logs, profile, salvage)
    experiences, files = loaded.experiences, loaded.files
    check_output(output, files, (".json",), force=force)
    from execmodel.core.handle_grasp import HANDLE_GRASP
    from execmodel.core.preconditions import DEFAULT_MODE
    from execmodel.formats.model_file import provenance, write_model

    given = parse_preconditions(preconditions, HANDLE_GRASP)
    model, labelled = learn_from(experiences, files, given)
    write_model(output, model, provenance(files, "learn"))
    report.learned(
        model, len(labelled), int(labelled.success.sum()), output, given=given is not None
    )
    main_set = model.preconditions.get(DEFAULT_MODE, next(iter(model.preconditions.values())))
    _emit_json(
        as_json,
        {
            "experiences": len(labelled),
            "successes": int(labelled.success.sum()),
            # The set of experiences without a mode (or the only set), and every set by mode.
            "preconditions": {k: int(v) for k, v in main_set.values.items()},
            "preconditions_by_mode": {
                mode: {k: int(v) for k, v in pre.values.items()}
                for mode, pre in model.preconditions.items()
            },
            "skipped": loaded.skipped,
            "model": str(output),
        },
    )


def diagnose(
    logs: Logs,
    model_path: ModelOption,
    output: Annotated[
        Path, typer.Option("--output", "-o", metavar="FILE", help="Diagnoses file to write.")
    ],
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
    _set_quiet(quiet)
    from execmodel.formats.inputs import check_output
    from execmodel.formats.model_file import read_model

    from . import report
    from .common import (
        draw_failures,
        failure_batch,
        load_logs,
        of_action,
        resolve_profile,
        run_diagnosis,
        write_diagnoses,
    )

    workers = _workers(jobs, scheduler)
    model_file = read_model(model_path)
    loaded = load_logs(logs, profile, salvage, workers=workers)
    experiences, files = loaded.experiences, loaded.files
    row_output(output, [*files, model_path], as_json, force=force)
    if plot is not None:
        check_output(plot, [], (".png",), force=force)
    from execmodel.formats.diagnoses import diagnosis_columns

    search = _search_params(
        model_file.model, runs, alpha, samples, sigma_ratio, expansion, max_expansions
    )
    batch = failure_batch(of_action(experiences, model_file.model.action), model_file.model)
    failures = batch.failures
    diagnoses = run_diagnosis(model_file.model, batch, search, seed, workers)
    columns = diagnosis_columns(failures, diagnoses, batch.expected, model_file, search, seed)
    if plot is not None:  # first: a figure that cannot be drawn leaves no result
        draw_failures(plot, batch, columns["relations"])
    write_diagnoses(output, columns, failures, resolve_profile(profile).frame)
    report.diagnosed(failures, diagnoses, columns, output)
    _emit_json(
        as_json,
        {
            "failures": len(failures),
            "diagnosed": int(diagnoses.found.sum()),
            "relations": report.relation_counts(columns["relations"]),
            "causes": report.cause_counts(columns["relations"]),
            "skipped": loaded.skipped,
            "output": str(output),
        },
    )


def correct(
    logs: Logs,
    model_path: ModelOption,
    output: Annotated[
        Path, typer.Option("--output", "-o", metavar="FILE", help="Synthetic experiences to write.")
    ],
    diagnoses_path: Annotated[
        Path | None, typer.Option("--diagnoses", help="Reuse these diagnoses.", metavar="FILE")
    ] = None,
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
    _set_quiet(quiet)
    from execmodel.formats.inputs import check_output
    from execmodel.formats.model_file import read_model

    from .common import (
        correct_logged,
        failure_batch,
        load_diagnoses_for,
        load_logs,
        of_action,
        usable_success_model,
    )

    model_file = read_model(model_path)
    model = model_file.model
    usable_success_model(model, model_path)
    workers = _workers(jobs, scheduler)
    loaded = load_logs(logs, profile, salvage, workers=workers)
    experiences, files = loaded.experiences, loaded.files
    inputs = [*files, model_path, *([diagnoses_path] if diagnoses_path else [])]
    row_output(output, inputs, as_json, force=force)
    if plot is not None:
        check_output(plot, [], (".png",), force=force)
    correction = _correction_params(kappa, candidates, method, min_success)
    batch = failure_batch(of_action(experiences, model.action), model)
    failures = batch.failures
    if diagnoses_path is not None:
        diagnosed, falsifying = load_diagnoses_for(
            diagnoses_path, failures, model.library, model_file.model_id, force
        )
    else:
        diagnosed, falsifying = _diagnoses_to_correct(model, batch, alpha, method, seed, workers)
    corrections = correct_logged(model, batch, diagnosed, falsifying, correction, seed, workers)
    _write_corrections(
        output, plot, model, batch, corrections, diagnosed, falsifying, profile, as_json, loaded
    )


def _write_corrections(
    output, plot, model, batch, corrections, diagnosed, falsifying, profile, as_json, loaded
) -> None:
    """``correct``'s figure, synthetic experiences, report and summary."""
    import numpy as np
    from execmodel.core.correction import BELOW_MIN_SUCCESS

    from . import report
    from .common import correction_words, draw_failures, resolve_profile, write_synthetic

    failures = batch.failures
    if plot is not None:
        relations = [[model.library.names[k] for k in np.flatnonzero(r)] for r in diagnosed]
        draw_failures(plot, batch, relations, corrections.corrected)
    frame = resolve_profile(profile).frame
    write_synthetic(output, failures, corrections, diagnosed, falsifying, frame)
    report.corrected(failures, corrections, output, correction_words(failures, corrections))
    _emit_json(
        as_json,
        {
            "failures": len(failures),
            "corrected": int(corrections.ok.sum()),
            "corrected_from_violation": corrections.how.count("from_violation"),
            "below_min_success": corrections.reason.count(BELOW_MIN_SUCCESS),
            "skipped": loaded.skipped,
            "output": str(output),
        },
    )


MethodOption = Annotated[
    str,
    typer.Option(
        help="'centre': moved parameters to the middle of the region where the preconditions "
        "hold; 'paper': Algorithm 2 (gamma steps away from x_f, best F).",
        metavar="TEXT",
    ),
]
MinSuccessOption = Annotated[
    float,
    typer.Option(
        help="Corrections whose predicted success F is below this are not made.", metavar="FLOAT"
    ),
]
KappaOption = Annotated[
    float, typer.Option(help="κ: gamma shape of Algorithm 2's steps.", metavar="FLOAT")
]
CandidatesOption = Annotated[
    int, typer.Option(help="s_max: Algorithm 2's candidates.", metavar="N")
]
CorrectionAlphaOption = Annotated[
    float | None,
    typer.Option(
        help="α of the diagnosis run here when --diagnoses is not given (default: 0.2 with "
        "--method centre, as moving a parameter that was not a cause to the middle of R costs "
        "nothing; the model's α with --method paper).",
        metavar="FLOAT",
    ),
]


def _correction_params(kappa: float, candidates: int, method: str, min_success: float):
    """CorrectionParams from the options; a value out of bounds names its option."""
    return _settings(
        CorrectionParams, kappa=kappa, candidates=candidates, method=method, min_success=min_success
    )


def _diagnoses_to_correct(model, batch, alpha, method, seed, workers):
    """D and x_f for ``correct`` without --diagnoses: the paper's search settings, Σ as the
    model has it, α = 0.2 for the middle-of-R method (CORRECTION_ALPHA)."""
    from execmodel.core.correction import CORRECTION_ALPHA

    from .common import run_diagnosis

    if alpha is None and method == "centre":
        alpha = CORRECTION_ALPHA
    search = _paper_search(model, alpha)
    result = run_diagnosis(model, batch, search, seed, workers)
    return result.relations, result.falsifying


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
    output: Annotated[
        Path,
        typer.Option("--output", "-o", metavar="FILE", help="Table to write (.parquet, .csv)."),
    ],
    repeats: Annotated[
        int, typer.Option(help="Diagnoses per value, seeds S, S+1, ...", metavar="N")
    ] = 5,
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
    _set_quiet(quiet)
    from execmodel.core.search_tuning import sweep_values
    from execmodel.formats.inputs import check_output
    from execmodel.formats.model_file import read_model
    from execmodel.formats.tables import TABLE_SUFFIXES

    from . import report
    from .common import annotated_failures, failure_batch, load_logs, of_action, parse_values

    model = read_model(model_path).model
    loaded = load_logs(logs, profile, salvage)
    experiences, files = loaded.experiences, loaded.files
    check_output(output, [*files, model_path], TABLE_SUFFIXES, force=force)
    if plot is not None:
        check_output(plot, [*files, model_path], (".png",), force=force)
    if not 1 <= repeats <= 1000:
        raise InputError(None, "--repeats must be in [1, 1000]")
    try:
        chosen = sweep_values(parameter, parse_values(values))
    except ValueError as error:
        option = "--parameter" if "parameter" in str(error) else "--values"
        raise InputError(None, f"{option}: {error}") from None
    base = _search_params(model, runs, alpha, samples, sigma_ratio, expansion, max_expansions)
    batch = failure_batch(of_action(experiences, model.action), model)
    batch, truth = annotated_failures(batch, model.library)
    rows = _sweep_rows(model, batch, truth, base, parameter, chosen, repeats, seed)
    _write_sweep(output, plot, rows, parameter, chosen, repeats, truth, len(batch.failures))
    report.swept(parameter, rows, output, plot)
    _emit_json(
        as_json,
        {
            "parameter": parameter,
            "values": len(chosen),
            "repeats": repeats,
            "failures": len(batch.failures),
            "ground_truth": int(truth.sum()),
            "skipped": loaded.skipped,
            "output": str(output),
            "plot": None if plot is None else str(plot),
        },
    )


def _sweep_rows(model, batch, truth, base, parameter, chosen, repeats, seed):
    """The sweep's diagnoses, with a progress bar on a terminal."""
    import numpy as np
    from execmodel.core.diagnosis import diagnose_failures
    from execmodel.core.search_tuning import sweep as sweep_diagnoses

    from . import report

    with report.progress("Sweeping", len(chosen) * repeats) as advance:

        def diagnose_at(search, run_seed: int) -> np.ndarray:
            found = diagnose_failures(batch.batch, search, batch.streams(run_seed, "diagnosis"))
            advance(1)
            return found.relations

        try:
            return sweep_diagnoses(
                diagnose_at, truth, base, model.sigma_anchor, parameter, chosen, repeats, seed
            )
        except ValueError as error:
            raise InputError(None, f"--values: {error}") from None


def _write_sweep(output, plot, rows, parameter, chosen, repeats, truth, failures) -> None:
    """The table and, with ``plot``, the figure: both or neither."""
    import numpy as np
    from execmodel.formats.atomic import atomic_outputs
    from execmodel.formats.plots import write_sweep_figure
    from execmodel.formats.tables import sweep_table, write_table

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
                int(truth.sum()),
                title=f"{failures} annotated failures",
            )


def tune(
    logs: Logs,
    model_path: ModelOption,
    output: Annotated[
        Path, typer.Option("--output", "-o", metavar="FILE", help="Model file to write.")
    ],
    objective: Annotated[
        str, typer.Option(help="What to maximise: f1 (of relations).", metavar="TEXT")
    ] = "f1",
    min_precision: Annotated[
        float | None,
        typer.Option(
            help="Instead: the most recall whose precision is at least this.", metavar="FLOAT"
        ),
    ] = None,
    folds: Annotated[int, typer.Option(help="K of the K-fold cross-validation.", metavar="N")] = 5,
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
    _set_quiet(quiet)
    from execmodel.core.model import SearchDefaults
    from execmodel.formats.inputs import check_output
    from execmodel.formats.model_file import provenance, read_model, write_model

    from . import report
    from .common import annotated_failures, failure_batch, load_logs, of_action, tuning_summary

    model_file = read_model(model_path)
    model = model_file.model
    loaded = load_logs(logs, profile, salvage)
    experiences, files = loaded.experiences, loaded.files
    check_output(output, [*files, model_path], (".json",), force=force)
    if objective != "f1":
        raise InputError(None, f"--objective: unknown objective {objective!r} (f1)")
    if min_precision is not None and not 0 < min_precision <= 1:
        raise InputError(None, "--min-precision must be in (0, 1]")
    if not 2 <= folds <= 100:
        raise InputError(None, "--folds must be in [2, 100]")
    base = _search_params(model, runs, None, samples, 1.0, expansion, max_expansions)
    batch = failure_batch(of_action(experiences, model.action), model)
    batch, truth = annotated_failures(batch, model.library)
    tuned = _tune(model, batch, truth, base, seed, min_precision, folds, per_parameter)
    sigma = tuple(r * a for r, a in zip(tuned.ratios, model.sigma_anchor, strict=True))
    new_model = replace(model, search=SearchDefaults(sigma=sigma, alpha=tuned.alpha))
    origin = provenance([*files, model_path], "tune")
    origin["tuning"] = tuning_summary(tuned, len(batch.failures))
    write_model(output, new_model, origin)
    report.tuned(tuned, sigma, len(batch.failures), output)
    summary = tuning_summary(tuned, len(batch.failures))
    _emit_json(as_json, {**summary, "skipped": loaded.skipped, "model": str(output)})


def _tune(model, batch, truth, base, seed, min_precision, folds, per_parameter):
    """Algorithm 1's support at every Σ of the grid (one seed for all), then the choice by
    cross-validation; a progress bar on a terminal."""
    import numpy as np
    from execmodel.core.diagnosis import diagnose_failures
    from execmodel.core.search_tuning import PER_PARAMETER_RATIOS, TUNING_RATIOS, tune_search

    from . import report

    n_params = len(model.sigma_anchor)
    grid = len(PER_PARAMETER_RATIOS) ** n_params if per_parameter else len(TUNING_RATIOS)
    streams = batch.streams(seed, "diagnosis")  # one seed for every Σ of the grid
    with report.progress("Tuning", grid) as advance:

        def support_of(ratios: tuple[float, ...]) -> np.ndarray:
            sigma = tuple(r * a for r, a in zip(ratios, model.sigma_anchor, strict=True))
            search = replace(base, sigma=sigma)
            found = diagnose_failures(batch.batch, search, streams)
            advance(1)
            return found.support

        return tune_search(
            support_of,
            truth,
            n_params,
            np.random.default_rng([seed, 2]),
            min_precision=min_precision,
            folds=folds,
            per_parameter=per_parameter,
        )


def retrain(
    logs: Logs,
    model_path: ModelOption,
    output: Annotated[
        Path, typer.Option("--output", "-o", metavar="FILE", help="New model file to write.")
    ],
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
    _set_quiet(quiet)
    from execmodel.core.model import corrected_failures, retrain_model, retrain_work
    from execmodel.formats.inputs import check_output
    from execmodel.formats.model_file import provenance, read_model, write_model

    from . import report
    from .common import failure_arrays, learned_from, load_logs, of_action

    model_file = read_model(model_path)
    loaded = load_logs(logs, profile, salvage)
    experiences, files = loaded.experiences, loaded.files
    experiences = of_action(experiences, model_file.model.action)
    check_output(output, [*files, model_path], (".json",), force=force)
    synthetic = experiences.take(experiences.synthetic)
    if len(synthetic) == 0:
        raise InputError(files[0], "no synthetic experiences (write them with `correct`)")
    e = experiences
    failed = e.take(corrected_failures(e.failed, e.synthetic, e.episode_id, e.source_episode_id))
    failed_params, _ = failure_arrays(failed)
    synthetic_params, _ = failure_arrays(synthetic)
    # A sparse F keeps no rows: the failures are added unless they come from its own logs.
    known = learned_from(model_file, sorted({Path(p) for p in failed.source}))
    try:
        work = retrain_work(
            model_file.model, failed_params, synthetic_params, only_corrections, known
        )
        with report.progress("Refitting the success model", work) as advance:
            model = retrain_model(
                model_file.model, failed_params, synthetic_params, only_corrections, advance, known
            )
    except ValueError as error:
        raise InputError(model_path, f"cannot refit the success model: {error}") from None
    command = "retrain --only-corrections" if only_corrections else "retrain"
    origin = provenance([*files, model_path], command)
    write_model(output, model, origin)
    report.retrained(model, len(failed), len(synthetic), output)
    _emit_json(
        as_json,
        {
            "failed": len(failed),
            "synthetic": len(synthetic),
            "training_experiences": model.success_model.n_experiences,
            "skipped": loaded.skipped,
            "model": str(output),
        },
    )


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
    _set_quiet(quiet)
    from . import report
    from .common import resolve_profile

    chosen = resolve_profile(profile)
    from execmodel.formats.info import describe, unreadable

    described = [describe(path, chosen) for path in paths]
    report.described(described, to_stdout=not as_json)
    _emit_json(as_json, {"files": described})
    failed = unreadable(described)
    for path, problem in failed:
        typer.echo(f"execmodel: error: {InputError(path, problem)}", err=True)
    if failed:
        raise typer.Exit(2)


def run(
    logs: Logs,
    output_dir: Annotated[
        Path,
        typer.Option(
            "--output", "-o", metavar="FOLDER", help="Folder for the results (made if missing)."
        ),
    ],
    preconditions: Annotated[
        str | None,
        typer.Option(
            help="Learn with these preconditions: name=0|1,... or a TOML file.", metavar="TEXT"
        ),
    ] = None,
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
    _set_quiet(quiet)
    from execmodel.formats.inputs import check_output

    from . import report
    from .common import load_logs

    if model_path is not None and preconditions is not None:
        raise InputError(None, "--model and --preconditions: give one (a model has its own)")
    workers = _workers(jobs, scheduler)
    loaded = load_logs(logs, profile, salvage, workers=workers)
    experiences, files = loaded.experiences, loaded.files
    output_dir.mkdir(parents=True, exist_ok=True)
    names = ["diagnoses.parquet", "corrections.parquet", "retrained.json", "report.md"]
    if model_path is None:
        names.insert(0, "model.json")
    targets = {name: output_dir / name for name in names}
    if plot is not None:
        targets["plot"] = plot
    inputs = [*files, *([model_path] if model_path else [])]
    for target in targets.values():
        check_output(target, inputs, (Path(target).suffix.lower(),), force=force)
    nightly = _nightly(experiences, files, model_path, preconditions, seed, targets, workers)
    summary = _write_nightly(nightly, loaded, inputs, targets, profile, seed)
    report.ran(summary, output_dir)
    _emit_json(as_json, summary)


@dataclass
class _Nightly:
    """What ``run`` computed, before anything is written."""

    model_file: object
    batch: object
    search: object
    diagnoses: object
    moved: object
    corrections: object
    retrained: object


def _nightly(experiences, files, model_path, preconditions, seed, targets, workers) -> _Nightly:
    """Learn (or read) the model, diagnose, correct (the middle of R, from relations found in
    a fifth of the runs) and retrain, in one pass over the logs' experiences."""
    from execmodel.core.correction import CORRECTION_ALPHA
    from execmodel.core.handle_grasp import HANDLE_GRASP
    from execmodel.core.model import retrain_model
    from execmodel.formats.model_file import ModelFile, provenance, read_model

    from .common import (
        correct_logged,
        failure_batch,
        learn_from,
        learned_from,
        of_action,
        parse_preconditions,
        run_diagnosis,
        usable_success_model,
    )

    if model_path is None:
        model, _ = learn_from(experiences, files, parse_preconditions(preconditions, HANDLE_GRASP))
        model_file = ModelFile(model, provenance(files, "run"))
    else:
        model_file = read_model(model_path)
        model = model_file.model
    usable_success_model(model, model_path or targets["model.json"])
    batch = failure_batch(of_action(experiences, model.action), model)
    search = _paper_search(model, None)
    diagnoses = run_diagnosis(model, batch, search, seed, workers)
    moved = diagnoses.relations | (diagnoses.support > CORRECTION_ALPHA)
    corrections = correct_logged(model, batch, moved, diagnoses.falsifying, None, seed, workers)
    ok = corrections.ok
    known = model_path is None or learned_from(model_file, files)
    retrained = retrain_model(
        model, batch.params[ok], corrections.corrected[ok], failures_learned=known
    )
    return _Nightly(model_file, batch, search, diagnoses, moved, corrections, retrained)


def _write_nightly(n: _Nightly, loaded, inputs, targets, profile, seed) -> dict:
    """Every output of ``run``, or none of them; returns the summary."""
    from execmodel.formats.atomic import atomic_outputs
    from execmodel.formats.diagnoses import diagnosis_columns
    from execmodel.formats.model_file import ModelFile, provenance, write_model

    from . import report
    from .common import draw_failures, resolve_profile, write_diagnoses, write_synthetic

    frame = resolve_profile(profile).frame
    model, model_file, batch = n.model_file.model, n.model_file, n.batch
    with atomic_outputs(list(targets.values())) as temporary:
        written = dict(zip(targets, temporary, strict=True))
        if "model.json" in written:
            sha = write_model(written["model.json"], model, model_file.provenance)
            model_file = ModelFile(model, model_file.provenance, sha)
        columns = diagnosis_columns(
            batch.failures, n.diagnoses, batch.expected, model_file, n.search, seed
        )
        write_diagnoses(written["diagnoses.parquet"], columns, batch.failures, frame)
        write_synthetic(
            written["corrections.parquet"],
            batch.failures,
            n.corrections,
            n.moved,
            n.diagnoses.falsifying,
            frame,
        )
        write_model(written["retrained.json"], n.retrained, provenance(inputs, "run"))
        summary = {
            "experiences": len(loaded.experiences),
            "failures": len(batch.failures),
            "diagnosed": int(n.diagnoses.found.sum()),
            "relations": report.relation_counts(columns["relations"]),
            "causes": report.cause_counts(columns["relations"]),
            "corrected": int(n.corrections.ok.sum()),
            "corrected_from_violation": n.corrections.how.count("from_violation"),
            "training_experiences": n.retrained.success_model.n_experiences,
            "skipped": loaded.skipped,
            "outputs": [str(t) for t in targets.values()],
        }
        markdown = report.nightly_markdown(summary, columns, loaded.files, loaded.reports)
        written["report.md"].write_text(markdown)
        if "plot" in written:
            draw_failures(written["plot"], batch, columns["relations"], n.corrections.corrected)
    return summary


#: The commands, in the order of the work: recordings -> model -> diagnoses -> corrections.
for _command in (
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
    except InputError as error:
        _fail(str(error), 2)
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
