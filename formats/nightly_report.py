"""``report.md``, the nightly job's report: the night's figures, what was skipped and why, the
failures by cause, then each failure's explanation."""

from __future__ import annotations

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


def nightly_markdown(
    summary: dict,
    columns,
    logs: Sequence[Path],
    reports: Sequence = (),
    phrases: Mapping[str, str] | None = None,
) -> str:
    """The report's text from ``run``'s summary, the diagnoses' columns (``episode_id``,
    ``explanation``), the logs read, their extraction reports and the causes' phrases."""
    phrases = phrases or {}
    skipped_by_file = [
        f"  - {r.source}: {skipped_words(r.skipped())}"
        for r in reports
        if any(r.skipped().values())
    ] + [f"  - {r.source}: {r.dropped_transforms_why}" for r in reports if r.dropped_transforms]
    lines = [
        "# execmodel nightly report",
        "",
        f"- logs: {len(logs)} file(s), {summary['experiences']} experiences",
        f"- skipped: {skipped_words(summary['skipped'])}",
        *skipped_by_file,
        f"- failures: {summary['failures']}, diagnosed: {summary['diagnosed']}",
        f"- corrected: {summary['corrected']} ({summary['corrected_from_violation']} from a "
        "grasp that violated the preconditions as commanded)",
        f"- retrained success model: {summary['training_experiences']} experiences",
        "",
        "## Failures by cause",
        "",
        "| the gripper was | failures |",
        "|---|---|",
        *[f"| {phrases.get(c, c)} | {n} |" for c, n in summary["causes"].items()],
        "",
        "## Failures",
        "",
        "| episode | explanation |",
        "|---|---|",
        *[f"| {e} | {x} |" for e, x in zip(columns.episode_id, columns.explanation, strict=True)],
        "",
    ]
    return "\n".join(lines)
