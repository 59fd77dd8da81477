"""Experience correction: Algorithm 2 of the paper, and a correction aimed at the middle of R.

For a failed parameterisation x with diagnoses D and falsifying parameterisation x_f, the moved
parameters are φ = M(d), d in D, and those whose preconditions x already violates as commanded.

``method="paper"`` (Algorithm 2): Δx = x_f - x; for j = 1..s_max,
Q_jφ = -sgn(Δx_φ) · Γ(κ, θ = |Δx_φ|) (a gamma draw of shape κ and scale θ, moving away from x_f);
candidates x + Q_j that satisfy R_q are scored with the success model, F(x + Q_j), and the best
one is the corrected experience x*. Unlike the published implementation, candidates are scored
at x + Q_j (not at Q_j), and κ is a parameter (not fixed to 2).

``method="centre"`` (the default): each moved parameter goes to the middle of the interval
where its preconditions hold (the point farthest from every precondition boundary on that
axis; for an interval open on one side, the model's successes' median inside it). The grasp a
detector's noise moves least out of R, where the paper's candidates, chosen by an F learned
from a few successes, mostly land near R's boundary and fail on the real handle.

An angle's interval is an arc of its circle (its window's segments where R holds, the first
and the last joined when both are): its middle is taken on the circle (the perpendicular
grasps of a symmetric object, ``(π/2 - eps, π/2) ∪ [-π/2, -π/2 + eps)``, have theirs at
±π/2), distances to it are rotations, and every candidate is wrapped into the window.

Either way, a failure that violates R as commanded (a "too far" grasp: x_f = x, so Algorithm 2
has no step to take) is first moved to the nearest point where R holds and corrected from
there (``from_violation``; the others are ``local``). A correction whose predicted success
F(x*) is below ``min_success`` is not a correction.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .batch import FailureBatch
from .relations import wrap
from .settings import CorrectionParams
from .streams import FailureStreams

#: Why a failure has no correction.
NO_DIAGNOSIS = "no diagnosis"
ZERO_UPDATE = "the falsifying update is zero: the failure already violates its diagnoses"
NO_VALID_CANDIDATE = "no candidate satisfies the preconditions"
BELOW_MIN_SUCCESS = "the predicted success is below --min-success"

#: How a correction was made: from the failed grasp itself, or from the nearest point of R.
LOCAL, FROM_VIOLATION = "local", "from_violation"

#: α for the diagnoses a correction is made from (``method="centre"``): a relation found in a
#: fifth of the runs is worth moving for. Moving a parameter that was not a cause to the middle
#: of R costs nothing, while leaving a real cause in place makes the correction fail.
CORRECTION_ALPHA = 0.2

#: How far inside R a projected point is put, metres: strict bounds exclude the boundary.
_INSIDE = 1e-9


@dataclass(frozen=True)
class Corrections:
    """Corrections of N failures.

    Attributes
    ----------
    corrected : ndarray
        ``(N, n_parameters)`` x*, relative to the box centre, metres (NaN when none).
    predicted_success : ndarray
        ``(N,)`` F(x*) (NaN when none).
    valid_candidates : ndarray
        ``(N,)`` number of candidates that satisfied R_q.
    reason : tuple[str, ...]
        ``(N,)`` why there is no correction, "" when there is one.
    how : tuple[str, ...]
        ``(N,)`` ``"local"`` or ``"from_violation"`` (how the correction started).
    """

    corrected: np.ndarray
    predicted_success: np.ndarray
    valid_candidates: np.ndarray
    reason: tuple[str, ...]
    how: tuple[str, ...]

    @property
    def ok(self) -> np.ndarray:
        return np.array([r == "" for r in self.reason], dtype=bool)


def correct_failures(
    batch: FailureBatch,
    diagnosed: np.ndarray,
    falsifying: np.ndarray,
    predict_success: Callable[[np.ndarray], np.ndarray],
    correction: CorrectionParams,
    streams: FailureStreams,
    successes: np.ndarray | None = None,
    frame: tuple[str, ...] | None = None,
) -> Corrections:
    """Correct failed parameterisations.

    Parameters
    ----------
    batch : FailureBatch
        the failures x (relative to their box centres), boxes and preconditions R_q.
    diagnosed : ndarray
        ``(N, n_relations)`` bool, the accepted diagnoses D.
    falsifying : ndarray
        ``(N, P)`` x_f, relative to the box centre, metres (angles relative to the object,
        radians).
    predict_success : callable
        the success model F, ``(M, P) -> (M,)`` in [0, 1], each point's value independent of
        the other points of the call (as ``SuccessModel.predict``), or a failure's correction
        would depend on the other failures.
    correction : CorrectionParams
        the method, κ, s_max and the least predicted success.
    streams : FailureStreams
        one random stream per failure, the only source of randomness (``method="paper"``): a
        failure's candidates do not depend on the other failures.
    successes : ndarray, optional
        ``(S, P)`` the model's successful experiences, relative to their box centres;
        ``method="centre"`` aims at their median on an axis whose interval is open on one side.
    frame : tuple of str, optional
        F's frame (``success_model.FRAMES``): ``predict_success`` is then called with the
        points and the half sizes of their failures' boxes, and ``successes`` are F's inputs
        in that frame (each failure's median taken on its own box).
    """
    library, params = batch.library, batch.params
    n_failures, n_params = params.shape
    if len(streams) != n_failures:
        raise ValueError(f"{len(streams)} random streams for {n_failures} failures")
    diagnosed = np.asarray(diagnosed, dtype=bool)
    on_axis = library.relation_parameters[:, None] == np.arange(n_params)[None, :]  # (R, P)
    violated = batch.violations(params)
    lows, highs = _intervals(batch)
    start = np.clip(params, lows + _INSIDE, highs - _INSIDE)  # the nearest point where R holds
    from_violation = violated.any(axis=1)
    moved = ((diagnosed | violated).astype(np.int8) @ on_axis.astype(np.int8)) > 0  # (N, P)

    periods = library.periods
    angles = np.flatnonzero(~np.isnan(periods))
    for axis in angles:  # onto the arc along the circle, not the line
        start[:, axis] = _onto_arc(params[:, axis], lows[:, axis], highs[:, axis], periods[axis])

    if correction.method == "centre":
        targets = _centres(lows, highs, params, successes, batch.half_sizes, frame)
        for axis in angles:
            targets[:, axis] = _arc_middles(
                lows[:, axis], highs[:, axis], params[:, axis], periods[axis]
            )
        candidates = np.where(moved, targets, start)[:, None, :]  # one candidate each
    else:
        candidates = _algorithm_2(
            params, start, falsifying, moved, lows, highs, correction, streams, periods
        )
    s_max = candidates.shape[1]
    flat = candidates.reshape(-1, n_params)
    satisfied = ~batch.violations(flat, np.repeat(np.arange(n_failures), s_max)).any(axis=1)
    has_move = np.any(moved & (candidates[:, 0, :] != params), axis=1) | from_violation
    usable = satisfied.reshape(n_failures, s_max) & has_move[:, None]

    scores = np.full(n_failures * s_max, -np.inf)
    chosen = usable.reshape(-1)
    if chosen.any() and frame is None:
        scores[chosen] = predict_success(flat[chosen])
    elif chosen.any():
        halves = np.repeat(batch.half_sizes, s_max, axis=0)[chosen]
        scores[chosen] = predict_success(flat[chosen], halves)
    scores = scores.reshape(n_failures, s_max)
    best = np.argmax(scores, axis=1)
    rows = np.arange(n_failures)
    any_valid = usable.any(axis=1)
    predicted = np.where(any_valid, scores[rows, best], np.nan)
    high_enough = any_valid & (predicted >= correction.min_success)
    corrected = np.where(high_enough[:, None], candidates[rows, best], np.nan)

    return Corrections(
        corrected=corrected,
        predicted_success=np.where(high_enough, predicted, np.nan),
        valid_candidates=usable.sum(axis=1),
        reason=_reasons(high_enough, diagnosed.any(axis=1) | from_violation, has_move, any_valid),
        how=tuple(
            "" if not ok else FROM_VIOLATION if v else LOCAL
            for ok, v in zip(high_enough, from_violation, strict=True)
        ),
    )


def _reasons(corrected, found, has_move, any_valid) -> tuple[str, ...]:
    """Why each failure has no correction (the first reason that applies), "" if it has one."""
    return tuple(
        ""
        if ok
        else NO_DIAGNOSIS
        if not f
        else ZERO_UPDATE
        if not m
        else NO_VALID_CANDIDATE
        if not v
        else BELOW_MIN_SUCCESS
        for ok, f, m, v in zip(corrected, found, has_move, any_valid, strict=True)
    )


def _intervals(batch: FailureBatch) -> tuple[np.ndarray, np.ndarray]:
    """``(lows, highs)``, each ``(N, P)``: per axis, the interval where the preconditions on it
    hold that contains the parameter, or the nearest one (±inf where unbounded, NaN where the
    preconditions hold nowhere on the axis).

    The breakpoints of all relations cut an axis into segments; adjacent segments where R holds
    form one interval.
    """
    params = batch.params
    n, n_params = params.shape
    lows = np.full((n, n_params), np.nan)
    highs = np.full((n, n_params), np.nan)
    for axis in range(n_params):
        period = batch.library.parameters[axis].period
        if period is not None:
            lows[:, axis], highs[:, axis] = _arcs(batch, axis, period)
            continue
        segments = batch.segments(axis)
        inside_all = segments.inside  # computed from all N rows: once per axis, not per row
        for i in range(n):
            x, best = params[i, axis], np.inf
            for lo, hi in _runs(inside_all[i], segments.edges[i]):
                distance = lo - x if x < lo else x - hi if x > hi else 0.0
                if distance < best:
                    best, lows[i, axis], highs[i, axis] = distance, lo, hi
    return lows, highs


def _runs(inside: np.ndarray, edges: np.ndarray):
    """The ``[low, high]`` of each run of consecutive segments where ``inside`` holds."""
    s = 0
    while s < len(inside):
        if not inside[s]:
            s += 1
            continue
        end = s
        while end + 1 < len(inside) and inside[end + 1]:
            end += 1
        yield edges[s], edges[end + 1]
        s = end + 1


def _arcs(batch: FailureBatch, axis: int, period: float) -> tuple[np.ndarray, np.ndarray]:
    """An angle's ``(lows, highs)``, each ``(N,)``: the arc of its circle where its
    preconditions hold that contains the angle, or the nearest one along the circle.

    ``low`` is in the window and ``high`` may pass its end (``high - low`` <= period): an arc
    across ``±period/2`` ends at ``high - period``. The whole circle is ``(-inf, inf)`` (no
    bound), none NaN.
    """
    segments = batch.segments(axis)
    inside_all, params = segments.inside, batch.params[:, axis]
    n = len(params)
    lows, highs = np.full(n, np.nan), np.full(n, np.nan)
    for i in range(n):
        inside, edges, x = inside_all[i], segments.edges[i], params[i]
        if inside.all():
            lows[i], highs[i] = -np.inf, np.inf
            continue
        arcs = [[lo, hi] for lo, hi in _runs(inside, edges)]
        if len(arcs) > 1 and inside[0] and inside[-1]:  # the first and last meet on the circle
            first = arcs.pop(0)
            arcs[-1][1] = first[1] + period
        best = np.inf
        for lo, hi in arcs:
            distance = float(_gap(x, lo, hi, period))
            if distance < best:
                best, lows[i], highs[i] = distance, lo, hi
    return lows, highs


def _gap(x, lo, hi, period):
    """The rotation from angle ``x`` to the arc ``[lo, hi]`` (0 on it), elementwise."""
    ahead = np.mod(np.asarray(x, dtype=float) - lo, period)
    on = ahead <= hi - lo
    return np.where(on, 0.0, np.minimum(ahead - (hi - lo), period - ahead))


def _onto_arc(x, lows, highs, period) -> np.ndarray:
    """Each angle as it is when on its arc, else the arc's end nearest it along the circle
    (:data:`_INSIDE` within it), wrapped; NaN where there is no arc."""
    x = np.asarray(x, dtype=float)
    bounded = np.isfinite(lows) & np.isfinite(highs)
    lo = np.where(bounded, lows, 0.0)
    hi = np.where(bounded, highs, 0.0)
    ahead = np.mod(x - lo, period)  # the rotation from the arc's low end to x
    on = ahead <= hi - lo
    to_high = ahead - (hi - lo)
    to_low = period - ahead
    end = np.where(to_low <= to_high, lo + _INSIDE, hi - _INSIDE)
    moved = wrap(np.where(on, x, end), period)
    out = np.where(bounded, moved, x)
    return np.where(np.isnan(lows), np.nan, out)


def _arc_middles(lows, highs, params, period) -> np.ndarray:
    """The middle of each arc, wrapped; the angle itself on the whole circle."""
    bounded = np.isfinite(lows) & np.isfinite(highs)
    with np.errstate(invalid="ignore"):  # -inf + inf of the whole circle: not used
        middle = wrap(np.where(bounded, (lows + highs) / 2.0, 0.0), period)
    out = np.where(bounded, middle, params)
    return np.where(np.isnan(lows), np.nan, out)


def _centres(
    lows: np.ndarray,
    highs: np.ndarray,
    params: np.ndarray,
    successes: np.ndarray | None,
    half_sizes: np.ndarray | None = None,
    frame: tuple[str, ...] | None = None,
) -> np.ndarray:
    """``(N, P)``: the middle of each interval; on an interval open on one side, the median of
    the successes inside it (the finite end otherwise); unbounded: the parameter itself. With
    F's ``frame``, the successes are F's inputs, put on each failure's box (``half_sizes``)."""
    from .success_model import from_inputs

    with np.errstate(invalid="ignore"):  # -inf + inf of an unbounded axis: replaced below
        centres = (lows + highs) / 2
    for axis in range(params.shape[1]):
        lo, hi = lows[:, axis], highs[:, axis]
        half_open = np.isfinite(lo) != np.isfinite(hi)
        for i in np.flatnonzero(half_open):
            inside = np.empty(0)
            if successes is not None and len(successes):
                coordinate = successes[:, axis]
                if frame is not None:
                    coordinate = from_inputs(successes, half_sizes[i], frame)[:, axis]
                inside = coordinate[(coordinate > lo[i]) & (coordinate < hi[i])]
            end = lo[i] if np.isfinite(lo[i]) else hi[i]
            centres[i, axis] = float(np.median(inside)) if len(inside) else end
        unbounded = ~np.isfinite(lo) & ~np.isfinite(hi)
        centres[unbounded, axis] = params[unbounded, axis]
    return centres


def _algorithm_2(
    params: np.ndarray,
    start: np.ndarray,
    falsifying: np.ndarray,
    moved: np.ndarray,
    lows: np.ndarray,
    highs: np.ndarray,
    correction: CorrectionParams,
    streams: FailureStreams,
    periods: np.ndarray | None = None,
) -> np.ndarray:
    """``(N, s_max, P)`` candidates start + Q_j, Q_jφ = -sgn(Δx_φ)·Γ(κ, |Δx_φ|).

    A parameter that violates R as commanded has no Δx (x_f = x): its steps go on into the
    interval, with θ = the distance from the start to the interval's middle. An angle's Δx
    and distances are rotations (``periods``: ``(P,)``, NaN for the other kinds), and its
    candidates are wrapped into its window.
    """
    n_failures, n_params = params.shape
    delta = np.asarray(falsifying, dtype=float) - params
    projected = start != params
    with np.errstate(invalid="ignore"):  # -inf + inf of an unbounded axis: not used
        middle = np.where(np.isfinite(lows) & np.isfinite(highs), (lows + highs) / 2, start)
    to_start, to_middle = start - params, middle - start
    angles = [] if periods is None else np.flatnonzero(~np.isnan(periods))
    for axis in angles:
        period = periods[axis]
        delta[:, axis] = wrap(delta[:, axis], period)
        to_start[:, axis] = wrap(to_start[:, axis], period)
        to_middle[:, axis] = wrap(wrap(middle[:, axis], period) - start[:, axis], period)
    direction = np.where(projected, np.sign(to_start), -np.sign(delta))
    scale = np.where(projected, np.abs(to_middle), np.abs(delta))
    shape = (correction.candidates, n_params)
    draws = np.zeros((n_failures, *shape))
    for i in range(n_failures):
        draws[i] = streams.generator(i).gamma(correction.kappa, 1.0, size=shape)
    steps = np.where(moved[:, None, :], direction[:, None, :] * draws * scale[:, None, :], 0)
    candidates = start[:, None, :] + steps
    for axis in angles:
        candidates[:, :, axis] = wrap(candidates[:, :, axis], periods[axis])
    return candidates
