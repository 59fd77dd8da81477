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

The raw quantities of an attempt (:class:`~.experiences.Experiences`: the gripper, the box and
the ``extra`` columns) become parameters through :meth:`RelationLibrary.parameters_of`, and
parameters become raw quantities again through :meth:`RelationLibrary.raw_of`:

* a position on axis a is ``gripper[a] - box centre[a]``; its bounds' anchors are the box's
  ``min`` (``-size/2``), ``centre`` (0) and ``max`` (``+size/2``) on that axis;
* an angle is ``wrap(extra[source[0]] - extra[source[1]])`` (the gripper's yaw minus the
  object's, by default ``gripper_<name>`` and ``object_<name>``), in ``[-period/2,
  period/2)``; its relations bound the *folded* angle ``|wrap(Δ)|`` in ``[0, period/2]``,
  with the anchors ``zero`` (0) and ``right`` (π/2, a right angle);
* a scalar is ``extra[source[0]]`` (by default the column named after it); its anchor is
  ``zero``.

Because each relation constrains a single parameter, the set of parameters that satisfies a
precondition set is a product of per-parameter sets; :func:`axis_segments` exposes that structure
for the fast diagnosis search (for an angle, the period window ``[-period/2, period/2)`` cut
where its relations change). The map M (relation -> parameter) a library declares is checked
against the one its relations' evaluation shows (:func:`derive_parameter_map`).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np

Anchor = Literal["min", "centre", "max", "zero", "right"]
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

#: The anchors each kind's bounds may use.
KIND_ANCHORS: Mapping[ParameterKind, tuple[str, ...]] = {
    "position": ("min", "centre", "max"),
    "angle": ("zero", "right"),
    "scalar": ("zero",),
}

#: The value of an angle's ``right`` anchor, radians.
RIGHT_ANGLE = math.pi / 2

#: Box axes, in the order of a box's (min_x, min_y, min_z, max_x, max_y, max_z).
BOX_AXES = 3

_COMPARE = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}


class LibraryError(ValueError):
    """A relation library that cannot be used as declared (a bad anchor, threshold, group or a
    relation -> parameter map its relations' evaluation contradicts); the message names the
    relation or parameter at fault."""


def wrap(values, period: float):
    """``values`` wrapped into ``[-period/2, period/2)``; values already there are returned as
    they are (bit for bit), so wrapping twice changes nothing."""
    values = np.asarray(values, dtype=float)
    half = period / 2.0
    wrapped = np.mod(values + half, period) - half
    wrapped = np.where(wrapped >= half, wrapped - period, wrapped)  # rounding up to period
    return np.where((values >= -half) & (values < half), values, wrapped)


def fold(values, period: float):
    """The folded angle ``|wrap(values)|``, in ``[0, period/2]``."""
    return np.abs(wrap(values, period))


