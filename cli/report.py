"""Human-readable reports on stderr: rich tables, and a progress bar only on a terminal."""

from __future__ import annotations

import contextlib
import functools
import io
import sys
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from execmodel.formats.nightly_report import skipped_words
from execmodel.formats.summaries import cause_counts

if TYPE_CHECKING:  # imported where used: a command that fails on its input imports neither
    from execmodel.core.evaluation import Evaluation
    from execmodel.core.relations import RelationLibrary
    from execmodel.formats.recording import ExtractionReport
    from rich.console import Console


def _table(title: str):
    """A rich table (rich is imported by the first report that draws one)."""
    from rich.table import Table

    return Table(title=title)


class Report:
    """Where the reports go: stderr, as rich text on a terminal and as plain text elsewhere.

    On a terminal: rich tables, colour (unless ``NO_COLOR``), progress bars. In a pipe or a
    cron job: no colour, prose and paths never wrapped, tables as plain Markdown-style rows,
    no trailing spaces, so that ``grep`` and mail readers see whole lines. ``quiet``: nothing.
    """

    def __init__(self) -> None:
        self.quiet = False

    @functools.cached_property
    def terminal(self) -> Console:
        """The rich console on stderr, made at its first use (it reads the environment then)."""
        from rich.console import Console

        return Console(stderr=True, highlight=False)

    @property
    def is_terminal(self) -> bool:
        return self.terminal.is_terminal

    def print(self, *objects, **options) -> None:
        if self.quiet:
            return
        if self.is_terminal:
            self.terminal.print(*objects, **options)
            return
        from rich import box
        from rich.console import Console
        from rich.table import Table

        plain = Console(
            file=io.StringIO(),
            width=10_000,
            soft_wrap=True,
            no_color=True,
            highlight=False,
            force_terminal=False,
            emoji=False,
        )
        for item in objects:
            if isinstance(item, Table):
                item.box = box.MARKDOWN
                item.title_justify = "left"
        with plain.capture() as captured:
            plain.print(*objects, **options)
        text = "\n".join(line.rstrip() for line in captured.get().splitlines())
        sys.stderr.write(text + "\n")


#: The report, on stderr (``--quiet``: nothing).
out = Report()


