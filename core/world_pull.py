"""A drawer-pull world: the handle world's drawers, a goal on the handle, a pull of some
distance and duration, and whether the drawer opens.

The ground truth the execution model never sees, built on the handle world (:mod:`.world`). An
episode is one attempt to pull a drawer open by its handle:

1. :func:`.world.sample_handles` draws the real handle boxes and the detector's reports;
2. a policy (:func:`random_policy`, or a learned model) turns the *detected* box into a goal for
   the gripper (where the fingers close on the handle), a pull distance and a duration;
3. :func:`execute_pulls` moves the arm to the goal, with positioning noise, closes the fingers
   and pulls, and decides from the *true* handle whether the drawer opens and, if not, why.

The drawer opens when the fingers hold the handle and the motion is slow enough:

- the goal must lie on the handle along x: between its front face (``min_x``) and its back face
  (``max_x``), widened by ``grip_depth_tolerance`` (else the fingers close in front of it, or
  push into the drawer);
- along y and z, the handle world's rules (:class:`~.world.WorldParams`: ``finger_margin`` inside
  the handle's ends, the finger pads' tolerance about its centre along z);
- the motion must last at least ``min_duration`` of its mode (1.5 s for a short and for a long
  pull, by default): faster, the drawer's resistance tears the handle out of the fingers.

Frame: robot base, metres; x forward, y left, z up. All functions are vectorised over N
episodes, pure, and draw randomness only from the :class:`numpy.random.Generator` they are given.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import world
from .experiences import Experiences
from .pull import PULL
from .settings import MAX_EPISODES
from .world import GraspOutcomes, Handles, pattern_tables

__all__ = [
    "ACTION",
    "CAUSES",
    "CAUSE_RELATIONS",
    "OBJECT_TYPE",
    "RELATION_ORDER",
    "GraspOutcomes",
    "Handles",
    "PullParams",
    "Session",
    "execute_pulls",
    "nominal_pull",
    "pull_modes",
    "random_policy",
    "session_experiences",
    "simulate_session",
]

#: The action and object type of the experiences :func:`session_experiences` makes.
ACTION = PULL.action
OBJECT_TYPE = "DrawerHandle"

#: Ground-truth failure causes, mapped to the relations a person labelling the failure would
#: name (the pull library's causes).
CAUSE_RELATIONS: dict[str, tuple[str, ...]] = PULL.cause_relations

#: The cause names, in the order they are reported.
CAUSES: tuple[str, ...] = tuple(CAUSE_RELATIONS)

#: Canonical order of relation names in :attr:`GraspOutcomes.failure_relations` (the pull
#: library's order).
RELATION_ORDER: tuple[str, ...] = PULL.names


def pull_modes(distance: np.ndarray) -> np.ndarray:
    """``(N,)`` object array: the pull library's mode of each distance (m), ``"short"`` under
    :data:`.pull.SHORT_DISTANCE`, ``"long"`` from there."""
    rule = PULL.mode_rule
    distance = np.asarray(distance, dtype=float)
    return np.where(distance < rule.threshold, rule.below, rule.above).astype(object)


@dataclass(frozen=True)
class PullParams:
    """Constants of the simulated pull world: the handle world's (detector, arm, handles) and
    the pull's own. Lengths in metres, durations in seconds."""

    handles: world.WorldParams = field(default_factory=world.WorldParams)
    """The handle world: handle sizes and poses, the detector, the arm's positioning noise, the
    finger margin along y, the finger pads' tolerance along z, the slip rate."""
    grip_depth_tolerance: float = 0.0
    """How far in front of the front face or past the back face the goal may lie."""
    min_duration: tuple[float, float] = (1.5, 1.5)
    """The shortest motion that keeps the handle in the fingers, for a short and a long pull."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.grip_depth_tolerance) and self.grip_depth_tolerance >= 0):
            raise ValueError("grip_depth_tolerance must be finite and >= 0")
        if len(self.min_duration) != 2 or not all(
            np.isfinite(d) and d >= 0 for d in self.min_duration
        ):
            raise ValueError("min_duration must be two finite durations >= 0")

    @classmethod
    def noiseless(cls) -> PullParams:
        """The same world with a perfect detector, a perfect arm and no slips."""
        return cls(handles=world.WorldParams.noiseless())


#: How :func:`random_policy` explores: the std of the goal about the detected centre along x
#: (m) and along y and z (fractions of the half size), and the ranges of the pull's distance
#: (m) and duration (s).
RANDOM_DEPTH_SPREAD: float = 0.012
RANDOM_SPREAD: tuple[float, float] = (0.3, 0.4)
RANDOM_DISTANCE_RANGE: tuple[float, float] = (0.05, 0.35)
RANDOM_DURATION_RANGE: tuple[float, float] = (1.0, 3.5)


def random_policy(
    detected_boxes: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Goals ``(N, 3)`` (m), distances ``(N,)`` (m) and durations ``(N,)`` (s) of an exploring
    operator: the goal about the detected centre (normal spreads :data:`RANDOM_DEPTH_SPREAD`
    along x, :data:`RANDOM_SPREAD` of the half size along y and z), distance and duration
    uniform in :data:`RANDOM_DISTANCE_RANGE` and :data:`RANDOM_DURATION_RANGE`."""
    boxes = world._as_boxes(detected_boxes)
    n = boxes.shape[0]
    centre = (boxes[:, :3] + boxes[:, 3:]) / 2
    half = (boxes[:, 3:] - boxes[:, :3]) / 2
    spread = np.column_stack(
        [
            np.full(n, RANDOM_DEPTH_SPREAD),
            RANDOM_SPREAD[0] * half[:, 1],
            RANDOM_SPREAD[1] * half[:, 2],
        ]
    )
    goal = centre + spread * rng.standard_normal((n, 3))
    distance = rng.uniform(*RANDOM_DISTANCE_RANGE, n)
    duration = rng.uniform(*RANDOM_DURATION_RANGE, n)
    return goal, distance, duration


