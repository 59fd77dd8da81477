"""Sampling action parameters from an execution model, for execution.

The rule of the published implementation: pick a successful training experience at random, draw
from a normal distribution around it whose standard deviation is the GP's predictive standard
deviation there, and accept the draw once it satisfies the preconditions R_q for the handle at
hand; otherwise try again.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .batch import FailureBatch
from .relations import RelationLibrary
from .success_model import AnySuccessModel

#: Attempts per handle before giving up (a handle whose R_q no draw satisfies).
MAX_ATTEMPTS = 1000


@dataclass(frozen=True)
class Proposals:
    """Proposed parameters for N handles.

    Attributes
    ----------
    params : ndarray
        ``(N, P)`` relative to the box centre, metres (angles wrapped into their window,
        radians); NaN where no draw was accepted.
    attempts : ndarray
        ``(N,)`` draws made until acceptance (``MAX_ATTEMPTS`` when none was).
    accepted : ndarray
        ``(N,)`` bool.
    """

    params: np.ndarray
    attempts: np.ndarray
    accepted: np.ndarray


def sample_parameters(
    library: RelationLibrary,
    model: AnySuccessModel,
    half_sizes: np.ndarray,
    thresholds: Mapping[str, float],
    required: np.ndarray,
    expected: np.ndarray,
    rng: np.random.Generator,
    max_attempts: int = MAX_ATTEMPTS,
) -> Proposals:
    """One proposal per handle by rejection sampling (vectorized over the handles).

    Parameters
    ----------
    half_sizes : ndarray
        ``(N, P)`` half sizes of the detected boxes, metres.
    required, expected : ndarray
        ``(N, n_relations)`` preconditions R_q for each handle's mode.
    """
    half_sizes = np.asarray(half_sizes, dtype=float)
    n, n_params = half_sizes.shape
    successes = model.successes
    if len(successes) == 0:
        raise ValueError("the success model has no successful experience to sample around")
    # Predictive std at each successful point, computed once.
    spread = model.predict_std(successes)
    # The handles' preconditions, as a batch (its parameters are not used: only the draws').
    rules = FailureBatch(
        library, np.zeros((n, n_params)), half_sizes, thresholds, required, expected
    )
    params = np.full((n, n_params), np.nan)
    attempts = np.zeros(n, dtype=np.int64)
    pending = np.arange(n)
    for _ in range(max_attempts):
        if len(pending) == 0:
            break
        pick = rng.integers(0, len(successes), size=len(pending))
        draws = successes[pick] + spread[pick, None] * rng.standard_normal((len(pending), n_params))
        draws = library.wrap_angles(draws)  # an angle's draws onto its window (none: as drawn)
        ok = ~rules.violations(draws, pending).any(axis=1)
        attempts[pending] += 1
        params[pending[ok]] = draws[ok]
        pending = pending[~ok]
    accepted = ~np.isnan(params).any(axis=1)
    return Proposals(params=params, attempts=attempts, accepted=accepted)
