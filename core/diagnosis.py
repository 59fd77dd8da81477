"""Failure diagnosis: Algorithm 1 of the paper with its stability wrapper, many failures at once.

Algorithm 1 (``diagnoseFailure``) for a failed parameterisation x, preconditions R_q, k_max samples
per search region, initial standard deviations Σ and expansion ratio r:

* D <- {}; while D is empty: X <- {}; draw k_max samples x' ~ N(x, Σ) one after the other; the
  relations of x' whose values differ from R_q form C; D <- D ∪ C; X keeps, per parameter (through
  M), the falsifying update x'_φ - x_φ of smallest magnitude; when D holds two relations of one
  disjoint group whose diagnosed values are both true, both leave D and their parameter's update
  leaves X. If D is still empty after k_max samples, Σ <- Σ (1 + r).
* x_f = x + Σ_k X_k.

The stability wrapper runs it n times and keeps the relations found in more than a fraction α of the
runs; x_f per parameter is the mean of that parameter's updates over the runs that found them.

How this is computed fast without changing the output distribution
-----------------------------------------------------------------
Each relation depends on one parameter and each disjoint group lies on one parameter, so within a
round Algorithm 1 splits into independent per-parameter processes: the relations of parameter φ
enter and leave D, and X_φ changes, only through the samples whose φ-coordinate falls outside the
set where φ's preconditions hold (a union of segments between the relations' breakpoints). The
φ-coordinates of a round's samples are i.i.d. N(x_φ, Σ_φ), independent across parameters, so per
run:

1. the first round in which any coordinate falls outside its set is drawn directly from the exact
   per-round probabilities Π_φ P(inside)^k_max (unproductive rounds are skipped, not simulated);
2. per parameter, the number N_φ of outside coordinates in that round is drawn from
   Binomial(k_max, P(outside)), jointly conditioned on at least one N_φ > 0, and split over the
   outside segments (multinomial);
3. when no two relations that a parameter's occupied segments violate, both diagnosed true, share a
   disjoint group, no conflict can arise whatever the order of the coordinates: D gains every
   relation those segments violate and X_φ is the smallest-magnitude update of the N_φ
   coordinates, the nearest of each segment's drawn directly as an order statistic of its
   truncated normal (an angle a quarter turn off, whose samples fall on both sides of the
   perpendicular band's edge, is one of these);
4. otherwise the coordinates are drawn in a random order (a truncated normal per segment) and D
   and X are updated sample by sample exactly as Algorithm 1 does. If D ends empty, the search
   continues from the next round.

Everything is vectorized across failures and runs; step 4 loops over the sample index only.
``tests/test_diagnosis_oracle.py`` checks the result against a plain per-sample implementation.

Angles
------
An angle's samples x'_φ ~ N(x_φ, Σ_φ) are wrapped into its window [-period/2, period/2)
before its relations are evaluated, so on its window they follow the wrapped normal centred
at x_φ; its update is the rotation wrap(x'_φ - x_φ) (never more than half a period), and
x_f is wrapped. Its segments are those of its window (``axis_segments``), their masses the
wrapped normal's (a sum over the periods within 8 Σ_φ; once Σ_φ exceeds the period the wrapped
normal is uniform to within 5e-9, and is taken as uniform); the coordinates of step 3 and 4 are
drawn by inverting the wrapped normal's distribution function restricted to their segment,
with the same uniforms from the failure's stream as a position's: in closed form (the
truncated normal of one copy) when the other copies carry at most 1e-12 of the segment's
mass, by bisection otherwise.

scipy.special (the normal and binomial distribution functions) is imported in the functions that
use it: importing it takes about 0.3 s, which every command line paid at start, even one that
fails on its input before it diagnoses anything.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .batch import FailureBatch
from .relations import wrap
from .settings import SearchParams
from .streams import FailureStreams, UniformPool

#: Runs × search rounds (failures × n × (max_expansions + 1)) computed together. The arrays of
#: a chunk grow with this product, so peak memory does not grow with --max-expansions: measured
#: by ``benchmarks/diagnosis_memory.py`` on 3,200 failures at k_max = 200, 530 MB with n = 1 and
#: 1,000 expansions, 526 MB with n = 1 and 5,000, 195 MB with n = 10 and 2,000 (a baseline
#: process is 91 MB). The replay of step 4 also grows with k_max, the coordinates of a round:
#: 64 failures at k_max = 100,000 and n = 50 peak at 2 GB. With --jobs N, each of the N
#: processes holds one chunk. A fixed number, so that results never depend on the machine (they
#: do not depend on the chunking either: each failure draws from its own stream); at the
#: paper's settings a chunk is 64 failures.
CHUNK_CELLS = 3200 * 201

# The bounds of the search settings (core/settings.py) bound one chunk too: one failure's runs
# are never split between chunks, and n × (max_expansions + 1) ≤ 2,000,000 keeps a chunk of one
# failure within about 1 GB.


@dataclass(frozen=True)
class Diagnoses:
    """Diagnosis of N failures.

    Attributes
    ----------
    relations : ndarray
        ``(N, n_relations)`` bool, the accepted diagnoses D.
    support : ndarray
        ``(N, n_relations)`` fraction of the n runs whose D held each relation.
    falsifying : ndarray
        ``(N, n_parameters)`` x_f, relative to the box centre, metres (angles wrapped into
        their window, radians).
    expansions : ndarray
        ``(N,)`` median number of search-region growths the runs needed.
    exhausted_runs : ndarray
        ``(N,)`` runs that reached ``max_expansions`` without a diagnosis.
    already_violated : ndarray
        ``(N, n_relations)`` preconditions the failed parameters violate as
        they stand.
    """

    relations: np.ndarray
    support: np.ndarray
    falsifying: np.ndarray
    expansions: np.ndarray
    exhausted_runs: np.ndarray
    already_violated: np.ndarray

    @property
    def found(self) -> np.ndarray:
        """``(N,)`` bool: at least one relation was accepted."""
        return self.relations.any(axis=1)


@dataclass(frozen=True)
class RunResults:
    """Outcome of each single run of Algorithm 1: ``(R, ...)`` arrays, R = failures × runs."""

    found: np.ndarray  # (R, n_relations) bool, D at the end of the run
    updates: np.ndarray  # (R, n_parameters) X: the smallest update per parameter; NaN if none
    expansions: np.ndarray  # (R,) growths of Σ before D became non-empty
    exhausted: np.ndarray  # (R,) bool, max_expansions reached without a diagnosis


def diagnose_failures(
    batch: FailureBatch,
    search: SearchParams,
    streams: FailureStreams,
    progress: Callable[[int], None] | None = None,
) -> Diagnoses:
    """Diagnose failed parameterisations (Algorithm 1 run n times, stability threshold α).

    Parameters
    ----------
    batch : FailureBatch
        The failures x (relative to their box centres), their boxes and preconditions R_q.
    search : SearchParams
        Σ, k_max, r, the bound on expansions, n and α.
    streams : FailureStreams
        One random stream per failure, the only source of randomness: a failure's diagnosis
        depends on its stream alone, not on the other failures or the chunking.
    progress : callable, optional
        Called with the number of failures done after each chunk (for progress bars).
    """
    library, params = batch.library, batch.params
    n_failures, n_params = params.shape
    if len(search.sigma) != n_params:
        raise ValueError(f"sigma has {len(search.sigma)} entries, parameters have {n_params}")
    n_relations = len(library.relations)
    if len(streams) != n_failures:
        raise ValueError(f"{len(streams)} random streams for {n_failures} failures")

    support = np.zeros((n_failures, n_relations))
    accepted = np.zeros((n_failures, n_relations), dtype=bool)
    falsifying = params.copy()
    expansions = np.zeros(n_failures, dtype=np.int64)
    exhausted = np.zeros(n_failures, dtype=np.int64)
    relation_parameter = library.relation_parameters
    # Failures per chunk: memory is bounded by runs × rounds, whatever the settings.
    chunk = max(1, CHUNK_CELLS // (search.runs * (search.max_expansions + 1)))
    for start in range(0, n_failures, chunk):
        rows = slice(start, min(start + chunk, n_failures))
        runs = run_algorithm_1(batch.take(rows), search, streams.take(rows).pool())
        n_chunk = rows.stop - rows.start
        found = runs.found.reshape(n_chunk, search.runs, n_relations)
        updates = runs.updates.reshape(n_chunk, search.runs, n_params)
        chunk_support = found.mean(axis=1)
        chunk_accepted = chunk_support > search.alpha
        for p in range(n_params):
            on_p = chunk_accepted & (relation_parameter == p)[None, :]
            # Runs that found any accepted relation of parameter p and kept an update for it.
            use = np.any(found & on_p[:, None, :], axis=2) & ~np.isnan(updates[:, :, p])
            count = use.sum(axis=1)
            total = np.where(use, updates[:, :, p], 0.0).sum(axis=1)
            mean_update = np.divide(total, count, out=np.zeros(n_chunk), where=count > 0)
            falsifying[rows, p] = params[rows, p] + mean_update
        support[rows] = chunk_support
        accepted[rows] = chunk_accepted
        by_failure = runs.expansions.reshape(n_chunk, search.runs)
        expansions[rows] = np.median(by_failure, axis=1).astype(np.int64)
        exhausted[rows] = runs.exhausted.reshape(n_chunk, search.runs).sum(axis=1)
        if progress is not None:
            progress(n_chunk)

    return Diagnoses(
        relations=accepted,
        support=support,
        falsifying=library.wrap_angles(falsifying),
        expansions=expansions,
        exhausted_runs=exhausted,
        already_violated=batch.violations(params),
    )


def _segment_masses(edges: np.ndarray, centre: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Gaussian mass of each segment: ``(N, n_rounds, S)`` for edges ``(N, S + 1)``.

    ``centre`` is ``(N,)`` and ``sigma`` ``(n_rounds,)``. Upper-tail segments are computed from the
    survival function so that small masses far from the mean keep their precision.
    """
    from scipy.special import ndtr  # see the module docstring

    z = (edges[:, None, :] - centre[:, None, None]) / sigma[None, :, None]
    below, above = ndtr(z), ndtr(-z)  # once per edge: each inner edge bounds two segments
    return np.where(
        z[..., :-1] > 0, above[..., :-1] - above[..., 1:], below[..., 1:] - below[..., :-1]
    )