@dataclass(frozen=True)
class Parameter:
    """One action parameter φ: its name, kind and unit, and where its value comes from.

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
    source : tuple[str, ...] or None
        the raw columns (``Experiences.extra``) the value is made of: an angle's two,
        ``(gripper's, object's)``, a scalar's one. None: ``("gripper_<name>",
        "object_<name>")`` for an angle, ``(name,)`` for a scalar; a position always comes from
        the gripper and the box (None).
    sigma_anchor : float or None
        an angle's or a scalar's Σ anchor, in its unit (5° for a yaw, 0.1 s for a duration): the
        initial standard deviation of the diagnosis search and the scale F measures it in. None
        for a position, whose anchor is 10% of the mean box size along its axis, or of the
        band the preconditions leave it where that is narrower (:func:`.model.sigma_anchor`).
    """

    name: str
    kind: ParameterKind = "position"
    unit: str = "m"
    axis: int | None = None
    period: float | None = None
    source: tuple[str, ...] | None = None
    sigma_anchor: float | None = None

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
        if self.source is not None:
            object.__setattr__(self, "source", tuple(self.source))
            wanted = {"position": 0, "angle": 2, "scalar": 1}[self.kind]
            if self.kind == "position":
                raise ValueError(f"parameter {self.name!r}: a position comes from the box")
            if len(self.source) != wanted or not all(isinstance(c, str) for c in self.source):
                raise ValueError(f"parameter {self.name!r}: a {self.kind} has {wanted} source")
        if self.sigma_anchor is not None:
            if self.kind == "position":
                raise ValueError(
                    f"parameter {self.name!r}: a position's Σ anchor comes from the boxes"
                )
            if not (math.isfinite(self.sigma_anchor) and self.sigma_anchor > 0):
                raise ValueError(f"parameter {self.name!r}: the Σ anchor must be positive")

    @property
    def columns(self) -> tuple[str, ...]:
        """The raw ``extra`` columns of an angle (gripper's, object's) or a scalar (one);
        ``()`` for a position."""
        if self.kind == "position":
            return ()
        if self.source is not None:
            return self.source
        if self.kind == "angle":
            return (f"gripper_{self.name}", f"object_{self.name}")
        return (self.name,)

    @property
    def half_period(self) -> float | None:
        """Half an angle's period (the end of its window), None for the other kinds."""
        return None if self.period is None else self.period / 2.0

    @classmethod
    def position(cls, name: str, axis: int) -> Parameter:
        """A coordinate along box axis ``axis``, relative to the box centre, metres."""
        return cls(name, "position", "m", axis)

    @classmethod
    def angle(
        cls,
        name: str,
        axis: int = 2,
        period: float = 2 * math.pi,
        source: tuple[str, str] | None = None,
        sigma_anchor: float | None = None,
    ) -> Parameter:
        """An angle about ``axis`` relative to the object's orientation, radians."""
        return cls(name, "angle", "rad", axis, period, source, sigma_anchor)

    @classmethod
    def scalar(
        cls,
        name: str,
        unit: str = "s",
        source: str | None = None,
        sigma_anchor: float | None = None,
    ) -> Parameter:
        """A plain quantity in ``unit`` (seconds or metres), bounded by thresholds alone."""
        return cls(
            name, "scalar", unit, None, None, None if source is None else (source,), sigma_anchor
        )


@dataclass(frozen=True)
class ModeRule:
    """A qualitative mode made of a quantity: ``below`` where ``column < threshold``, else
    ``above`` (a pull: "short" under 0.15 m, "long" from there).

    ``column`` names a parameter of the library (its value as :meth:`RelationLibrary.parameters_of`
    gives it) or, when no parameter has that name, a raw ``extra`` column.
    """

    column: str
    threshold: float
    below: str
    above: str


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

    ``threshold`` names an entry of the library's thresholds (in the unit of the parameter);
    ``None`` means no offset. The anchors a bound may use depend on its parameter's kind
    (:data:`KIND_ANCHORS`); an angle's bound applies to the folded angle ``|wrap(Δ)|``.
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


