"""The object-grasp relation library, registered in :mod:`.actions`.

Parameters: the gripper (palm) position relative to the detected object's box centre, metres,
in the robot base frame (x forward, y left, z up), and ``yaw``, the gripper's yaw minus the
object's, radians, with period π: a two-finger gripper turned by half a turn makes the same
grasp. Relations on ``yaw`` bound the folded angle ``a = |wrap(yaw)|`` in [0, π/2], anchored at
``"zero"`` (0) and ``"right"`` (π/2): ``parallel_along_z`` is ``a < tol``,
``perpendicular_along_z`` is ``|a - π/2| < tol``, with ``tol`` the ``yaw_tolerance`` threshold
(0.435 rad, about 25°). The position relations are the handle grasp's ten, with the object's
words (:func:`.fridge_handle.handle_relations`).
"""

from __future__ import annotations

import math

from .fridge_handle import handle_causes, handle_relations
from .handle_grasp import HANDLE_GRASP
from .relations import Bound, Cause, Parameter, Relation, RelationLibrary, positions

#: ``yaw_tolerance``: how far (radians, about 25°) the gripper may turn from an axis of the
#: object and still count as parallel (or perpendicular) to it.
YAW_TOLERANCE = 0.435

#: Σ anchor of ``yaw``: about 5°, radians.
YAW_SIGMA_ANCHOR = 0.087

YAW = 3  # the index of ``yaw`` among the parameters

GRASP_OBJECT = RelationLibrary(
    action="grasp_object",
    parameters=(
        *positions("xyz"),
        Parameter.angle("yaw", axis=2, period=math.pi, sigma_anchor=YAW_SIGMA_ANCHOR),
    ),
    relations=(
        *handle_relations(noun="object", support=None),
        Relation(
            "parallel_along_z",
            YAW,
            (Bound("<", "zero", "yaw_tolerance", +1.0),),
            "parallel to the object's grasp axis",
            beyond="turned off the object's grasp axis ({d} past the tolerance)",
            close="nearly turned off the object's grasp axis (within {d} of the tolerance)",
        ),
        Relation(
            "perpendicular_along_z",
            YAW,
            (
                Bound(">", "right", "yaw_tolerance", -1.0),
                Bound("<", "right", "yaw_tolerance", +1.0),
            ),
            "across the object's grasp axis",
            beyond="turned across the object's grasp axis ({d} inside the tolerance)",
            close="nearly turned across the object's grasp axis ({d} short of it)",
        ),
    ),
    disjoint_groups=(
        *HANDLE_GRASP.disjoint_groups,
        ("parallel_along_z", "perpendicular_along_z"),
    ),
    default_thresholds={**HANDLE_GRASP.default_thresholds, "yaw_tolerance": YAW_TOLERANCE},
    causes=(
        *handle_causes(noun="object", support=None),
        Cause("turned", ("parallel_along_z",), "turned off the object's grasp axis"),
    ),
    # The handle grasp's hand-set preconditions, and the fingers along the object's grasp axis.
    paper_preconditions=(
        *HANDLE_GRASP.paper_preconditions,
        ("parallel_along_z", True),
        ("perpendicular_along_z", False),
    ),
)