#: An angle's wrapped normal sums the periods within this many Σ of the mean; above one period
#: of Σ it is taken as uniform (it differs from uniform by at most 2 exp(-2π²) = 5e-9).
_WRAP_SIGMAS = 8.0

#: Bisection steps of the wrapped normal's inverse (enough to reach every float of a window).
_BISECTIONS = 64


def _copies_reach(sigma: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """``(uniform, reach)``, elementwise for ``sigma``: whether the wrapped normal is taken as
    uniform, and else the largest |k| of the normal's copies (shifted by k periods) summed.

    A point of the window and the centre are less than a period apart, so copy k is at least
    (|k| - 1) periods from every point: the copies up to floor(8 Σ / period) + 1 hold all
    the mass within 8 Σ of the centre; those beyond, a period or more from every point of the
    window (a mass under e^-640 at Σ = 5° on a half turn), are left out.
    """
    sigma = np.asarray(sigma, dtype=float)
    uniform = sigma > period
    return uniform, np.where(uniform, 0.0, np.floor(_WRAP_SIGMAS * sigma / period) + 1.0)


def _wrapped_mass(lo, hi, centre, sigma, period: float) -> np.ndarray:
    """Mass of ``[lo, hi]`` (in the window, lo <= hi) under the normal N(centre, sigma²)
    wrapped onto the circle of ``period``: elementwise, broadcast.

    Each term is one period's copy of the normal's mass, from whichever tail keeps precision;
    the periods summed depend on sigma alone, so an element's value does not depend on the
    others of the call.
    """
    from scipy.special import ndtr  # see the module docstring

    lo, hi, centre, sigma = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (lo, hi, centre, sigma))
    )
    uniform, reach = _copies_reach(sigma, period)
    top = int(reach.max(initial=0.0))
    total = np.zeros(lo.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        for k in range(-top, top + 1):
            shift = k * period - centre
            z_lo = (lo + shift) / sigma
            z_hi = (hi + shift) / sigma
            term = np.where(z_lo > 0, ndtr(-z_lo) - ndtr(-z_hi), ndtr(z_hi) - ndtr(z_lo))
            total += np.where(abs(k) <= reach, term, 0.0)
    flat = np.clip((hi - lo) / period, 0.0, 1.0)
    return np.where(uniform, flat, np.maximum(total, 0.0))


def _wrapped_segment_masses(
    edges: np.ndarray, centre: np.ndarray, sigma: np.ndarray, period: float
) -> np.ndarray:
    """:func:`_segment_masses` for an angle: ``(N, n_rounds, S)`` masses of the window's
    segments under the wrapped normal.

    The same sums as :func:`_wrapped_mass`, term for term: each period's copy is computed only
    for the rounds whose Σ reaches it (elsewhere its term is 0), and the normal's distribution
    function once per edge.
    """
    from scipy.special import ndtr  # see the module docstring

    sigma = np.asarray(sigma, dtype=float)
    centre = np.asarray(centre, dtype=float)
    uniform, reach = _copies_reach(sigma, period)
    top = int(reach.max(initial=0.0))
    n, n_edges = edges.shape
    total = np.zeros((n, len(sigma), n_edges - 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        for k in range(-top, top + 1):
            used = np.flatnonzero((abs(k) <= reach) & ~uniform)
            if len(used) == 0:
                continue
            shift = k * period - centre
            z = (edges[:, None, :] + shift[:, None, None]) / sigma[None, used, None]
            below, above = ndtr(z), ndtr(-z)
            term = np.where(
                z[..., :-1] > 0, above[..., :-1] - above[..., 1:], below[..., 1:] - below[..., :-1]
            )
            total[:, used] += term
    flat = np.clip((edges[:, None, 1:] - edges[:, None, :-1]) / period, 0.0, 1.0)
    return np.where(uniform[None, :, None], flat, np.maximum(total, 0.0))


def _circular_gap(y, lo, hi, period: float) -> np.ndarray:
    """How far the angle ``y`` is from the arc ``[lo, hi]`` of the window, along the circle
    (0 on it)."""
    ahead = np.mod(y - lo, period)
    on = ahead <= hi - lo
    return np.where(on, 0.0, np.minimum(ahead - (hi - lo), period - ahead))


def _arc_mass(lo, hi, centre, reach, sigma, period: float) -> np.ndarray:
    """Mass of the segment ``[lo, hi]`` within ``reach`` of ``centre`` along the circle
    (``reach`` <= period/2), under the wrapped normal."""
    total = np.zeros(np.broadcast(lo, hi, centre, reach, sigma).shape)
    for j in (-1, 0, 1):
        a = np.maximum(lo, centre - reach + j * period)
        b = np.minimum(hi, centre + reach + j * period)
        total += np.where(b > a, _wrapped_mass(a, np.maximum(a, b), centre, sigma, period), 0.0)
    return total


#: A segment's wrapped mass is taken from its single dominant copy of the normal (closed
#: form, :func:`_truncated_quantile`) when the other copies together carry at most this
#: fraction of it; otherwise the wrapped distribution is inverted by bisection.
_NEGLIGIBLE_COPIES = 1e-12


def _all_copies(lo, hi, centre, sigma, period: float):
    """The copies of :func:`_wrapped_mass` for the segments ``[lo, hi]`` (1-D, equal lengths):
    ``(total, closed, k)`` with ``total`` exactly :func:`_wrapped_mass`, ``closed`` where one
    copy ``k`` (the normal shifted by k periods) carries all but at most
    ``_NEGLIGIBLE_COPIES`` of a positive total, away from the uniform regime."""
    from scipy.special import ndtr  # see the module docstring

    lo, hi, centre, sigma = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (lo, hi, centre, sigma))
    )
    uniform, reach = _copies_reach(sigma, period)
    top = int(reach.max(initial=0.0))
    total = np.zeros(lo.shape)
    best = np.full(lo.shape, -1.0)
    best_k = np.zeros(lo.shape)
    terms = []
    with np.errstate(invalid="ignore", divide="ignore"):
        for k in range(-top, top + 1):
            at = np.flatnonzero(abs(k) <= reach)  # elsewhere the copy's term is 0
            shift = k * period - centre[at]
            z_lo = (lo[at] + shift) / sigma[at]
            z_hi = (hi[at] + shift) / sigma[at]
            term = np.where(z_lo > 0, ndtr(-z_lo) - ndtr(-z_hi), ndtr(z_hi) - ndtr(z_lo))
            total[at] += term
            terms.append((k, at, term))
            larger = term > best[at]
            best[at[larger]] = term[larger]
            best_k[at[larger]] = float(k)
    flat = np.clip((hi - lo) / period, 0.0, 1.0)
    total = np.where(uniform, flat, np.maximum(total, 0.0))
    # The other copies' mass, bounded by the sum of their terms' magnitudes.
    others = np.zeros(lo.shape)
    for k, at, term in terms:
        others[at] += np.where(best_k[at] != k, np.abs(term), 0.0)
    closed = ~uniform & (best > 0) & (others <= _NEGLIGIBLE_COPIES * best)
    return total, closed, best_k


def _dominant_copy(lo, hi, centre, sigma, period: float):
    """:func:`_all_copies`, screened first: the copy of the normal nearest the segment is
    dominant when the normal's tails beyond its two neighbouring copies (which bound the mass
    of every other copy) hold at most ``_NEGLIGIBLE_COPIES`` of its mass; only the segments
    that fail this test have all their copies summed. ``total`` is then exact where
    ``closed`` is false, and positive where it is true."""
    from scipy.special import ndtr  # see the module docstring

    lo, hi, centre, sigma = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (lo, hi, centre, sigma))
    )
    # Offsets of the segment's copies k = -1, 0, 1 from the centre; the nearest is kept.
    a0, b0 = lo - centre, hi - centre
    shifts = np.array([-1.0, 0.0, 1.0])
    a_k = a0[:, None] + shifts * period
    b_k = b0[:, None] + shifts * period
    k = shifts[np.argmin(np.maximum(0.0, np.maximum(a_k, -b_k)), axis=1)]
    a, b = a0 + k * period, b0 + k * period
    with np.errstate(invalid="ignore", divide="ignore"):
        z_lo, z_hi = a / sigma, b / sigma
        best = np.where(z_lo > 0, ndtr(-z_lo) - ndtr(-z_hi), ndtr(z_hi) - ndtr(z_lo))
        others = ndtr(-(period - b) / sigma) + ndtr(-(a + period) / sigma)
    closed = (sigma <= period) & (best > 0) & (others <= _NEGLIGIBLE_COPIES * best)
    total = np.where(closed, best, 0.0)
    rest = np.flatnonzero(~closed)
    if len(rest):
        total[rest], closed[rest], k[rest] = _all_copies(
            lo[rest], hi[rest], centre[rest], sigma[rest], period
        )
    return total, closed, k


