"""The promotion gate of a nightly job: may a retrained model replace the one on the robot?

The paper asks that an updated model be verified before a robot applies it. :func:`verify_models`
compares two execution models M = (R, F) of one action on held-out experiences (the caller leaves
out what either model was trained on) and lists the reasons not to promote the new one:

- its held-out AUC is lower than the current model's by more than ``auc_drop``;
- its expected calibration error is higher by more than ``calibration_rise``;
- it newly rejects more than ``max_rejected`` of the recorded successes: its preconditions R do
  not hold there, or its F says less than 0.5, where the current model accepted them;
- it drops a precondition of the current model that held for every recorded success of its mode;
- in a simulated world, its proposals succeed less often than the current model's by more than
  ``closed_loop_drop`` (when the caller ran one).

A model's predicted success of an attempt is F clipped to [0, 1] where its preconditions hold and
0 where they do not: M predicts that an attempt outside R fails.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import DataError
from .settings import GateThresholds

#: Equal-width bins of the expected calibration error.
CALIBRATION_BINS = 10


@dataclass(frozen=True)
class HeldOutScores:
    """How well one model predicts the held-out outcomes.

    Attributes
    ----------
    auc : float or None
        area under the ROC curve of the predicted success; None without both outcomes.
    brier : float
        mean squared error of the predicted success against the 0/1 outcome.
    calibration_error : float
        expected calibration error over :data:`CALIBRATION_BINS` equal-width bins.
    rejected_successes : float
        share of the recorded successes the model rejects (R false, or F < 0.5); NaN without
        successes.
    """

    auc: float | None
    brier: float
    calibration_error: float
    rejected_successes: float


@dataclass(frozen=True)
class PreconditionChange:
    """The preconditions of one mode the new model added and removed (``name=0|1``)."""

    mode: str
    added: tuple[str, ...]
    removed: tuple[str, ...]


@dataclass(frozen=True)
class Verdict:
    """The gate's answer: the scores of both models, what changed, and the reasons (if any) not
    to promote the new model."""

    new: HeldOutScores
    current: HeldOutScores
    attempts: int
    successes: int
    newly_rejected: float  # share of the successes the new model rejects and the current did not
    changes: tuple[PreconditionChange, ...]
    lost: tuple[str, ...]
    closed_loop: tuple[float, float] | None
    reasons: tuple[str, ...]

    @property
    def promote(self) -> bool:
        return not self.reasons


def calibration_error(predicted: np.ndarray, outcome: np.ndarray) -> float:
    """Expected calibration error: over 10 equal-width bins of the predicted probability, the
    gap between the mean prediction and the share of successes, weighted by the bin's size."""
    predicted = np.asarray(predicted, dtype=float)
    outcome = np.asarray(outcome, dtype=float)
    if len(predicted) == 0:
        return math.nan
    bins = np.minimum((predicted * CALIBRATION_BINS).astype(int), CALIBRATION_BINS - 1)
    predicted_sum = np.bincount(bins, weights=predicted, minlength=CALIBRATION_BINS)
    outcome_sum = np.bincount(bins, weights=outcome, minlength=CALIBRATION_BINS)
    return float(np.abs(predicted_sum - outcome_sum).sum() / len(predicted))


