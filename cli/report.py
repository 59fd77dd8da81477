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
        """The console on stderr, made at its first use (it reads the environment then)."""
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


console = Report()


@contextlib.contextmanager
def progress(label: str, total: int) -> Iterator[Callable[[int], None]]:
    """A progress bar on an interactive terminal; nothing in pipelines and cron jobs."""
    if not console.is_terminal or console.quiet or total == 0:
        yield lambda done: None
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    columns = (f"[bold]{label}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console.terminal, transient=True) as bar:
        task = bar.add_task(label, total=total)
        yield lambda done: bar.advance(task, done)


@contextlib.contextmanager
def status(label: str) -> Iterator[None]:
    """A spinner with a label on an interactive terminal (work without countable steps)."""
    if not console.is_terminal or console.quiet:
        yield
        return
    with console.terminal.status(label):
        yield


def left_out(counts, action: str) -> None:
    """Rows of other actions than the model's, left out."""
    if counts:
        names = ", ".join(counts)
        console.print(
            f"[yellow]Left out {sum(counts.values())} rows of other actions ({names}); "
            f"this model is for {action}"
        )


def learned(learned, output: Path, given: bool, skipped: dict) -> dict:
    """``learn``: the preconditions per mode and F; returns the ``--json`` summary."""
    from execmodel.core.preconditions import DEFAULT_MODE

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
    console.print(table)
    f = model.success_model
    sparse = f"sparse ({len(f.weights)} inducing points) " if hasattr(f, "weights") else ""
    console.print(
        f"Success model: {sparse}GP, constant × RBF (constant {f.constant:.3g}, "
        f"length scale {f.length_scale:.3g} m); Σ anchor "
        + ", ".join(f"{1000 * s:.1f}" for s in model.sigma_anchor)
        + f" mm. Wrote {output}"
    )
    bounds = f.at_bounds()
    if bounds:
        console.print(f"[yellow]Warning: the success model's {', '.join(bounds)}")
    main_set = model.preconditions.get(DEFAULT_MODE, next(iter(model.preconditions.values())))
    return {
        "experiences": n,
        "successes": successes,
        # The set of experiences without a mode (or the only set), and every set by mode.
        "preconditions": {k: int(v) for k, v in main_set.values.items()},
        "preconditions_by_mode": {
            mode: {k: int(v) for k, v in pre.values.items()}
            for mode, pre in model.preconditions.items()
        },
        "skipped": skipped,
        "model": str(output),
    }


def cause_counts(relations, library: RelationLibrary) -> dict[str, int]:
    """Failures each cause explains (a failure may have several), most frequent first."""
    counts = Counter(cause for names in relations for cause in library.causes_of(names))
    return dict(counts.most_common())


def relation_counts(relations) -> dict[str, int]:
    """Failures each relation was diagnosed in, by name."""
    return dict(sorted(Counter(name for names in relations for name in names).items()))


def diagnosed(found, rows, library: RelationLibrary, output: Path, skipped: dict) -> dict:
    """``diagnose``: the failures by cause and the first ten explained; the summary."""
    n, diagnoses = len(found.failures), found.diagnoses
    done = int(diagnoses.found.sum())
    causes = cause_counts(rows["relations"], library)
    table = _table(f"Diagnoses of {n} failed attempts ({done} diagnosed), by cause")
    table.add_column("the gripper was")
    table.add_column("failures", justify="right")
    phrases = dict(library.cause_phrases)
    for cause, count in causes.items():
        table.add_row(phrases.get(cause, cause), str(count))
    if n - done:
        table.add_row("(no diagnosis)", str(n - done))
    console.print(table)
    shown = min(n, 10)
    if shown:
        detail = _table(f"First {shown} failures")
        detail.add_column("episode")
        detail.add_column("explanation")
        for i in range(shown):
            detail.add_row(str(rows["episode_id"][i]), rows["explanation"][i])
        console.print(detail)
    console.print(f"Wrote {output}")
    return {
        "failures": n,
        "diagnosed": done,
        "relations": relation_counts(rows["relations"]),
        "causes": causes,
        "skipped": skipped,
        "output": str(output),
    }


def corrected(done, output: Path, skipped: dict) -> dict:
    """``correct``: how the failures were corrected, the first ten; the summary."""
    from execmodel.core.correction import BELOW_MIN_SUCCESS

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
    console.print(table)
    if words:
        detail = _table(f"First {min(10, len(words))} failures")
        detail.add_column("episode")
        detail.add_column("correction")
        for i in range(min(10, len(words))):
            detail.add_row(str(failures.episode_id[i]), words[i] or corrections.reason[i])
        console.print(detail)
    console.print(f"Wrote {output}")
    return {
        "failures": len(failures),
        "corrected": int(corrections.ok.sum()),
        "corrected_from_violation": corrections.how.count("from_violation"),
        "below_min_success": corrections.reason.count(BELOW_MIN_SUCCESS),
        "skipped": skipped,
        "output": str(output),
    }


def retrained(done, output: Path, skipped: dict) -> dict:
    """``retrain``: what F was refitted on; the summary."""
    f = done.model.success_model
    failed, synthetic = len(done.failed), len(done.synthetic)
    console.print(
        f"Retrained the success model on {f.n_experiences} experiences "
        f"({failed} failures as 0, {synthetic} corrections as 1). Wrote {output}"
    )
    return {
        "failed": failed,
        "synthetic": synthetic,
        "training_experiences": f.n_experiences,
        "skipped": skipped,
        "model": str(output),
    }


def simulated(experiences, episodes: int, outputs: list[Path]) -> dict:
    """``simulate``: attempts and failures written; the summary."""
    n = len(experiences)
    failures = int((~experiences.success).sum())
    line = f"Simulated {n} attempts, {failures} failures"
    if episodes - n:
        line += f" ({episodes - n} handles got no proposal from the model)"
    console.print(line + ". Wrote " + ", ".join(str(o) for o in outputs))
    return {
        "episodes": n,
        "failures": failures,
        "successes": n - failures,
        "no_proposal": episodes - n,
        "outputs": [str(o) for o in outputs],
    }


def sampled(handles: int, proposals: int, output: Path) -> dict:
    console.print(f"Proposed grasps for {proposals} of {handles} handles. Wrote {output}")
    return {"handles": handles, "proposals": proposals, "output": str(output)}


def _number(value: float) -> float | None:
    return None if value != value else round(value, 6)  # NaN -> null


def evaluated(result: Evaluation, skipped: dict) -> dict:
    """``evaluate``: recall per cause and false positives; the summary."""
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
    console.print(table)
    fps = ", ".join(f"{k} {v}" for k, v in result.false_positives_by_relation.items())
    console.print(
        f"False positives: {result.false_positives} (precision {_percent(result.precision)})"
        + (f": {fps}" if fps else "")
    )
    if result.missing:
        console.print(f"[yellow]{result.missing} annotated failures have no diagnosis row")
    categories = {
        cause: {
            "failures": c.failures,
            "ground_truth": c.ground_truth,
            "correct": c.correct,
            "recall": _number(c.recall),
        }
        for cause, c in result.by_category.items()
    }
    return {
        "failures": result.failures,
        "ground_truth": result.ground_truth,
        "correct": result.correct,
        "false_positives": result.false_positives,
        "recall": _number(result.recall),
        "precision": _number(result.precision),
        "missing_diagnoses": result.missing,
        "by_category": categories,
        "false_positives_by_relation": dict(result.false_positives_by_relation),
        "skipped": skipped,
    }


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
            console.print(f"[yellow]{escape(line)}")
        if r.dropped_transforms:
            console.print(f"[yellow]{escape(f'{r.source}: {r.dropped_transforms_why}')}")
        if r.salvage:
            console.print(f"[yellow]{escape(f'{r.source}: salvaged: {r.salvage}')}")


def copies(pairs: list[tuple[Path, Path]]) -> None:
    """Files read once because they are byte-identical copies of another input."""
    for copy, original in pairs:
        console.print(f"[yellow]{copy}: a byte-identical copy of {original}, read once")


def passed_over(files: list[tuple[Path, str]]) -> None:
    """Our own results found in log folders, not read as logs."""
    for path, what in files:
        console.print(f"[yellow]{path}: passed over: {what}")


def extracted(loaded, output: Path) -> dict:
    """``extract``: experiences written; the summary."""
    e = loaded.experiences
    console.print(f"Extracted {len(e)} experiences. Wrote {output}")
    return {
        "experiences": len(e),
        "failures": int(e.failed.sum()),
        "skipped": loaded.skipped,
        "salvaged": [r.salvage for r in loaded.reports if r.salvage],
        "files": [str(f) for f in loaded.files],
        "output": str(output),
    }


def swept(parameter: str, swept, repeats: int, output: Path, plot, skipped: dict) -> dict:
    """``sweep``: mean counts per value (about 20 rows: the table has the rest); the summary."""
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
    console.print(table)
    console.print(f"Wrote {output}" + (f", {plot}" if plot else ""))
    return {
        "parameter": parameter,
        "values": len(chosen),
        "repeats": repeats,
        "failures": len(data.failures),
        "ground_truth": int(data.truth.sum()),
        "skipped": skipped,
        "output": str(output),
        "plot": None if plot is None else str(plot),
    }


def tuning_summary(tuned, failures: int) -> dict:
    """What ``tune`` chose and how well, for ``--json`` and the model's provenance."""

    def counts(c) -> dict:
        return {
            "correct": c.correct,
            "false_positives": c.false_positives,
            "ground_truth": c.ground_truth,
            "recall": _number(c.recall),
            "precision": _number(c.precision),
            "f1": _number(c.f1),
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


def tuned(result, model, failures: int, output: Path, skipped: dict) -> dict:
    """``tune``: the chosen settings, and their cross-validated score; the summary."""
    ratios = ", ".join(f"{r:g}" for r in result.ratios)
    sigmas = ", ".join(f"{1000 * s:.1f}" for s in model.search.sigma)
    cv = result.cross_validated
    console.print(
        f"Tuned on {failures} annotated failures ({result.objective}, {result.folds}-fold): "
        f"Σ = {sigmas} mm ({ratios} × anchor), α = {result.alpha:g}"
    )
    console.print(
        f"Held-out (cross-validated): recall {_percent(cv.recall)}, precision "
        f"{_percent(cv.precision)}, F1 {cv.f1:.3f}"
    )
    console.print(f"Wrote {output}")
    return {**tuning_summary(result, failures), "skipped": skipped, "model": str(output)}


def described(descriptions: list[dict], to_stdout: bool = False) -> None:
    """``info``: a few lines per file, and a topic table for recordings.

    ``to_stdout``: the description is the command's output (``info x.bag | grep goal``), on
    stdout, as a terminal or a pipe takes it; otherwise it is a report, on stderr.
    """
    out = _describe_console() if to_stdout else console
    for d in descriptions:
        kind = f" ({d['format']})" if "format" in d else ""
        out.print(f"[bold]{_escape(d['path'])}[/bold]: {d['kind']}{kind}")
        if "problem" in d:
            out.print(f"  [yellow]{_escape(d['problem'])}")
        if d["kind"] == "folder":
            described(d["logs"], to_stdout)
        elif d["kind"] != "unreadable":
            _DESCRIBE.get(d["kind"], _describe_table)(d, out)


def _describe_console() -> Report:
    """A report console on stdout: rich on a terminal, plain lines in a pipe (as on stderr)."""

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

    out = Stdout()
    out.quiet = console.quiet
    return out


def _escape(text: str) -> str:
    from rich.markup import escape

    return escape(str(text))


def _describe_model(d: dict, out: Report) -> None:
    training, kernel = d["training"], d["kernel"]
    inducing = kernel.get("inducing_points")
    sparse = f"sparse GP on {inducing} inducing points, " if inducing else ""
    out.print(
        f"  {d['action']}, model id {d['model_id']}; F from {training['experiences']} "
        f"experiences ({training['successes']} successes), {sparse}constant × RBF (constant "
        f"{kernel['constant']:.3g}, length scale {kernel['length_scale']:.3g} m)"
    )
    for mode, values in d["preconditions"].items():
        required = ", ".join(f"{k}={v}" for k, v in values.items())
        out.print(f"  preconditions {mode}: {required}")
    if d["search"]:
        sigma = ", ".join(f"{1000 * v:.1f}" for v in d["search"]["sigma"])
        out.print(f"  tuned search: Σ = {sigma} mm, α = {d['search']['alpha']:g}")
    out.print(f"  made by: {_escape(d['provenance'].get('command', '?'))}")


def _describe_recording(d: dict, out: Report) -> None:
    if d.get("time_range"):
        span = f"{d['time_range']['start']} to {d['time_range']['end']}"
        out.print(f"  {span} ({d['duration_s']:.3f} s)" if d.get("duration_s") else f"  {span}")
    table = _table("topics")
    for name in ("topic", "type", "messages", "rate (Hz)"):
        table.add_column(name, justify="left" if name in ("topic", "type") else "right")
    for t in d["topics"]:
        rate = t.get("rate_hz")
        table.add_row(
            _escape(t["topic"]),
            _escape(t["type"]),
            str(t["messages"]),
            "–" if rate is None else f"{rate:.3g}",
        )
    out.print(table)
    for topic, frames in (d.get("frames") or {}).items():
        out.print(f"  frames on {_escape(topic)}: {_escape(', '.join(frames))}")
    if d.get("transforms") is not None:
        _describe_transforms(d["transforms"], out)
    if d.get("attempts") is not None:
        skipped = ", ".join(f"{n} {why}" for why, n in d["skipped"].items() if n)
        out.print(
            f"  {d['attempts']} attempts, {d['failures']} failures"
            + (f"; skipped: {skipped}" if skipped else "")
        )


def _describe_transforms(tf: dict, out: Report) -> None:
    """The transform tree: each frame's parent, static or moving, whether it reaches the
    profile frame; the static edges that changed; the samples dropped."""
    topics = ", ".join(tf["topics"])
    if not tf["frames"]:
        out.print(f"  no transforms on {_escape(topics)}")
    else:
        target = tf["profile_frame"]
        table = _table(f"transform tree ({topics})")
        for name in ("frame", "parent", "kind", "samples", f"reaches {target}"):
            table.add_column(_escape(name), justify="right" if name == "samples" else "left")
        for link in tf["frames"]:
            table.add_row(
                _escape(link["frame"]),
                "(root)" if link["parent"] is None else _escape(link["parent"]),
                link["kind"],
                str(link["samples"]) if link["parent"] is not None else "",
                "yes" if link["reaches_profile_frame"] else "no",
            )
        out.print(table)
    for change in tf["static_changes"]:
        first, *later = change["from"]
        out.print(
            f"  static {_escape(change['parent'])} -> {_escape(change['child'])} changed at "
            f"{', '.join(later)} (first published {first})"
        )
    if tf["dropped"]["samples"]:
        out.print(f"  [yellow]{_escape(tf['dropped']['why'])}")


def _describe_diagnoses(d: dict, out: Report) -> None:
    out.print(f"  {d['failures']} failures, {d['diagnosed']} diagnosed")
    if "made_with" in d:
        made = "; ".join(f"{k} {', '.join(map(str, v))}" for k, v in d["made_with"].items())
        out.print(f"  made with {made}")


def _describe_sweep(d: dict, out: Report) -> None:
    swept = ", ".join(d["parameter"])
    out.print(f"  {d['rows']} rows: {d['values']} values of {swept}")


def _describe_table(d: dict, out: Report) -> None:
    out.print(
        f"  {d['rows']} rows: {d['successes']} successes, {d['failures']} failures "
        f"({d['annotated_failures']} annotated), {d['synthetic']} synthetic"
    )


_DESCRIBE = {
    "model": _describe_model,
    "recording": _describe_recording,
    "diagnoses": _describe_diagnoses,
    "sweep": _describe_sweep,
}


def nightly_summary(done, loaded, targets) -> dict:
    """``run --json``: what the night held, found and fixed."""
    from execmodel.core.workflows import relation_names

    relations = relation_names(done.model.library, done.diagnosed.diagnoses.relations)
    corrections = done.corrected.corrections
    return {
        "experiences": len(loaded.experiences),
        "failures": len(done.diagnosed.failures),
        "diagnosed": int(done.diagnosed.diagnoses.found.sum()),
        "relations": relation_counts(relations),
        "causes": cause_counts(relations, done.model.library),
        "corrected": int(corrections.ok.sum()),
        "corrected_from_violation": corrections.how.count("from_violation"),
        "training_experiences": done.retrained.success_model.n_experiences,
        "skipped": loaded.skipped,
        "outputs": [str(t) for t in targets.values()],
    }


def ran(summary: dict, folder: Path, phrases) -> None:
    table = _table(f"{summary['failures']} failures, by cause")
    table.add_column("the gripper was")
    table.add_column("failures", justify="right")
    for cause, count in summary["causes"].items():
        table.add_row(phrases.get(cause, cause), str(count))
    console.print(table)
    console.print(
        f"Diagnosed {summary['diagnosed']} of {summary['failures']} failures, corrected "
        f"{summary['corrected']}; the retrained model learned from "
        f"{summary['training_experiences']} experiences. Wrote {folder}"
    )
    if any(summary["skipped"].values()):
        console.print(f"[yellow]Skipped {skipped_words(summary['skipped'])}")


def predicted(scores, output: Path, skipped: dict) -> dict:
    """``predict``: how many were scored, and F's AUC; the summary."""
    n, holding, auc = len(scores.experiences), int(scores.holds.sum()), scores.auc
    line = f"Scored {n} experiences; the preconditions hold for {holding}"
    if auc is not None:
        line += f"; AUC of F against the known outcomes {auc:.3f}"
    console.print(f"{line}. Wrote {output}")
    success = scores.success
    return {
        "experiences": n,
        "preconditions_hold": holding,
        "mean_predicted_success": round(float(success.mean()), 6) if len(success) else None,
        "auc": None if auc is None else round(auc, 6),
        "skipped": skipped,
        "output": str(output),
    }