def _nearest_of_wrapped(
    lo, hi, centre, sigma, period: float, count, pool: UniformPool, owner: np.ndarray
) -> np.ndarray:
    """:func:`_nearest_of_truncated` for an angle: of ``count`` draws of the wrapped normal
    restricted to the window's segment ``[lo, hi]``, the rotation from ``centre`` of smallest
    magnitude (signed, radians).

    With G(t) the probability that a draw is within t of the centre, the nearest has
    G = v = 1 - (1 - u)^(1 / count); t is found in closed form where one copy of the normal
    carries the segment's mass (the nearest of its truncated normal), else by bisection, and
    its side is the one on the segment (a fair coin when both are).
    """
    lo, hi, centre, sigma, count = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (lo, hi, centre, sigma, count))
    )
    u = pool.uniform(owner)
    coin_u = pool.uniform(owner)  # the same two uniforms per element, in the same order
    v = -np.expm1(np.log1p(-u) / count)
    total, closed, k = _dominant_copy(lo, hi, centre, sigma, period)
    reach_found = np.empty(len(lo))
    if np.any(closed):
        c = closed
        a = (lo[c] + k[c] * period - centre[c]) / sigma[c]
        b = (hi[c] + k[c] * period - centre[c]) / sigma[c]
        reach_found[c] = np.minimum(np.abs(sigma[c] * _nearest_z(a, b, v[c])), period / 2.0)
    rest = ~closed
    if np.any(rest):
        r = rest
        reach_found[r] = _nearest_reach_by_bisection(
            lo[r], hi[r], centre[r], sigma[r], period, v[r] * total[r]
        )
    # A segment whose mass underflowed: its point nearest the centre.
    nearest_point = np.minimum(_circular_gap(centre, lo, hi, period), period / 2.0)
    reach = np.where(total > 0, reach_found, nearest_point)
    ahead = _circular_gap(centre + reach, lo, hi, period)
    behind = _circular_gap(centre - reach, lo, hi, period)
    coin = np.where(coin_u < 0.5, -1.0, 1.0)
    sign = np.where(ahead < behind, 1.0, np.where(behind < ahead, -1.0, coin))
    return sign * reach