def _check_phrase(relation: str, field_name: str, template: str) -> None:
    """A ``beyond`` or ``close`` phrase takes the distance as ``{d}`` and no other field (the
    explanation fills it with words such as "12.5 mm"); LibraryError otherwise."""
    try:
        template.format(d="1 mm")
    except (KeyError, IndexError, ValueError, AttributeError):
        raise LibraryError(
            f"{relation}: {field_name} {template!r} is not a phrase whose only field is {{d}} "
            "(the distance; write a brace as {{ or }})"
        ) from None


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
    mode_rule : ModeRule or None
        how a row's mode is made of its quantities (:meth:`modes_of`); None: the rows' own
        modes.
    """

    action: str
    parameters: tuple[Parameter, ...]
    relations: tuple[Relation, ...]
    disjoint_groups: tuple[tuple[str, ...], ...]
    default_thresholds: Mapping[str, float] = field(default_factory=dict)
    causes: tuple[Cause, ...] = ()
    paper_preconditions: tuple[tuple[str, bool], ...] = ()
    mode_rule: ModeRule | None = None

    def __post_init__(self) -> None:
        names = self.names
        if len(set(names)) != len(names):
            raise LibraryError(f"{self.action}: duplicate relation names")
        if len(set(self.parameter_names)) != len(self.parameters):
            raise LibraryError(f"{self.action}: duplicate parameter names")
        for group in self.disjoint_groups:
            unknown = set(group) - set(names)
            if unknown:
                raise LibraryError(f"{self.action}: disjoint group names unknown {sorted(unknown)}")
        for relation in self.relations:
            if not 0 <= relation.parameter < len(self.parameters):
                raise LibraryError(f"{relation.name}: parameter index out of range")
            parameter = self.parameters[relation.parameter]
            for bound in relation.bounds:
                if bound.anchor not in KIND_ANCHORS[parameter.kind]:
                    fits = ", ".join(KIND_ANCHORS[parameter.kind])
                    raise LibraryError(
                        f"{relation.name}: anchor {bound.anchor!r} does not fit the "
                        f"{parameter.kind} {parameter.name!r} (its anchors: {fits})"
                    )
                if bound.threshold is not None and bound.threshold not in self.default_thresholds:
                    raise LibraryError(f"{relation.name}: unknown threshold {bound.threshold!r}")
            for field_name in ("beyond", "close"):
                _check_phrase(relation.name, field_name, getattr(relation, field_name))
        by_name = {r.name: r for r in self.relations}
        for group in self.disjoint_groups:
            if len({by_name[name].parameter for name in group}) != 1:
                # The diagnosis search treats each parameter's relations independently.
                raise LibraryError(
                    f"{self.action}: disjoint group {group} spans several parameters"
                )
        causes = [cause.name for cause in self.causes]
        if len(set(causes)) != len(causes):
            raise LibraryError(f"{self.action}: duplicate cause names")
        for cause in self.causes:
            if not cause.relations:
                raise LibraryError(f"{self.action}: cause {cause.name!r} names no relation")
            unknown = set(cause.relations) - set(names)
            if unknown:
                raise LibraryError(f"{cause.name}: unknown relations {sorted(unknown)}")
        given = [name for name, _ in self.paper_preconditions]
        if len(set(given)) != len(given) or set(given) - set(names):
            raise LibraryError(f"{self.action}: preconditions name unknown or repeated relations")
        rule = self.mode_rule
        if rule is not None and not (
            isinstance(rule, ModeRule)
            and math.isfinite(rule.threshold)
            and rule.below != rule.above
        ):
            raise LibraryError(f"{self.action}: a mode rule needs a finite threshold, two modes")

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
    def kinds(self) -> tuple[str, ...]:
        """The kind of each parameter, in order."""
        return tuple(p.kind for p in self.parameters)

    @property
    def positions_only(self) -> bool:
        """True when every parameter is a position (the handle grasp): what the others need
        (scales of F, wrapping, declared Σ anchors) is then inert."""
        return all(p.kind == "position" for p in self.parameters)

    @property
    def periods(self) -> np.ndarray:
        """``(P,)`` each angle's period, NaN for the other kinds."""
        return np.array([np.nan if p.period is None else p.period for p in self.parameters])

    def wrap_angles(self, params: np.ndarray) -> np.ndarray:
        """``(N, P)`` parameters with each angle wrapped into its window ``[-period/2,
        period/2)``; the array itself (not a copy) when the library has no angle."""
        params = np.asarray(params, dtype=float)
        angles = [p for p, parameter in enumerate(self.parameters) if parameter.kind == "angle"]
        if not angles:
            return params
        params = params.copy()
        for p in angles:
            params[..., p] = wrap(params[..., p], self.parameters[p].period)
        return params

    def parameters_of(self, experiences) -> tuple[np.ndarray, np.ndarray]:
        """``(params, half_sizes)``, each ``(N, P)``, of :class:`~.experiences.Experiences`.

        A position on axis a: ``gripper[:, a] - box centre[:, a]``, half size half the box
        along a (metres); an angle: ``wrap(extra[gripper's] - extra[object's])`` in
        ``[-period/2, period/2)``, radians; a scalar: ``extra[its column]``; the half size of
        an angle or a scalar is 0 (no bound uses it). A missing column is a KeyError naming it.
        """
        gripper = np.asarray(experiences.gripper, dtype=float)
        boxes = np.asarray(experiences.boxes, dtype=float)
        if self.positions_only:  # today's arithmetic, bit for bit
            axes = list(self.axes)
            if axes == list(range(BOX_AXES)):  # no copy: a copy's sums differ in the last bit
                return gripper - centres_of(boxes), half_sizes_of(boxes)
            return gripper[:, axes] - centres_of(boxes)[:, axes], half_sizes_of(boxes)[:, axes]
        n = len(gripper)
        params = np.zeros((n, self.n_parameters))
        half_sizes = np.zeros((n, self.n_parameters))
        centres, halves = centres_of(boxes), half_sizes_of(boxes)
        for p, parameter in enumerate(self.parameters):
            if parameter.kind == "position":
                params[:, p] = gripper[:, parameter.axis] - centres[:, parameter.axis]
                half_sizes[:, p] = halves[:, parameter.axis]
            elif parameter.kind == "angle":
                own, other = (_column(experiences, c) for c in parameter.columns)
                params[:, p] = wrap(own - other, parameter.period)
            else:
                params[:, p] = _column(experiences, parameter.columns[0])
        return params, half_sizes

    def raw_of(self, params: np.ndarray, experiences) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``(gripper, extra)`` of ``(N, P)`` parameters on the objects of ``experiences``: the
        inverse of :meth:`parameters_of`, for corrected parameters.

        ``gripper`` is ``(N, 3)``: each position parameter's box centre plus the parameter
        (the other coordinates as the experiences have them); ``extra`` holds each angle's
        gripper column, ``object + param`` wrapped into ``[-π, π)``, and each scalar's column
        as it is (the other extra columns are not included).
        """
        params = np.asarray(params, dtype=float)
        boxes = np.asarray(experiences.boxes, dtype=float)
        if self.positions_only:  # today's arithmetic, bit for bit
            if list(self.axes) == list(range(BOX_AXES)):
                return params + centres_of(boxes), {}
            gripper = np.array(experiences.gripper, dtype=float)
            gripper[:, list(self.axes)] = self.box_absolute(params, boxes)
            return gripper, {}
        gripper = np.array(experiences.gripper, dtype=float)
        centres = centres_of(boxes)
        extra: dict[str, np.ndarray] = {}
        for p, parameter in enumerate(self.parameters):
            if parameter.kind == "position":
                gripper[:, parameter.axis] = params[:, p] + centres[:, parameter.axis]
            elif parameter.kind == "angle":
                own, other = parameter.columns
                extra[own] = wrap(_column(experiences, other) + params[:, p], 2 * math.pi)
            else:
                extra[parameter.columns[0]] = params[:, p].copy()
        return gripper, extra

    def modes_of(self, experiences) -> np.ndarray:
        """``(N,)`` str: each row's mode, by :attr:`mode_rule` (its column below the threshold:
        ``below``, else ``above``), or the rows' own modes when the library has no rule."""
        rule = self.mode_rule
        if rule is None:
            return np.asarray(experiences.mode)
        if rule.column in self.parameter_names:
            values = self.parameters_of(experiences)[0][:, self.parameter_names.index(rule.column)]
        else:
            values = _column(experiences, rule.column)
        return np.where(values < rule.threshold, rule.below, rule.above).astype(object)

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
        """Value of each bound of ``relation``: a list of ``(N,)`` arrays, in its parameter's
        unit (box-relative metres for a position, a folded angle for an angle).

        ``half_sizes`` is ``(N, n_parameters)``: half the box size along each parameter's axis.
        """
        half = half_sizes[:, relation.parameter]
        kind = self.parameters[relation.parameter].kind
        if kind == "position":
            anchors = {"min": -half, "centre": np.zeros_like(half), "max": half}
        else:
            anchors = {"zero": np.zeros_like(half), "right": np.full_like(half, RIGHT_ANGLE)}
        values = []
        for bound in relation.bounds:
            offset = 0.0 if bound.threshold is None else bound.sign * thresholds[bound.threshold]
            values.append(anchors[bound.anchor] + offset)
        return values

    def relation_values(self, params: np.ndarray, parameter: int) -> np.ndarray:
        """What the relations on ``parameter`` compare: the column itself, or for an angle the
        folded angle ``|wrap(Δ)|``."""
        value = params[:, parameter]
        period = self.parameters[parameter].period
        return value if period is None else fold(value, period)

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
            ``(N, n_parameters)`` the parameters: positions relative to the box centre, metres;
            angles relative to the object (any value: they are wrapped), radians; scalars.
        half_sizes : ndarray
            ``(N, n_parameters)`` half the box size along each parameter's axis, metres
            (broadcastable; :meth:`parameters_of`); unused for angles and scalars.
        thresholds : mapping of str to float
            threshold name -> value (in the unit of the parameters whose bounds use it).

        Returns
        -------
        ``(N, n_relations)`` bool.
        """
        params = np.asarray(params, dtype=float)
        half_sizes = np.broadcast_to(np.asarray(half_sizes, dtype=float), params.shape)
        out = np.ones((params.shape[0], len(self.relations)), dtype=bool)
        for j, relation in enumerate(self.relations):
            value = self.relation_values(params, relation.parameter)
            for bound, limit in zip(
                relation.bounds, self.bound_values(relation, half_sizes, thresholds), strict=True
            ):
                out[:, j] &= _COMPARE[bound.op](value, limit)
        return out

    def breakpoints(
        self, parameter: int, half_sizes: np.ndarray, thresholds: Mapping[str, float]
    ) -> np.ndarray:
        """``(N, B)`` sorted bound values of all relations on ``parameter`` (box-relative).

        For an angle, the values of Δ in its window ``(-period/2, period/2)`` where a bound of
        the folded angle lies: ±b for each bound b in ``(0, period/2)``, 0 for b = 0.
        """
        values = [
            limit
            for relation in self.relations
            if relation.parameter == parameter
            for limit in self.bound_values(relation, half_sizes, thresholds)
        ]
        if not values:
            return np.zeros((half_sizes.shape[0], 0))
        stacked = np.stack(values, axis=1)
        period = self.parameters[parameter].period
        if period is None:
            return np.sort(stacked, axis=1)
        # An angle's bounds do not depend on the row: cut the window once.
        cuts = set()
        for b in stacked[0] if len(stacked) else ():
            if b == 0.0:
                cuts.add(0.0)
            elif 0.0 < b < period / 2.0:
                cuts.update((-float(b), float(b)))
        row = np.array(sorted(cuts))
        return np.broadcast_to(row, (half_sizes.shape[0], len(row))).copy()


def _column(experiences, name: str) -> np.ndarray:
    """``(N,)`` float: the raw column ``name`` of the experiences' ``extra``."""
    extra = getattr(experiences, "extra", None) or {}
    if name not in extra:
        known = ", ".join(sorted(extra)) or "none"
        raise KeyError(f"the experiences have no column {name!r} (they have {known})")
    return np.asarray(extra[name], dtype=float)


