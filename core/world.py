"""A handle-grasp world: true handles, a noisy detector, a noisy arm and the physics of a grasp.

This is the ground truth that the execution model never sees. An episode is one Toyota HSR
attempt to grasp a drawer handle:

1. :func:`sample_handles` draws the real handle boxes and what the detector reports about them;
2. a policy (:func:`random_policy`, or a learned model) turns the *detected* box into a commanded
   gripper (palm) position;
3. :func:`execute_grasps` moves the arm there, with positioning noise, and decides from the
   *true* box whether the grasp holds and, if not, why (Table I of Mitrevski et al., ICRA 2021).

Frame: robot base, metres; x forward (towards the drawer), y left, z up. A box is an array of six
floats ``(min_x, min_y, min_z, max_x, max_y, max_z)``. The drawer front is right behind the handle,
so anything past the handle's front face (``min_x``) hits the handle or the drawer.

All functions are vectorised over N episodes, pure (no I/O, no printing), and draw randomness
only from the :class:`numpy.random.Generator` they are given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import handle_grasp
from .settings import MAX_EPISODES  # the most attempts one session may hold

__all__ = [
    "CAUSES",
    "Session",
    "simulate_session",
    "CAUSE_RELATIONS",
    "RANDOM_APPROACH_RANGE",
    "RELATION_ORDER",
    "GraspOutcomes",
    "Handles",
    "WorldParams",
    "execute_grasps",
    "nominal_grasp",
    "other_handles_in_view",
    "random_policy",
    "sample_handles",
]

#: Ground-truth failure causes (Table I of the paper), in the paper's order, mapped to the
#: relations a person labelling the failure would name (the paper's Table I).
CAUSE_RELATIONS = handle_grasp.CAUSE_RELATIONS

#: The cause names, in the order they are reported.
CAUSES: tuple[str, ...] = tuple(CAUSE_RELATIONS)

#: Canonical order of relation names in :attr:`GraspOutcomes.failure_relations`.
RELATION_ORDER: tuple[str, ...] = handle_grasp.HANDLE_GRASP.names

#: How far in front of the detected front face :func:`random_policy` may put the palm, metres.
RANDOM_APPROACH_RANGE: float = 0.11

_FINGER_REACH = 0.05


@dataclass(frozen=True)
class WorldParams:
    """Constants of the simulated world. Lengths in metres, rates as fractions in [0, 1].

    The defaults are the "realistic" world, tuned so that the paper's experiment-1 protocol
    (:func:`random_policy`) fails in about 85% of attempts, mostly because the palm stops too far
    from the handle, as in Table I of the paper.
    """

    detection_centre_noise: float | tuple[float, float, float] = (0.008, 0.004, 0.003)
    """Std of the detector's error on the box centre, per axis (x, y, z): an RGB-D detector errs
    most in depth; about 1 cm in all."""
    detection_size_noise: float = 0.05
    """Relative std of the detector's error on the box size, per axis (log-normal, so > 0)."""
    detection_outlier_rate: float = 0.03
    """Fraction of detections whose centre error has std ``detection_outlier_noise`` instead."""
    detection_outlier_noise: float = 0.04
    """Std of the centre error of an outlier detection, per axis."""
    positioning_noise: float | tuple[float, float, float] = (0.003, 0.003, 0.002)
    """Std of the arm's positioning error, per axis (x, y, z); about 0.5 cm in all."""
    finger_reach: float = _FINGER_REACH
    """The palm may stop at most this far in front of the handle's front face (else too far)."""
    palm_clearance: float = 0.002
    """The palm must stop at least this far in front of the front face (else collision)."""
    finger_margin: float = 0.025
    """The palm must stay this far inside the handle's ends along y (else too left / right)."""
    finger_pad_tolerance: float = 0.0
    """The palm may be at most this far from the handle's centre along z (else too high / low),
    plus ``finger_pad_fraction`` of the handle's half height."""
    finger_pad_fraction: float = 0.6
    """Part of the handle's half height the finger pads tolerate on top of the tolerance."""
    slip_rate: float = 0.02
    """Fraction of otherwise good grasps that fail anyway, with no explainable cause."""
    handle_depth_range: tuple[float, float] = (0.02, 0.04)
    """Uniform range of the handle's size along x."""
    handle_width_range: tuple[float, float] = (0.08, 0.20)
    """Uniform range of the handle's size along y."""
    handle_height_range: tuple[float, float] = (0.015, 0.03)
    """Uniform range of the handle's size along z."""
    handle_centre_x_range: tuple[float, float] = (0.5, 0.8)
    """Uniform range of the handle centre's x."""
    handle_centre_y_range: tuple[float, float] = (-0.2, 0.2)
    """Uniform range of the handle centre's y."""
    handle_centre_z_range: tuple[float, float] = (0.3, 0.9)
    """Uniform range of the handle centre's z."""

    def __post_init__(self) -> None:
        for name in (
            "detection_centre_noise",
            "detection_size_noise",
            "detection_outlier_noise",
            "positioning_noise",
            "finger_reach",
            "palm_clearance",
            "finger_margin",
            "finger_pad_tolerance",
            "finger_pad_fraction",
        ):
            value = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        for name in ("detection_outlier_rate", "slip_rate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        if self.palm_clearance >= self.finger_reach:
            raise ValueError("palm_clearance must be smaller than finger_reach")
        for name in (
            "handle_depth_range",
            "handle_width_range",
            "handle_height_range",
            "handle_centre_x_range",
            "handle_centre_y_range",
            "handle_centre_z_range",
        ):
            low, high = getattr(self, name)
            if not low <= high:
                raise ValueError(f"{name} must be (low, high) with low <= high, got {(low, high)}")
        for name in ("handle_depth_range", "handle_width_range", "handle_height_range"):
            if getattr(self, name)[0] <= 0:
                raise ValueError(f"{name} must hold positive sizes")

    @classmethod
    def noiseless(cls) -> WorldParams:
        """The same world with a perfect detector, a perfect arm and no slips."""
        return cls(
            detection_centre_noise=0.0,
            detection_size_noise=0.0,
            detection_outlier_rate=0.0,
            detection_outlier_noise=0.0,
            positioning_noise=0.0,
            slip_rate=0.0,
        )


@dataclass(frozen=True)
class Handles:
    """Handles of N episodes, as they are and as the detector sees them.

    Both arrays have shape (N, 6), rows ``(min_x, min_y, min_z, max_x, max_y, max_z)`` in metres,
    robot base frame, with min <= max on every axis.
    """

    true_boxes: np.ndarray
    """(N, 6) the real handles."""
    detected_boxes: np.ndarray
    """(N, 6) what the detector reports (noisy)."""


@dataclass(frozen=True)
class GraspOutcomes:
    """Outcomes of N grasp attempts.

    A failed attempt with empty ``causes`` is an unexplained slip.
    """

    success: np.ndarray
    """(N,) bool, whether the grasp held."""
    causes: tuple[tuple[str, ...], ...]
    """Per episode, the names of the causes of failure (in :data:`CAUSES` order); () if none."""
    failure_relations: tuple[tuple[str, ...], ...]
    """Per episode, the union of the causes' relations (in :data:`RELATION_ORDER`); () if none."""


def _as_boxes(boxes: np.ndarray) -> np.ndarray:
    boxes = np.asarray(boxes, dtype=np.float64)
    if boxes.ndim != 2 or boxes.shape[1] != 6:
        raise ValueError(f"boxes must have shape (N, 6), got {boxes.shape}")
    return boxes


def _as_positions(positions: np.ndarray, n: int) -> np.ndarray:
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != (n, 3):
        raise ValueError(f"positions must have shape ({n}, 3), got {positions.shape}")
    return positions


def sample_handles(n: int, rng: np.random.Generator, world: WorldParams = WorldParams()) -> Handles:
    """Draw ``n`` real handles and the detector's noisy reports of them.

    True handles have sizes and centres uniform in the ``handle_*_range`` of ``world``. The
    detector adds Gaussian noise to the centre (std ``detection_centre_noise`` per axis, or
    ``detection_outlier_noise`` for a fraction ``detection_outlier_rate`` of detections) and
    multiplies each size by a log-normal factor ``exp(N(0, detection_size_noise))``, so detected
    boxes always have min <= max.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    p = world
    size_low = np.array(
        [p.handle_depth_range[0], p.handle_width_range[0], p.handle_height_range[0]]
    )
    size_high = np.array(
        [p.handle_depth_range[1], p.handle_width_range[1], p.handle_height_range[1]]
    )
    centre_low = np.array(
        [p.handle_centre_x_range[0], p.handle_centre_y_range[0], p.handle_centre_z_range[0]]
    )
    centre_high = np.array(
        [p.handle_centre_x_range[1], p.handle_centre_y_range[1], p.handle_centre_z_range[1]]
    )
    size = rng.uniform(size_low, size_high, size=(n, 3))
    centre = rng.uniform(centre_low, centre_high, size=(n, 3))

    outlier = rng.random(n) < p.detection_outlier_rate
    centre_std = np.where(
        outlier[:, None], p.detection_outlier_noise, np.asarray(p.detection_centre_noise)
    )
    detected_centre = centre + centre_std * rng.standard_normal((n, 3))
    detected_size = size * np.exp(p.detection_size_noise * rng.standard_normal((n, 3)))

    true_boxes = np.hstack([centre - size / 2, centre + size / 2])
    detected_boxes = np.hstack(
        [detected_centre - detected_size / 2, detected_centre + detected_size / 2]
    )
    return Handles(true_boxes=true_boxes, detected_boxes=detected_boxes)


def random_policy(
    detected_boxes: np.ndarray,
    rng: np.random.Generator,
    *,
    approach_range: float = RANDOM_APPROACH_RANGE,
) -> np.ndarray:
    """Commanded gripper positions of the paper's experiment 1, shape (N, 3), metres.

    y and z are uniform within the detected box; x is uniform between the detected front face
    (``min_x``) and ``approach_range`` in front of it.
    """
    boxes = _as_boxes(detected_boxes)
    n = boxes.shape[0]
    x = boxes[:, 0] - approach_range * rng.random(n)
    y = rng.uniform(boxes[:, 1], boxes[:, 4])
    z = rng.uniform(boxes[:, 2], boxes[:, 5])
    return np.column_stack([x, y, z])


def nominal_grasp(boxes: np.ndarray, *, standoff: float = _FINGER_REACH / 2) -> np.ndarray:
    """The ideal grasp of each box, shape (N, 3), metres.

    The palm stops ``standoff`` in front of the front face (half the default finger reach),
    centred on the box along y and z.
    """
    boxes = _as_boxes(boxes)
    centre = (boxes[:, :3] + boxes[:, 3:]) / 2
    return np.column_stack([boxes[:, 0] - standoff, centre[:, 1], centre[:, 2]])


def _cause_mask(true_boxes: np.ndarray, reached: np.ndarray, world: WorldParams) -> np.ndarray:
    """(N, len(CAUSES)) bool, which causes of failure hold for palms at ``reached``."""
    min_x, min_y, min_z, max_x, max_y, max_z = true_boxes.T
    x, y, z = reached.T
    centre_z = (min_z + max_z) / 2
    pad = world.finger_pad_tolerance + world.finger_pad_fraction * (max_z - min_z) / 2
    columns = {
        "too_far": x < min_x - world.finger_reach,
        "collision": x > min_x - world.palm_clearance,
        "too_left": y > max_y - world.finger_margin,
        "too_right": y < min_y + world.finger_margin,
        "too_high": z - centre_z > pad,
        "too_low": centre_z - z > pad,
    }
    return np.column_stack([columns[cause] for cause in CAUSES])


def pattern_tables(
    causes: tuple[str, ...],
    cause_relations: dict[str, tuple[str, ...]],
    relation_order: tuple[str, ...],
) -> tuple[np.ndarray, np.ndarray]:
    """Object arrays mapping a bit code of causes (bit i: ``causes[i]``) to its cause names
    and its relation names (in ``relation_order``): the labels of a simulated world."""
    n_codes = 1 << len(causes)
    cause_table = np.empty(n_codes, dtype=object)
    relation_table = np.empty(n_codes, dtype=object)
    for code in range(n_codes):
        named = tuple(c for i, c in enumerate(causes) if code >> i & 1)
        relations = {r for c in named for r in cause_relations[c]}
        cause_table[code] = named
        relation_table[code] = tuple(r for r in relation_order if r in relations)
    return cause_table, relation_table


_CAUSE_TABLE, _RELATION_TABLE = pattern_tables(CAUSES, CAUSE_RELATIONS, RELATION_ORDER)


def execute_grasps(
    true_boxes: np.ndarray,
    commanded: np.ndarray,
    rng: np.random.Generator,
    world: WorldParams = WorldParams(),
) -> GraspOutcomes:
    """Move the palm to ``commanded`` (N, 3) and grasp the real handles ``true_boxes`` (N, 6).

    The arm reaches ``commanded + N(0, positioning_noise)`` per axis. Each cause of failure is
    judged independently on the reached position against the true box (several may hold):

    - ``too_far``: palm more than ``finger_reach`` in front of the front face (``min_x``);
    - ``collision``: palm less than ``palm_clearance`` in front of the front face, or past it;
    - ``too_left`` / ``too_right``: palm within ``finger_margin`` of, or beyond, the handle's
      left (+y) / right (-y) end;
    - ``too_high`` / ``too_low``: palm more than ``finger_pad_tolerance`` above / below the
      handle's centre along z.

    A grasp with no cause still slips, unexplained, with probability ``slip_rate``.
    """
    true_boxes = _as_boxes(true_boxes)
    n = true_boxes.shape[0]
    commanded = _as_positions(commanded, n)
    reached = commanded + np.asarray(world.positioning_noise) * rng.standard_normal((n, 3))
    slipped = rng.random(n) < world.slip_rate

    mask = _cause_mask(true_boxes, reached, world)
    codes = mask.astype(np.int64) @ (1 << np.arange(len(CAUSES)))
    success = (codes == 0) & ~slipped
    return GraspOutcomes(
        success=success,
        causes=tuple(_CAUSE_TABLE[codes]),
        failure_relations=tuple(_RELATION_TABLE[codes]),
    )


def other_handles_in_view(
    detected_boxes: np.ndarray, rng: np.random.Generator, rate: float = 0.15
) -> list[np.ndarray]:
    """Detections of other handles in view (the drawer above or below), per episode.

    With probability ``rate`` an episode also sees a second handle, on the drawer above: 15–30 cm
    higher and 2–8 cm farther away, so the target stays the handle nearest the robot. Returns,
    per episode, a ``(k, 6)`` array of boxes (k = 0 or 1).
    """
    boxes = _as_boxes(detected_boxes)
    n = boxes.shape[0]
    seen = rng.random(n) < rate
    lift = rng.uniform(0.15, 0.30, n)
    farther = rng.uniform(0.02, 0.08, n)
    shift = np.column_stack([farther, np.zeros(n), lift])
    other = boxes + np.hstack([shift, shift])
    return [other[i : i + 1] if seen[i] else np.zeros((0, 6)) for i in range(n)]


@dataclass(frozen=True)
class Session:
    """A simulated session: the handles, the grasps commanded and what became of them.

    ``proposed`` is (N,) bool: the policy had a grasp for the handle (always, for the random
    policy); ``commanded`` rows where it had none are NaN and their outcomes are failures.
    ``others`` are the other handles in view, per episode (see :func:`other_handles_in_view`).
    """

    handles: Handles
    commanded: np.ndarray
    proposed: np.ndarray
    outcomes: GraspOutcomes
    others: list[np.ndarray]


def simulate_session(
    episodes: int,
    seed: int,
    handles_seed: int | None = None,
    policy=None,
    world: WorldParams = WorldParams(),
) -> Session:
    """A session of ``episodes`` attempts, the way ``execmodel simulate`` runs it.

    The handles (and other handles in view) come from ``handles_seed`` (default ``seed``), the
    policy's and the arm's draws from a stream of ``seed`` of their own, so the same handles can
    be grasped by another policy. ``policy`` is None for the paper's random policy, or
    ``policy(detected_boxes, rng) -> (commanded (N, 3), proposed (N,))``.
    """
    if not 1 <= episodes <= MAX_EPISODES:
        raise ValueError(f"episodes must be in [1, {MAX_EPISODES}]")
    handle_rng = np.random.default_rng(seed if handles_seed is None else handles_seed)
    rng = np.random.default_rng([seed, 1])  # policy and execution: independent of the handles
    handles = sample_handles(episodes, handle_rng, world)
    if policy is None:
        commanded = random_policy(handles.detected_boxes, rng)
        proposed = np.ones(episodes, dtype=bool)
    else:
        commanded, proposed = policy(handles.detected_boxes, rng)
    outcomes = execute_grasps(handles.true_boxes, np.nan_to_num(commanded), rng, world)
    others = other_handles_in_view(handles.detected_boxes, handle_rng)
    return Session(handles, commanded, proposed, outcomes, others)