def nominal_pull(boxes: np.ndarray) -> np.ndarray:
    """The ideal goal on each handle: its box centre, ``(N, 3)`` metres."""
    boxes = world._as_boxes(boxes)
    return (boxes[:, :3] + boxes[:, 3:]) / 2


def _cause_mask(
    true_boxes: np.ndarray,
    reached: np.ndarray,
    duration: np.ndarray,
    distance: np.ndarray,
    params: PullParams,
) -> np.ndarray:
    """(N, len(CAUSES)) bool, which causes of failure hold for the fingers at ``reached``."""
    min_x, min_y, min_z, max_x, max_y, max_z = true_boxes.T
    x, y, z = reached.T
    p = params.handles
    centre_z = (min_z + max_z) / 2
    pad = p.finger_pad_tolerance + p.finger_pad_fraction * (max_z - min_z) / 2
    shortest = np.where(pull_modes(distance) == PULL.mode_rule.below, *params.min_duration)
    columns = {
        "short_of_handle": x < min_x - params.grip_depth_tolerance,
        "into_drawer": x > max_x + params.grip_depth_tolerance,
        "too_left": y > max_y - p.finger_margin,
        "too_right": y < min_y + p.finger_margin,
        "too_high": z - centre_z > pad,
        "too_low": centre_z - z > pad,
        "too_fast": duration < shortest,
    }
    return np.column_stack([columns[cause] for cause in CAUSES])


_CAUSE_TABLE, _RELATION_TABLE = pattern_tables(CAUSES, CAUSE_RELATIONS, RELATION_ORDER)


def execute_pulls(
    true_boxes: np.ndarray,
    goal: np.ndarray,
    distance: np.ndarray,
    duration: np.ndarray,
    rng: np.random.Generator,
    params: PullParams = PullParams(),
) -> GraspOutcomes:
    """Close the fingers at ``goal`` (N, 3) on the real handles ``true_boxes`` (N, 6) and pull
    ``distance`` (N,) metres in ``duration`` (N,) seconds.

    The arm reaches ``goal + N(0, positioning_noise)``; the duration is kept exactly. Each
    cause of failure is judged independently (several may hold; see the module's docstring):
    ``short_of_handle`` / ``into_drawer`` (x before the front face / past the back face),
    ``too_left`` / ``too_right`` / ``too_high`` / ``too_low`` (the handle world's rules), and
    ``too_fast`` (a motion shorter than its mode's ``min_duration``). A pull with no cause
    still slips, unexplained, with the handle world's ``slip_rate``.
    """
    true_boxes = world._as_boxes(true_boxes)
    n = true_boxes.shape[0]
    goal = world._as_positions(goal, n)
    distance = np.asarray(distance, dtype=float)
    duration = np.asarray(duration, dtype=float)
    if distance.shape != (n,) or duration.shape != (n,):
        raise ValueError(f"distance and duration must have shape ({n},)")
    p = params.handles
    reached = goal + np.asarray(p.positioning_noise) * rng.standard_normal((n, 3))
    slipped = rng.random(n) < p.slip_rate
    mask = _cause_mask(true_boxes, reached, duration, distance, params)
    codes = mask.astype(np.int64) @ (1 << np.arange(len(CAUSES)))
    return GraspOutcomes(
        success=(codes == 0) & ~slipped,
        causes=tuple(_CAUSE_TABLE[codes]),
        failure_relations=tuple(_RELATION_TABLE[codes]),
    )


