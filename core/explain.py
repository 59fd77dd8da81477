"""One human sentence per diagnosis: the causes in the robot's terms, with distances.

"The gripper was too far left: 12 mm left of the handle's left end, and too high: 8.0 mm above
the handle's top edge."
Each diagnosed relation is described by its distance from the commanded grasp to the relation's
nearest bound (the boundary it crossed, or came close to), in its parameter's unit: millimetres
for metres (centimetres from 10 cm up), degrees for radians, seconds; a ``centered_*`` relation
that accompanies another relation of its parameter is left to that one. An angle's distances
are taken on the folded angle ``|wrap(Δ)|`` its relations bound ("turned 32° off the object's
axis"). Relation names never appear in the sentence: they have their own column.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .relations import BOX_AXES, RelationLibrary, fold, wrap

#: The words of a move along each box axis of the robot base frame: (positive, negative).
AXIS_DIRECTIONS = (("forward", "back"), ("left", "right"), ("up", "down"))


def describe(library: RelationLibrary, relation: str, value: bool) -> str:
    """ "below the handle" for a true relation, "not centred on ..." for a false one."""
    phrase = library.relations[library.index(relation)].phrase
    return phrase if value else f"not {phrase}"


def distance_words(metres: float) -> str:
    """12 mm, 4.5 mm, 14 cm: millimetres below 10 cm, centimetres from there."""
    metres = abs(float(metres))
    if metres >= 0.1:
        return f"{100 * metres:.0f} cm"
    millimetres = 1000 * metres
    return f"{millimetres:.1f} mm" if millimetres < 10 else f"{millimetres:.0f} mm"


def amount_words(value: float, unit: str) -> str:
    """The size of ``value`` in words, by its unit: :func:`distance_words` for metres
    (``"m"``), degrees for radians (``"rad"``: 3.5°, 12°), seconds for ``"s"`` (0.25 s, 1.5 s)."""
    value = abs(float(value))
    if unit == "m":
        return distance_words(value)
    if unit == "rad":
        degrees = math.degrees(value)
        return f"{degrees:.1f}°" if degrees < 10 else f"{degrees:.0f}°"
    if unit == "s":
        return f"{value:.2f} s" if value < 1 else f"{value:.1f} s"
    raise ValueError(f"no words for the unit {unit!r}")


def explain_diagnosis(
    library: RelationLibrary,
    diagnosed: np.ndarray,
    expected: np.ndarray,
    already_violated: np.ndarray,
    expansions: int,
    support: np.ndarray | None = None,
    alpha: float = 0.8,
    params: np.ndarray | None = None,
    half_sizes: np.ndarray | None = None,
    thresholds: Mapping[str, float] | None = None,
) -> str:
    """The explanation of one failure.

    ``diagnosed``, ``expected`` and ``already_violated`` are ``(n_relations,)`` bool: D, the
    precondition values of the failure's mode, and the preconditions the grasp violated as
    commanded; ``support`` the fraction of runs that found each relation, α the threshold.
    With ``params`` and ``half_sizes`` (``(n_parameters,)``: the grasp relative to the box
    centre and the box's half sizes along each parameter's axis, metres) and ``thresholds``,
    causes carry distances, in the unit of each relation's parameter.
    """
    picked = np.flatnonzero(diagnosed)
    if len(picked) == 0:
        if support is not None and np.max(support, initial=0.0) > 0:
            best = int(np.argmax(support))
            nearest = describe(library, library.names[best], not expected[best])
            return (
                f"No diagnosis: no violation was found in more than {alpha:.0%} of the runs "
                f"(the nearest: {nearest}, in {support[best]:.0%} of them)."
            )
        return (
            "No diagnosis: no precondition violation was found near the grasp "
            f"(search region grown {expansions} times)."
        )
    if params is None or half_sizes is None:
        parts = [describe(library, library.names[j], not expected[j]) for j in picked]
        return "The gripper was " + _join(parts) + "."
    values = library.thresholds(thresholds)
    relations = library.relations
    axes_with_main = {
        relations[j].parameter for j in picked if not relations[j].name.startswith("centered_")
    }
    parts = []
    for j in picked:
        relation = relations[j]
        if relation.name.startswith("centered_") and relation.parameter in axes_with_main:
            continue  # "above" already says where the gripper was along z
        x = float(params[relation.parameter])
        bounds = library.bound_values(relation, np.asarray(half_sizes, float)[None, :], values)
        limits = [float(b[0]) for b in bounds]
        period = library.parameters[relation.parameter].period
        if period is not None:  # the folded angle, and the bounds it can reach
            x = float(fold(x, period))
            limits = [b for b in limits if 0.0 <= b <= period / 2.0] or limits
        nearest = min(limits, key=lambda b: abs(x - b))
        template = relation.beyond if already_violated[j] else relation.close
        if relation.name.startswith("centered_"):
            nearest = 0.0  # the distance from the centre is what a person reads
            if not expected[j]:  # diagnosed as centred: inside the handle along that axis
                phrase = relation.phrase.replace("{", "{{").replace("}", "}}")  # text, not fields
                template = f"{phrase} ({{d}} from its centre)"
        if not template:
            parts.append(describe(library, relation.name, not expected[j]))
            continue
        unit = library.parameters[relation.parameter].unit
        parts.append(template.format(d=amount_words(x - nearest, unit)))
    # Parts carry a colon ("too low: 2.2 mm from ..."): a comma before "and" keeps them apart.
    sentence = "The gripper was " + _join(parts, serial=True)
    if not any(already_violated[j] for j in picked) and expansions:
        sentence += f" (found after {expansions} search-region expansions)"
    return sentence + "."


def explain_correction(
    moved_by: np.ndarray, predicted_success: float, library: RelationLibrary | None = None
) -> str:
    """ "moved 14 mm back and 6 mm down; predicted success 0.82" from ``(P,)`` moves.

    The moves are along the parameters of ``library`` (each position in the words of its box
    axis, :data:`AXIS_DIRECTIONS`); without a library, along x, y and z. An angle's move is
    the rotation (wrapped: never more than half its period), "turned 12° anticlockwise"; a
    scalar's "duration 0.25 s longer".
    """
    if library is None or library.positions_only:
        axes = range(BOX_AXES) if library is None else library.axes
        kinds = [("position", axis, None, "") for axis in axes]
    else:
        kinds = [(p.kind, p.axis, p.period, p.name) for p in library.parameters]
    words = []
    for step, (kind, axis, period, name) in zip(moved_by, kinds, strict=True):
        if kind == "position":
            positive, negative = AXIS_DIRECTIONS[axis]
            if abs(step) >= 5e-5:
                words.append(f"{distance_words(step)} {positive if step > 0 else negative}")
        elif kind == "angle":
            step = float(wrap(step, period))
            if abs(step) >= 5e-4:  # below 0.03°
                turn = "anticlockwise" if step > 0 else "clockwise"
                words.append(f"turned {amount_words(step, 'rad')} {turn}")
        else:
            unit = library.parameters[library.parameter_names.index(name)].unit
            if abs(step) >= (5e-5 if unit == "m" else 5e-3):
                longer = "longer" if step > 0 else "shorter"
                words.append(f"{name} {amount_words(step, unit)} {longer}")
    moves = "moved " + _join(words) if words else "not moved"
    return f"{moves}; predicted success {predicted_success:.2f}"


def _join(parts: list[str], serial: bool = False) -> str:
    """``a and b``, ``a, b and c``; ``serial``: ``a, and b``, ``a, b, and c``."""
    if len(parts) == 1:
        return parts[0]
    return ", ".join(parts[:-1]) + (", and " if serial else " and ") + parts[-1]
