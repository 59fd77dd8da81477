"""Relations over action parameters, declared as data.

A relation library describes, for one action, the qualitative relations the execution model
reasons with. Every relation depends on exactly one action parameter (the paper's mapping M:
relation -> parameter) and is a conjunction of half-line conditions on that parameter, each bound
being an anchor of the object's bounding box (its min, max or centre on the relation's axis) plus
a signed threshold.

Parameters are the gripper position relative to the box centre, so the anchors are box-relative:
``min = -size/2``, ``centre = 0``, ``max = +size/2`` on each axis. Because each relation
constrains a single axis, the set of parameters that satisfies a precondition set is a product of
per-axis sets; :func:`axis_segments` exposes that structure for the fast diagnosis search.
"""

from __future__ import annotations

import operator
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

Anchor = Literal["min", "centre", "max"]
Comparison = Literal["<", "<=", ">", ">="]

_COMPARE = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}


@dataclass(frozen=True)
class Bound:
    """One half-line condition ``parameter <op> anchor + sign * threshold``.

    ``threshold`` names an entry of the library's thresholds (metres); ``None`` means no offset.
    """

    op: Comparison
    anchor: Anchor
    threshold: str | None = None
    sign: float = 1.0

    @property
    def is_lower(self) -> bool:
        """True when the bound limits the parameter from below (``>`` or ``>=``)."""
        return self.op in (">", ">=")


@dataclass(frozen=True)
class Relation:
    """A named relation: true where every bound holds on parameter ``parameter`` (an axis index).

    ``phrase`` completes "the gripper was ..." when the relation is true. ``beyond`` and
    ``close`` complete it with a distance ``{d}`` to the relation's nearest bound, when the
    grasp violated its precondition as commanded (beyond the bound) or came close to it; empty
    when the relation only accompanies another on its axis (``centered_*`` beside ``above``).
    """

    name: str
    parameter: int
    bounds: tuple[Bound, ...]
    phrase: str
    beyond: str = ""
    close: str = ""


