"""What the commands tell a person: each function turns a command's result into the items a
terminal shows, in order: rich tables, and lines of text with rich markup (``[yellow]...``).

Nothing here prints. The command line prints the items on stderr (``cli.report``), as rich
text on a terminal and as :func:`plain_text` in a pipe; ``--quiet`` prints none. The
``--json`` summaries are :mod:`.summaries`, the nightly ``report.md`` :mod:`.nightly_report`.
rich is imported by the first function that draws a table.
"""

from __future__ import annotations

import io
import math
from collections import Counter
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .nightly_report import skipped_words
from .summaries import cause_counts

if TYPE_CHECKING:
    from execmodel.core.evaluation import Evaluation
    from execmodel.core.relations import RelationLibrary
    from rich.table import Table

    from .logs import LogsRead

#: What a report function returns: rich tables and lines of rich markup, shown in order.
Items = list[Any]

#: The rows of a per-failure detail table (the output file has all of them).
FIRST_FAILURES = 10


def plain_text(*items: Any, **options: Any) -> str:
    """The items as a pipe or a cron job takes them: no colour, prose and paths never wrapped,
    tables as Markdown-style rows with left-aligned titles, no trailing spaces (``options``:
    rich's ``Console.print`` options)."""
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
    for item in items:
        if isinstance(item, Table):
            item.box = box.MARKDOWN
            item.title_justify = "left"
    with plain.capture() as captured:
        plain.print(*items, **options)
    return "\n".join(line.rstrip() for line in captured.get().splitlines())


def _table(title: str, *columns: str, right: Iterable[str] = ()) -> Table:
    """A rich table with these columns; those named in ``right`` are right-justified."""
    from rich.table import Table

    table = Table(title=title)
    right = set(right)
    for name in columns:
        table.add_column(name, justify="right" if name in right else "left")
    return table


def _percent(value: float) -> str:
    return "–" if value != value else f"{100 * value:.1f}%"


def left_out(counts: Mapping[str, int], action: str, chosen_by: str = "this model is for") -> Items:
    """Rows of other actions than the chosen one, left out (``counts``: rows per action;
    ``chosen_by``: what chose ``action``)."""
    if not counts:
        return []
    names = ", ".join(counts)
    return [
        f"[yellow]Left out {sum(counts.values())} rows of other actions ({names}); "
        f"{chosen_by} {action}"
    ]


def _failures_by_cause(title: str, counts: Mapping[str, int], phrases: Mapping[str, str]) -> Table:
    """One row per cause, named by the words that complete "the gripper was ..."."""
    table = _table(title, "the gripper was", "failures", right=["failures"])
    for cause, count in counts.items():
        table.add_row(phrases.get(cause, cause), str(count))
    return table


def _first_failures(episodes, texts: list[str], column: str) -> Table:
    """The first failures' episode ids beside one text each (an explanation, a correction)."""
    shown = min(FIRST_FAILURES, len(texts))
    table = _table(f"First {shown} failures", "episode", column)
    for i in range(shown):
        table.add_row(str(episodes[i]), texts[i])
    return table


def learned(learned, output: Path, given: bool) -> Items:
    """``learn``: the preconditions per mode and F (``given``: set by --preconditions)."""
    model, labelled = learned.model, learned.labelled
    n, successes = len(labelled), int(labelled.success.sum())
    origin = "given (--preconditions)" if given else "learned"
    title = f"Preconditions {origin}; F from {n} experiences ({successes} successes)"
    table = _table(title, "mode", "relation", "required value", right=["required value"])
    for mode, pre in sorted(model.preconditions.items()):
        for name, value in pre.values.items():
            table.add_row(mode or "(default)", name, "1" if value else "0")
    from execmodel.core.success_model import describe_kernel

    f = model.success_model
    sparse = f"sparse ({len(f.weights)} inducing points) " if hasattr(f, "weights") else ""
    items = [
        table,
        f"Success model: {sparse}GP, {describe_kernel(f)}; Σ anchor "
        + _per_parameter(model.library, model.sigma_anchor)
        + f". Wrote {output}",
    ]
    bounds = f.at_bounds()
    if bounds:
        items.append(f"[yellow]Warning: the success model's {', '.join(bounds)}")
    return items + [f"[yellow]Warning: {line}" for line in learned.warnings]


