"""The handle-grasp relation library (the one the paper uses), registered in :mod:`.actions`.

Parameters are the gripper position relative to the detected handle box centre, metres, in the
robot base frame: x forward (towards the drawer), y left, z up. ``eps`` (0.05 m) is the distance
that makes the gripper "far" in front of the handle and the tolerance of the ``centered_along_*``
relations. Its causes are Table I's categories; its hand-set preconditions the paper's.
"""

from __future__ import annotations

from .relations import Bound, Cause, Relation, RelationLibrary, positions

X, Y, Z = 0, 1, 2


def _centered(parameter: int, axis: str) -> Relation:
    # Within eps of the centre and inside the box on that axis.
    return Relation(
        name=f"centered_along_{axis}",
        parameter=parameter,
        bounds=(
            Bound(">", "centre", "eps", -1.0),
            Bound("<", "centre", "eps", +1.0),
            Bound(">=", "min"),
            Bound("<=", "max"),
        ),
        phrase=f"centred on the handle along {axis}",
        beyond="off the handle's centre along " + axis + ": {d} from it",
        close="off the handle's centre along " + axis + ": {d} from it",
    )


HANDLE_GRASP = RelationLibrary(
    action="grasp_handle",
    parameters=positions("xyz"),
    relations=(
        Relation(
            "in_front_of_x",
            X,
            (Bound("<", "min"),),
            "in front of the handle",
            beyond="too close: {d} past the handle's front face, into the handle or the drawer",
            close="too close: only {d} in front of the handle's front face",
        ),
        Relation(
            "far_in_front_of_x",
            X,
            (Bound("<", "min", "eps", -1.0),),
            "too far in front of the handle to reach it",
            beyond="too far in front of the handle: {d} beyond the fingers' reach",
            close="nearly out of reach: {d} from the farthest the fingers reach",
        ),
        Relation(
            "behind_x",
            X,
            (Bound(">", "max"),),
            "behind the handle, inside the drawer",
            beyond="behind the handle: {d} past its back face",
            close="nearly behind the handle: {d} from its back face",
        ),
        Relation(
            "in_front_of_y",
            Y,
            (Bound("<", "min"),),
            "to the right of the handle",
            beyond="too far right: {d} right of the handle's right end",
            close="too far right: {d} from the handle's right end",
        ),
        Relation(
            "behind_y",
            Y,
            (Bound(">", "max"),),
            "to the left of the handle",
            beyond="too far left: {d} left of the handle's left end",
            close="too far left: {d} from the handle's left end",
        ),
        Relation(
            "above",
            Z,
            (Bound(">", "max"),),
            "above the handle",
            beyond="too high: {d} above the handle's top edge",
            close="too high: {d} from the handle's top edge",
        ),
        Relation(
            "below",
            Z,
            (Bound("<", "min"),),
            "below the handle",
            beyond="too low: {d} below the handle's bottom edge",
            close="too low: {d} from the handle's bottom edge",
        ),
        _centered(X, "x"),
        _centered(Y, "y"),
        _centered(Z, "z"),
    ),
    disjoint_groups=(
        ("in_front_of_x", "behind_x", "centered_along_x"),
        ("far_in_front_of_x", "behind_x", "centered_along_x"),
        ("in_front_of_y", "behind_y", "centered_along_y"),
        ("above", "below", "centered_along_z"),
    ),
    default_thresholds={"eps": 0.05},
    # Ground-truth cause categories (Table I of the paper), the relations that explain each,
    # and how a person names each, completing "the gripper was ...".
    causes=(
        Cause("too_far", ("far_in_front_of_x",), "too far in front of the handle to reach it"),
        Cause(
            "collision",
            ("in_front_of_x", "centered_along_x"),
            "too close, into the handle or the drawer",
        ),
        Cause("too_left", ("behind_y",), "too far left"),
        Cause("too_right", ("in_front_of_y",), "too far right"),
        Cause("too_high", ("above", "centered_along_z"), "too high"),
        Cause("too_low", ("below", "centered_along_z"), "too low"),
    ),
    # The preconditions the paper's operator set by hand for the drawer-handle experiments.
    paper_preconditions=(
        ("in_front_of_x", True),
        ("far_in_front_of_x", False),
        ("behind_x", False),
        ("in_front_of_y", False),
        ("behind_y", False),
        ("above", False),
        ("below", False),
        ("centered_along_x", False),
        ("centered_along_z", True),
    ),
)

# Compatibility names, until every caller asks the library (``HANDLE_GRASP.cause_relations``,
# ``.cause_phrases``, ``.paper_preconditions``) or the registry (``actions.action_library``).

#: Ground-truth cause categories (Table I of the paper) and the relations that explain each.
CAUSE_RELATIONS: dict[str, tuple[str, ...]] = HANDLE_GRASP.cause_relations

#: How a person names each cause, completing "the gripper was ...".
CAUSE_PHRASES: dict[str, str] = HANDLE_GRASP.cause_phrases

#: The preconditions the paper's operator set by hand for the drawer-handle experiments.
PAPER_PRECONDITIONS: dict[str, bool] = dict(HANDLE_GRASP.paper_preconditions)