@dataclass(frozen=True)
class RelationLibrary:
    """The relations of one action, with M, the disjoint groups and the default thresholds.

    Attributes
    ----------
    action : str
        action name, e.g. ``"grasp_handle"``.
    parameter_names : tuple[str, ...]
        names of the action parameters Φ, e.g. ``("x", "y", "z")``.
    relations : tuple[Relation, ...]
        the relations, in a fixed canonical order (columns of :meth:`evaluate`).
    disjoint_groups : tuple[tuple[str, ...], ...]
        groups of relations of which at most one can be true at a time.
    default_thresholds : mapping of str to float
        threshold name -> value in metres.
    """

    action: str
    parameter_names: tuple[str, ...]
    relations: tuple[Relation, ...]
    disjoint_groups: tuple[tuple[str, ...], ...]
    default_thresholds: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = self.names
        if len(set(names)) != len(names):
            raise ValueError(f"{self.action}: duplicate relation names")
        for group in self.disjoint_groups:
            unknown = set(group) - set(names)
            if unknown:
                raise ValueError(f"{self.action}: disjoint group names unknown {sorted(unknown)}")
        by_name = {r.name: r for r in self.relations}
        for group in self.disjoint_groups:
            if len({by_name[name].parameter for name in group}) != 1:
                # The diagnosis search treats each parameter's relations independently.
                raise ValueError(f"{self.action}: disjoint group {group} spans several parameters")
        for relation in self.relations:
            if not 0 <= relation.parameter < len(self.parameter_names):
                raise ValueError(f"{relation.name}: parameter index out of range")
            for bound in relation.bounds:
                if bound.threshold is not None and bound.threshold not in self.default_thresholds:
                    raise ValueError(f"{relation.name}: unknown threshold {bound.threshold!r}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.relations)

    @property
    def n_parameters(self) -> int:
        return len(self.parameter_names)

    @property
    def relation_parameters(self) -> np.ndarray:
        """M as an array: ``(n_relations,)`` parameter index of each relation."""
        return np.array([r.parameter for r in self.relations], dtype=np.intp)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"unknown relation {name!r} for action {self.action}") from None

    def group_matrix(self) -> np.ndarray:
        """``(n_groups, n_relations)`` bool: membership of each relation in each disjoint group."""
        matrix = np.zeros((len(self.disjoint_groups), len(self.relations)), dtype=bool)
        for g, group in enumerate(self.disjoint_groups):
            for name in group:
                matrix[g, self.index(name)] = True
        return matrix

    def thresholds(self, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
        """The default thresholds updated with ``overrides`` (unknown names are an error)."""
        values = dict(self.default_thresholds)
        for name, value in (overrides or {}).items():
            if name not in values:
                raise KeyError(f"unknown threshold {name!r} for action {self.action}")
            values[name] = float(value)
        return values

    def bound_values(
        self, relation: Relation, half_sizes: np.ndarray, thresholds: Mapping[str, float]
    ) -> list[np.ndarray]:
        """Box-relative value of each bound of ``relation``: a list of ``(N,)`` arrays (metres)."""
        half = half_sizes[:, relation.parameter]
        anchors = {"min": -half, "centre": np.zeros_like(half), "max": half}
        values = []
        for bound in relation.bounds:
            offset = 0.0 if bound.threshold is None else bound.sign * thresholds[bound.threshold]
            values.append(anchors[bound.anchor] + offset)
        return values

    def evaluate(
        self,
        params: np.ndarray,
        half_sizes: np.ndarray,
        thresholds: Mapping[str, float],
    ) -> np.ndarray:
        """Relation values at the given parameters.

        Parameters
        ----------
        params : ndarray
            ``(N, n_parameters)`` gripper position relative to the box centre, metres.
        half_sizes : ndarray
            ``(N, n_parameters)`` half the box size per axis, metres (broadcastable).
        thresholds : mapping of str to float
            threshold name -> metres.

        Returns
        -------
        ``(N, n_relations)`` bool.
        """
        params = np.asarray(params, dtype=float)
        half_sizes = np.broadcast_to(np.asarray(half_sizes, dtype=float), params.shape)
        out = np.ones((params.shape[0], len(self.relations)), dtype=bool)
        for j, relation in enumerate(self.relations):
            value = params[:, relation.parameter]
            for bound, limit in zip(
                relation.bounds, self.bound_values(relation, half_sizes, thresholds), strict=True
            ):
                out[:, j] &= _COMPARE[bound.op](value, limit)
        return out

    def breakpoints(
        self, parameter: int, half_sizes: np.ndarray, thresholds: Mapping[str, float]
    ) -> np.ndarray:
        """``(N, B)`` sorted bound values of all relations on ``parameter`` (box-relative)."""
        values = [
            limit
            for relation in self.relations
            if relation.parameter == parameter
            for limit in self.bound_values(relation, half_sizes, thresholds)
        ]
        if not values:
            return np.zeros((half_sizes.shape[0], 0))
        return np.sort(np.stack(values, axis=1), axis=1)


def half_sizes_of(boxes: np.ndarray) -> np.ndarray:
    """``(N, 3)`` half box sizes from ``(N, 6)`` boxes.

    Boxes are ordered (min_x, min_y, min_z, max_x, max_y, max_z).
    """
    boxes = np.asarray(boxes, dtype=float)
    return (boxes[:, 3:] - boxes[:, :3]) / 2.0


def centres_of(boxes: np.ndarray) -> np.ndarray:
    """``(N, 3)`` box centres from ``(N, 6)`` boxes."""
    boxes = np.asarray(boxes, dtype=float)
    return (boxes[:, 3:] + boxes[:, :3]) / 2.0


@dataclass(frozen=True)
class AxisSegments:
    """The real line of one parameter cut at the relations' breakpoints.

    ``edges`` is ``(N, S + 1)`` with ``-inf`` and ``+inf`` at the ends; segment ``s`` spans
    ``edges[:, s] .. edges[:, s + 1]``. ``violations`` is ``(N, S, n_relations)`` bool: the
    preconditions (all on this parameter) that a point in the segment's interior violates.
    """

    edges: np.ndarray
    violations: np.ndarray

    @property
    def inside(self) -> np.ndarray:
        """``(N, S)`` bool: the preconditions on this parameter hold in the segment."""
        return ~self.violations.any(axis=2)


def axis_segments(
    library: RelationLibrary,
    parameter: int,
    half_sizes: np.ndarray,
    thresholds: Mapping[str, float],
    required: np.ndarray,
    expected: np.ndarray,
) -> AxisSegments:
    """Per-axis decomposition of the set where the preconditions hold.

    ``required`` and ``expected`` are ``(N, n_relations)`` bool: whether each relation is a
    precondition for the row, and its precondition value. Relation values are constant between
    breakpoints, so each segment is classified by evaluating the relations at one interior point.
    """
    n = half_sizes.shape[0]
    cuts = library.breakpoints(parameter, half_sizes, thresholds)
    edges = np.concatenate([np.full((n, 1), -np.inf), cuts, np.full((n, 1), np.inf)], axis=1)
    # An interior point of every segment: midpoints, and one metre beyond the outermost cuts.
    if cuts.shape[1]:
        probes = np.concatenate(
            [cuts[:, :1] - 1.0, (cuts[:, 1:] + cuts[:, :-1]) / 2.0, cuts[:, -1:] + 1.0], axis=1
        )
    else:
        probes = np.zeros((n, 1))
    n_segments = probes.shape[1]
    on_axis = library.relation_parameters == parameter
    mask = required & on_axis[None, :]
    violations = np.zeros((n, n_segments, len(library.relations)), dtype=bool)
    for s in range(n_segments):
        points = np.zeros((n, library.n_parameters))
        points[:, parameter] = probes[:, s]
        values = library.evaluate(points, half_sizes, thresholds)
        violations[:, s] = mask & (values != expected)
    return AxisSegments(edges=edges, violations=violations)
