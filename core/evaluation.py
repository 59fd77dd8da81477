"""The paper's accounting of diagnoses against ground truth (experiment 1, Table I).

Counts are over relations: a failure annotated "too low" contributes two ground-truth relations
(below, centered_along_z). A diagnosed relation is correct when the annotation holds it and a false
positive otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from .handle_grasp import CAUSE_RELATIONS


@dataclass(frozen=True)
class CategoryCounts:
    """Counts for one cause category (or overall)."""

    failures: int = 0
    ground_truth: int = 0
    correct: int = 0

    @property
    def recall(self) -> float:
        return self.correct / self.ground_truth if self.ground_truth else float("nan")


class RelationScores:
    """Recall, precision and F1 of relation counts ``correct``, ``false_positives`` and
    ``ground_truth`` (NaN where undefined)."""

    correct: int
    false_positives: int
    ground_truth: int

    @property
    def recall(self) -> float:
        return self.correct / self.ground_truth if self.ground_truth else float("nan")

    @property
    def precision(self) -> float:
        found = self.correct + self.false_positives
        return self.correct / found if found else float("nan")

    @property
    def f1(self) -> float:
        denominator = 2 * self.correct + self.false_positives + (self.ground_truth - self.correct)
        return 2 * self.correct / denominator if denominator else float("nan")


@dataclass(frozen=True)
class Evaluation(RelationScores):
    """Diagnoses against ground truth.

    Attributes
    ----------
    failures : int
        failures compared (those with an annotation and a diagnosis row).
    ground_truth, correct, false_positives : int
        relation counts over all failures.
    by_category : Mapping[str, CategoryCounts]
        Table I's categories -> counts of their relations in failures with that cause.
    false_positives_by_relation : Mapping[str, int]
        relation -> times diagnosed without being annotated.
    missing : int
        annotated failures that have no diagnosis row.
    """

    failures: int
    ground_truth: int
    correct: int
    false_positives: int
    by_category: Mapping[str, CategoryCounts]
    false_positives_by_relation: Mapping[str, int] = field(default_factory=dict)
    missing: int = 0


def causes_of(relations: Sequence[str]) -> list[str]:
    """Table I categories of an annotation, identified by each category's first relation.

    far_in_front_of_x, in_front_of_x, behind_y, in_front_of_y, above and below each belong to one
    category; the centered_* relations are companions shared between categories.
    """
    present = set(relations)
    return [cause for cause, rels in CAUSE_RELATIONS.items() if rels[0] in present]


def evaluate_diagnoses(
    truth: Mapping[str, Sequence[str]], diagnosed: Mapping[str, Sequence[str]]
) -> Evaluation:
    """Compare diagnosed relations with annotated ones, per failure id."""
    ground = correct = false_positive = failures = missing = 0
    categories = {cause: [0, 0, 0] for cause in CAUSE_RELATIONS}
    fp_by_relation: dict[str, int] = {}
    for episode, annotated in truth.items():
        if episode not in diagnosed:
            missing += 1
            continue
        failures += 1
        expected, found = set(annotated), set(diagnosed[episode])
        ground += len(expected)
        correct += len(expected & found)
        for name in sorted(found - expected):
            false_positive += 1
            fp_by_relation[name] = fp_by_relation.get(name, 0) + 1
        for cause in causes_of(annotated):
            rels = set(CAUSE_RELATIONS[cause])
            counts = categories[cause]
            counts[0] += 1
            counts[1] += len(rels)
            counts[2] += len(rels & found)
    return Evaluation(
        failures=failures,
        ground_truth=ground,
        correct=correct,
        false_positives=false_positive,
        by_category={c: CategoryCounts(*v) for c, v in categories.items()},
        false_positives_by_relation=dict(sorted(fp_by_relation.items())),
        missing=missing,
    )
