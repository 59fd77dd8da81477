"""The handle-grasp relation library written out plainly, for the tests to judge the product by.

Nothing here comes from ``execmodel``: the relations, the parameter each depends on (M), the
disjoint groups, the paper's preconditions and their masks are spelled out from their meaning,
as ``core/handle_grasp.py`` states them. Parameters are the gripper position relative to the box
centre (metres), so the box anchors are ``min = -h``, ``centre = 0``, ``max = +h`` with ``h``
half the box size on the axis, and ``eps`` is 0.05 m:

=====================  ====================================================
in_front_of_x          x < -h_x
far_in_front_of_x      x < -h_x - eps
behind_x               x > h_x
in_front_of_y          y < -h_y
behind_y               y > h_y
above                  z > h_z
below                  z < -h_z
centered_along_a       -eps < a < eps  and  -h_a <= a <= h_a   (a = x, y, z)
=====================  ====================================================

``tests/test_relation_bounds.py`` compares the product's relations with these on points exactly
on every bound and one ulp either side; ``tests/test_diagnosis_oracle.py``'s plain Algorithm 1
evaluates these, not the product's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

EPS = 0.05
X, Y, Z = 0, 1, 2

#: M: relation -> the parameter (axis) it depends on.
PARAMETER: dict[str, int] = {
    "in_front_of_x": X,
    "far_in_front_of_x": X,
    "behind_x": X,
    "in_front_of_y": Y,
    "behind_y": Y,
    "above": Z,
    "below": Z,
    "centered_along_x": X,
    "centered_along_y": Y,
    "centered_along_z": Z,
}

#: Relations of which at most one can hold at a time.
GROUPS: tuple[tuple[str, ...], ...] = (
    ("in_front_of_x", "behind_x", "centered_along_x"),
    ("far_in_front_of_x", "behind_x", "centered_along_x"),
    ("in_front_of_y", "behind_y", "centered_along_y"),
    ("above", "below", "centered_along_z"),
)

#: The preconditions the paper's operator set by hand for the drawer-handle experiments.
PAPER_PRECONDITIONS: dict[str, bool] = {
    "in_front_of_x": True,
    "far_in_front_of_x": False,
    "behind_x": False,
    "in_front_of_y": False,
    "behind_y": False,
    "above": False,
    "below": False,
    "centered_along_x": False,
    "centered_along_z": True,
}


def bounds(half: float, axis: int, eps: float = EPS) -> list[float]:
    """Every bound value of the relations on ``axis`` for a box of half size ``half``."""
    values = [-half, half, -eps, eps]
    return values + [-half - eps] if axis == X else values


def relations(
    points: np.ndarray, half: np.ndarray, names: Sequence[str], eps: float = EPS
) -> np.ndarray:
    """``(K, len(names))`` bool: the relations ``names`` at ``(K, 3)`` points (box-relative, m)
    of boxes of half sizes ``half`` (``(3,)`` or ``(K, 3)``)."""
    points = np.asarray(points, dtype=float)
    half = np.broadcast_to(np.asarray(half, dtype=float), points.shape)
    x, y, z = points[:, X], points[:, Y], points[:, Z]
    hx, hy, hz = half[:, X], half[:, Y], half[:, Z]

    def centred(a: np.ndarray, h: np.ndarray) -> np.ndarray:
        return (-eps < a) & (a < eps) & (-h <= a) & (a <= h)

    value = {
        "in_front_of_x": lambda: x < -hx,
        "far_in_front_of_x": lambda: x < -hx - eps,
        "behind_x": lambda: x > hx,
        "in_front_of_y": lambda: y < -hy,
        "behind_y": lambda: y > hy,
        "above": lambda: z > hz,
        "below": lambda: z < -hz,
        "centered_along_x": lambda: centred(x, hx),
        "centered_along_y": lambda: centred(y, hy),
        "centered_along_z": lambda: centred(z, hz),
    }
    return np.stack([value[name]() for name in names], axis=1).reshape(len(points), len(names))


def masks(preconditions: Mapping[str, bool], names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(required, expected)`` in the order of ``names``: whether each relation is a
    precondition, and the value it must have (False where it is none)."""
    required = np.array([name in preconditions for name in names], dtype=bool)
    expected = np.array([bool(preconditions.get(name, False)) for name in names], dtype=bool)
    return required, expected


def violations(
    points: np.ndarray,
    half: np.ndarray,
    preconditions: Mapping[str, bool],
    names: Sequence[str],
    eps: float = EPS,
) -> np.ndarray:
    """``(K, len(names))`` bool: the preconditions each point violates."""
    required, expected = masks(preconditions, names)
    return required & (relations(points, half, names, eps) != expected)
