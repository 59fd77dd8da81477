"""The pull relation library (pulling a drawer open by its handle), registered in
:mod:`.actions`.

Parameters: the goal position of the gripper relative to the detected handle's box centre,
metres, in the robot base frame (x forward, y left, z up): where the fingers close on the
handle; ``distance``, how far the drawer is to be pulled out from its closed front, metres; and
``duration``, the duration of the pulling motion, seconds. The position relations are the handle
grasp's, less ``far_in_front_of_x`` (the goal lies on the handle, not in front of it); the time
relation ``short_motion`` is ``duration < short_duration`` (1.5 s). The mode is qualitative in
the distance: ``"short"`` below ``short_distance`` (0.15 m), ``"long"`` otherwise
(:data:`PULL_MODES`), and preconditions are learned per mode.
"""

from __future__ import annotations

from dataclasses import replace

from .fridge_handle import handle_relations
from .relations import Bound, Cause, ModeRule, Parameter, Relation, RelationLibrary, positions

#: ``short_duration``: a motion shorter than this (s) is a short one.
SHORT_DURATION = 1.5

#: ``short_distance``: a pull shorter than this (m) is of the ``"short"`` mode.
SHORT_DISTANCE = 0.15

#: Σ anchors of ``distance`` (m) and ``duration`` (s): 10% of their thresholds.
DISTANCE_SIGMA_ANCHOR = 0.1 * SHORT_DISTANCE
DURATION_SIGMA_ANCHOR = 0.1 * SHORT_DURATION

#: The position relations of a pull (the handle grasp's but ``far_in_front_of_x``).
POSITION_RELATIONS = (
    "in_front_of_x",
    "behind_x",
    "in_front_of_y",
    "behind_y",
    "above",
    "below",
    "centered_along_x",
    "centered_along_y",
    "centered_along_z",
)

DISTANCE, DURATION = 3, 4  # the indices of the scalar parameters


#: The pull's modes: ``"short"`` below 0.15 m, ``"long"`` from there.
PULL_MODES = ModeRule("distance", SHORT_DISTANCE, "short", "long")


def _position_relations() -> tuple[Relation, ...]:
    relations = handle_relations(POSITION_RELATIONS)
    # A pull's goal lies on the handle: a goal in front of it violates the precondition
    # (in_front_of_x false), where for a grasp it is what is required.
    words = {
        "in_front_of_x": dict(
            beyond="in front of the handle, closing on nothing ({d} short of its front face)",
            close="nearly in front of the handle (within {d} of its front face)",
        ),
    }
    return tuple(replace(r, **words.get(r.name, {})) for r in relations)


PULL = RelationLibrary(
    action="pull",
    parameters=(
        *positions("xyz"),
        Parameter.scalar("distance", "m", sigma_anchor=DISTANCE_SIGMA_ANCHOR),
        Parameter.scalar("duration", "s", sigma_anchor=DURATION_SIGMA_ANCHOR),
    ),
    relations=(
        *_position_relations(),
        Relation(
            "short_motion",
            DURATION,
            (Bound("<", "zero", "short_duration", +1.0),),
            "pulled in a short motion",
            beyond="pulled too fast (the motion {d} too short)",
            close="pulled nearly too fast (the motion only {d} longer than too short)",
        ),
    ),
    disjoint_groups=(
        ("in_front_of_x", "behind_x", "centered_along_x"),
        ("in_front_of_y", "behind_y", "centered_along_y"),
        ("above", "below", "centered_along_z"),
    ),
    default_thresholds={"eps": 0.05, "short_duration": SHORT_DURATION},
    causes=(
        Cause(
            "short_of_handle",
            ("in_front_of_x", "centered_along_x"),
            "short of the handle: the fingers closed in front of it",
        ),
        Cause(
            "into_drawer",
            ("behind_x", "centered_along_x"),
            "past the handle: into the drawer",
        ),
        Cause("too_left", ("behind_y",), "too far left"),
        Cause("too_right", ("in_front_of_y",), "too far right"),
        Cause("too_high", ("above", "centered_along_z"), "too high"),
        Cause("too_low", ("below", "centered_along_z"), "too low"),
        Cause("too_fast", ("short_motion",), "pulled too fast: the handle slipped"),
    ),
    # Set by hand for both modes: the fingers on the handle, centred on it along x and z, and
    # the motion not a short one.
    paper_preconditions=(
        ("in_front_of_x", False),
        ("behind_x", False),
        ("in_front_of_y", False),
        ("behind_y", False),
        ("above", False),
        ("below", False),
        ("centered_along_x", True),
        ("centered_along_z", True),
        ("short_motion", False),
    ),
    mode_rule=PULL_MODES,
)