@dataclass(frozen=True)
class Session:
    """A simulated session of pulls: the handles, the pulls commanded and what became of them.

    ``commanded`` is ``(N, 3)`` goals (m), ``distance`` and ``duration`` ``(N,)`` (m, s);
    ``proposed`` ``(N,)`` bool, the policy had a pull for the handle (always, for the random
    policy); rows where it had none are NaN and their outcomes are failures.
    """

    handles: Handles
    commanded: np.ndarray
    distance: np.ndarray
    duration: np.ndarray
    proposed: np.ndarray
    outcomes: GraspOutcomes


def simulate_session(
    episodes: int,
    seed: int,
    handles_seed: int | None = None,
    policy=None,
    params: PullParams = PullParams(),
) -> Session:
    """A session of ``episodes`` pulls, as :func:`.world.simulate_session` makes one of grasps.

    The handles come from ``handles_seed`` (default ``seed``: the same handles as the handle
    world's session of that seed), the policy's and the arm's draws from a stream of ``seed``
    of their own. ``policy`` is None for :func:`random_policy`, or ``policy(detected_boxes,
    rng) -> (goal (N, 3), distance (N,), duration (N,), proposed (N,))``.
    """
    if not 1 <= episodes <= MAX_EPISODES:
        raise ValueError(f"episodes must be in [1, {MAX_EPISODES}]")
    handle_rng = np.random.default_rng(seed if handles_seed is None else handles_seed)
    rng = np.random.default_rng([seed, 1])
    handles = world.sample_handles(episodes, handle_rng, params.handles)
    if policy is None:
        goal, distance, duration = random_policy(handles.detected_boxes, rng)
        proposed = np.ones(episodes, dtype=bool)
    else:
        goal, distance, duration, proposed = policy(handles.detected_boxes, rng)
        proposed = np.asarray(proposed, dtype=bool)
    outcomes = execute_pulls(
        handles.true_boxes,
        np.nan_to_num(goal),
        np.nan_to_num(distance),
        np.nan_to_num(duration),
        rng,
        params,
    )
    outcomes = GraspOutcomes(
        success=outcomes.success & proposed,
        causes=outcomes.causes,
        failure_relations=outcomes.failure_relations,
    )
    return Session(handles, goal, distance, duration, proposed, outcomes)


def session_experiences(
    session: Session, start_ns: int, period_ns: int, prefix: str = "sim"
) -> Experiences:
    """The session as experiences, one attempt every ``period_ns`` from ``start_ns``, episode
    ids ``<prefix>-<index:05d>``, every row labelled (the failures with their
    ``failure_relations``), the rows the policy proposed nothing for left out.

    ``boxes`` are the detected handle boxes, ``gripper`` the goals, ``mode`` the distance's
    mode (the library's rule, :meth:`.relations.RelationLibrary.modes_of`); ``extra`` holds
    ``distance`` (m) and ``duration`` (s).
    """
    n = len(session.outcomes.success)
    success = np.asarray(session.outcomes.success, dtype=bool)
    distance = np.asarray(session.distance, dtype=float)
    experiences = Experiences(
        episode_id=np.array([f"{prefix}-{i:05d}" for i in range(n)], dtype=object),
        stamp=(start_ns + period_ns * np.arange(n, dtype=np.int64)).astype("datetime64[ns]"),
        action=np.full(n, ACTION, dtype=object),
        object_type=np.full(n, OBJECT_TYPE, dtype=object),
        gripper=np.asarray(session.commanded, dtype=float),
        boxes=np.asarray(session.handles.detected_boxes, dtype=float),
        success=success,
        labelled=np.ones(n, dtype=bool),
        mode=np.full(n, "", dtype=object),
        failure_relations=tuple(
            None if s else tuple(r)
            for s, r in zip(success, session.outcomes.failure_relations, strict=True)
        ),
        synthetic=np.zeros(n, dtype=bool),
        source_episode_id=np.full(n, None, dtype=object),
        source=np.full(n, "", dtype=object),
        extra={"distance": distance, "duration": np.asarray(session.duration, dtype=float)},
    )
    experiences = replace(experiences, mode=PULL.modes_of(experiences))
    return experiences.take(np.asarray(session.proposed, dtype=bool))
