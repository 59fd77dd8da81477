"""The paper's sensitivity sweeps (Fig. 3) and search settings tuned from annotated failures.

Both score diagnoses against ground-truth annotations, counting relations as the paper does:
a diagnosed relation is correct when the annotation holds it and a false positive otherwise.

Tuning ("optimising the search region automatically", the paper's future work) chooses Σ per
parameter and α. Algorithm 1 is run once per Σ on a grid of per-axis multiples of the anchor;
its support (the fraction of the n runs that found each relation) then gives the diagnoses for
every α at no further cost. The choice is made by K-fold cross-validation over the failures: the
settings chosen on K - 1 folds are scored on the held-out fold, so the reported score is never
measured on the failures it was chosen on; the settings returned are those chosen on all
failures.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from itertools import product

import numpy as np

from .diagnosis import SearchParams
from .evaluation import RelationScores
from .settings import SettingError

#: The parameters a sweep may vary, and the SearchParams field each sets.
SWEEP_PARAMETERS = {"sigma-ratio": "sigma", "expansion": "expansion", "samples": "samples"}

#: Multiples of the Σ anchor that tuning tries (one for all parameters), and the thresholds α.
TUNING_RATIOS = tuple(round(0.3 + 0.1 * k, 1) for k in range(13))  # 0.3 .. 1.5
TUNING_ALPHAS = (0.6, 0.7, 0.8, 0.9)
#: With ``per_parameter``: each parameter's multiple, independently (5^3 = 125 settings).
PER_PARAMETER_RATIOS = (0.4, 0.6, 0.8, 1.0, 1.25)


@dataclass(frozen=True)
class Counts(RelationScores):
    """Relation counts of diagnoses against annotations."""

    correct: int
    false_positives: int
    ground_truth: int


def count(found: np.ndarray, truth: np.ndarray) -> Counts:
    """Counts of ``(N, n_relations)`` diagnosed relations against annotated ones (both bool)."""
    return Counts(
        correct=int((found & truth).sum()),
        false_positives=int((found & ~truth).sum()),
        ground_truth=int(truth.sum()),
    )


def sweep_values(parameter: str, values: Sequence[float]) -> list[float]:
    """Validated values of a swept parameter (k_max rounded to whole samples, each once)."""
    if parameter not in SWEEP_PARAMETERS:
        raise SettingError("parameter", f"must be one of {', '.join(SWEEP_PARAMETERS)}")
    out = [float(v) for v in values]
    if not out or not all(np.isfinite(out)):
        raise SettingError("values", "must be finite numbers")
    if parameter == "samples":
        out = list(dict.fromkeys(float(max(1, round(v))) for v in out))
    return out


def search_for(base: SearchParams, anchor: Sequence[float], parameter: str, value: float):
    """``base`` with the swept parameter set: Σ = value × anchor, r = value, or k_max = value."""
    if parameter == "sigma-ratio":
        return replace(base, sigma=tuple(value * a for a in anchor))
    if parameter == "expansion":
        return replace(base, expansion=value)
    return replace(base, samples=int(value))


@dataclass(frozen=True)
class SweepRow:
    """One diagnosis run of a sweep: the value, the repeat, its seed and the counts."""

    parameter: str
    value: float
    repeat: int
    seed: int
    counts: Counts


def sweep(
    diagnose: Callable[[SearchParams, int], np.ndarray],
    truth: np.ndarray,
    base: SearchParams,
    anchor: Sequence[float],
    parameter: str,
    values: Sequence[float],
    repeats: int,
    seed: int,
) -> list[SweepRow]:
    """Diagnose the annotated failures for each value, ``repeats`` times, and count.

    Parameters
    ----------
    diagnose : callable
        ``(search, seed) -> (N, n_relations)`` bool accepted diagnoses of the failures.
    truth : ndarray
        ``(N, n_relations)`` bool, the annotated relations.
    base : SearchParams
        The settings that the sweep does not vary.
    anchor : sequence of float
        The Σ anchor, metres (for ``sigma-ratio``).
    repeats : int
        Runs per value; repeat r uses seed ``seed + r`` (the same for every value, so the curves
        differ by the value alone), so ``diagnose --seed`` reproduces any row.
    """
    if repeats < 1:
        raise SettingError("repeats", "must be at least 1")
    rows = []
    for value in sweep_values(parameter, values):
        try:
            search = search_for(base, anchor, parameter, value)
        except SettingError as error:  # the value made a setting out of its bounds
            raise SettingError("values", f"{value:g} makes {error}") from None
        for repeat in range(repeats):
            found = diagnose(search, seed + repeat)
            rows.append(SweepRow(parameter, value, repeat, seed + repeat, count(found, truth)))
    return rows


@dataclass(frozen=True)
class TunedSearch:
    """Search settings chosen from annotated failures.

    Attributes
    ----------
    ratios : tuple of float
        Σ per parameter as multiples of the anchor.
    alpha : float
        α.
    objective : str
        ``"f1"``, or ``"recall at precision >= P"``.
    cross_validated : Counts
        Held-out counts of the tuning procedure (every failure scored by settings chosen
        without it).
    chosen : Counts
        Counts of the returned settings on all the failures (optimistic: chosen on them).
    folds : int
        K.
    """

    ratios: tuple[float, ...]
    alpha: float
    objective: str
    cross_validated: Counts
    chosen: Counts
    folds: int


def tune_search(
    support_of: Callable[[tuple[float, ...]], np.ndarray],
    truth: np.ndarray,
    n_parameters: int,
    rng: np.random.Generator,
    min_precision: float | None = None,
    folds: int = 5,
    per_parameter: bool = False,
    ratios: Sequence[float] = TUNING_RATIOS,
    alphas: Sequence[float] = TUNING_ALPHAS,
    per_parameter_ratios: Sequence[float] = PER_PARAMETER_RATIOS,
) -> TunedSearch:
    """Choose Σ ratios per parameter and α by K-fold cross-validation over the failures.

    Parameters
    ----------
    support_of : callable
        ``(ratios per parameter) -> (N, n_relations)`` support of each relation over the n runs.
    truth : ndarray
        ``(N, n_relations)`` bool, the annotated relations.
    rng : numpy.random.Generator
        Assigns failures to folds.
    min_precision : float, optional
        None: maximise the F1 of relations; P: maximise recall subject to precision >= P (the
        most precise setting when none reaches P).
    per_parameter : bool
        Tune each parameter's Σ multiple on its own grid (125 settings) instead of one multiple
        for all. The richer grid fits a few hundred failures' noise: on simulated sessions it
        did worse on held-out failures than the single multiple.

    With one multiple for all parameters, the score of a multiple is averaged with its two
    neighbours' on the grid before choosing: the score is smooth in Σ while its estimate from a
    few hundred failures is not, and a lone spike is noise.
    """
    n_failures = len(truth)
    folds = max(2, min(folds, n_failures))
    if per_parameter:
        grid = list(product(per_parameter_ratios, repeat=n_parameters))
    else:
        grid = [(r,) * n_parameters for r in ratios]
    supports = np.stack([support_of(tuple(r)) for r in grid])  # (G, N, R)
    thresholds = np.asarray(alphas, dtype=float)
    # found[g, a, f, r]: diagnoses with Σ g and α a; per-failure counts then sum over any fold.
    found = supports[:, None] > thresholds[None, :, None, None]
    correct = (found & truth).sum(axis=3)  # (G, A, N)
    false_positives = (found & ~truth).sum(axis=3)
    ground = truth.sum(axis=1)  # (N,)
    fold_of = rng.permutation(n_failures) % folds

    def best(members: np.ndarray) -> tuple[int, int]:
        c = correct[:, :, members].sum(axis=2)
        fp = false_positives[:, :, members].sum(axis=2)
        gt = int(ground[members].sum())
        score = _objective(c, fp, gt, min_precision)
        if not per_parameter and len(grid) > 2:
            padded = np.concatenate([score[:1], score, score[-1:]])
            score = (padded[:-2] + padded[1:-1] + padded[2:]) / 3
        g, a = np.unravel_index(np.argmax(score), score.shape)  # first best: smallest grid
        return int(g), int(a)

    held = np.zeros(3, dtype=np.int64)
    for k in range(folds):
        train, test = fold_of != k, fold_of == k
        g, a = best(train)
        held += (correct[g, a, test].sum(), false_positives[g, a, test].sum(), ground[test].sum())
    g, a = best(np.ones(n_failures, dtype=bool))
    objective = "f1" if min_precision is None else f"recall at precision >= {min_precision:g}"
    return TunedSearch(
        ratios=tuple(float(r) for r in grid[g]),
        alpha=float(thresholds[a]),
        objective=objective,
        cross_validated=Counts(int(held[0]), int(held[1]), int(held[2])),
        chosen=Counts(
            int(correct[g, a].sum()), int(false_positives[g, a].sum()), int(ground.sum())
        ),
        folds=folds,
    )


def _objective(
    correct: np.ndarray, false_positives: np.ndarray, ground: int, min_precision: float | None
) -> np.ndarray:
    """The score to maximise for arrays of counts."""
    found = correct + false_positives
    if min_precision is None:
        denominator = 2 * correct + false_positives + (ground - correct)
        return np.where(denominator > 0, 2 * correct / np.maximum(denominator, 1), 0.0)
    precision = np.where(found > 0, correct / np.maximum(found, 1), 1.0)
    recall = correct / max(ground, 1)
    # Recall where the precision is reached; otherwise below every such setting, by precision.
    return np.where(precision >= min_precision, 1.0 + recall, precision)


def parse_values(text: str) -> list[float]:
    """``--values``: a list ``0.1,0.5,1`` or a range ``start:stop:count`` (inclusive, linear)."""
    try:
        if ":" in text:
            start, stop, count = text.split(":")
            n = int(count)
            if n < 1 or n > 100_000:
                raise ValueError
            values = np.linspace(float(start), float(stop), n).tolist()
        else:
            values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SettingError(
            "values", f"must be numbers a,b,c or start:stop:count, not {text!r}"
        ) from None
    if not values or not all(np.isfinite(values)):
        raise SettingError("values", f"must hold finite numbers, not {text!r}")
    return values