#: Random points per parameter on which :func:`derive_parameter_map` perturbs it, and values
#: each is perturbed to.
MAP_POINTS, MAP_VALUES = 64, 64


def derive_parameter_map(library: RelationLibrary) -> tuple[int | None, ...]:
    """M as the relations' evaluation shows it: per relation, the one parameter whose changes
    change it (None when none does).

    On :data:`MAP_POINTS` random points of a plausible box around zero (positions within a
    few box sizes and thresholds of the centre, boxes of 1 to 20 cm; angles over their
    window; scalars within twice their thresholds), each parameter in turn is set to
    :data:`MAP_VALUES` other values and :meth:`RelationLibrary.evaluate` says which relations
    change. A relation that changes with several parameters is a :class:`LibraryError` (the
    diagnosis needs each relation on one parameter). Seeded: the same library, the same map.
    """
    rng = np.random.default_rng(0)
    thresholds = library.thresholds()
    reach = 2.0 * (1.0 + max((abs(v) for v in thresholds.values()), default=0.0))
    n_params = library.n_parameters
    half = rng.uniform(0.005, 0.1, size=(MAP_POINTS, n_params))
    base = np.empty((MAP_POINTS, n_params))
    spans = []
    for p, parameter in enumerate(library.parameters):
        if parameter.kind == "angle":
            span = (-parameter.period / 2.0, parameter.period / 2.0)
        elif parameter.kind == "position":
            span = (-min(reach, 1.0) - 0.2, min(reach, 1.0) + 0.2)
        else:
            span = (-reach, reach)
        spans.append(span)
        base[:, p] = rng.uniform(*span, size=MAP_POINTS)
    reference = library.evaluate(base, half, thresholds)
    depends = np.zeros((len(library.relations), n_params), dtype=bool)
    for p in range(n_params):
        values = np.linspace(*spans[p], MAP_VALUES)
        points = np.repeat(base, MAP_VALUES, axis=0)
        points[:, p] = np.tile(values, MAP_POINTS)
        changed = library.evaluate(points, np.repeat(half, MAP_VALUES, axis=0), thresholds)
        changed = changed != np.repeat(reference, MAP_VALUES, axis=0)
        depends[:, p] = changed.any(axis=0)
    derived: list[int | None] = []
    for j, relation in enumerate(library.relations):
        on = np.flatnonzero(depends[j])
        if len(on) > 1:
            names = ", ".join(library.parameter_names[p] for p in on)
            raise LibraryError(f"{relation.name}: depends on several parameters ({names})")
        derived.append(int(on[0]) if len(on) else None)
    return tuple(derived)


