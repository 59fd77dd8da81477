"""The product's handle-grasp relations and preconditions against their plain definitions.

Samples of a normal distribution never fall exactly on a bound, so a bound made strict or
loose (``<=`` turned ``<``, ``>`` turned ``>=``) changes no statistic of the diagnosis: only
points exactly on the bounds tell. Here every bound of every relation (``plain_handle_grasp``)
is evaluated exactly, one ulp below and one ulp above, on boxes smaller and larger than eps (so
that both the box's and eps's bounds of ``centered_along_*`` are the binding ones), with the
default eps and another one.
"""

from __future__ import annotations

import itertools

import numpy as np
import plain_handle_grasp as plain
import pytest
from execmodel.core.batch import FailureBatch
from execmodel.core.handle_grasp import HANDLE_GRASP, PAPER_PRECONDITIONS
from execmodel.core.preconditions import PreconditionSet

NAMES = HANDLE_GRASP.names
#: Half box sizes (x, y, z), metres: the oracle's handle, a small one, one larger than eps on
#: every axis (eps's bounds of centered_* lie inside the box), and one exactly eps.
HALVES = [
    (0.015, 0.06, 0.01),
    (0.01, 0.04, 0.008),
    (0.08, 0.07, 0.3),
    (plain.EPS, plain.EPS, plain.EPS),
]
EPSILONS = [plain.EPS, 0.03]


def points_on_bounds(half: tuple[float, float, float], eps: float) -> np.ndarray:
    """``(K, 3)`` points exactly on each bound of each axis and one ulp either side of it, the
    other coordinates at the centre or on a bound of their own axis."""
    per_axis = []
    for axis in range(3):
        values = []
        for b in plain.bounds(half[axis], axis, eps):
            values += [np.nextafter(b, -np.inf), b, np.nextafter(b, np.inf)]
        per_axis.append(sorted(set([0.0, *values])))
    # Every combination would be 16 x 13 x 13; each axis's values against a few of the others'
    # (the relations depend on one axis each, so this still tries every bound on every axis).
    rows = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for v in per_axis[axis]:
            for u, w in itertools.product(per_axis[others[0]][::5], per_axis[others[1]][::5]):
                point = np.zeros(3)
                point[axis], point[others[0]], point[others[1]] = v, u, w
                rows.append(point)
    return np.array(rows)


def _mismatches(product: np.ndarray, expected: np.ndarray, points: np.ndarray) -> list[str]:
    out = []
    for i, j in zip(*np.nonzero(product != expected), strict=True):
        out.append(
            f"{NAMES[j]} at ({', '.join(repr(float(v)) for v in points[i])}): product "
            f"{bool(product[i, j])}, plain {bool(expected[i, j])}"
        )
    return out


def test_the_plain_library_names_the_products_relations() -> None:
    assert set(NAMES) == set(plain.PARAMETER)
    assert [plain.PARAMETER[n] for n in NAMES] == HANDLE_GRASP.relation_parameters.tolist()
    assert {frozenset(g) for g in HANDLE_GRASP.disjoint_groups} == {
        frozenset(g) for g in plain.GROUPS
    }
    assert PAPER_PRECONDITIONS == plain.PAPER_PRECONDITIONS
    assert HANDLE_GRASP.thresholds() == {"eps": plain.EPS}


@pytest.mark.parametrize("eps", EPSILONS)
@pytest.mark.parametrize("half", HALVES, ids=lambda h: "x".join(f"{2000 * v:g}" for v in h))
def test_relations_on_every_bound_and_one_ulp_either_side(
    half: tuple[float, float, float], eps: float
) -> None:
    points = points_on_bounds(half, eps)
    product = HANDLE_GRASP.evaluate(points, np.array(half), HANDLE_GRASP.thresholds({"eps": eps}))
    problems = _mismatches(product, plain.relations(points, np.array(half), NAMES, eps), points)
    assert not problems, f"{len(problems)} mismatches: " + "; ".join(problems[:8])


def test_relations_on_random_points_and_boxes() -> None:
    rng = np.random.default_rng(7)
    half = rng.uniform(0.002, 0.12, (20_000, 3))
    points = rng.normal(0.0, 0.08, (20_000, 3))
    product = HANDLE_GRASP.evaluate(points, half, HANDLE_GRASP.thresholds())
    problems = _mismatches(product, plain.relations(points, half, NAMES), points)
    assert not problems, "; ".join(problems[:8])


def _precondition_sets() -> list[dict[str, bool]]:
    """The paper's preconditions, none, all of them either way, and random subsets."""
    rng = np.random.default_rng(3)
    sets = [dict(PAPER_PRECONDITIONS), {}, dict.fromkeys(NAMES, True), dict.fromkeys(NAMES, False)]
    for _ in range(20):
        chosen = rng.random(len(NAMES)) < 0.5
        sets.append({n: bool(rng.random() < 0.5) for n, c in zip(NAMES, chosen, strict=True) if c})
    return sets


def test_precondition_masks() -> None:
    for preconditions in _precondition_sets():
        required, expected = PreconditionSet(preconditions).masks(HANDLE_GRASP)
        plain_required, plain_expected = plain.masks(preconditions, NAMES)
        assert required.tolist() == plain_required.tolist(), preconditions
        # Where a relation is no precondition its expected value is never looked at.
        assert expected[required].tolist() == plain_expected[plain_required].tolist(), preconditions


@pytest.mark.parametrize("half", HALVES[:3], ids=["handle", "small", "large"])
def test_violations_on_every_bound(half: tuple[float, float, float]) -> None:
    """FailureBatch.violations, the one precondition check of diagnosis and correction."""
    points = points_on_bounds(half, plain.EPS)
    for preconditions in _precondition_sets():
        required, expected = PreconditionSet(preconditions).masks(HANDLE_GRASP)
        batch = FailureBatch(
            HANDLE_GRASP, points, np.array(half), HANDLE_GRASP.thresholds(), required, expected
        )
        product = batch.violations(points)
        problems = _mismatches(
            product, plain.violations(points, np.array(half), preconditions, NAMES), points
        )
        assert not problems, f"{preconditions}: " + "; ".join(problems[:8])


def test_the_bound_points_reach_every_bound() -> None:
    """The points above do sit on each bound and one ulp either side, on every axis."""
    half = HALVES[0]
    points = points_on_bounds(half, plain.EPS)
    for axis in range(3):
        for b in plain.bounds(half[axis], axis):
            for v in (np.nextafter(b, -np.inf), b, np.nextafter(b, np.inf)):
                assert np.any(points[:, axis] == v), (axis, b, v)
    # Each relation is true and false somewhere among them, or the comparison proves little.
    values = plain.relations(points, np.array(half), NAMES)
    assert values.any(axis=0).all() and (~values).any(axis=0).all()
