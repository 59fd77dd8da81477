"""The paper's accounting of diagnoses against ground truth (experiment 1, Table I).

Counts are over relations: a failure annotated "too low" contributes two ground-truth relations
(below, centered_along_z). A diagnosed relation is correct when the annotation holds it and a false
positive otherwise. The categories are the causes of the action's relation library
(:attr:`.relations.RelationLibrary.causes`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from .actions import DEFAULT_ACTION, action_library
from .relations import RelationLibrary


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


def causes_of(relations: Sequence[str], library: RelationLibrary | None = None) -> list[str]:
    """The causes of an annotation: ``library.causes_of(relations)``.

    ``library`` None is the default action's library (a compatibility default, until every
    caller passes its model's library).
    """
    return _or_default(library).causes_of(relations)


def evaluate_diagnoses(
    truth: Mapping[str, Sequence[str]],
    diagnosed: Mapping[str, Sequence[str]],
    library: RelationLibrary | None = None,
) -> Evaluation:
    """Compare diagnosed relations with annotated ones, per failure id, counting by the causes
    of ``library`` (None: the default action's library, a compatibility default)."""
    library = _or_default(library)
    cause_relations = library.cause_relations
    ground = correct = false_positive = failures = missing = 0
    categories = {cause: [0, 0, 0] for cause in cause_relations}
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
        for cause in library.causes_of(annotated):
            rels = set(cause_relations[cause])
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


def _or_default(library: RelationLibrary | None) -> RelationLibrary:
    return action_library(DEFAULT_ACTION) if library is None else library
