"""An object-grasp world: true boxes, a noisy detector, a noisy arm and a two-finger grasp.

The ground truth the execution model never sees, built like the handle world
(:mod:`.world`). An episode is one attempt to grasp a box-shaped object standing on a table
from the front, the fingers closing across it:

1. :func:`sample_objects` draws the real objects (size, position and yaw) and what the detector
   reports about them: the box the object fills in the robot frame and its yaw;
2. a policy (:func:`random_policy`, or a learned model) turns the *detected* box and yaw into a
   commanded palm position and gripper yaw;
3. :func:`execute_grasps` moves the arm there, with positioning noise, and decides from the
   *true* object whether the grasp holds and, if not, why.

Frame: robot base, metres and radians; x forward, y left, z up, yaw about z. A box is
``(min_x, min_y, min_z, max_x, max_y, max_z)``: the axis-aligned extent of the object in the
robot frame, as a detector reports it. An object's yaw is the direction of its grasp axis, the
one the fingers must close along; the gripper is symmetric, so a yaw and the same yaw plus half a
turn are one grasp (period π).

The palm must stop in front of the box's front face within the fingers' reach, near its centre
along y and z (the handle world's rules, :class:`~.world.WorldParams`, with the margins along y
and z as fractions of the object's half size), and the gripper's yaw must be within
``yaw_tolerance`` of the object's grasp axis, modulo half a turn.

All functions are vectorised over N episodes, pure, and draw randomness only from the
:class:`numpy.random.Generator` they are given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .experiences import Experiences
from .object_grasp import GRASP_OBJECT
from .relations import wrap
from .settings import MAX_EPISODES
from .world import GraspOutcomes, pattern_tables

__all__ = [
    "ACTION",
    "CAUSES",
    "CAUSE_RELATIONS",
    "OBJECT_TYPE",
    "RELATION_ORDER",
    "GraspOutcomes",
    "Objects",
    "Session",
    "WorldParams",
    "execute_grasps",
    "nominal_grasp",
    "random_policy",
    "sample_objects",
    "session_experiences",
    "simulate_session",
    "wrap_angle",
]

#: The action and object type of the experiences :func:`session_experiences` makes.
ACTION = GRASP_OBJECT.action
OBJECT_TYPE = "Box"

#: Ground-truth failure causes, mapped to the relations a person labelling the failure would
#: name (the object grasp library's causes): the handle grasp's, and ``turned`` when the
#: gripper was off the object's grasp axis.
CAUSE_RELATIONS: dict[str, tuple[str, ...]] = GRASP_OBJECT.cause_relations

#: The cause names, in the order they are reported.
CAUSES: tuple[str, ...] = tuple(CAUSE_RELATIONS)

#: Canonical order of relation names in :attr:`GraspOutcomes.failure_relations` (the object
#: grasp library's order).
RELATION_ORDER: tuple[str, ...] = GRASP_OBJECT.names


def wrap_angle(angle: np.ndarray, period: float = 2 * math.pi) -> np.ndarray:
    """``angle`` (radians) wrapped into ``[-period/2, period/2)`` (:func:`.relations.wrap`)."""
    return wrap(angle, period)


@dataclass(frozen=True)
class WorldParams:
    """Constants of the simulated object world. Lengths in metres, angles in radians, rates as
    fractions in [0, 1].

    The defaults make :func:`random_policy` succeed in about 40% of attempts, two failures in
    five turned off the object's grasp axis.
    """

    detection_centre_noise: float = 0.005
    """Std of the detector's error on the box centre, per axis."""
    detection_size_noise: float = 0.005
    """Std of the detector's error on the box size, per axis (sizes stay >= 1 mm)."""
    detection_yaw_noise: float = math.radians(2.0)
    """Std of the detector's error on the object's yaw."""
    positioning_noise: tuple[float, float, float] = (0.003, 0.003, 0.002)
    """Std of the arm's positioning error, per axis (x, y, z)."""
    yaw_noise: float = math.radians(1.0)
    """Std of the arm's error on the gripper's yaw."""
    finger_reach: float = 0.05
    """The palm may stop at most this far in front of the box's front face (else too far)."""
    palm_clearance: float = 0.002
    """The palm must stop at least this far in front of the front face (else collision)."""
    centre_fraction_y: float = 0.6
    """The palm must stay within this fraction of the box's half size of its centre along y
    (else too left / right)."""
    centre_fraction_z: float = 0.6
    """The same along z (else too high / low)."""
    yaw_tolerance: float = 0.435
    """The most the gripper's yaw may differ from the object's grasp axis (modulo π), about
    25° (the object grasp's ``yaw_tolerance``, as the handle world's reach is its ``eps``)."""
    slip_rate: float = 0.02
    """Fraction of otherwise good grasps that fail anyway, with no explainable cause."""
    length_range: tuple[float, float] = (0.06, 0.14)
    """Uniform range of the object's size along its grasp axis."""
    width_range: tuple[float, float] = (0.04, 0.08)
    """Uniform range of the object's size across its grasp axis."""
    height_range: tuple[float, float] = (0.06, 0.20)
    """Uniform range of the object's height."""
    centre_x_range: tuple[float, float] = (0.5, 0.8)
    """Uniform range of the object centre's x."""
    centre_y_range: tuple[float, float] = (-0.2, 0.2)
    """Uniform range of the object centre's y."""
    table_z_range: tuple[float, float] = (0.4, 0.8)
    """Uniform range of the height of the table the object stands on."""

    def __post_init__(self) -> None:
        for name in (
            "detection_centre_noise",
            "detection_size_noise",
            "detection_yaw_noise",
            "positioning_noise",
            "yaw_noise",
            "finger_reach",
            "palm_clearance",
            "centre_fraction_y",
            "centre_fraction_z",
            "yaw_tolerance",
        ):
            value = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not 0.0 <= self.slip_rate <= 1.0:
            raise ValueError(f"slip_rate must be in [0, 1], got {self.slip_rate!r}")
        if self.palm_clearance >= self.finger_reach:
            raise ValueError("palm_clearance must be smaller than finger_reach")
        if not self.yaw_tolerance < math.pi / 2:
            raise ValueError("yaw_tolerance must be below a quarter turn")
        for name in (
            "length_range",
            "width_range",
            "height_range",
            "centre_x_range",
            "centre_y_range",
            "table_z_range",
        ):
            low, high = getattr(self, name)
            if not low <= high:
                raise ValueError(f"{name} must be (low, high) with low <= high, got {(low, high)}")
        for name in ("length_range", "width_range", "height_range"):
            if getattr(self, name)[0] <= 0:
                raise ValueError(f"{name} must hold positive sizes")

    @classmethod
    def noiseless(cls) -> WorldParams:
        """The same world with a perfect detector, a perfect arm and no slips."""
        return cls(
            detection_centre_noise=0.0,
            detection_size_noise=0.0,
            detection_yaw_noise=0.0,
            positioning_noise=(0.0, 0.0, 0.0),
            yaw_noise=0.0,
            slip_rate=0.0,
        )


