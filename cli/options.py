"""The options the commands share, declared once. Their bounds are the settings dataclasses'
(:mod:`execmodel.core.settings`), checked when the command makes its settings; typer checks
only what it parses (a number, a path)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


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

#: The settings' fields whose option is not named after them.
_OPTION_OF_FIELD = {"sigma": "--sigma-ratio"}


def option_of(field: str) -> str:
    """The option that sets a settings field (an error names it): ``max_expansions`` is
    ``--max-expansions``."""
    return _OPTION_OF_FIELD.get(field, "--" + field.replace("_", "-"))


def _output(help: str):
    return Annotated[Path, typer.Option("--output", "-o", metavar="FILE", help=help)]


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
RowsOutput = _output(
    "Rows to write: .parquet, .mcap (with a 3D scene per attempt), .jsonl, .csv, or - for JSON "
    "Lines on stdout."
)
ExperiencesOutput = _output(
    "Experiences to write: .parquet, .jsonl, .csv, or - for JSON Lines on stdout."
)
ModelOutput = _output("Model file to write (.json).")
TableOutput = _output("Table to write (.parquet or .csv).")
ProposalsOutput = _output("Proposals to write (.parquet).")
DiagnosesOption = Annotated[
    Path | None, typer.Option("--diagnoses", help="Reuse these diagnoses.", metavar="FILE")
]
PreconditionsOption = Annotated[
    str | None,
    typer.Option(
        help="Preconditions instead of the learned ones: name=0|1,... or a TOML file.",
        metavar="NAME=0|1,...|FILE.toml",
    ),
]
ActionOption = Annotated[
    str | None,
    typer.Option(
        "--action",
        metavar="NAME|FILE.toml",
        help="The action: a built-in (execmodel actions) or a relation library in TOML "
        "(default: the logs' own action).",
    ),
]
JsonFlag = Annotated[bool, typer.Option("--json", help="Print a JSON summary on stdout.")]
ForceFlag = Annotated[
    bool, typer.Option("--force", help="Replace an existing output (its permissions are kept).")
]
PlotOption = Annotated[
    Path | None,
    typer.Option(metavar="FIG.png", help="Also draw the failures around the handle box (PNG)."),
]


def _foxglove_base(text: str | None) -> str | None:
    """Checked as it is parsed, before any work: an http(s) URL (formats.foxglove)."""
    from execmodel.formats.foxglove import check_base

    return check_base(text)


FoxgloveOption = Annotated[
    str | None,
    typer.Option(
        "--foxglove-base",
        metavar="URL",
        callback=_foxglove_base,
        help="Where the recordings are served (https://...): each row gets a foxglove_url "
        "that opens its recording in Foxglove at the attempt's time.",
    ),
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

#: The most local processes --jobs may start.
MAX_JOBS = 256


def _jobs(value: int) -> int:
    if not 0 <= value <= MAX_JOBS:
        raise typer.BadParameter(f"must be a whole number in [0, {MAX_JOBS}] (0: one per core)")
    return value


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
MethodOption = Annotated[
    str,
    typer.Option(
        help="'centre': moved parameters to the middle of the region where the preconditions "
        "hold; 'paper': Algorithm 2 (gamma steps away from x_f, best F).",
        metavar="centre|paper",
    ),
]


KernelOption = Annotated[
    str,
    typer.Option(
        help="F's kernel: 'ard', a length scale per parameter and a noise term (calibrated); "
        "'paper', the published constant × RBF with no noise term (to reproduce the paper).",
        metavar="ard|paper",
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
