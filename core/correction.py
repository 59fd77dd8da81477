"""Experience correction: Algorithm 2 of the paper, for many failures at once.

For a failed parameterisation x with diagnoses D and falsifying parameterisation x_f:
Δx = x_f - x; for each parameter φ = M(d), d in D, and j = 1..s_max,
Q_jφ = -sgn(Δx_φ) · Γ(κ, θ = |Δx_φ|) (a gamma draw of shape κ and scale θ, moving away from x_f);
candidates x + Q_j that satisfy R_q are scored with the success model, F(x + Q_j), and the best
one is the corrected experience x*.

Unlike the published implementation, candidates are scored at x + Q_j (not at Q_j), and κ is a
parameter (not fixed to 2).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from .relations import RelationLibrary

#: Why a failure has no correction.
NO_DIAGNOSIS = "no diagnosis"
ZERO_UPDATE = "the falsifying update is zero: the failure already violates its diagnoses"
NO_VALID_CANDIDATE = "no candidate satisfies the preconditions"


@dataclass(frozen=True)
class CorrectionParams:
    """κ, the gamma shape (κ >= 1), and s_max, the number of candidates per failure."""

    kappa: float = 2.0
    candidates: int = 10

    def __post_init__(self) -> None:
        if not (np.isfinite(self.kappa) and self.kappa >= 1.0):
            raise ValueError("kappa must be >= 1")
        if self.candidates < 1:
            raise ValueError("candidates (s_max) must be at least 1")


@dataclass(frozen=True)
class Corrections:
    """Corrections of F failures.

    Attributes
    ----------
    corrected: ``(F, n_parameters)`` x*, relative to the box centre, metres (NaN when none).
    predicted_success: ``(F,)`` F(x*) (NaN when none).
    valid_candidates: ``(F,)`` number of candidates that satisfied R_q.
    reason: ``(F,)`` why there is no correction, "" when there is one.
    """

    corrected: np.ndarray
    predicted_success: np.ndarray
    valid_candidates: np.ndarray
    reason: tuple[str, ...]

    @property
    def ok(self) -> np.ndarray:
        return np.array([r == "" for r in self.reason], dtype=bool)


def correct_failures(
    library: RelationLibrary,
    params: np.ndarray,
    half_sizes: np.ndarray,
    thresholds: Mapping[str, float],
    required: np.ndarray,
    expected: np.ndarray,
    diagnosed: np.ndarray,
    falsifying: np.ndarray,
    success: Callable[[np.ndarray], np.ndarray],
    correction: CorrectionParams,
    rng: np.random.Generator,
) -> Corrections:
    """Correct failed parameterisations (Algorithm 2).

    Parameters
    ----------
    params: ``(F, P)`` failed parameters x, relative to the box centre, metres.
    half_sizes: ``(F, P)`` half the detected box size, metres.
    required, expected: ``(F, n_relations)`` preconditions R_q of each failure's mode.
    diagnosed: ``(F, n_relations)`` bool, the accepted diagnoses D.
    falsifying: ``(F, P)`` x_f, relative to the box centre, metres.
    success: the success model F, ``(M, P) -> (M,)`` in [0, 1].
    correction: κ and s_max.
    rng: the only source of randomness.
    """
    params = np.asarray(params, dtype=float)
    n_failures, n_params = params.shape
    s_max = correction.candidates
    delta = np.asarray(falsifying, dtype=float) - params
    moved = (np.asarray(diagnosed, dtype=bool).astype(np.int8) @ (
        library.relation_parameters[:, None] == np.arange(n_params)[None, :]
    ).astype(np.int8)) > 0  # (F, P): parameters M(d) of the diagnoses
    scale = np.abs(delta)
    draws = rng.gamma(correction.kappa, 1.0, size=(n_failures, s_max, n_params))
    steps = np.where(moved[:, None, :], -np.sign(delta)[:, None, :] * draws * scale[:, None, :], 0)
    candidates = params[:, None, :] + steps  # (F, s_max, P)

    flat = candidates.reshape(-1, n_params)
    repeat = np.repeat(np.arange(n_failures), s_max)
    values = library.evaluate(flat, np.asarray(half_sizes)[repeat], thresholds)
    satisfied = ~np.any(required[repeat] & (values != expected[repeat]), axis=1)
    has_update = np.any(moved & (scale > 0), axis=1)
    usable = satisfied.reshape(n_failures, s_max) & has_update[:, None]

    scores = np.full(n_failures * s_max, -np.inf)
    chosen = usable.reshape(-1)
    if chosen.any():
        scores[chosen] = success(flat[chosen])
    scores = scores.reshape(n_failures, s_max)
    best = np.argmax(scores, axis=1)
    rows = np.arange(n_failures)
    any_valid = usable.any(axis=1)
    corrected = np.where(any_valid[:, None], candidates[rows, best], np.nan)
    predicted = np.where(any_valid, scores[rows, best], np.nan)

    found = np.asarray(diagnosed, dtype=bool).any(axis=1)
    reason = tuple(
        "" if ok else NO_DIAGNOSIS if not f else ZERO_UPDATE if not u else NO_VALID_CANDIDATE
        for ok, f, u in zip(any_valid, found, has_update, strict=True)
    )
    return Corrections(
        corrected=corrected,
        predicted_success=predicted,
        valid_candidates=usable.sum(axis=1),
        reason=reason,
    )