def diagnosed(found, rows, library: RelationLibrary, output: Path) -> Items:
    """``diagnose``: the failures by cause and the first ten explained."""
    n = len(found.failures)
    done = int(found.diagnoses.found.sum())
    title = f"Diagnoses of {n} failed attempts ({done} diagnosed), by cause"
    causes = cause_counts(rows.relations, library)
    table = _failures_by_cause(title, causes, dict(library.cause_phrases))
    if n - done:
        table.add_row("(no diagnosis)", str(n - done))
    items = [table]
    if n:
        items.append(
            _first_failures(rows.episode_id, rows.explanation[:FIRST_FAILURES], "explanation")
        )
    return [*items, f"Wrote {with_layouts([output])}"]


def corrected(done, output: Path) -> Items:
    """``correct``: how the failures were corrected, the first ten."""
    failures, corrections, words = done.failures.failures, done.corrections, done.words
    title = f"Corrections of {len(failures)} failed attempts"
    table = _table(title, "outcome", "failures", right=["failures"])
    table.add_row("corrected from the failed grasp", str(corrections.how.count("local")))
    table.add_row(
        "corrected from the nearest grasp where the preconditions hold",
        str(corrections.how.count("from_violation")),
    )
    for reason, count in Counter(r for r in corrections.reason if r).most_common():
        table.add_row(f"not corrected: {reason}", str(count))
    items = [table]
    if words:
        shown = words[:FIRST_FAILURES]
        texts = [word or why for word, why in zip(shown, corrections.reason, strict=False)]
        items.append(_first_failures(failures.episode_id, texts, "correction"))
    return [*items, f"Wrote {with_layouts([output])}"]


def retrained(done, output: Path) -> Items:
    """``retrain``: what F was refitted on."""
    f = done.model.success_model
    failed, synthetic = len(done.failed), len(done.synthetic)
    return [
        f"Retrained the success model on {f.n_experiences} experiences "
        f"({failed} failures as 0, {synthetic} corrections as 1). Wrote {output}"
    ]


def simulated(experiences, episodes: int, outputs: list[Path]) -> Items:
    """``simulate``: attempts and failures written."""
    n = len(experiences)
    failures = int((~experiences.success).sum())
    line = f"Simulated {n} attempts, {failures} failures"
    if episodes - n:
        line += f" ({episodes - n} handles got no proposal from the model)"
    return [line + ". Wrote " + with_layouts(outputs)]


def with_layouts(outputs: list[Path]) -> str:
    """The outputs' names, each MCAP file's Foxglove layout after it (``-``: stdout)."""
    from .outputs import STDOUT, written_files

    if [str(output) for output in outputs] == [STDOUT]:
        return "the rows to stdout (JSON Lines)"
    return ", ".join(str(f) for output in outputs for f in written_files(output) or [output])


def sampled(handles: int, proposals: int, output: Path) -> Items:
    """``sample``: how many handles got a proposal."""
    return [f"Proposed grasps for {proposals} of {handles} handles. Wrote {output}"]


def extracted(kept, output: Path) -> Items:
    """``extract``: the experiences written (``kept``, ``core.workflows.OfAction``), and the
    rows of other actions left out."""
    rows = kept.rows
    action = str(rows.action[0]) if len(rows) else ""
    return [
        *left_out(kept.left_out, action, "--action keeps"),
        f"Extracted {len(rows)} experiences. Wrote {with_layouts([output])}",
    ]


