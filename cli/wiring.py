"""What every command does around its one call into core: options into settings, logs and
models read and reported, outputs checked before any work starts."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from execmodel.formats import terminal_report
from execmodel.formats.errors import InputError

from . import report

if TYPE_CHECKING:  # imported where used: a command that fails on its input imports none
    from execmodel.core.execution import Execution
    from execmodel.formats.logs import LogsRead
    from execmodel.formats.model_file import ModelFile


def begin(quiet: bool) -> None:
    """``--quiet``: the report prints nothing (errors are not the report's: they still show)."""
    report.out.quiet = quiet


def execution(jobs: int = 1, scheduler: str | None = None) -> Execution:
    """Where the chunks run (``--jobs``, ``--scheduler``), with progress bars on a terminal."""
    from execmodel.core.execution import Execution, Workers

    return Execution(Workers(jobs=jobs, scheduler=scheduler), report.progress)


def load_logs(
    logs: Sequence[Path],
    profile: Path | None,
    salvage: bool,
    where: Execution | None = None,
    action: str | None = None,
) -> LogsRead:
    """Experiences from LOG... (Parquet and recordings) with a profile; what was skipped, copied
    or passed over is reported on stderr. Files named directly are checked first, as reading
    would (missing, a result of ours, a pipe, no log), before the readers are imported."""
    from execmodel.formats.inputs import expand_inputs
    from execmodel.formats.log_formats import sniff_format
    from execmodel.formats.profile import recording_profile

    chosen = recording_profile(profile, action)

    if not any(Path(log).is_dir() for log in logs):
        for path in expand_inputs(logs):
            sniff_format(path)
    from execmodel.formats.logs import read_logs

    mapper = None
    if where is not None and where.parallel:
        mapper = where.mapper()
        if where.workers.scheduler is not None:  # cluster workers open them from their folder
            logs = [Path(log).absolute() for log in logs]
    read = read_logs(logs, chosen, salvage, mapper)
    report.show(terminal_report.read_logs(read))
    return read


def model_and_logs(
    model_path: Path,
    logs: Sequence[Path],
    profile: Path | None,
    salvage: bool,
    where: Execution | None = None,
    usable: bool = False,
) -> tuple[ModelFile, LogsRead]:
    """The model file (``usable``: its F must evaluate, as predictions and corrections need),
    then the logs (:func:`load_logs`)."""
    from execmodel.formats.model_file import read_model, read_usable_model

    model_file = (read_usable_model if usable else read_model)(model_path)
    return model_file, load_logs(logs, profile, salvage, where)


def target(path: Path, kind: str, inputs: Sequence[Path | None], force: bool) -> Path:
    """An output path of ``kind`` (see ``formats.outputs.ENDINGS``; or an ending itself),
    checked before any work: its ending, its folder, never an input, not replaced unless
    ``force``."""
    from execmodel.formats.outputs import check_target

    return check_target(path, kind, [p for p in inputs if p is not None], force)


def row_output(
    output: Path,
    inputs: Sequence[Path | None],
    as_json: bool,
    plot: Path | None = None,
    force: bool = False,
    kind: str = "rows",
) -> None:
    """Check a row result's target, ``-`` (JSON Lines on stdout) or a file of a known ending,
    and ``--plot``'s figure, if any."""
    from execmodel.formats.outputs import STDOUT

    if str(output) != STDOUT:
        target(output, kind, inputs, force)
    elif as_json:
        raise InputError(None, "-o - and --json both write to stdout: choose one")
    if plot is not None:
        target(plot, "figure", [], force)


def counts_sources(model_file: ModelFile | None) -> Callable[[Sequence[str]], bool]:
    """Whether a model's F already counts the experiences of these source files (retraining
    must not count them twice); a model learned in this run (None) counts them all."""
    if model_file is None:
        return lambda sources: True
    from execmodel.formats.model_file import learned_from

    return lambda sources: learned_from(model_file, [Path(s) for s in sources])


def emit_json(enabled: bool, summary: dict) -> None:
    """``--json``: the summary on stdout, one line, keys sorted."""
    if enabled:
        sys.stdout.write(json.dumps(summary, sort_keys=True) + "\n")
