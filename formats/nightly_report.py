"""``report.md``, the nightly job's summary: the night, what was skipped and why, the failures
by cause, the figure, the most frequent explanations and where the full results are (the
failures one by one are in ``report.html`` and the diagnoses table)."""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path

#: Why an attempt was skipped (the keys of ``skipped`` in every ``--json`` summary).
SKIP_REASONS = {
    "without_outcome": "without an outcome",
    "without_detection": "without a detection before the goal",
    "unknown_outcome": "with an unknown outcome string",
    "damaged": "in damaged chunks",
    "untransformable": "whose frames have no transform",
    "without_quantity": "without a duration or distance message near the goal",
}


def skipped_words(skipped: Mapping[str, int]) -> str:
    """``12 attempts (10 without an outcome, 2 in damaged chunks)``, or ``none``."""
    total = sum(skipped.values())
    if not total:
        return "none"
    parts = [f"{n} {SKIP_REASONS.get(why, why)}" for why, n in skipped.items() if n]
    return f"{total} attempt{'s' if total != 1 else ''} ({', '.join(parts)})"


#: The explanation patterns listed: the most frequent ones.
PATTERNS = 20

#: A number inside an explanation (``1.4``, ``36``, ``-2.0``): patterns replace it by "…".
_NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


def explanation_patterns(explanations: Sequence[str], episodes: Sequence[str], most: int):
    """The ``most`` most frequent explanations with their numbers left out, as
    ``(pattern, failures, an example episode, its explanation)``, most frequent first (ties
    in the order first seen)."""
    counts: Counter[str] = Counter()
    example: dict[str, tuple[str, str]] = {}
    for text, episode in zip(explanations, episodes, strict=True):
        pattern = _NUMBER.sub("…", text)
        counts[pattern] += 1
        example.setdefault(pattern, (episode, text))
    return [(p, n, *example[p]) for p, n in counts.most_common(most)]


def _cell(text: str) -> str:
    """Text for a Markdown table cell: ``|`` and line breaks would end the cell."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def nightly_markdown(
    summary: dict,
    columns,
    logs: Sequence[Path],
    reports: Sequence = (),
    phrases: Mapping[str, str] | None = None,
    figure: str | None = None,
    line: str | None = None,
) -> str:
    """The report's text: a summary, not a listing (its size does not grow with the failures
    beyond the patterns' examples). From ``run``'s summary, the diagnoses' columns
    (``episode_id``, ``explanation``), the logs read, their extraction reports, the causes'
    phrases, the ``--plot`` figure's path relative to the report (None: none drawn) and the
    night in one line (as the HTML page has it; None: made from the summary)."""
    phrases = phrases or {}
    skipped_by_file = [
        f"  - {_cell(r.source)}: {skipped_words(r.skipped())}"
        for r in reports
        if any(r.skipped().values())
    ] + [
        f"  - {_cell(r.source)}: {_cell(r.dropped_transforms_why)}"
        for r in reports
        if r.dropped_transforms
    ]
    patterns = explanation_patterns(columns.explanation, columns.episode_id, PATTERNS)
    lines = [
        "# execmodel nightly report",
        "",
        line or f"{len(logs)} input(s) · {summary['experiences']} attempts",
        "",
        f"- logs: {len(logs)} file(s), {summary['experiences']} experiences",
        f"- skipped: {skipped_words(summary['skipped'])}",
        *skipped_by_file,
        f"- failures: {summary['failures']}, diagnosed: {summary['diagnosed']}",
        f"- corrected: {summary['corrected']} ({summary['corrected_from_violation']} from a "
        "grasp that violated the preconditions as commanded)",
        f"- retrained success model: {summary['training_experiences']} experiences",
        *_verification_lines(summary.get("verification")),
        "",
        "## Failures by cause",
        "",
        "A failure with several causes counts once for each.",
        "",
        "| the gripper was | failures |",
        "|---|---|",
        *[f"| {_cell(phrases.get(c, c))} | {n} |" for c, n in summary["causes"].items()],
        "",
    ]
    if not summary["failures"]:
        lines += ["No failures this night: nothing to diagnose.", ""]
    if figure:
        lines += ["## Figure", "", f"[![the failures by cause]({figure})]({figure})", ""]
    if patterns:
        lines += [
            f"## The {len(patterns)} most frequent explanations",
            "",
            "Numbers left out (…); each with one failure it explains.",
            "",
            "| failures | explanation | for example |",
            "|---|---|---|",
            *[
                f"| {n} | {_cell(pattern)} | {_cell(episode)}: {_cell(text)} |"
                for pattern, n, episode, text in patterns
            ],
            "",
        ]
    lines += [
        "## The full results",
        "",
        "- `report.html`: this report with figures and a table of the failures to sort and filter",
        "- `diagnoses.parquet`: one row per failure, its diagnosis and explanation",
        "- `corrections.parquet`: one row per corrected failure, as a synthetic experience",
        "",
    ]
    return "\n".join(lines)


def _verification_lines(verification: Mapping | None) -> list[str]:
    """``run --verify-against``: the gate's verdict, and why."""
    if verification is None:
        return []
    held_out = verification["left_out"]["held_out"]
    if verification["promote"]:
        return [f"- verified on {held_out} held-out attempts: promote"]
    reasons = [f"  - {_cell(reason)}" for reason in verification["reasons"]]
    return [f"- verified on {held_out} held-out attempts: do not promote", *reasons]
