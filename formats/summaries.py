"""The ``--json`` summaries: one JSON object per command on stdout, built here from what the
command's workflow returned (keys sorted when written; NaN as null)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


def _number(value: float) -> float | None:
    return None if value != value else round(value, 6)  # NaN -> null


def relation_counts(relations: Sequence[Sequence[str]]) -> dict[str, int]:
    """Failures each relation was diagnosed in, by name."""
    return dict(sorted(Counter(name for names in relations for name in names).items()))


def cause_counts(relations: Sequence[Sequence[str]], library) -> dict[str, int]:
    """Failures each cause explains (a failure may have several), most frequent first."""
    counts = Counter(cause for names in relations for cause in library.causes_of(names))
    return dict(counts.most_common())


def layouts(outputs: Sequence[Path]) -> list[str]:
    """The Foxglove layouts written beside the MCAP files among ``outputs``."""
    from .outputs import written_files

    return [str(beside) for output in outputs for beside in written_files(output)[1:]]


def layout_entry(output: Path) -> dict[str, str]:
    """``{"layout": path}`` for an MCAP output, nothing for another."""
    found = layouts([output])
    return {"layout": found[0]} if found else {}


def learned(learned, output: Path, skipped: Mapping[str, int]) -> dict[str, Any]:
    from execmodel.core.preconditions import DEFAULT_MODE

    model, labelled = learned.model, learned.labelled
    main_set = model.preconditions.get(DEFAULT_MODE, next(iter(model.preconditions.values())))
    return {
        "experiences": len(labelled),
        "successes": int(labelled.success.sum()),
        # The set of experiences without a mode (or the only set), and every set by mode.
        "preconditions": {k: int(v) for k, v in main_set.values.items()},
        "preconditions_by_mode": {
            mode: {k: int(v) for k, v in pre.values.items()}
            for mode, pre in model.preconditions.items()
        },
        "skipped": dict(skipped),
        "model": str(output),
    }


def diagnosed(found, rows, library, output: Path, skipped: Mapping[str, int]) -> dict[str, Any]:
    return {
        "failures": len(found.failures),
        "diagnosed": int(found.diagnoses.found.sum()),
        "relations": relation_counts(rows.relations),
        "causes": cause_counts(rows.relations, library),
        "skipped": dict(skipped),
        "output": str(output),
        **layout_entry(output),
    }


def corrected(done, output: Path, skipped: Mapping[str, int]) -> dict[str, Any]:
    from execmodel.core.correction import BELOW_MIN_SUCCESS

    corrections = done.corrections
    return {
        "failures": len(done.failures),
        "corrected": int(corrections.ok.sum()),
        "corrected_from_violation": corrections.how.count("from_violation"),
        "below_min_success": corrections.reason.count(BELOW_MIN_SUCCESS),
        "skipped": dict(skipped),
        "output": str(output),
        **layout_entry(output),
    }


def retrained(done, output: Path, skipped: Mapping[str, int]) -> dict[str, Any]:
    return {
        "failed": len(done.failed),
        "synthetic": len(done.synthetic),
        "training_experiences": done.model.success_model.n_experiences,
        "skipped": dict(skipped),
        "model": str(output),
    }


def simulated(experiences, episodes: int, outputs: Sequence[Path]) -> dict[str, Any]:
    n, failures = len(experiences), int((~experiences.success).sum())
    return {
        "episodes": n,
        "failures": failures,
        "successes": n - failures,
        "no_proposal": episodes - n,
        "outputs": [str(o) for o in outputs],
        **({"layouts": layouts(outputs)} if layouts(outputs) else {}),
    }


def sampled(handles: int, proposals: int, output: Path) -> dict[str, Any]:
    return {"handles": handles, "proposals": proposals, "output": str(output)}


def evaluated(result, skipped: Mapping[str, int]) -> dict[str, Any]:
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
        "skipped": dict(skipped),
    }


def extracted(kept, read, output: Path) -> dict[str, Any]:
    """``extract``: ``kept`` the rows written (``core.workflows.OfAction``) of what was
    ``read`` (``formats.logs.LogsRead``), ``left_out`` the other actions' rows (only when there
    were some)."""
    experiences = kept.rows
    left_out = {"left_out": dict(kept.left_out)} if kept.left_out else {}
    return {
        "experiences": len(experiences),
        "failures": int(experiences.failed.sum()),
        **left_out,
        "skipped": dict(read.skipped),
        "salvaged": [r.salvage for r in read.reports if r.salvage],
        "files": [str(f) for f in read.files],
        "output": str(output),
    }


def swept(parameter: str, swept, repeats: int, output: Path, plot, skipped) -> dict[str, Any]:
    data, chosen, _ = swept
    return {
        "parameter": parameter,
        "values": len(chosen),
        "repeats": repeats,
        "failures": len(data.failures),
        "ground_truth": int(data.truth.sum()),
        "skipped": dict(skipped),
        "output": str(output),
        "plot": None if plot is None else str(plot),
    }


def tuning(tuned, failures: int) -> dict[str, Any]:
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


def tuned(tuned, failures: int, output: Path, skipped) -> dict[str, Any]:
    return {**tuning(tuned, failures), "skipped": dict(skipped), "model": str(output)}


def predicted(scores, output: Path, skipped: Mapping[str, int]) -> dict[str, Any]:
    success, auc = scores.success, scores.auc
    return {
        "experiences": len(scores.experiences),
        "preconditions_hold": int(scores.holds.sum()),
        "mean_predicted_success": round(float(success.mean()), 6) if len(success) else None,
        "auc": None if auc is None else round(auc, 6),
        "skipped": dict(skipped),
        "output": str(output),
    }


def nightly(done, experiences: int, skipped, targets: Mapping[str, Path]) -> dict[str, Any]:
    """``run --json``: what the night held, found and fixed."""
    from execmodel.core.workflows import relation_names

    relations = relation_names(done.model.library, done.diagnosed.diagnoses.relations)
    corrections = done.corrected.corrections
    summary = {
        "experiences": experiences,
        "failures": len(done.diagnosed.failures),
        "diagnosed": int(done.diagnosed.diagnoses.found.sum()),
        "relations": relation_counts(relations),
        "causes": cause_counts(relations, done.model.library),
        "corrected": int(corrections.ok.sum()),
        "corrected_from_violation": corrections.how.count("from_violation"),
        "training_experiences": done.retrained.success_model.n_experiences,
        "skipped": dict(skipped),
        "outputs": [str(t) for t in targets.values()],
    }
    if done.verdict is not None:  # run --verify-against
        summary["verification"] = verified(done.verdict, {"held_out": done.held_out}, {})
    return summary


def actions(libraries) -> dict[str, Any]:
    """``actions --json``: each library's parameters (name, kind, unit), relations and causes."""
    return {
        "actions": [
            {
                "action": library.action,
                "parameters": [
                    {"name": p.name, "kind": p.kind, "unit": p.unit} for p in library.parameters
                ],
                "relations": list(library.names),
                "causes": list(library.cause_names),
            }
            for library in libraries
        ]
    }


def _held_out(scores) -> dict[str, Any]:
    return {
        "auc": None if scores.auc is None else _number(scores.auc),
        "brier": _number(scores.brier),
        "calibration_error": _number(scores.calibration_error),
        "rejected_successes": _number(scores.rejected_successes),
    }


def verified(verdict, held_out: Mapping[str, int], skipped: Mapping[str, int]) -> dict[str, Any]:
    """``verify``: both models' held-out scores, what changed, and the verdict with its reasons.

    ``held_out`` counts the experiences left out because a model was trained on their file."""
    loop = verdict.closed_loop
    return {
        "promote": verdict.promote,
        "reasons": list(verdict.reasons),
        "attempts": verdict.attempts,
        "successes": verdict.successes,
        "new": _held_out(verdict.new),
        "current": _held_out(verdict.current),
        "newly_rejected_successes": _number(verdict.newly_rejected),
        "preconditions": {
            change.mode: {"added": list(change.added), "removed": list(change.removed)}
            for change in verdict.changes
        },
        "lost_preconditions": list(verdict.lost),
        "closed_loop": None
        if loop is None
        else {"new": _number(loop[0]), "current": _number(loop[1])},
        "left_out": dict(held_out),
        "skipped": dict(skipped),
    }