def _nearest_z(lo: np.ndarray, hi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """t with P(|Z| <= t | Z in [lo, hi]) = v for Z ~ N(0, 1): the magnitude of the nearest
    in :func:`_nearest_of_truncated` (the same formulas, without its draws)."""
    from scipy.special import ndtr, ndtri  # see the module docstring

    above = lo >= 0
    below = hi <= 0
    one_sided = np.where(above, _truncated_quantile(lo, hi, v), _truncated_quantile(lo, hi, 1 - v))
    with np.errstate(invalid="ignore", divide="ignore"):
        mass = ndtr(hi) - ndtr(lo)
        near = np.minimum(-lo, hi)
        inner = (1.0 - 2.0 * ndtr(-near)) / mass
        symmetric = ndtri(0.5 + 0.5 * v * mass)
        upper_tail = ndtri(v * mass + ndtr(lo))
        lower_tail = -ndtri(ndtr(hi) - v * mass)
    straddling = np.where(v <= inner, symmetric, np.where(hi > -lo, upper_tail, -lower_tail))
    straddling = np.clip(np.nan_to_num(straddling, nan=0.0), lo, hi)
    return np.abs(np.where(above | below, one_sided, straddling))


def _nearest_reach_by_bisection(lo, hi, centre, sigma, period: float, target) -> np.ndarray:
    """The reach t whose arc around ``centre`` holds ``target`` of the segment's mass."""
    low = np.zeros(len(lo))
    high = np.full(len(lo), period / 2.0)
    for _ in range(_BISECTIONS):
        middle = (low + high) / 2.0
        below = _arc_mass(lo, hi, centre, middle, sigma, period) < target
        low = np.where(below, middle, low)
        high = np.where(below, high, middle)
    return high


def _wrapped_quantile(lo, hi, centre, sigma, period: float, u) -> np.ndarray:
    """The ``u``-quantile of the wrapped normal restricted to the window's segment
    ``[lo, hi]``, as a rotation from ``centre``: the truncated normal's quantile where one copy
    of the normal carries the segment's mass, else bisection on its distribution function."""
    lo, hi, centre, sigma, u = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (lo, hi, centre, sigma, u))
    )
    total, closed, k = _dominant_copy(lo, hi, centre, sigma, period)
    point = np.empty(len(lo))
    if np.any(closed):
        c = closed
        shift = k[c] * period - centre[c]
        z = _truncated_quantile((lo[c] + shift) / sigma[c], (hi[c] + shift) / sigma[c], u[c])
        point[c] = np.clip(sigma[c] * z - shift, lo[c], hi[c])
    rest = ~closed
    if np.any(rest):
        r = rest
        low, high = lo[r].copy(), hi[r].copy()
        target = u[r] * total[r]
        for _ in range(_BISECTIONS):
            middle = (low + high) / 2.0
            below = _wrapped_mass(lo[r], middle, centre[r], sigma[r], period) < target
            low = np.where(below, middle, low)
            high = np.where(below, high, middle)
        point[r] = high
    point = np.where(total > 0, point, lo + u * (hi - lo))
    return wrap(point - centre, period)


