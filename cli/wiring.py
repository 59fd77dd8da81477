"""What every command does around its one call into core: options into settings, logs and
models read and reported, outputs checked before any work starts."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from execmodel.formats.errors import InputError

from . import report

if TYPE_CHECKING:  # imported where used: a command that fails on its input imports none
    from execmodel.core.execution import Execution
    from execmodel.core.experiences import Experiences
    from execmodel.core.relations import RelationLibrary
    from execmodel.core.workflows import SearchOptions
    from execmodel.formats.model_file import ModelFile
    from execmodel.formats.profile import TopicProfile


def begin(quiet: bool) -> None:
    """``--quiet``: the report prints nothing (errors are not the report's: they still show)."""
    report.out.quiet = quiet


def execution(jobs: int = 1, scheduler: str | None = None) -> Execution:
    """Where the chunks run (``--jobs``, ``--scheduler``), with progress bars on a terminal."""
    from execmodel.core.execution import Execution, Workers

    return Execution(Workers(jobs=jobs, scheduler=scheduler), report.progress)


def profile_of(path: Path | None, action: str | None = None) -> TopicProfile:
    """The user's TOML profile, or the built-in profile of ``action`` (None: hsr-handle-grasp)."""
    from execmodel.formats.profile import HSR_HANDLE_GRASP, profile_of_action, read_profile

    if path is not None:
        return read_profile(path)
    return HSR_HANDLE_GRASP if action is None else profile_of_action(action)


def recording_profile(path: Path | None, action: str | None) -> TopicProfile | None:
    """The profile recordings are read with: the user's, the built-in one of ``--action``, or
    None: each recording's own built-in profile, by the goal topic it holds."""
    return None if path is None and action is None else profile_of(path, action)


def action_of(text: str | None) -> RelationLibrary | None:
    """``--action``: a built-in library by name, or a relation library in TOML (registered
    under its action name); None when not given."""
    if text is None:
        return None
    from execmodel.core.actions import UnknownAction, action_library, register

    if text.endswith(".toml") or Path(text).is_file():
        from execmodel.formats.library_file import read_library_toml

        library = read_library_toml(Path(text))
        try:
            return register(library)
        except ValueError as error:
            raise InputError(text, str(error)) from None
    try:
        return action_library(text)
    except UnknownAction as error:
        raise InputError(None, f"--action: {error}") from None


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
    profile: Path | None,
    salvage: bool,
    where: Execution | None = None,
    action: str | None = None,
) -> LoadedLogs:
    """Experiences from LOG... (Parquet and recordings) with a profile; what was skipped, copied
    or passed over is reported on stderr. Files named directly are checked first, as reading
    would (missing, a result of ours, a pipe, no log), before the readers are imported."""
    chosen = recording_profile(profile, action)
    from execmodel.formats.inputs import expand_inputs
    from execmodel.formats.log_formats import sniff_format

    if not any(Path(log).is_dir() for log in logs):
        for path in expand_inputs(logs):
            sniff_format(path)
    from execmodel.formats.logs import read_logs
    from execmodel.formats.recording import skipped_attempts

    mapper = None
    if where is not None and where.parallel:
        mapper = where.mapper()
        if where.workers.scheduler is not None:  # cluster workers open them from their folder
            logs = [Path(log).absolute() for log in logs]
    read = read_logs(logs, chosen, salvage, mapper)
    report.extraction(read.reports)
    report.copies(read.copies)
    report.repeats(read.repeats)
    report.passed_over(read.passed_over)
    return LoadedLogs(read.experiences, read.files, read.reports, skipped_attempts(read.reports))


def checked_model(path: Path) -> ModelFile:
    """A model file whose F can be evaluated; otherwise bad input naming the file."""
    from execmodel.formats.model_file import read_model

    model_file = read_model(path)
    try:
        model_file.model.success_model.check()
    except ValueError as error:
        raise InputError(path, f"unusable success model: {error}") from None
    return model_file


def target(path: Path, kind: str, inputs: Sequence[Path | None], force: bool) -> Path:
    """An output path of ``kind`` (see ``formats.outputs.ENDINGS``; or an ending itself),
    checked before any work: its ending, its folder, never an input, not replaced unless
    ``force``."""
    from execmodel.formats.outputs import check_target

    return check_target(path, kind, [p for p in inputs if p is not None], force)


def row_output(
    output: Path, inputs: list[Path], as_json: bool, mcap: bool = True, force: bool = False
) -> None:
    """Check a row result's target: ``-`` (JSON Lines on stdout) or a file of a known ending."""
    from execmodel.formats.outputs import STDOUT

    if str(output) == STDOUT:
        if as_json:
            raise InputError(None, "-o - and --json both write to stdout: choose one")
        return
    target(output, "rows" if mcap else "experiences", inputs, force)


def search_options(runs, alpha, samples, sigma_ratio, expansion, max_expansions) -> SearchOptions:
    from execmodel.core.workflows import SearchOptions

    return SearchOptions(runs, alpha, samples, sigma_ratio, expansion, max_expansions)