@contextlib.contextmanager
def progress(label: str, total: int) -> Iterator[Callable[[int], None]]:
    """A progress bar on an interactive terminal; nothing in pipelines and cron jobs."""
    if not out.is_terminal or out.quiet or total == 0:
        yield lambda done: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    columns = (f"[bold]{label}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=out.terminal, transient=True) as bar:
        task = bar.add_task(label, total=total)
        yield lambda done: bar.advance(task, done)


@contextlib.contextmanager
def status(label: str) -> Iterator[None]:
    """A spinner with a label on an interactive terminal (work without countable steps)."""
    if not out.is_terminal or out.quiet:
        yield
        return
    with out.terminal.status(label):
        yield


def left_out(counts, action: str) -> None:
    """Rows of other actions than the model's, left out."""
    if counts:
        names = ", ".join(counts)
        out.print(
            f"[yellow]Left out {sum(counts.values())} rows of other actions ({names}); "
            f"this model is for {action}"
        )


def learned(learned, output: Path, given: bool) -> None:
    """``learn``: the preconditions per mode and F."""

    model, labelled = learned.model, learned.labelled
    n, successes = len(labelled), int(labelled.success.sum())
    origin = "given (--preconditions)" if given else "learned"
    table = _table(f"Preconditions {origin}; F from {n} experiences ({successes} successes)")
    table.add_column("mode")
    table.add_column("relation")
    table.add_column("required value", justify="right")
    for mode, pre in sorted(model.preconditions.items()):
        for name, value in pre.values.items():
            table.add_row(mode or "(default)", name, "1" if value else "0")
    out.print(table)
    f = model.success_model
    from execmodel.core.success_model import describe_kernel

    sparse = f"sparse ({len(f.weights)} inducing points) " if hasattr(f, "weights") else ""
    out.print(
        f"Success model: {sparse}GP, {describe_kernel(f)}; Σ anchor "
        + ", ".join(f"{1000 * s:.1f}" for s in model.sigma_anchor)
        + f" mm. Wrote {output}"
    )
    bounds = f.at_bounds()
    if bounds:
        out.print(f"[yellow]Warning: the success model's {', '.join(bounds)}")
    for line in learned.warnings:
        out.print(f"[yellow]Warning: {line}")


def diagnosed(found, rows, library: RelationLibrary, output: Path) -> None:
    """``diagnose``: the failures by cause and the first ten explained."""
    n, diagnoses = len(found.failures), found.diagnoses
    done = int(diagnoses.found.sum())
    causes = cause_counts(rows.relations, library)
    table = _table(f"Diagnoses of {n} failed attempts ({done} diagnosed), by cause")
    table.add_column("the gripper was")
    table.add_column("failures", justify="right")
    phrases = dict(library.cause_phrases)
    for cause, count in causes.items():
        table.add_row(phrases.get(cause, cause), str(count))
    if n - done:
        table.add_row("(no diagnosis)", str(n - done))
    out.print(table)
    shown = min(n, 10)
    if shown:
        detail = _table(f"First {shown} failures")
        detail.add_column("episode")
        detail.add_column("explanation")
        for i in range(shown):
            detail.add_row(str(rows.episode_id[i]), rows.explanation[i])
        out.print(detail)
    out.print(f"Wrote {output}")


def corrected(done, output: Path) -> None:
    """``correct``: how the failures were corrected, the first ten."""
    failures, corrections, words = done.failures.failures, done.corrections, done.words
    reasons = Counter(r for r in corrections.reason if r)
    table = _table(f"Corrections of {len(failures)} failed attempts")
    table.add_column("outcome")
    table.add_column("failures", justify="right")
    table.add_row("corrected from the failed grasp", str(corrections.how.count("local")))
    table.add_row(
        "corrected from the nearest point of R", str(corrections.how.count("from_violation"))
    )
    for reason, count in reasons.most_common():
        table.add_row(f"not corrected: {reason}", str(count))
    out.print(table)
    if words:
        detail = _table(f"First {min(10, len(words))} failures")
        detail.add_column("episode")
        detail.add_column("correction")
        for i in range(min(10, len(words))):
            detail.add_row(str(failures.episode_id[i]), words[i] or corrections.reason[i])
        out.print(detail)
    out.print(f"Wrote {output}")


def retrained(done, output: Path) -> None:
    """``retrain``: what F was refitted on."""
    f = done.model.success_model
    failed, synthetic = len(done.failed), len(done.synthetic)
    out.print(
        f"Retrained the success model on {f.n_experiences} experiences "
        f"({failed} failures as 0, {synthetic} corrections as 1). Wrote {output}"
    )


def simulated(experiences, episodes: int, outputs: list[Path]) -> None:
    """``simulate``: attempts and failures written."""
    n = len(experiences)
    failures = int((~experiences.success).sum())
    line = f"Simulated {n} attempts, {failures} failures"
    if episodes - n:
        line += f" ({episodes - n} handles got no proposal from the model)"
    out.print(line + ". Wrote " + ", ".join(str(o) for o in outputs))


def sampled(handles: int, proposals: int, output: Path) -> None:
    out.print(f"Proposed grasps for {proposals} of {handles} handles. Wrote {output}")


def evaluated(result: Evaluation) -> None:
    """``evaluate``: recall per cause and false positives."""
    table = _table(f"Diagnoses against ground truth ({result.failures} failures)")
    for name, justify in (
        ("cause", "left"),
        ("failures", "right"),
        ("ground truth", "right"),
        ("correct", "right"),
        ("recall", "right"),
    ):
        table.add_column(name, justify=justify)
    for cause, counts in result.by_category.items():
        table.add_row(
            cause.replace("_", " "),
            str(counts.failures),
            str(counts.ground_truth),
            str(counts.correct),
            _percent(counts.recall),
        )
    table.add_row(
        "[bold]all relations",
        "",
        str(result.ground_truth),
        str(result.correct),
        _percent(result.recall),
        end_section=True,
    )
    out.print(table)
    fps = ", ".join(f"{k} {v}" for k, v in result.false_positives_by_relation.items())
    out.print(
        f"False positives: {result.false_positives} (precision {_percent(result.precision)})"
        + (f": {fps}" if fps else "")
    )
    if result.missing:
        out.print(f"[yellow]{result.missing} annotated failures have no diagnosis row")


def _percent(value: float) -> str:
    return "–" if value != value else f"{100 * value:.1f}%"


def extraction(reports: list[ExtractionReport]) -> None:
    """What reading the robot recordings skipped, one line per recording that skipped anything."""
    from rich.markup import escape

    for r in reports:
        if any(r.skipped().values()):
            line = f"{r.source}: skipped {skipped_words(r.skipped())}"
            if r.unknown_outcomes:
                seen = ", ".join(f"{text!r} ×{n}" for text, n in r.unknown_outcomes[:5])
                line += f"; unknown outcome strings: {seen}"
            out.print(f"[yellow]{escape(line)}")
        if r.dropped_transforms:
            out.print(f"[yellow]{escape(f'{r.source}: {r.dropped_transforms_why}')}")
        if r.salvage:
            out.print(f"[yellow]{escape(f'{r.source}: salvaged: {r.salvage}')}")


def copies(pairs: list[tuple[Path, Path]]) -> None:
    """Files read once because they are byte-identical copies of another input."""
    for copy, original in pairs:
        out.print(f"[yellow]{copy}: a byte-identical copy of {original}, read once")


def passed_over(files: list[tuple[Path, str]]) -> None:
    """Our own results found in log folders, not read as logs."""
    for path, what in files:
        out.print(f"[yellow]{path}: passed over: {what}")


def extracted(n: int, output: Path) -> None:
    out.print(f"Extracted {n} experiences. Wrote {output}")


def swept(parameter: str, swept, output: Path, plot) -> None:
    """``sweep``: mean counts per value (about 20 rows: the table has the rest)."""
    data, chosen, rows = swept
    table = _table(f"Sweep of {parameter}")
    for name in ("value", "correct", "false positives", "ground truth", "recall"):
        table.add_column(name, justify="right")
    by_value: dict[float, list] = {}
    for row in rows:
        by_value.setdefault(row.value, []).append(row.counts)
    step = max(1, len(by_value) // 20)
    for k, (value, counts) in enumerate(by_value.items()):
        if k % step and k != len(by_value) - 1:
            continue
        correct = sum(c.correct for c in counts) / len(counts)
        wrong = sum(c.false_positives for c in counts) / len(counts)
        truth = counts[0].ground_truth
        table.add_row(
            f"{value:g}", f"{correct:.1f}", f"{wrong:.1f}", str(truth), _percent(correct / truth)
        )
    out.print(table)
    out.print(f"Wrote {output}" + (f", {plot}" if plot else ""))


def tuned(result, model, failures: int, output: Path) -> None:
    """``tune``: the chosen settings, and their cross-validated score."""
    ratios = ", ".join(f"{r:g}" for r in result.ratios)
    sigmas = ", ".join(f"{1000 * s:.1f}" for s in model.search.sigma)
    cv = result.cross_validated
    out.print(
        f"Tuned on {failures} annotated failures ({result.objective}, {result.folds}-fold): "
        f"Σ = {sigmas} mm ({ratios} × anchor), α = {result.alpha:g}"
    )
    out.print(
        f"Held-out (cross-validated): recall {_percent(cv.recall)}, precision "
        f"{_percent(cv.precision)}, F1 {cv.f1:.3f}"
    )
    out.print(f"Wrote {output}")


def actions(libraries, to_stdout: bool) -> None:
    """``actions``: one row per built-in library."""
    table = _table("Actions")
    for name in ("action", "parameters", "relations", "causes"):
        table.add_column(name)
    for library in libraries:
        parameters = ", ".join(f"{p.name} ({p.unit})" for p in library.parameters)
        table.add_row(
            library.action,
            parameters,
            ", ".join(library.names),
            ", ".join(library.cause_names),
        )
    (_stdout_report() if to_stdout else out).print(table)


def described(descriptions: list[dict], to_stdout: bool = False) -> None:
    """``info``: a few lines per file, and a topic table for recordings.

    ``to_stdout``: the description is the command's output (``info x.bag | grep goal``), on
    stdout, as a terminal or a pipe takes it; otherwise it is a report, on stderr.
    """
    from execmodel.formats.info_text import description_lines

    shown = _stdout_report() if to_stdout else out
    for d in descriptions:
        for line in description_lines(d):
            shown.print(line)
        if d["kind"] == "folder":
            described(d["logs"], to_stdout)


def _stdout_report() -> Report:
    """A report on stdout: rich on a terminal, plain lines in a pipe (as on stderr)."""

    class Stdout(Report):
        @functools.cached_property
        def terminal(self) -> Console:
            from rich.console import Console

            return Console(highlight=False)  # stdout

        def print(self, *objects, **options) -> None:
            if self.is_terminal or self.quiet:
                super().print(*objects, **options)
                return
            with contextlib.redirect_stderr(sys.stdout):  # the plain text goes to sys.stderr
                super().print(*objects, **options)

    report = Stdout()
    report.quiet = out.quiet
    return report


def ran(summary: dict, folder: Path, phrases) -> None:
    table = _table(f"{summary['failures']} failures, by cause")
    table.add_column("the gripper was")
    table.add_column("failures", justify="right")
    for cause, count in summary["causes"].items():
        table.add_row(phrases.get(cause, cause), str(count))
    out.print(table)
    out.print(
        f"Diagnosed {summary['diagnosed']} of {summary['failures']} failures, corrected "
        f"{summary['corrected']}; the retrained model learned from "
        f"{summary['training_experiences']} experiences. Wrote {folder}"
    )
    if any(summary["skipped"].values()):
        out.print(f"[yellow]Skipped {skipped_words(summary['skipped'])}")


def predicted(scores, output: Path) -> None:
    """``predict``: how many were scored, and F's AUC."""
    n, holding, auc = len(scores.experiences), int(scores.holds.sum()), scores.auc
    line = f"Scored {n} experiences; the preconditions hold for {holding}"
    if auc is not None:
        line += f"; AUC of F against the known outcomes {auc:.3f}"
    out.print(f"{line}. Wrote {output}")