def _truncated_quantile(lo: np.ndarray, hi: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The ``u``-quantile of N(0, 1) restricted to [lo, hi], elementwise.

    Segments mostly above zero are mirrored below it, so the CDF is evaluated where it is small
    and ``log_ndtr`` / ``ndtri_exp`` keep full precision far in the tails.
    """
    from scipy.special import log_ndtr, ndtri_exp  # see the module docstring

    mirror = (lo + hi) > 0
    a = np.where(mirror, -hi, lo)
    b = np.where(mirror, -lo, hi)
    u = np.where(mirror, 1.0 - u, u)
    log_a, log_b = log_ndtr(a), log_ndtr(b)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ratio = np.exp(log_a - log_b)
        ratio = np.where(np.isfinite(ratio), ratio, 0.0)
        z = ndtri_exp(log_b + np.log(ratio + u * (1.0 - ratio)))
    z = np.clip(np.nan_to_num(z, nan=0.0), a, b)
    return np.where(mirror, -z, z)


def _nearest_of_truncated(
    lo: np.ndarray, hi: np.ndarray, count: np.ndarray, pool: UniformPool, owner: np.ndarray
) -> np.ndarray:
    """Of ``count`` i.i.d. draws of N(0, 1) restricted to [lo, hi], the one of smallest magnitude.

    Drawn directly: with G the CDF of |Z|, the minimum of ``count`` draws has CDF
    1 - (1 - G)^count, so G(min) = v = 1 - (1 - u)^(1 / count) for u uniform. ``owner``: the
    failure (pool row) of each element.
    """
    from scipy.special import ndtr, ndtri  # see the module docstring

    u = pool.uniform(owner)
    v = -np.expm1(np.log1p(-u) / count)
    above = lo >= 0
    below = hi <= 0
    one_sided = np.where(above, _truncated_quantile(lo, hi, v), _truncated_quantile(lo, hi, 1 - v))
    # Segment around zero: |Z| <= t has probability (Φ(min(t, hi)) - Φ(max(-t, lo))) / mass.
    with np.errstate(invalid="ignore"):
        mass = ndtr(hi) - ndtr(lo)
        near = np.minimum(-lo, hi)
        inner = (1.0 - 2.0 * ndtr(-near)) / mass
        symmetric = ndtri(0.5 + 0.5 * v * mass)
        upper_tail = ndtri(v * mass + ndtr(lo))  # beyond the near end, only +t remains
        lower_tail = -ndtri(ndtr(hi) - v * mass)  # only -t remains
    sign = np.where(pool.uniform(owner) < 0.5, -1.0, 1.0)
    straddling = np.where(v <= inner, sign * symmetric, np.where(hi > -lo, upper_tail, -lower_tail))
    straddling = np.clip(np.nan_to_num(straddling, nan=0.0), lo, hi)
    return np.where(above | below, one_sided, straddling)


def _draw_outside_counts(
    log_inside: np.ndarray,
    log_inside_from: np.ndarray,
    k_max: int,
    pool: UniformPool,
    owner: np.ndarray,
) -> np.ndarray:
    """Per run and parameter, the number of a round's k_max coordinates outside the set.

    ``log_inside`` and ``log_inside_from`` are ``(R, P)``: log P(coordinate inside) and its sum
    over parameters φ.. P-1. The counts are independent binomials conditioned on not all being
    zero, drawn parameter by parameter: a count is forced positive with probability
    P(N_φ > 0) / P(some N_φ.. > 0) while all earlier counts were zero. A positive count is
    1 + Binomial(k_max - m, q) after its first outside coordinate at truncated-geometric index m.
    ``owner`` ``(R,)``: the failure (pool row) of each run.
    """
    n_runs, n_params = log_inside.shape
    counts = np.zeros((n_runs, n_params), dtype=np.int64)
    must = np.ones(n_runs, dtype=bool)
    for p in range(n_params):
        log_in = log_inside[:, p]
        p_positive = -np.expm1(k_max * log_in)
        with np.errstate(divide="ignore", invalid="ignore"):
            forced = p_positive / -np.expm1(k_max * log_inside_from[:, p])
        chance = np.where(must, np.nan_to_num(forced, nan=1.0), p_positive)
        positive = pool.uniform(owner) < chance
        must &= ~positive
        rows = np.flatnonzero(positive)
        u = pool.uniform(owner[rows])
        with np.errstate(divide="ignore", invalid="ignore"):
            first = np.ceil(np.log1p(-u * p_positive[rows]) / log_in[rows])
        first = np.clip(np.nan_to_num(first, nan=1.0, posinf=k_max), 1, k_max).astype(np.int64)
        later = _count_after(first, log_in[rows], k_max, pool, owner[rows])
        counts[rows, p] = 1 + later
    return counts


def _binomial_quantile(u: np.ndarray, n: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The ``u``-quantile of Binomial(n, q), elementwise: the least k with P(X <= k) >= u.

    Inversion of scipy's binomial CDF (``bdtr``): from the normal approximation's guess, step
    up or down until the CDF brackets ``u`` (a step or two; the CDF is evaluated, never summed).
    """
    from scipy.special import bdtr, ndtri  # see the module docstring

    n = np.asarray(n, dtype=np.int64)
    q = np.clip(q, 0.0, 1.0)
    spread = np.sqrt(n * q * (1.0 - q))
    with np.errstate(invalid="ignore"):
        guess = np.floor(n * q + spread * ndtri(np.clip(u, 1e-12, 1.0 - 1e-12)) + 0.5)
    k = np.clip(np.nan_to_num(guess), 0, n).astype(np.int64)
    cdf = bdtr(k, n, q)
    up = np.flatnonzero((cdf < u) & (k < n))
    while up.size:
        k[up] += 1
        cdf[up] = bdtr(k[up], n[up], q[up])
        up = up[(cdf[up] < u[up]) & (k[up] < n[up])]
    down = np.flatnonzero(k > 0)
    while down.size:
        below = bdtr(k[down] - 1, n[down], q[down])
        down = down[below >= u[down]]
        k[down] -= 1
        down = down[k[down] > 0]
    return k


def _count_after(
    first: np.ndarray, log_inside: np.ndarray, k_max: int, pool: UniformPool, owner: np.ndarray
) -> np.ndarray:
    """Binomial(k_max - first, 1 - exp(log_inside)), elementwise: the outside coordinates among
    the samples after index ``first``."""
    return _binomial_quantile(pool.uniform(owner), k_max - first, -np.expm1(log_inside))


def _split_over_segments(
    counts: np.ndarray, weights: np.ndarray, pool: UniformPool, owner: np.ndarray
) -> np.ndarray:
    """Multinomial(counts, weights / their sum) row by row: ``(M, S)`` from ``(M,)`` counts and
    ``(M, S)`` non-negative weights with a positive sum.

    Segment by segment, a binomial of the coordinates left with the segment's share of the
    weight left; a uniform is drawn only where that share is strictly between 0 and 1.
    """
    left_weight = np.cumsum(weights[:, ::-1], axis=1)[:, ::-1]  # the last positive one: p = 1
    per_segment = np.zeros(weights.shape, dtype=np.int64)
    left = np.asarray(counts, dtype=np.int64).copy()
    for s in range(weights.shape[1]):
        with np.errstate(divide="ignore", invalid="ignore"):
            share = np.where(left_weight[:, s] > 0, weights[:, s] / left_weight[:, s], 0.0)
        share = np.clip(share, 0.0, 1.0)
        per_segment[:, s] = np.where(share >= 1.0, left, 0)
        drawn = np.flatnonzero((left > 0) & (share > 0.0) & (share < 1.0))
        if drawn.size:
            u = pool.uniform(owner[drawn])
            per_segment[drawn, s] = _binomial_quantile(u, left[drawn], share[drawn])
        left -= per_segment[:, s]
    return per_segment


@dataclass(frozen=True)
class _Rounds:
    """What every search round of every failure of a chunk looks like, computed once.

    Per parameter p: ``segments[p]`` (its line cut where its relations change), ``masses[p]``
    ``(N, n_rounds, S)`` the Gaussian mass of each outside segment in each round (0 inside).
    ``log_inside`` ``(F, n_rounds, P)``: log P(a coordinate falls inside R on p);
    ``log_round_ok`` ``(N, n_rounds)``: log P(a round of k_max samples violates nothing);
    ``log_inside_from`` ``(N, n_rounds, P)``: the sum of ``log_inside`` over parameters p and
    after.
    """

    sigma: np.ndarray  # (n_rounds, P) Σ of each round
    segments: list
    masses: list
    log_inside: np.ndarray
    log_round_ok: np.ndarray
    log_inside_from: np.ndarray


def _rounds(batch: FailureBatch, search: SearchParams) -> _Rounds:
    n_failures, n_params = batch.params.shape
    sigma_rounds = search.sigma_per_round()
    segments, masses = [], []
    log_inside = np.zeros((n_failures, len(sigma_rounds), n_params))
    periods = batch.library.periods
    for p in range(n_params):
        seg = batch.segments(p)
        if np.isnan(periods[p]):
            mass = _segment_masses(seg.edges, batch.params[:, p], sigma_rounds[:, p])
        else:
            mass = _wrapped_segment_masses(
                seg.edges, batch.params[:, p], sigma_rounds[:, p], float(periods[p])
            )
        inside = seg.inside[:, None, :]
        outside_mass = np.where(inside, 0.0, mass).sum(axis=2)
        inside_mass = np.where(inside, mass, 0.0).sum(axis=2)
        with np.errstate(divide="ignore"):
            log_inside[:, :, p] = np.where(
                outside_mass < 0.5,
                np.log1p(-np.minimum(outside_mass, 1.0)),
                np.log(inside_mass),
            )
        segments.append(seg)
        masses.append(np.where(inside, 0.0, mass))  # only outside segments are ever drawn
    return _Rounds(
        sigma=sigma_rounds,
        segments=segments,
        masses=masses,
        log_inside=log_inside,
        log_round_ok=search.samples * log_inside.sum(axis=2),
        log_inside_from=np.cumsum(log_inside[:, :, ::-1], axis=2)[:, :, ::-1],
    )


def run_algorithm_1(batch: FailureBatch, search: SearchParams, pool: UniformPool) -> RunResults:
    """The n single runs of Algorithm 1 for each of N failures: results for R = N × n runs.

    Arguments as :func:`diagnose_failures`, with ``pool`` drawing from the failures' streams
    (row f of the pool is failure f); run ``f * n + k`` is run k of failure f. Each pass
    of the loop takes every active run to its next productive round (step 1) and draws that
    round's outside coordinates (steps 2 to 4, :func:`_draw_round`).
    """
    n_failures, n_params = batch.params.shape
    n_relations = len(batch.library.relations)
    rounds_of = _rounds(batch, search)
    n_total = n_failures * search.runs
    failure_of = np.repeat(np.arange(n_failures), search.runs)
    found = np.zeros((n_total, n_relations), dtype=bool)
    updates = np.full((n_total, n_params), np.nan)
    expansions = np.full(n_total, search.max_expansions, dtype=np.int64)
    exhausted = np.zeros(n_total, dtype=bool)
    next_round = np.zeros(n_total, dtype=np.int64)
    active = np.ones(n_total, dtype=bool)

    while np.any(active):
        runs = np.flatnonzero(active)
        has_round, rounds = _next_productive_round(
            rounds_of, failure_of[runs], next_round[runs], pool
        )
        exhausted[runs[~has_round]] = True
        active[runs[~has_round]] = False
        runs = runs[has_round]
        if len(runs) == 0:
            break
        d_set, x_set = _draw_round(batch, search, rounds_of, failure_of[runs], rounds, pool)
        done = d_set.any(axis=1)
        found[runs[done]] = d_set[done]
        updates[runs[done]] = x_set[done]
        expansions[runs[done]] = rounds[done]
        active[runs[done]] = False
        retry = runs[~done]
        next_round[retry] = rounds[~done] + 1
        over = retry[next_round[retry] >= search.max_expansions + 1]
        exhausted[over] = True
        active[over] = False

    return RunResults(found=found, updates=updates, expansions=expansions, exhausted=exhausted)


def _next_productive_round(
    rounds_of: _Rounds, f: np.ndarray, next_round: np.ndarray, pool: UniformPool
) -> tuple[np.ndarray, np.ndarray]:
    """1. The first productive round at or after ``next_round`` of each run of failure ``f``.

    P(rounds i..j all unproductive) is exp(sum of log_round_ok over i..j). Returns whether a
    run has one before Σ stops growing, and the round of those that do.
    """
    n_rounds = rounds_of.log_round_ok.shape[1]
    later = np.arange(n_rounds)[None, :] >= next_round[:, None]
    unproductive_through = np.where(later, rounds_of.log_round_ok[f], 0.0).cumsum(axis=1)
    log_u = np.log1p(-pool.uniform(f))
    hit = later & (unproductive_through < log_u[:, None])
    has_round = hit.any(axis=1)
    return has_round, hit[has_round].argmax(axis=1)


def _draw_round(
    batch: FailureBatch,
    search: SearchParams,
    rounds_of: _Rounds,
    f: np.ndarray,
    rounds: np.ndarray,
    pool: UniformPool,
) -> tuple[np.ndarray, np.ndarray]:
    """Steps 2 to 4 for runs of failures ``f`` in their productive ``rounds``: D and X.

    2. The number of outside coordinates per parameter, split over the outside segments.
    3. No two relations the occupied segments violate can clash in a disjoint group: D gains
       them all, X_φ is the nearest of the coordinates (an order statistic of the truncated
       normal per segment).
    4. A clash is possible: the coordinates in a random order, replayed for the exact updates.
    """
    params, n_params = batch.params, batch.params.shape[1]
    counts = _draw_outside_counts(
        rounds_of.log_inside[f, rounds],
        rounds_of.log_inside_from[f, rounds],
        search.samples,
        pool,
        f,
    )
    d_set = np.zeros((len(f), len(batch.library.relations)), dtype=bool)
    x_set = np.full((len(f), n_params), np.nan)
    groups = batch.library.group_matrix().astype(np.int8)
    sequences = []  # (run, segment, parameter) of coordinates that need step 4
    for p in range(n_params):
        with_p = np.flatnonzero(counts[:, p] > 0)
        if len(with_p) == 0:
            continue
        segments = rounds_of.segments[p]
        fp, rp = f[with_p], rounds[with_p]
        weights = rounds_of.masses[p][fp, rp]
        # Underflowed rows: spread evenly over the outside segments.
        underflowed = weights.sum(axis=1, keepdims=True) == 0
        weights = np.where(underflowed, ~segments.inside[fp], weights)
        per_segment = _split_over_segments(counts[with_p, p], weights, pool, fp)
        occupied = per_segment > 0
        # D gains every relation its occupied segments violate unless two of them, both
        # diagnosed true, share a disjoint group: only then can the order matter.
        union = np.any(occupied[:, :, None] & segments.violations[fp], axis=1)
        true_union = (union & ~batch.expected[fp]).astype(np.int8)
        order_free = ~np.any(true_union @ groups.T >= 2, axis=1)

        rows = with_p[order_free]  # 3.
        if len(rows):
            occ = occupied[order_free]
            r_idx, s_idx = np.nonzero(occ)
            fr = f[rows][r_idx]
            sigma = rounds_of.sigma[rounds[rows][r_idx], p]
            edges = segments.edges[fr]
            count = per_segment[order_free][r_idx, s_idx]
            period = batch.library.parameters[p].period
            if period is None:
                lo = (edges[np.arange(len(fr)), s_idx] - params[fr, p]) / sigma
                hi = (edges[np.arange(len(fr)), s_idx + 1] - params[fr, p]) / sigma
                nearest = sigma * _nearest_of_truncated(lo, hi, count, pool, fr)
            else:
                lo = edges[np.arange(len(fr)), s_idx]
                hi = edges[np.arange(len(fr)), s_idx + 1]
                nearest = _nearest_of_wrapped(lo, hi, params[fr, p], sigma, period, count, pool, fr)
            best = np.full(occ.shape, np.inf)
            best[r_idx, s_idx] = nearest
            pick = np.argmin(np.abs(best), axis=1)
            x_set[rows, p] = best[np.arange(len(rows)), pick]
            d_set[rows] |= union[order_free]
        rows = with_p[~order_free]  # 4.
        if len(rows):
            r_idx, s_idx = np.nonzero(per_segment[~order_free])
            reps = per_segment[~order_free][r_idx, s_idx]
            sequences.append((np.repeat(rows[r_idx], reps), np.repeat(s_idx, reps), p))
    if sequences:
        _replay_sequences(batch, rounds_of, sequences, f, rounds, d_set, x_set, pool)
    return d_set, x_set


def _replay_sequences(
    batch: FailureBatch,
    rounds_of: _Rounds,
    sequences: list[tuple[np.ndarray, np.ndarray, int]],
    f: np.ndarray,
    rounds: np.ndarray,
    d_set: np.ndarray,
    x_set: np.ndarray,
    pool: UniformPool,
) -> None:
    """Step 4: Algorithm 1's updates of D and X, coordinate by coordinate, in place.

    ``sequences`` lists, per parameter, the (run, segment) of each outside coordinate. Parameters
    are independent, so each run's coordinates are replayed parameter after parameter, in a random
    order within a parameter. Rows of ``d_set`` ``(runs, n_relations)`` and ``x_set`` ``(runs,
    P)`` are the runs of failures ``f`` in their ``rounds``.
    """
    run, segment, parameter, delta, violations = _ordered_coordinates(
        batch, rounds_of, sequences, f, rounds, pool
    )
    _apply_in_order(batch, run, parameter, delta, violations, f, d_set, x_set)


def _ordered_coordinates(batch, rounds_of, sequences, f, rounds, pool):
    """The outside coordinates in a random order within each (run, parameter), with their
    updates (drawn from the truncated normal of their segment) and their violations."""
    params, segments = batch.params, rounds_of.segments
    run = np.concatenate([s[0] for s in sequences])
    segment = np.concatenate([s[1] for s in sequences])
    parameter = np.concatenate([np.full(len(s[0]), s[2]) for s in sequences])
    # Random order within (run, parameter): sort by run, then parameter, then a random key.
    order = np.lexsort((pool.uniform(f[run]), parameter, run))
    run, segment, parameter = run[order], segment[order], parameter[order]
    fr = f[run]
    sigma = rounds_of.sigma[rounds[run], parameter]
    centre = params[fr, parameter]
    lo = np.empty(len(run))
    hi = np.empty(len(run))
    violations = np.zeros((len(run), len(batch.library.relations)), dtype=bool)
    for p in np.unique(parameter):
        at = parameter == p
        edges = segments[p].edges[fr[at]]
        idx = np.arange(at.sum())
        lo[at] = edges[idx, segment[at]]
        hi[at] = edges[idx, segment[at] + 1]
        violations[at] = segments[p].violations[fr[at], segment[at]]
    uniforms = pool.uniform(fr)
    delta = sigma * _truncated_quantile((lo - centre) / sigma, (hi - centre) / sigma, uniforms)
    for p in np.unique(parameter):
        period = batch.library.parameters[p].period
        if period is not None:
            at = parameter == p
            delta[at] = _wrapped_quantile(
                lo[at], hi[at], centre[at], sigma[at], period, uniforms[at]
            )
    return run, segment, parameter, delta, violations


def _apply_in_order(batch, run, parameter, delta, violations, f, d_set, x_set) -> None:
    """D and X updated coordinate by coordinate, as Algorithm 1 does: D gains the coordinate's
    violations, X keeps the smallest update, and two true relations of one disjoint group
    leave D with their parameter's update."""
    library = batch.library
    to_parameter = library.relation_parameters[:, None] == np.arange(batch.params.shape[1])
    groups = library.group_matrix().astype(np.int8)
    diagnosed_true = ~batch.expected
    # Lay the coordinates out per run, runs with the longest sequences first, so that the runs
    # still going at step t are a prefix.
    unique_runs, start, length = np.unique(run, return_index=True, return_counts=True)
    position = np.arange(len(run)) - np.repeat(start, length)
    by_length = np.argsort(-length, kind="stable")
    rank = np.empty_like(by_length)
    rank[by_length] = np.arange(len(by_length))
    slot = np.repeat(rank, length)
    unique_runs, length = unique_runs[by_length], length[by_length]
    width = int(length[0])
    padded_c = np.zeros((len(unique_runs), width, d_set.shape[1]), dtype=bool)
    padded_c[slot, position] = violations
    padded_delta = np.zeros((len(unique_runs), width))
    padded_delta[slot, position] = delta
    padded_param = np.zeros((len(unique_runs), width), dtype=np.int64)
    padded_param[slot, position] = parameter

    d_local = d_set[unique_runs]
    x_local = x_set[unique_runs]
    true_value = diagnosed_true[f[unique_runs]]
    still = np.searchsorted(-length, -np.arange(width), side="left")  # runs with length > t
    for t in range(width):
        live = int(still[t])
        c = padded_c[:live, t]
        d_now = d_local[:live]
        d_now |= c
        x_now = x_local[:live]
        p_t = padded_param[:live, t]
        step = padded_delta[:live, t]
        rows = np.arange(live)
        current = x_now[rows, p_t]
        better = ~(np.abs(step) >= np.abs(current))  # NaN (no entry yet) counts as worse
        x_now[rows[better], p_t[better]] = step[better]
        true_now = d_now & true_value[:live]
        clash = (true_now.astype(np.int8) @ groups.T) >= 2
        if clash.any():
            removed = (clash.astype(np.int8) @ groups > 0) & true_now
            d_now &= ~removed
            x_now[removed @ to_parameter] = np.nan
    d_set[unique_runs] = d_local
    x_set[unique_runs] = x_local