def evaluated(result: Evaluation, phrases: Mapping[str, str]) -> Items:
    """``evaluate``: recall per cause and false positives, counted by relation (a failure may
    have several); each cause by the words ``diagnose`` uses (``phrases``)."""
    counted = ("failures", "relations in truth", "found", "recall")
    title = (
        f"Diagnoses against ground truth ({result.failures} failures), counted by relation: "
        "a failure may have several"
    )
    table = _table(title, "the gripper was", *counted, right=counted)
    for cause, counts in result.by_category.items():
        table.add_row(
            phrases.get(cause, cause.replace("_", " ")),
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
    fps = ", ".join(f"{k} {v}" for k, v in result.false_positives_by_relation.items())
    items = [
        table,
        f"False positives: {result.false_positives} (precision {_percent(result.precision)})"
        + (f": {fps}" if fps else ""),
    ]
    if result.missing:
        items.append(f"[yellow]{result.missing} annotated failures have no diagnosis row")
    return items


def read_logs(read: LogsRead) -> Items:
    """What reading LOG... skipped, per recording that skipped anything; the files read once
    because they are byte-identical copies of another input, and the attempts read once because
    an earlier file holds them with the same values; our own results found in log folders and
    not read as logs."""
    from rich.markup import escape

    items = []
    for r in read.reports:
        if any(r.skipped().values()):
            line = f"{r.source}: skipped {skipped_words(r.skipped())}"
            if r.unknown_outcomes:
                seen = ", ".join(f"{text!r} ×{n}" for text, n in r.unknown_outcomes[:5])
                line += f"; unknown outcome strings: {seen}"
            items.append(f"[yellow]{escape(line)}")
        if r.dropped_transforms:
            items.append(f"[yellow]{escape(f'{r.source}: {r.dropped_transforms_why}')}")
        if r.salvage:
            items.append(f"[yellow]{escape(f'{r.source}: salvaged: {r.salvage}')}")
    items += [
        f"[yellow]{copy}: a byte-identical copy of {original}, read once"
        for copy, original in read.copies
    ]
    for later, earlier, n in read.repeats:
        what = f"{n} attempt{'s' if n != 1 else ''}"
        items.append(f"[yellow]{later}: {what} also in {earlier} (the same values), read once")
    return items + [f"[yellow]{path}: passed over: {what}" for path, what in read.passed_over]


def swept(parameter: str, swept, output: Path, plot: Path | None) -> Items:
    """``sweep``: mean counts per value (about 20 rows: the table has the rest)."""
    data, chosen, rows = swept
    columns = ("value", "correct", "false positives", "ground truth", "recall")
    table = _table(f"Sweep of {parameter}", *columns, right=columns)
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
            f"{value:g}",
            f"{correct:.1f}",
            f"{wrong:.1f}",
            str(truth),
            _percent(correct / truth if truth else math.nan),  # no annotated relation: no recall
        )
    return [table, f"Wrote {output}" + (f", {plot}" if plot else "")]


def _per_parameter(library, values) -> str:
    """One value per parameter in its display unit: "4.9, 11.0, 4.1 mm" when all are metres,
    else each with its own ("4.9 mm, 5.0°, 0.15 s")."""
    units = [p.unit for p in library.parameters]
    if all(unit == "m" for unit in units):
        return ", ".join(f"{1000 * v:.1f}" for v in values) + " mm"
    words = {
        "m": lambda v: f"{1000 * v:.1f} mm",
        "rad": lambda v: f"{math.degrees(v):.1f}°",
        "s": lambda v: f"{v:.3g} s",
    }
    return ", ".join(
        words.get(unit, lambda v, u=unit: f"{v:g} {u}")(float(v))
        for unit, v in zip(units, values, strict=True)
    )


def tuned(result, model, failures: int, output: Path) -> Items:
    """``tune``: the chosen settings, and their cross-validated score."""
    ratios = ", ".join(f"{r:g}" for r in result.ratios)
    sigmas = _per_parameter(model.library, model.search.sigma)
    cv = result.cross_validated
    return [
        f"Tuned on {failures} annotated failures ({result.objective}, {result.folds}-fold): "
        f"Σ = {sigmas} ({ratios} × anchor), α = {result.alpha:g}",
        f"Held-out (cross-validated): recall {_percent(cv.recall)}, precision "
        f"{_percent(cv.precision)}, F1 {cv.f1:.3f}",
        f"Wrote {output}",
    ]


