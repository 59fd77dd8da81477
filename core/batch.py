"""A batch of failed parameterisations with what the searches need to know about them."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import TypeVar

import numpy as np

from .relations import AxisSegments, RelationLibrary, axis_segments

Row = TypeVar("Row")


@dataclass(frozen=True)
class FailureBatch:
    """N failed parameterisations, their boxes and the preconditions R_q of their modes.

    Diagnosis (Algorithm 1) and correction (Algorithm 2) take one of these.

    Attributes
    ----------
    library : RelationLibrary
        The action's relations (M, disjoint groups).
    params : ndarray
        ``(N, P)`` failed parameters x (:meth:`.relations.RelationLibrary.parameters_of`):
        positions relative to the box centre, metres; angles relative to the object, radians,
        wrapped into their window here; scalars.
    half_sizes : ndarray
        ``(N, P)`` half the detected box size along each position's axis, metres (0 for the
        other kinds).
    thresholds : mapping
        Relation thresholds, in their parameters' units.
    required, expected : ndarray
        ``(N, n_relations)`` bool: whether each relation is a precondition of the failure's
        mode, and its precondition value.
    """

    library: RelationLibrary
    params: np.ndarray
    half_sizes: np.ndarray
    thresholds: Mapping[str, float]
    required: np.ndarray
    expected: np.ndarray

    def __post_init__(self) -> None:
        params = np.asarray(self.params, dtype=float)
        if params.ndim != 2 or params.shape[1] != self.library.n_parameters:
            raise ValueError(f"params must be (N, {self.library.n_parameters})")
        shape = (params.shape[0], len(self.library.relations))
        object.__setattr__(self, "params", self.library.wrap_angles(params))
        object.__setattr__(
            self, "half_sizes", np.broadcast_to(np.asarray(self.half_sizes, float), params.shape)
        )
        for name in ("required", "expected"):
            mask = np.broadcast_to(np.asarray(getattr(self, name), dtype=bool), shape)
            object.__setattr__(self, name, mask)

    def __len__(self) -> int:
        return len(self.params)

    def take(self, rows) -> FailureBatch:
        """The failures at ``rows`` (a slice, an index array or a boolean mask)."""
        return FailureBatch(
            self.library,
            self.params[rows],
            self.half_sizes[rows],
            self.thresholds,
            self.required[rows],
            self.expected[rows],
        )

    def violations(self, points: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """``(N, n_relations)`` bool: the preconditions ``points`` violate.

        ``points`` is ``(N, P)``, relative to the box centre of failure ``rows[i]`` (of failure
        i when ``rows`` is None).
        """
        rows = np.arange(len(self)) if rows is None else rows
        values = self.library.evaluate(points, self.half_sizes[rows], self.thresholds)
        return self.required[rows] & (values != self.expected[rows])

    def segments(self, parameter: int) -> AxisSegments:
        """Parameter ``parameter``'s line cut where its relations change (see axis_segments)."""
        return axis_segments(
            self.library, parameter, self.half_sizes, self.thresholds, self.required, self.expected
        )


def concatenate_rows(parts: Sequence[Row]) -> Row:
    """One result from per-chunk results of the same dataclass, row after row.

    Every field of a result (a frozen dataclass such as ``Diagnoses`` or ``Corrections``) has
    one entry per failure along its first axis: an array or a tuple.
    """
    if not parts:
        raise ValueError("no parts to concatenate")
    values = {}
    for f in fields(parts[0]):
        column = [getattr(part, f.name) for part in parts]
        is_tuple = isinstance(column[0], tuple)
        values[f.name] = (
            tuple(x for c in column for x in c) if is_tuple else np.concatenate(column, axis=0)
        )
    return type(parts[0])(**values)