@dataclass(frozen=True)
class Objects:
    """Objects of N episodes, as they are and as the detector sees them.

    Boxes are ``(N, 6)`` rows ``(min_x, min_y, min_z, max_x, max_y, max_z)``, metres, robot
    base frame; yaws ``(N,)`` radians in ``[-π, π)``, the direction of the grasp axis.
    """

    true_boxes: np.ndarray
    """(N, 6) the real objects' extents."""
    true_yaw: np.ndarray
    """(N,) the real objects' yaw."""
    detected_boxes: np.ndarray
    """(N, 6) what the detector reports (noisy)."""
    detected_yaw: np.ndarray
    """(N,) the yaw the detector reports (noisy)."""


def _as_boxes(boxes: np.ndarray) -> np.ndarray:
    boxes = np.asarray(boxes, dtype=np.float64)
    if boxes.ndim != 2 or boxes.shape[1] != 6:
        raise ValueError(f"boxes must have shape (N, 6), got {boxes.shape}")
    return boxes


def _as_shape(values: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {values.shape}")
    return values


def sample_objects(n: int, rng: np.random.Generator, world: WorldParams = WorldParams()) -> Objects:
    """Draw ``n`` real objects and the detector's noisy reports of them.

    An object is a cuboid of length (along its grasp axis), width and height uniform in the
    ``*_range`` of ``world``, its yaw uniform in ``[-π, π)``, its centre uniform in x and y and
    standing on a table of uniform height. Its box is its axis-aligned extent in the robot
    frame. The detector adds Gaussian noise to the box's centre and size (sizes stay >= 1 mm)
    and to the yaw.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    p = world
    length = rng.uniform(*p.length_range, n)
    width = rng.uniform(*p.width_range, n)
    height = rng.uniform(*p.height_range, n)
    yaw = rng.uniform(-math.pi, math.pi, n)
    cx = rng.uniform(*p.centre_x_range, n)
    cy = rng.uniform(*p.centre_y_range, n)
    cz = rng.uniform(*p.table_z_range, n) + height / 2
    cos, sin = np.abs(np.cos(yaw)), np.abs(np.sin(yaw))
    size = np.column_stack([cos * length + sin * width, sin * length + cos * width, height])
    centre = np.column_stack([cx, cy, cz])

    detected_centre = centre + p.detection_centre_noise * rng.standard_normal((n, 3))
    detected_size = np.maximum(size + p.detection_size_noise * rng.standard_normal((n, 3)), 1e-3)
    detected_yaw = wrap_angle(yaw + p.detection_yaw_noise * rng.standard_normal(n))
    return Objects(
        true_boxes=np.hstack([centre - size / 2, centre + size / 2]),
        true_yaw=yaw,
        detected_boxes=np.hstack(
            [detected_centre - detected_size / 2, detected_centre + detected_size / 2]
        ),
        detected_yaw=detected_yaw,
    )


#: How :func:`random_policy` explores: how far in front of the detected front face the palm
#: may stop (m), the spread along y and z as a fraction of the half size, the std of the yaw
#: around the detected grasp axis (rad) and the share of attempts turned by a quarter turn.
RANDOM_APPROACH_RANGE: float = 0.06
RANDOM_SPREAD: float = 0.4
RANDOM_YAW_SPREAD: float = 0.2
RANDOM_QUARTER_TURNS: float = 0.2


def random_policy(
    detected_boxes: np.ndarray, detected_yaw: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Commanded palm positions ``(N, 3)`` (m) and gripper yaws ``(N,)`` (rad, in [-π, π)) of
    an exploring operator.

    x is uniform between the detected front face and :data:`RANDOM_APPROACH_RANGE` in front of
    it; y and z are the detected centre plus a normal spread of :data:`RANDOM_SPREAD` of the
    half size. The yaw is the detected yaw plus N(0, :data:`RANDOM_YAW_SPREAD`), turned by a
    quarter turn in a share :data:`RANDOM_QUARTER_TURNS` of attempts and by half a turn (the
    same grasp) in half of them.
    """
    boxes = _as_boxes(detected_boxes)
    n = boxes.shape[0]
    detected_yaw = _as_shape(detected_yaw, (n,), "detected_yaw")
    centre = (boxes[:, :3] + boxes[:, 3:]) / 2
    half = (boxes[:, 3:] - boxes[:, :3]) / 2
    x = boxes[:, 0] - RANDOM_APPROACH_RANGE * rng.random(n)
    yz = centre[:, 1:] + RANDOM_SPREAD * half[:, 1:] * rng.standard_normal((n, 2))
    turns = (rng.random(n) < RANDOM_QUARTER_TURNS) * (math.pi / 2) + rng.integers(0, 2, n) * math.pi
    yaw = wrap_angle(detected_yaw + turns + RANDOM_YAW_SPREAD * rng.standard_normal(n))
    return np.column_stack([x, yz]), yaw


def nominal_grasp(
    boxes: np.ndarray, yaw: np.ndarray, *, standoff: float = 0.025
) -> tuple[np.ndarray, np.ndarray]:
    """The ideal grasp of each object: the palm ``standoff`` in front of the front face,
    centred along y and z, ``(N, 3)`` metres, and the object's yaw ``(N,)``."""
    boxes = _as_boxes(boxes)
    centre = (boxes[:, :3] + boxes[:, 3:]) / 2
    palm = np.column_stack([boxes[:, 0] - standoff, centre[:, 1], centre[:, 2]])
    return palm, wrap_angle(_as_shape(yaw, (boxes.shape[0],), "yaw"))


def _cause_mask(
    true_boxes: np.ndarray,
    true_yaw: np.ndarray,
    reached: np.ndarray,
    reached_yaw: np.ndarray,
    world: WorldParams,
) -> np.ndarray:
    """(N, len(CAUSES)) bool, which causes of failure hold for the palm at ``reached``."""
    min_x, min_y, min_z, max_x, max_y, max_z = true_boxes.T
    x, y, z = reached.T
    centre_y, centre_z = (min_y + max_y) / 2, (min_z + max_z) / 2
    margin_y = world.centre_fraction_y * (max_y - min_y) / 2
    margin_z = world.centre_fraction_z * (max_z - min_z) / 2
    off_axis = np.abs(wrap_angle(reached_yaw - true_yaw, math.pi))
    columns = {
        "too_far": x < min_x - world.finger_reach,
        "collision": x > min_x - world.palm_clearance,
        "too_left": y - centre_y > margin_y,
        "too_right": centre_y - y > margin_y,
        "too_high": z - centre_z > margin_z,
        "too_low": centre_z - z > margin_z,
        "turned": off_axis > world.yaw_tolerance,
    }
    return np.column_stack([columns[cause] for cause in CAUSES])


_CAUSE_TABLE, _RELATION_TABLE = pattern_tables(CAUSES, CAUSE_RELATIONS, RELATION_ORDER)


def execute_grasps(
    objects: Objects,
    commanded: np.ndarray,
    commanded_yaw: np.ndarray,
    rng: np.random.Generator,
    world: WorldParams = WorldParams(),
) -> GraspOutcomes:
    """Move the palm to ``commanded`` (N, 3) turned to ``commanded_yaw`` (N,) and grasp the
    real objects.

    The arm reaches ``commanded + N(0, positioning_noise)`` and ``commanded_yaw +
    N(0, yaw_noise)``. Each cause of failure is judged independently against the true object
    (several may hold):

    - ``too_far`` / ``collision``: palm more than ``finger_reach`` / less than
      ``palm_clearance`` in front of the box's front face (``min_x``), as for a handle;
    - ``too_left`` / ``too_right`` / ``too_high`` / ``too_low``: palm farther than
      ``centre_fraction_*`` of the half size from the box's centre along y / z;
    - ``turned``: ``|wrap_π(yaw - object yaw)| > yaw_tolerance`` (half a turn is the same grasp).

    A grasp with no cause still slips, unexplained, with probability ``slip_rate``.
    """
    true_boxes = _as_boxes(objects.true_boxes)
    n = true_boxes.shape[0]
    commanded = _as_shape(commanded, (n, 3), "commanded")
    commanded_yaw = _as_shape(commanded_yaw, (n,), "commanded_yaw")
    reached = commanded + np.asarray(world.positioning_noise) * rng.standard_normal((n, 3))
    reached_yaw = commanded_yaw + world.yaw_noise * rng.standard_normal(n)
    slipped = rng.random(n) < world.slip_rate
    mask = _cause_mask(true_boxes, objects.true_yaw, reached, reached_yaw, world)
    codes = mask.astype(np.int64) @ (1 << np.arange(len(CAUSES)))
    return GraspOutcomes(
        success=(codes == 0) & ~slipped,
        causes=tuple(_CAUSE_TABLE[codes]),
        failure_relations=tuple(_RELATION_TABLE[codes]),
    )


@dataclass(frozen=True)
class Session:
    """A simulated session: the objects, the grasps commanded and what became of them.

    ``commanded`` is ``(N, 3)`` palm positions (m), ``commanded_yaw`` ``(N,)`` gripper yaws
    (rad); ``proposed`` ``(N,)`` bool, the policy had a grasp for the object (always, for the
    random policy); rows where it had none are NaN and their outcomes are failures.
    """

    objects: Objects
    commanded: np.ndarray
    commanded_yaw: np.ndarray
    proposed: np.ndarray
    outcomes: GraspOutcomes


def simulate_session(
    episodes: int,
    seed: int,
    handles_seed: int | None = None,
    policy=None,
    world: WorldParams = WorldParams(),
) -> Session:
    """A session of ``episodes`` object grasps, as :func:`.world.simulate_session` makes one of
    handle grasps.

    The objects come from ``handles_seed`` (default ``seed``; named as the handle world's, so
    that one call serves every world), the policy's and the arm's draws from a stream of
    ``seed`` of their own. ``policy`` is None for :func:`random_policy`, or ``policy(
    detected_boxes, detected_yaw, rng) -> (commanded (N, 3), commanded_yaw (N,), proposed
    (N,))``.
    """
    if not 1 <= episodes <= MAX_EPISODES:
        raise ValueError(f"episodes must be in [1, {MAX_EPISODES}]")
    object_rng = np.random.default_rng(seed if handles_seed is None else handles_seed)
    rng = np.random.default_rng([seed, 1])
    objects = sample_objects(episodes, object_rng, world)
    if policy is None:
        commanded, commanded_yaw = random_policy(objects.detected_boxes, objects.detected_yaw, rng)
        proposed = np.ones(episodes, dtype=bool)
    else:
        commanded, commanded_yaw, proposed = policy(
            objects.detected_boxes, objects.detected_yaw, rng
        )
    outcomes = execute_grasps(
        objects, np.nan_to_num(commanded), np.nan_to_num(commanded_yaw), rng, world
    )
    if policy is not None:
        proposed = np.asarray(proposed, dtype=bool)
        outcomes = GraspOutcomes(
            success=outcomes.success & proposed,
            causes=outcomes.causes,
            failure_relations=outcomes.failure_relations,
        )
    return Session(objects, commanded, commanded_yaw, proposed, outcomes)


def session_experiences(
    session: Session, start_ns: int, period_ns: int, prefix: str = "sim"
) -> Experiences:
    """The session as experiences, one attempt every ``period_ns`` from ``start_ns``, episode
    ids ``<prefix>-<index:05d>``, every row labelled (the failures with their
    ``failure_relations``), the rows the policy proposed nothing for left out.

    ``boxes`` are the detected boxes, ``gripper`` the commanded palm positions; ``extra`` holds
    ``gripper_yaw`` (the commanded yaw) and ``object_yaw`` (the *detected* yaw), radians.
    """
    n = len(session.outcomes.success)
    success = np.asarray(session.outcomes.success, dtype=bool)
    experiences = Experiences(
        episode_id=np.array([f"{prefix}-{i:05d}" for i in range(n)], dtype=object),
        stamp=(start_ns + period_ns * np.arange(n, dtype=np.int64)).astype("datetime64[ns]"),
        action=np.full(n, ACTION, dtype=object),
        object_type=np.full(n, OBJECT_TYPE, dtype=object),
        gripper=np.asarray(session.commanded, dtype=float),
        boxes=np.asarray(session.objects.detected_boxes, dtype=float),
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
        extra={
            "gripper_yaw": np.asarray(session.commanded_yaw, dtype=float),
            "object_yaw": np.asarray(session.objects.detected_yaw, dtype=float),
        },
    )
    return experiences.take(np.asarray(session.proposed, dtype=bool))