def actions(libraries: Iterable[RelationLibrary]) -> Items:
    """``actions``: one row per built-in library."""
    table = _table("Actions", "action", "parameters", "relations", "causes")
    for library in libraries:
        parameters = ", ".join(f"{p.name} ({p.unit})" for p in library.parameters)
        table.add_row(
            library.action,
            parameters,
            ", ".join(library.names),
            ", ".join(library.cause_names),
        )
    return [table]


def described(descriptions: list[dict]) -> Items:
    """``info``: a few lines per file, and a topic table for recordings; a folder's logs after
    the folder's own lines."""
    from .info_text import description_lines

    items = []
    for d in descriptions:
        items += description_lines(d)
        if d["kind"] == "folder":
            items += described(d["logs"])
    return items


def ran(summary: dict, folder: Path, phrases: Mapping[str, str]) -> Items:
    """``run``: the failures by cause, what each stage did (``summary``: its ``--json``)."""
    table = _failures_by_cause(
        f"{summary['failures']} failures, by cause", summary["causes"], phrases
    )
    items = [
        table,
        f"Diagnosed {summary['diagnosed']} of {summary['failures']} failures, corrected "
        f"{summary['corrected']}; the retrained model learned from "
        f"{summary['training_experiences']} experiences. Wrote {folder}"
        + "".join(f", {o}" for o in summary["outputs"] if o.endswith(".png")),
    ]
    if any(summary["skipped"].values()):
        items.append(f"[yellow]Skipped {skipped_words(summary['skipped'])}")
    gate = summary.get("verification")
    if gate is not None:
        why = "; ".join(gate["reasons"])
        items.append("[green]Verified: promote" if gate["promote"] else f"[red]Refused: {why}")
    return items


def predicted(scores, output: Path) -> Items:
    """``predict``: how many were scored, and F's AUC."""
    n, holding, auc = len(scores.experiences), int(scores.holds.sum()), scores.auc
    line = f"Scored {n} experiences; the preconditions hold for {holding}"
    if auc is not None:
        line += f"; AUC of F against the known outcomes {auc:.3f}"
    return [f"{line}. Wrote {with_layouts([output])}"]


def _score(value: float | None, share: bool = False) -> str:
    if value is None or value != value:
        return "-"
    return f"{value:.1%}" if share else f"{value:.3f}"


def verified(verdict, left_out: int) -> Items:
    """``verify``: both models on the held-out attempts, what changed, and the verdict."""
    title = (
        f"Held-out attempts: {verdict.attempts} ({verdict.successes} successes; "
        f"{left_out} left out, in files a model was made from)"
    )
    table = _table(title, "", "new", "current", right=["new", "current"])
    new, current = verdict.new, verdict.current
    table.add_row("AUC", _score(new.auc), _score(current.auc))
    table.add_row("Brier score", _score(new.brier), _score(current.brier))
    table.add_row(
        "calibration error", _score(new.calibration_error), _score(current.calibration_error)
    )
    table.add_row(
        "recorded successes rejected",
        _score(new.rejected_successes, True),
        _score(current.rejected_successes, True),
    )
    if verdict.closed_loop is not None:
        loop_new, loop_current = verdict.closed_loop
        table.add_row(
            "simulated closed-loop success", _score(loop_new, True), _score(loop_current, True)
        )
    items: list = [table]
    for change in verdict.changes:
        added = ", ".join(change.added) or "none"
        removed = ", ".join(change.removed) or "none"
        items.append(
            f"Preconditions ({change.mode or 'default'}): added {added}; removed {removed}"
        )
    if verdict.promote:
        return [*items, "[green]Promote: the new model is no worse on the held-out attempts."]
    return [*items, "[red]Do not promote:", *(f"[red]  - {r}" for r in verdict.reasons)]


def help_text(doc: str) -> str:
    """A command's docstring as its ``--help``: the example kept on its own lines (click
    rewraps a paragraph unless it starts with a ``\\b`` line, and breaks a long command at its
    hyphens)."""
    return doc.replace("\n\n    Example:", "\n\n    \b\n    Example:")
