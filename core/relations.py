"""Relations over action parameters, declared as data.

A relation library describes, for one action, its parameters Φ, the qualitative relations the
execution model reasons with, the causes a person names for a failure, and the preconditions
set by hand for it. Every relation depends on exactly one action parameter (the paper's mapping
M: relation -> parameter) and is a conjunction of half-line conditions on that parameter.

Each parameter has a kind (:data:`ParameterKind`) and a unit:

* ``"position"``: a coordinate along one axis of the object's bounding box, relative to the box
  centre, metres. A bound is an anchor of the box on that axis (its min, max or centre) plus a
  signed threshold, so the anchors are box-relative: ``min = -size/2``, ``centre = 0``,
  ``max = +size/2``.
* ``"angle"``: an angle relative to the object's orientation about one axis, radians, with a
  period (``2π``, or ``π`` for a symmetric object).
* ``"scalar"``: a plain quantity (seconds, metres), whose bounds are thresholds alone.

Only positions are implemented so far (the handle grasp's x, y, z); the other kinds can be
declared, and every operation that needs their meaning says it is not implemented yet.

Because each relation constrains a single parameter, the set of parameters that satisfies a
precondition set is a product of per-parameter sets; :func:`axis_segments` exposes that structure
for the fast diagnosis search.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np

Anchor = Literal["min", "centre", "max"]
Comparison = Literal["<", "<=", ">", ">="]

#: What an action parameter is: a box-relative position along an axis, an angle relative to
#: the object's orientation, or a plain scalar.
ParameterKind = Literal["position", "angle", "scalar"]

#: The units each kind may be stated in.
KIND_UNITS: Mapping[ParameterKind, tuple[str, ...]] = {
    "position": ("m",),
    "angle": ("rad",),
    "scalar": ("s", "m"),
}

#: Box axes, in the order of a box's (min_x, min_y, min_z, max_x, max_y, max_z).
BOX_AXES = 3

_COMPARE = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}


@dataclass(frozen=True)
class Parameter:
    """One action parameter φ: its name, kind and unit.

    Attributes
    ----------
    name : str
        the parameter's name, e.g. ``"x"``; columns of results are named after it
        (``falsifying_x``, ``sigma_x``).
    kind : ParameterKind
        ``"position"``, ``"angle"`` or ``"scalar"`` (see the module's docstring).
    unit : str
        ``"m"`` for a position, ``"rad"`` for an angle, ``"s"`` or ``"m"`` for a scalar; the
        distances of explanations are given in it.
    axis : int or None
        a position's box axis (0, 1, 2: x, y, z of the box), an angle's axis of rotation;
        None for a scalar.
    period : float or None
        an angle's period, radians (``2π``, or ``π`` for a symmetric object); None otherwise.
    """

    name: str
    kind: ParameterKind = "position"
    unit: str = "m"
    axis: int | None = None
    period: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in get_args(ParameterKind):
            raise ValueError(f"parameter {self.name!r}: unknown kind {self.kind!r}")
        if self.unit not in KIND_UNITS[self.kind]:
            units = " or ".join(repr(u) for u in KIND_UNITS[self.kind])
            raise ValueError(f"parameter {self.name!r}: a {self.kind} is in {units}")
        if self.kind == "scalar":
            if self.axis is not None:
                raise ValueError(f"parameter {self.name!r}: a scalar has no axis")
        elif self.axis is None or not 0 <= self.axis < BOX_AXES:
            raise ValueError(f"parameter {self.name!r}: a {self.kind} needs an axis 0, 1 or 2")
        if self.kind == "angle":
            if self.period is None or not (math.isfinite(self.period) and self.period > 0):
                raise ValueError(f"parameter {self.name!r}: an angle needs a positive period")
        elif self.period is not None:
            raise ValueError(f"parameter {self.name!r}: only an angle has a period")

    @classmethod
    def position(cls, name: str, axis: int) -> Parameter:
        """A coordinate along box axis ``axis``, relative to the box centre, metres."""
        return cls(name, "position", "m", axis)

    @classmethod
    def angle(cls, name: str, axis: int = 2, period: float = 2 * math.pi) -> Parameter:
        """An angle about ``axis`` relative to the object's orientation, radians."""
        return cls(name, "angle", "rad", axis, period)

    @classmethod
    def scalar(cls, name: str, unit: str = "s") -> Parameter:
        """A plain quantity in ``unit`` (seconds or metres), bounded by thresholds alone."""
        return cls(name, "scalar", unit)


def positions(names: Iterable[str]) -> tuple[Parameter, ...]:
    """Position parameters along the box axes in order: ``positions("xyz")`` is x, y, z."""
    return tuple(Parameter.position(name, axis) for axis, name in enumerate(names))


@dataclass(frozen=True)
class Cause:
    """A failure cause a person would name, and the relations that explain it.

    ``relations[0]`` identifies the cause in an annotation or a diagnosis
    (:meth:`RelationLibrary.causes_of`); the others are companions a cause may share with
    another (``centered_along_z`` beside ``above`` and ``below``). ``phrase`` completes "the
    gripper was ...".
    """

    name: str
    relations: tuple[str, ...]
    phrase: str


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
    """A named relation: true where every bound holds on parameter ``parameter`` (the index of
    one of the library's parameters).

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
    """The relations of one action, with M, the disjoint groups, the default thresholds, the
    causes a person names and the preconditions set by hand.

    Libraries are registered by action name in :mod:`.actions`; a model file names its action
    and the library is looked up there.

    Attributes
    ----------
    action : str
        action name, e.g. ``"grasp_handle"``.
    parameters : tuple[Parameter, ...]
        the action parameters Φ, in the order of the columns of ``params`` arrays.
    relations : tuple[Relation, ...]
        the relations, in a fixed canonical order (columns of :meth:`evaluate`).
    disjoint_groups : tuple[tuple[str, ...], ...]
        groups of relations of which at most one can be true at a time.
    default_thresholds : mapping of str to float
        threshold name -> value, in the unit of the parameters whose bounds use it.
    causes : tuple[Cause, ...]
        the failure causes a person names (the paper's Table I for the handle grasp), each with
        the relations that explain it and its words; evaluation counts by them.
    paper_preconditions : tuple[tuple[str, bool], ...]
        relation -> required value: the preconditions an operator set by hand for this action
        (the paper's, for the handle grasp); empty when there are none.
    """

    action: str
    parameters: tuple[Parameter, ...]
    relations: tuple[Relation, ...]
    disjoint_groups: tuple[tuple[str, ...], ...]
    default_thresholds: Mapping[str, float] = field(default_factory=dict)
    causes: tuple[Cause, ...] = ()
    paper_preconditions: tuple[tuple[str, bool], ...] = ()

    def __post_init__(self) -> None:
        names = self.names
        if len(set(names)) != len(names):
            raise ValueError(f"{self.action}: duplicate relation names")
        if len(set(self.parameter_names)) != len(self.parameters):
            raise ValueError(f"{self.action}: duplicate parameter names")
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
            if not 0 <= relation.parameter < len(self.parameters):
                raise ValueError(f"{relation.name}: parameter index out of range")
            kind = self.parameters[relation.parameter].kind
            if kind != "position":
                raise NotImplementedError(
                    f"{relation.name}: relations on {kind} parameters are not implemented yet"
                )
            for bound in relation.bounds:
                if bound.threshold is not None and bound.threshold not in self.default_thresholds:
                    raise ValueError(f"{relation.name}: unknown threshold {bound.threshold!r}")
        causes = [cause.name for cause in self.causes]
        if len(set(causes)) != len(causes):
            raise ValueError(f"{self.action}: duplicate cause names")
        for cause in self.causes:
            if not cause.relations:
                raise ValueError(f"{self.action}: cause {cause.name!r} names no relation")
            unknown = set(cause.relations) - set(names)
            if unknown:
                raise ValueError(f"{cause.name}: unknown relations {sorted(unknown)}")
        given = [name for name, _ in self.paper_preconditions]
        if len(set(given)) != len(given) or set(given) - set(names):
            raise ValueError(f"{self.action}: preconditions name unknown or repeated relations")

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the action parameters Φ, e.g. ``("x", "y", "z")``."""
        return tuple(p.name for p in self.parameters)

    @property
    def axes(self) -> tuple[int, ...]:
        """The box axis of each parameter, for libraries whose parameters are all positions."""
        other = [p.name for p in self.parameters if p.kind != "position"]
        if other:
            raise NotImplementedError(
                f"{self.action}: box coordinates of {', '.join(other)} are not implemented yet"
            )
        return tuple(int(p.axis) for p in self.parameters)  # type: ignore[arg-type]

    def box_relative(self, points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """``(N, P)`` parameters from ``(N, 3)`` absolute positions and ``(N, 6)`` boxes: each
        position parameter's coordinate relative to the box centre, metres."""
        axes = list(self.axes)
        return np.asarray(points, dtype=float)[:, axes] - centres_of(boxes)[:, axes]

    def box_absolute(self, params: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """``(N, P)`` absolute coordinates of ``(N, P)`` box-relative parameters (metres)."""
        return np.asarray(params, dtype=float) + centres_of(boxes)[:, list(self.axes)]

    def box_half_sizes(self, boxes: np.ndarray) -> np.ndarray:
        """``(N, P)`` half the box size along each parameter's axis, metres, from ``(N, 6)``
        boxes: the ``half_sizes`` every method here takes."""
        return half_sizes_of(boxes)[:, list(self.axes)]

    @property
    def cause_names(self) -> tuple[str, ...]:
        return tuple(cause.name for cause in self.causes)

    @property
    def cause_relations(self) -> dict[str, tuple[str, ...]]:
        """Cause -> the relations that explain it, in the library's order of causes."""
        return {cause.name: cause.relations for cause in self.causes}

    @property
    def cause_phrases(self) -> dict[str, str]:
        """Cause -> its words, completing "the gripper was ...", in the order of causes."""
        return {cause.name: cause.phrase for cause in self.causes}

    def causes_of(self, relations: Iterable[str]) -> list[str]:
        """The causes of an annotation or a diagnosis, in the library's order: those whose first
        relation is among ``relations`` (companion relations alone name no cause)."""
        present = set(relations)
        return [cause.name for cause in self.causes if cause.relations[0] in present]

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
        """Box-relative value of each bound of ``relation``: a list of ``(N,)`` arrays (metres).

        ``half_sizes`` is ``(N, n_parameters)``: half the box size along each parameter's axis.
        """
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
            ``(N, n_parameters)`` the parameters, positions relative to the box centre, metres.
        half_sizes : ndarray
            ``(N, n_parameters)`` half the box size along each parameter's axis, metres
            (broadcastable; :meth:`box_half_sizes` of the boxes).
        thresholds : mapping of str to float
            threshold name -> value (metres for positions).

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
    """``(N, 3)`` half box sizes from ``(N, 6)`` boxes, metres.

    Boxes are ordered (min_x, min_y, min_z, max_x, max_y, max_z);
    :meth:`RelationLibrary.box_half_sizes` takes the columns of a library's parameters.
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
