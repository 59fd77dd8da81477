"""Sampling action parameters from an execution model, for execution.

With F of the ARD kernel, each round draws :data:`CANDIDATES` candidates per handle, each
around a successful training experience picked at random, keeps those that satisfy the
preconditions R_q for the handle at hand, and proposes, of the :data:`SHORTLIST` F rates
highest, the one whose F less :data:`CAUTION` predictive standard deviations is highest (where
F is high and sure of it: the highest mean among a thousand draws is partly the GP's noise); a
handle none of whose candidates satisfies R_q gets another round. Drawing around past
successes alone (the published implementation's rule, one candidate, which F of the paper's
kernel keeps) copies old grasps, good and lucky ones alike; ranking several by F keeps those
where F, which has learned from the failures too, expects success.

The spread of the draws around a success: for F with the ARD kernel, :data:`SPREAD_FRACTION`
of its length scale along each parameter (F changes little within a length scale, so the
candidates differ where F can tell them apart); for the paper's kernel, the GP's predictive
standard deviation there, as published (about 1 mm for its exact F, whose length scale sits at
its lower bound). An F that measures the parameters from the box (``success_model.FRAMES``)
is drawn around in its own inputs and each draw put on the handle at hand: a success halfway
to a handle's end is drawn around halfway to this handle's end.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .batch import FailureBatch
from .relations import RelationLibrary
from .success_model import ARD_KERNEL, AnySuccessModel, from_inputs

#: Rounds per handle before giving up (a handle whose R_q no draw satisfies).
MAX_ATTEMPTS = 1000

#: Candidates drawn per handle and round; of those that satisfy R_q, the :data:`SHORTLIST`
#: F rates highest are kept, and the one whose F less :data:`CAUTION` predictive standard
#: deviations is highest is proposed (the ARD kernel). Measured by benchmarks/success_model.py
#: (models from 300 attempts, the handles' true success probability of the proposals): 100
#: candidates by F alone 0.76, 1,000 0.78, 1,000 with the caution 0.79.
CANDIDATES = 1000
SHORTLIST = 10
CAUTION = 2.0

#: Draws held at once (candidates × handles of a block), bounding memory on many handles.
DRAWS_PER_BLOCK = 262144

#: The ARD kernel's draws: this fraction of F's length scale per parameter as their std, or
#: of the successes' own spread along it where that is smaller (see :func:`draw_spread`).
SPREAD_FRACTION = 0.5


@dataclass(frozen=True)
class Proposals:
    """Proposed parameters for N handles.

    Attributes
    ----------
    params : ndarray
        ``(N, P)`` relative to the box centre, metres (angles wrapped into their window,
        radians); NaN where no draw was accepted.
    attempts : ndarray
        ``(N,)`` rounds of draws made until acceptance (``MAX_ATTEMPTS`` when none was).
    accepted : ndarray
        ``(N,)`` bool.
    """

    params: np.ndarray
    attempts: np.ndarray
    accepted: np.ndarray


def draw_spread(model: AnySuccessModel, successes: np.ndarray) -> np.ndarray:
    """``(S, P)`` the std of the draws around each of the ``(S, P)`` successes, in each
    parameter's unit: for the ARD kernel :data:`SPREAD_FRACTION` of the smaller of its length
    scale and the successes' standard deviation along each parameter, or the paper kernel's
    predictive std at each success (the same on every axis).

    The successes' spread bounds the draws along a parameter F cannot tell apart: with a dozen
    successes F may give a parameter that matters a length scale at its top bound (it then
    ignores it), and draws half that far from the successes leave the region where grasps
    worked (`benchmarks/success_model.py`: models from 100 attempts, 0.69 -> 0.76 of the
    proposals' true success on the default world, seeds 1-6; from 300, unchanged)."""
    n_success, n_params = successes.shape
    if model.kernel == ARD_KERNEL:
        length_scale = np.asarray(model.length_scale, dtype=float)
        if model.scales is not None:  # the kernel's units back to the parameters'
            length_scale = length_scale * np.asarray(model.scales)
        if n_success > 1:
            own = np.std(successes, axis=0)
            length_scale = np.where(own > 0, np.minimum(length_scale, own), length_scale)
        return np.broadcast_to(SPREAD_FRACTION * length_scale, (n_success, n_params))
    return np.repeat(model.predict_std(successes)[:, None], n_params, axis=1)


def _best_draws(
    model, library, rules, successes, spread, half_sizes, handles, candidates, cautious, rng
) -> tuple[np.ndarray, np.ndarray]:
    """One round for ``handles``: ``(B, P)`` the chosen draw of each and ``(B,)`` whether any
    of its ``candidates`` draws satisfies R_q. ``cautious``: among the :data:`SHORTLIST` draws
    F rates highest, the one whose F less :data:`CAUTION` × its predictive std is highest."""
    n_handles, n_params = len(handles), successes.shape[1]
    count = n_handles * candidates
    pick = rng.integers(0, len(successes), size=count)
    draws = successes[pick] + spread[pick] * rng.standard_normal((count, n_params))
    owners = np.repeat(handles, candidates)
    if model.frame is not None:  # F's inputs onto each handle's box
        draws = from_inputs(draws, half_sizes[owners], model.frame)
    draws = library.wrap_angles(draws)  # an angle's draws onto its window (none: as drawn)
    ok = ~rules.violations(draws, owners).any(axis=1)
    scores = np.full(count, -np.inf)
    if candidates > 1 and ok.any():
        # pointwise: each draw's F its own (the half sizes matter only to an F with a frame)
        scores[ok] = model.predict(draws[ok], half_sizes[owners[ok]])
    scores = np.where(ok, scores, -np.inf).reshape(n_handles, candidates)
    best = np.argmax(scores, axis=1)  # the first valid draw when every score ties
    if cautious and ok.any():
        short = np.argsort(-scores, axis=1, kind="stable")[:, :SHORTLIST]
        short_scores = np.take_along_axis(scores, short, axis=1)
        valid = np.isfinite(short_scores)
        rows = (np.arange(n_handles)[:, None] * candidates + short)[valid]
        bound = np.full(short.shape, -np.inf)
        spread = model.predict_std(draws[rows], half_sizes[owners[rows]])
        bound[valid] = short_scores[valid] - CAUTION * spread
        best = short[np.arange(n_handles), np.argmax(bound, axis=1)]
    found = ok.reshape(n_handles, candidates).any(axis=1)
    chosen = draws.reshape(n_handles, candidates, n_params)[np.arange(n_handles), best]
    return chosen, found


def sample_parameters(
    library: RelationLibrary,
    model: AnySuccessModel,
    half_sizes: np.ndarray,
    thresholds: Mapping[str, float],
    required: np.ndarray,
    expected: np.ndarray,
    rng: np.random.Generator,
    max_attempts: int = MAX_ATTEMPTS,
    candidates: int | None = None,
) -> Proposals:
    """One proposal per handle: the best by F of ``candidates`` draws that satisfy R_q
    (vectorized over the handles).

    Parameters
    ----------
    half_sizes : ndarray
        ``(N, P)`` half sizes of the detected boxes, metres.
    required, expected : ndarray
        ``(N, n_relations)`` preconditions R_q for each handle's mode.
    rng : numpy.random.Generator
        every draw: the successes picked, then the normal steps around them.
    candidates : int, optional
        draws per handle and round (1: the published rule, the first draw that satisfies R_q);
        default :data:`CANDIDATES` for the ARD kernel, 1 for the paper's (its reproduction).
    """
    half_sizes = np.asarray(half_sizes, dtype=float)
    n, n_params = half_sizes.shape
    successes = model.successes
    if len(successes) == 0:
        raise ValueError("the success model has no successful experience to sample around")
    if candidates is None:
        candidates = CANDIDATES if model.kernel == ARD_KERNEL else 1
    if candidates < 1:
        raise ValueError("candidates must be at least 1")
    spread = draw_spread(model, successes)  # computed once
    # The handles' preconditions, as a batch (its parameters are not used: only the draws').
    rules = FailureBatch(
        library, np.zeros((n, n_params)), half_sizes, thresholds, required, expected
    )
    params = np.full((n, n_params), np.nan)
    attempts = np.zeros(n, dtype=np.int64)
    pending = np.arange(n)
    cautious = candidates > 1 and model.kernel == ARD_KERNEL
    block = max(1, DRAWS_PER_BLOCK // candidates)
    for _ in range(max_attempts):
        if len(pending) == 0:
            break
        found = np.zeros(len(pending), dtype=bool)
        for start in range(0, len(pending), block):  # bounded memory: blocks of handles
            handles = pending[start : start + block]
            chosen, ok = _best_draws(
                model,
                library,
                rules,
                successes,
                spread,
                half_sizes,
                handles,
                candidates,
                cautious,
                rng,
            )
            params[handles[ok]] = chosen[ok]
            found[start : start + block] = ok
        attempts[pending] += 1
        pending = pending[~found]
    accepted = ~np.isnan(params).any(axis=1)
    return Proposals(params=params, attempts=attempts, accepted=accepted)