def rejected(success: np.ndarray, holds: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: the attempts a model rejects (R false, or F < 0.5)."""
    return ~np.asarray(holds, dtype=bool) | (np.asarray(success) < 0.5)


def held_out_scores(success: np.ndarray, holds: np.ndarray, outcome: np.ndarray) -> HeldOutScores:
    """Scores of one model from F ``(N,)``, whether R holds ``(N,)`` and the outcomes ``(N,)``."""
    from sklearn.metrics import brier_score_loss, roc_auc_score

    outcome = np.asarray(outcome, dtype=bool)
    predicted = np.where(holds, np.clip(success, 0.0, 1.0), 0.0)
    refused = rejected(success, holds)
    both = len(np.unique(outcome)) == 2
    return HeldOutScores(
        auc=float(roc_auc_score(outcome, predicted)) if both else None,
        brier=float(brier_score_loss(outcome, predicted, pos_label=True)),
        calibration_error=calibration_error(predicted, outcome),
        rejected_successes=float(refused[outcome].mean()) if outcome.any() else math.nan,
    )


def _named(values: Mapping[str, bool]) -> set[str]:
    return {f"{name}={int(bool(value))}" for name, value in values.items()}


def precondition_changes(
    new: Mapping[str, Mapping[str, bool]], current: Mapping[str, Mapping[str, bool]]
) -> tuple[PreconditionChange, ...]:
    """Per mode of either model (sorted), the preconditions added and removed."""
    changes = []
    for mode in sorted(set(new) | set(current)):
        after, before = _named(new.get(mode, {})), _named(current.get(mode, {}))
        if after != before:
            changes.append(
                PreconditionChange(
                    mode, tuple(sorted(after - before)), tuple(sorted(before - after))
                )
            )
    return tuple(changes)


def lost_preconditions(
    new: Mapping[str, Mapping[str, bool]],
    current: Mapping[str, Mapping[str, bool]],
    relation_names: Sequence[str],
    relation_values: np.ndarray,
    modes: Sequence[str],
    outcome: np.ndarray,
) -> tuple[str, ...]:
    """The current model's preconditions (``name=0|1 (mode)``) that the new model no longer
    requires although they held for every held-out success of their mode (at least one).

    ``relation_values`` is ``(N, n_relations)`` bool in ``relation_names``' order."""
    modes = np.asarray(modes, dtype=object)
    outcome = np.asarray(outcome, dtype=bool)
    lost = []
    for mode, required in sorted(current.items()):
        successes = outcome & (modes == mode)
        if not successes.any():
            continue
        kept = new.get(mode, {})
        for name, value in sorted(required.items()):
            if name in kept and bool(kept[name]) == bool(value):
                continue
            column = relation_values[successes, list(relation_names).index(name)]
            if np.all(column == bool(value)):
                lost.append(f"{name}={int(bool(value))} ({mode})")
    return tuple(lost)


def _worse(
    name: str, new: float | None, current: float | None, margin: float, lower: bool
) -> str | None:
    """A reason when ``new`` is worse than ``current`` by more than ``margin`` (``lower``: lower
    is worse)."""
    if new is None or current is None or math.isnan(new) or math.isnan(current):
        return None
    fall = current - new if lower else new - current
    if fall > margin + 1e-12:
        way = "fell" if lower else "rose"
        return f"{name} {way} from {current:.3f} to {new:.3f} (more than {margin:g})"
    return None


def gate_reasons(
    new: HeldOutScores,
    current: HeldOutScores,
    newly_rejected: float,
    lost: Sequence[str],
    closed_loop: tuple[float, float] | None,
    thresholds: GateThresholds,
) -> tuple[str, ...]:
    """The reasons not to promote, one line each (empty: promote)."""
    reasons = [
        _worse("held-out AUC", new.auc, current.auc, thresholds.auc_drop, lower=True),
        _worse(
            "calibration error",
            new.calibration_error,
            current.calibration_error,
            thresholds.calibration_rise,
            lower=False,
        ),
    ]
    if not math.isnan(newly_rejected) and newly_rejected > thresholds.max_rejected:
        reasons.append(
            f"rejects {newly_rejected:.1%} of the recorded successes that the current model "
            f"accepts (more than {thresholds.max_rejected:.0%})"
        )
    reasons += [
        f"drops the precondition {name}, which held for every recorded success" for name in lost
    ]
    if closed_loop is not None:
        reasons.append(
            _worse(
                "simulated closed-loop success",
                closed_loop[0],
                closed_loop[1],
                thresholds.closed_loop_drop,
                lower=True,
            )
        )
    return tuple(reason for reason in reasons if reason)


def check_comparable(new_action: str, current_action: str) -> None:
    """Models of different actions cannot be compared."""
    if new_action != current_action:
        raise DataError(
            None, f"the models are of different actions ({new_action}, {current_action})"
        )