def check_parameter_map(library: RelationLibrary) -> None:
    """A :class:`LibraryError` naming the first relation whose declared parameter is not the
    one :func:`derive_parameter_map` finds (or that depends on none in a plausible box)."""
    for relation, derived in zip(library.relations, derive_parameter_map(library), strict=True):
        declared = library.parameter_names[relation.parameter]
        if derived is None:
            raise LibraryError(
                f"{relation.name}: declared on {declared!r} but changes with no parameter"
            )
        if derived != relation.parameter:
            raise LibraryError(
                f"{relation.name}: declared on {declared!r} but depends on "
                f"{library.parameter_names[derived]!r}"
            )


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

    ``edges`` is ``(N, S + 1)`` with ``-inf`` and ``+inf`` at the ends (an angle's: its
    window's ends ``∓period/2``, where the circle was cut open); segment ``s`` spans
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

    A position's or a scalar's line runs from ``-inf`` to ``+inf``; an angle's is its window
    ``[-period/2, period/2)`` (the circle cut open at ``±period/2``), so that its first and last
    segments meet on the circle.
    """
    n = half_sizes.shape[0]
    cuts = library.breakpoints(parameter, half_sizes, thresholds)
    period = library.parameters[parameter].period
    if period is not None:
        ends = np.full((n, 1), period / 2.0)
        edges = np.concatenate([-ends, cuts, ends], axis=1)
        probes = (edges[:, 1:] + edges[:, :-1]) / 2.0
    else:
        edges = np.concatenate([np.full((n, 1), -np.inf), cuts, np.full((n, 1), np.inf)], axis=1)
        # An interior point of every segment: midpoints, and one metre beyond the outermost cuts.
        if cuts.shape[1]:
            probes = np.concatenate(
                [cuts[:, :1] - 1.0, (cuts[:, 1:] + cuts[:, :-1]) / 2.0, cuts[:, -1:] + 1.0],
                axis=1,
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


def allowed_extent(
    library: RelationLibrary,
    parameter: int,
    half_sizes: np.ndarray,
    thresholds: Mapping[str, float],
    required: np.ndarray,
    expected: np.ndarray,
) -> np.ndarray:
    """``(N,)`` the length of the set where the preconditions on ``parameter`` hold, per row,
    in its unit: the sum of its inside segments (:func:`axis_segments`); ``inf`` where the set
    is unbounded, 0 where it is empty. Arguments as :func:`axis_segments`."""
    segments = axis_segments(library, parameter, half_sizes, thresholds, required, expected)
    with np.errstate(invalid="ignore"):  # inf - inf of a line without cuts, never inside alone
        lengths = np.diff(segments.edges, axis=1)
    return np.where(segments.inside, lengths, 0.0).sum(axis=1)
