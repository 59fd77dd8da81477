"""Angles and scalars as action parameters: raw columns to parameters and back, folded-angle
relations, the diagnosis and correction on a circle, the derived relation -> parameter map, Σ
anchors, F's scales and modes made of a quantity. Toy libraries of their own (an object grasp
with a yaw of period π, a pull with a duration), registered nowhere but where a test says."""

from __future__ import annotations

import math

import numpy as np
import pytest
from execmodel.core.actions import register, unregister
from execmodel.core.batch import FailureBatch
from execmodel.core.correction import correct_failures
from execmodel.core.diagnosis import _wrapped_mass, diagnose_failures
from execmodel.core.experiences import Experiences
from execmodel.core.explain import explain_correction, explain_diagnosis
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.core.model import learn_model, sigma_anchor
from execmodel.core.relations import (
    Bound,
    LibraryError,
    ModeRule,
    Parameter,
    Relation,
    RelationLibrary,
    axis_segments,
    centres_of,
    check_parameter_map,
    derive_parameter_map,
    positions,
    wrap,
)
from execmodel.core.settings import CorrectionParams, SearchParams
from execmodel.core.streams import FailureStreams
from execmodel.core.success_model import fit_sparse_success_model, fit_success_model

EPS_YAW = 0.2
YAW = 3
HALF_PI = math.pi / 2

OBJECT = RelationLibrary(
    action="toy_object_grasp",
    parameters=(*positions("xyz"), Parameter.angle("yaw", period=math.pi, sigma_anchor=0.087)),
    relations=(
        Relation("in_front_of_x", 0, (Bound("<", "min"),), "in front of the object"),
        Relation("above", 2, (Bound(">", "max"),), "above the object"),
        Relation(
            "parallel_along_z",
            YAW,
            (Bound("<", "zero", "eps_yaw", +1.0),),
            "parallel to the object's axis",
            beyond="turned {d} off the object's axis",
            close="turned within {d} of the largest turn off the object's axis",
        ),
        Relation(
            "perpendicular_along_z",
            YAW,
            (Bound(">", "right", "eps_yaw", -1.0), Bound("<", "right", "eps_yaw", +1.0)),
            "across the object's axis",
            beyond="turned {d} short of across the object's axis",
            close="turned within {d} of leaving across the object's axis",
        ),
    ),
    disjoint_groups=(("parallel_along_z", "perpendicular_along_z"),),
    default_thresholds={"eps_yaw": EPS_YAW},
)

PULL = RelationLibrary(
    action="toy_pull",
    parameters=(
        Parameter.scalar("distance", "m", sigma_anchor=0.02),
        Parameter.scalar("duration", "s", sigma_anchor=0.1),
    ),
    relations=(
        Relation("short_motion", 1, (Bound("<", "zero", "short_duration"),), "quick"),
        Relation("long_pull", 0, (Bound(">", "zero", "long_distance"),), "pulled far"),
    ),
    disjoint_groups=(),
    default_thresholds={"short_duration": 1.0, "long_distance": 0.3},
    mode_rule=ModeRule("distance", 0.15, "short", "long"),
)

BOX = np.array([0.4, -0.1, 0.2, 0.5, 0.1, 0.3])  # half sizes 0.05, 0.1, 0.05


def experiences(n: int, rng: np.random.Generator, **extra) -> Experiences:
    boxes = np.tile(BOX, (n, 1)) + rng.normal(0, 0.01, (n, 1))
    return Experiences(
        episode_id=np.array([f"e-{i:05d}" for i in range(n)], dtype=object),
        stamp=np.arange(n).astype("datetime64[ns]"),
        action=np.full(n, "toy", dtype=object),
        object_type=np.full(n, "box", dtype=object),
        gripper=centres_of(boxes) + rng.normal(0, 0.03, (n, 3)),
        boxes=boxes,
        success=rng.random(n) < 0.5,
        labelled=np.ones(n, dtype=bool),
        mode=np.full(n, "", dtype=object),
        failure_relations=(None,) * n,
        synthetic=np.zeros(n, dtype=bool),
        source_episode_id=np.full(n, None, dtype=object),
        source=np.full(n, "toy.parquet", dtype=object),
        extra={name: np.asarray(v, dtype=float) for name, v in extra.items()},
    )


def streams(n: int, purpose: str = "diagnosis") -> FailureStreams:
    return FailureStreams(0, tuple(f"f{i}" for i in range(n)), purpose)


def object_batch(yaw, required: dict[str, bool]) -> FailureBatch:
    yaw = np.atleast_1d(np.asarray(yaw, dtype=float))
    n = len(yaw)
    params = np.column_stack([np.full(n, -0.1), np.zeros(n), np.zeros(n), yaw])
    half = np.tile([0.05, 0.1, 0.05, 0.0], (n, 1))
    req = np.zeros(len(OBJECT.relations), dtype=bool)
    exp = np.zeros(len(OBJECT.relations), dtype=bool)
    for name, value in required.items():
        req[OBJECT.index(name)], exp[OBJECT.index(name)] = True, value
    return FailureBatch(OBJECT, params, half, OBJECT.thresholds(), req, exp)


# ---- raw quantities <-> parameters ----------------------------------------------------------


def test_a_position_only_library_keeps_todays_arithmetic_bit_for_bit() -> None:
    rows = experiences(50, np.random.default_rng(1))
    params, half = HANDLE_GRASP.parameters_of(rows)
    np.testing.assert_array_equal(params, rows.gripper - centres_of(rows.boxes))
    np.testing.assert_array_equal(half, rows.half_sizes)
    gripper, extra = HANDLE_GRASP.raw_of(params + 0.01, rows)
    np.testing.assert_array_equal(gripper, (params + 0.01) + centres_of(rows.boxes))
    assert extra == {}
    np.testing.assert_array_equal(HANDLE_GRASP.modes_of(rows), rows.mode)


def test_parameters_of_and_raw_of_round_trip_with_an_angle_and_scalars() -> None:
    rng = np.random.default_rng(2)
    n = 40
    gripper_yaw, object_yaw = rng.uniform(-math.pi, math.pi, (2, n))
    rows = experiences(n, rng, gripper_yaw=gripper_yaw, object_yaw=object_yaw)
    params, half = OBJECT.parameters_of(rows)
    np.testing.assert_array_equal(params[:, :3], rows.gripper - centres_of(rows.boxes))
    np.testing.assert_array_equal(half[:, :3], rows.half_sizes)
    assert np.all(half[:, YAW] == 0)
    assert np.all((params[:, YAW] >= -HALF_PI) & (params[:, YAW] < HALF_PI))
    np.testing.assert_allclose(
        np.cos(2 * params[:, YAW]), np.cos(2 * (gripper_yaw - object_yaw)), atol=1e-12
    )
    gripper, extra = OBJECT.raw_of(params, rows)
    np.testing.assert_allclose(gripper, rows.gripper, atol=1e-15)
    assert set(extra) == {"gripper_yaw"}
    assert np.all((extra["gripper_yaw"] >= -math.pi) & (extra["gripper_yaw"] < math.pi))
    back = experiences(
        n, np.random.default_rng(2), gripper_yaw=extra["gripper_yaw"], object_yaw=object_yaw
    )
    np.testing.assert_allclose(OBJECT.parameters_of(back)[0][:, YAW], params[:, YAW], atol=1e-12)

    distance, duration = rng.uniform(0, 0.4, n), rng.uniform(0.2, 3, n)
    pulls = experiences(n, rng, distance=distance, duration=duration)
    params, half = PULL.parameters_of(pulls)
    np.testing.assert_array_equal(params, np.column_stack([distance, duration]))
    assert np.all(half == 0)
    _, extra = PULL.raw_of(params * 2, pulls)
    np.testing.assert_array_equal(extra["duration"], duration * 2)
    with pytest.raises(KeyError, match="gripper_yaw"):
        OBJECT.parameters_of(pulls)


def test_declared_source_columns_are_read() -> None:
    yaw = Parameter.angle("yaw", period=math.pi, source=("palm", "lid"), sigma_anchor=0.1)
    t = Parameter.scalar("t", source="seconds", sigma_anchor=0.1)
    assert yaw.columns == ("palm", "lid") and t.columns == ("seconds",)
    assert Parameter.angle("roll").columns == ("gripper_roll", "object_roll")
    with pytest.raises(ValueError, match="comes from the box"):
        Parameter("x", "position", "m", 0, source=("a",))
    with pytest.raises(ValueError, match="Σ anchor"):
        Parameter.angle("yaw", sigma_anchor=-1.0)


def test_a_mode_rule_makes_each_rows_mode() -> None:
    rng = np.random.default_rng(3)
    rows = experiences(4, rng, distance=[0.1, 0.15, 0.149, 0.3], duration=[1, 1, 1, 1])
    assert PULL.modes_of(rows).tolist() == ["short", "long", "short", "long"]


# ---- relations on angles and scalars --------------------------------------------------------


def yaw_values(yaw) -> dict[str, np.ndarray]:
    yaw = np.asarray(yaw, dtype=float)
    points = np.zeros((len(yaw), 4))
    points[:, YAW] = yaw
    values = OBJECT.evaluate(
        points, np.tile([0.05, 0.1, 0.05, 0], (len(yaw), 1)), OBJECT.thresholds()
    )
    return {
        name: values[:, OBJECT.index(name)]
        for name in ("parallel_along_z", "perpendicular_along_z")
    }


def test_folded_angle_relations_on_their_exact_bounds() -> None:
    below, above = np.nextafter(EPS_YAW, 0), np.nextafter(EPS_YAW, 1)
    par = yaw_values([0.0, below, EPS_YAW, above, -below, -EPS_YAW, -above])["parallel_along_z"]
    assert par.tolist() == [True, True, False, False, True, False, False]
    edge = HALF_PI - EPS_YAW
    perp = yaw_values([edge, np.nextafter(edge, 2), -edge, -np.nextafter(edge, 2)])
    assert perp["perpendicular_along_z"].tolist() == [False, True, False, True]


def test_an_angle_wraps_around_its_period() -> None:
    a = yaw_values([HALF_PI, -HALF_PI, math.pi - 0.1, -0.1, 0.1 + 3 * math.pi, 0.1])
    assert a["perpendicular_along_z"].tolist()[:2] == [True, True]  # the same grasp
    assert a["parallel_along_z"].tolist()[2:] == [True] * 4
    assert wrap(HALF_PI, math.pi) == -HALF_PI
    inside = np.random.default_rng(4).uniform(-HALF_PI, HALF_PI, 1000)
    np.testing.assert_array_equal(wrap(inside, math.pi), inside)  # as they are, bit for bit


def test_scalar_relations_are_half_lines() -> None:
    values = PULL.evaluate(
        np.array([[0.1, 0.99], [0.31, 1.0]]), np.zeros((2, 2)), PULL.thresholds()
    )
    assert values.tolist() == [[True, False], [False, True]]


@pytest.mark.parametrize(
    ("parameter", "anchor"),
    [
        (Parameter.position("x", 0), "zero"),
        (Parameter.angle("yaw", sigma_anchor=0.1), "min"),
        (Parameter.scalar("t", sigma_anchor=0.1), "right"),
    ],
)
def test_anchors_must_fit_the_kind(parameter, anchor) -> None:
    with pytest.raises(LibraryError, match=f"anchor '{anchor}' does not fit"):
        RelationLibrary("bad", (parameter,), (Relation("r", 0, (Bound("<", anchor),), "r"),), ())


def test_an_angles_segments_are_its_window_cut_where_relations_change() -> None:
    batch = object_batch([0.0, 1.5], {"perpendicular_along_z": True})
    seg = axis_segments(
        OBJECT, YAW, batch.half_sizes, batch.thresholds, batch.required, batch.expected
    )
    e = HALF_PI - EPS_YAW
    np.testing.assert_allclose(seg.edges[0], [-HALF_PI, -e, -EPS_YAW, EPS_YAW, e, HALF_PI])
    assert seg.inside[0].tolist() == [True, False, False, False, True]


# ---- the relation -> parameter map ----------------------------------------------------------


class _ReadsAnotherColumn(RelationLibrary):
    """A library that computes its relations in code, reading z for the yaw relations."""

    def evaluate(self, params, half_sizes, thresholds):
        params = np.array(params, dtype=float)
        params[:, YAW] = params[:, 2] * 10
        return super().evaluate(params, half_sizes, thresholds)


def test_the_derived_map_is_the_declared_one() -> None:
    for library in (OBJECT, PULL, HANDLE_GRASP):
        assert derive_parameter_map(library) == tuple(r.parameter for r in library.relations)
        check_parameter_map(library)


def test_a_wrong_declaration_is_a_library_error_naming_the_relation() -> None:
    wrong = _ReadsAnotherColumn(**{f: getattr(OBJECT, f) for f in OBJECT.__dataclass_fields__})
    wrong = _ReadsAnotherColumn(**{**wrong.__dict__, "action": "toy_wrong"})
    with pytest.raises(
        LibraryError, match="parallel_along_z: declared on 'yaw' but depends on 'z'"
    ):
        register(wrong)
    constant = RelationLibrary(
        "toy_constant",
        (Parameter.scalar("t", sigma_anchor=0.1),),
        (Relation("never", 0, (Bound("<", "zero", "t0"), Bound(">", "zero", "t0")), "n"),),
        (),
        {"t0": 1.0},
    )
    with pytest.raises(LibraryError, match="never: declared on 't' but changes with no parameter"):
        register(constant)
    assert register(OBJECT) is OBJECT
    unregister(OBJECT.action)


# ---- diagnosis on a circle --------------------------------------------------------------------


def plain_yaw_runs(batch, sigma, k_max, runs, rng) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm 1 sample by sample on the yaw alone (positions far inside R): per run, D and
    the smallest rotation among the falsifying samples. No disjoint conflict can arise here."""
    found = np.zeros((runs, len(OBJECT.relations)), dtype=bool)
    update = np.full(runs, np.nan)
    x = batch.params[0]
    for r in range(runs):
        s = sigma
        while True:
            samples = np.tile(x, (k_max, 1))
            samples[:, YAW] = wrap(x[YAW] + s * rng.standard_normal(k_max), math.pi)
            violated = batch.violations(samples, np.zeros(k_max, dtype=int))
            hits = violated.any(axis=1)
            if hits.any():
                found[r] = violated.any(axis=0)
                turns = wrap(samples[hits, YAW] - x[YAW], math.pi)
                update[r] = turns[np.argmin(np.abs(turns))]
                break
            s *= 1.05
    return found, update


@pytest.mark.parametrize(
    ("yaw", "required", "sigma"),
    [
        (0.15, {"parallel_along_z": True}, 0.05),
        (-HALF_PI + 0.02, {"perpendicular_along_z": True}, 0.1),  # both sides, across ±π/2
        (1.45, {"perpendicular_along_z": True, "parallel_along_z": False}, 0.6),  # two patterns
    ],
)
def test_the_fast_diagnosis_of_a_yaw_matches_a_plain_algorithm_1(yaw, required, sigma) -> None:
    runs, k_max = 400, 10
    batch = object_batch(np.full(runs, yaw), required)
    search = SearchParams(sigma=(0.01, 0.01, 0.01, sigma), samples=k_max, runs=1, alpha=0.5)
    fast = diagnose_failures(batch, search, streams(runs))
    found, update = plain_yaw_runs(
        batch.take(slice(0, 1)), sigma, k_max, runs, np.random.default_rng(5)
    )

    # Within 4 standard errors of the difference of two independent estimates.
    def close(a: np.ndarray, b: np.ndarray) -> bool:
        error = math.sqrt(np.var(a) / len(a) + np.var(b) / len(b))
        return abs(np.mean(a) - np.mean(b)) <= 4 * error + 1e-3

    fast_update = wrap(fast.falsifying[:, YAW] - yaw, math.pi)
    for j in range(len(OBJECT.relations)):
        assert close(fast.support[:, j], found[:, j]), OBJECT.names[j]
    assert close(fast_update, update)
    assert close(np.abs(fast_update), np.abs(update))
    assert close(fast_update > 0, update > 0)
    assert np.all((fast.falsifying[:, YAW] >= -HALF_PI) & (fast.falsifying[:, YAW] < HALF_PI))


def test_a_yaw_failure_is_diagnosed_and_its_x_f_is_wrapped() -> None:
    batch = object_batch([0.15, -0.17], {"parallel_along_z": True, "in_front_of_x": True})
    search = SearchParams(sigma=(0.005, 0.01, 0.005, 0.087))
    found = diagnose_failures(batch, search, streams(2))
    assert found.relations[:, OBJECT.index("parallel_along_z")].all()
    assert not found.relations[:, OBJECT.index("in_front_of_x")].any()
    assert found.falsifying[0, YAW] >= EPS_YAW and found.falsifying[1, YAW] <= -EPS_YAW
    # At the window's end, half of the rotations go below -π/2: x_f comes back from +π/2.
    edge = object_batch(np.full(40, -HALF_PI), {"perpendicular_along_z": False})
    x_f = diagnose_failures(edge, SearchParams(sigma=(0.01, 0.01, 0.01, 0.05), runs=3), streams(40))
    x_f = x_f.falsifying[:, YAW]
    assert np.all((x_f >= -HALF_PI) & (x_f < HALF_PI)) and (x_f > 1.0).any()
    assert np.all(np.abs(wrap(x_f + HALF_PI, math.pi)) < 0.05)


def test_the_wrapped_normal_is_a_distribution_on_the_window() -> None:
    for sigma in (0.01, 0.5, 2.0, 3.0, 50.0):
        total = _wrapped_mass(-HALF_PI, HALF_PI, 1.2, sigma, math.pi)
        assert total == pytest.approx(1.0, abs=1e-8)


def test_a_scalar_failure_is_diagnosed_on_its_half_line() -> None:
    req = np.array([True, False])
    batch = FailureBatch(
        PULL, [[0.2, 0.9]], np.zeros((1, 2)), PULL.thresholds(), req, [True, False]
    )
    found = diagnose_failures(batch, SearchParams(sigma=(0.02, 0.1)), streams(1))
    assert found.relations[0].tolist() == [True, False]
    assert found.falsifying[0, 1] >= 1.0


# ---- correction on a circle ------------------------------------------------------------------


def correct(batch, diagnosed, method="centre", successes=None):
    falsifying = batch.params.copy()
    return correct_failures(
        batch,
        diagnosed,
        falsifying,
        lambda points: np.ones(len(points)),
        CorrectionParams(method=method),
        streams(len(batch), "correction"),
        successes,
    )


def test_the_centre_correction_turns_the_yaw_to_the_middle_of_its_arc() -> None:
    parallel = object_batch([0.15, -0.19], {"parallel_along_z": True})
    diagnosed = np.zeros((2, len(OBJECT.relations)), dtype=bool)
    diagnosed[:, OBJECT.index("parallel_along_z")] = True
    fixed = correct(parallel, diagnosed)
    assert fixed.ok.all()
    np.testing.assert_allclose(fixed.corrected[:, YAW], 0.0, atol=1e-15)
    np.testing.assert_array_equal(fixed.corrected[:, :3], parallel.params[:, :3])
    # Perpendicular required: the arc crosses ±π/2, its middle is there.
    perpendicular = object_batch([1.0, -0.4, -HALF_PI + 0.1], {"perpendicular_along_z": True})
    fixed = correct(perpendicular, np.zeros((3, len(OBJECT.relations)), dtype=bool))
    assert fixed.ok[:2].all() and fixed.how[:2] == ("from_violation", "from_violation")
    yaw = fixed.corrected[:2, YAW]
    assert np.all((yaw >= -HALF_PI) & (yaw < HALF_PI))
    np.testing.assert_allclose(np.abs(wrap(yaw - HALF_PI, math.pi)), 0.0, atol=1e-12)
    assert not fixed.ok[2]  # nothing diagnosed, nothing violated: no move


def test_the_paper_correction_steps_within_the_period() -> None:
    batch = object_batch(np.full(20, -HALF_PI + 0.15), {"perpendicular_along_z": True})
    diagnosed = np.zeros((20, len(OBJECT.relations)), dtype=bool)
    diagnosed[:, OBJECT.index("perpendicular_along_z")] = True
    falsifying = batch.params.copy()
    falsifying[:, YAW] = -HALF_PI + 0.21  # x_f past the arc's end: the steps go the other way
    fixed = correct_failures(
        batch,
        diagnosed,
        falsifying,
        lambda points: np.ones(len(points)),
        CorrectionParams(method="paper"),
        streams(20, "correction"),
    )
    assert fixed.ok.any()
    yaw = fixed.corrected[fixed.ok, YAW]
    assert np.all((yaw >= -HALF_PI) & (yaw < HALF_PI))
    assert not batch.violations(fixed.corrected[fixed.ok], np.flatnonzero(fixed.ok)).any()
    assert (yaw > 0).any()  # some stepped back across -π/2


# ---- words -----------------------------------------------------------------------------------


def test_explanations_measure_an_angle_on_its_folded_value() -> None:
    diagnosed = np.zeros(len(OBJECT.relations), dtype=bool)
    diagnosed[OBJECT.index("parallel_along_z")] = True
    expected = diagnosed.copy()
    words = {
        explain_diagnosis(
            OBJECT,
            diagnosed,
            expected,
            ~diagnosed & False,
            0,
            params=np.array([0, 0, 0, yaw]),
            half_sizes=np.array([0.05, 0.1, 0.05, 0]),
        )
        for yaw in (0.15, -0.15, math.pi - 0.15)
    }
    assert words == {
        "The gripper was turned within 2.9° of the largest turn off the object's axis."
    }
    violated = diagnosed.copy()
    turned = explain_diagnosis(
        OBJECT,
        diagnosed,
        expected,
        violated,
        0,
        params=np.array([0, 0, 0, 0.76]),
        half_sizes=np.array([0.05, 0.1, 0.05, 0]),
    )
    assert turned == "The gripper was turned 32° off the object's axis."
    moved = explain_correction(np.array([0.01, 0, 0, math.pi - 0.15]), 0.9, OBJECT)
    assert moved == "moved 10 mm forward and turned 8.6° clockwise; predicted success 0.90"
    assert explain_correction(np.array([0, 0.25]), 0.5, PULL) == (
        "moved duration 0.25 s longer; predicted success 0.50"
    )


# ---- Σ anchors and F's scales -----------------------------------------------------------------


def test_sigma_anchors_per_parameter() -> None:
    half = np.tile([0.05, 0.1, 0.05, 0.0], (3, 1))
    assert sigma_anchor(OBJECT, half) == pytest.approx((0.01, 0.02, 0.01, 0.087))
    assert sigma_anchor(HANDLE_GRASP, half[:, :3]) == sigma_anchor(half[:, :3])
    undeclared = RelationLibrary("toy_u", (Parameter.scalar("t"),), (), ())
    with pytest.raises(ValueError, match="'t': a scalar needs a declared Σ anchor"):
        sigma_anchor(undeclared, np.zeros((2, 1)))


def test_f_over_mixed_units_is_fitted_on_scaled_parameters() -> None:
    rng = np.random.default_rng(6)
    params = np.column_stack([rng.normal(0, 0.02, 60), rng.uniform(-HALF_PI, HALF_PI, 60)])
    success = (np.abs(params[:, 1]) < 0.3).astype(float)
    scales = (0.01, 0.087)
    scaled = fit_success_model(params, success, scales=scales)
    plain = fit_success_model(params / np.array(scales), success)
    assert scaled.scales == scales and plain.scales is None
    query = np.column_stack([rng.normal(0, 0.02, 9), rng.uniform(-1, 1, 9)])
    np.testing.assert_array_equal(scaled.predict(query), plain.predict(query / np.array(scales)))
    np.testing.assert_allclose(
        scaled.predict_std(query), plain.predict_std(query / np.array(scales)), rtol=1e-9
    )
    np.testing.assert_array_equal(scaled.successes, params[success >= 0.5])
    sparse = fit_sparse_success_model(
        params, success, scales=scales, hyperparameters=(1.0, 2.0), kernel="paper"
    )
    plain_sparse = fit_sparse_success_model(
        params / np.array(scales), success, hyperparameters=(1.0, 2.0), kernel="paper"
    )
    np.testing.assert_allclose(
        sparse.predict(query), plain_sparse.predict(query / np.array(scales)), atol=1e-9
    )
    np.testing.assert_allclose(sparse.successes * 0, 0)
    assert np.abs(sparse.successes).max(axis=0)[1] < HALF_PI + 1e-12  # in the parameters' units


def test_learning_a_mixed_library_scales_f_and_learns_per_mode() -> None:
    rng = np.random.default_rng(7)
    n = 80
    yaw = rng.uniform(-HALF_PI, HALF_PI, n)
    params = np.column_stack([rng.normal(-0.1, 0.01, n), np.zeros(n), np.zeros(n), yaw])
    half = np.tile([0.05, 0.1, 0.05, 0.0], (n, 1))
    success = np.abs(yaw) < EPS_YAW
    model = learn_model(OBJECT, params, half, success, [""] * n)
    assert model.success_model.scales == model.sigma_anchor
    assert model.sigma_anchor[YAW] == 0.087
    assert model.preconditions[""].values["parallel_along_z"] is True
    handle = learn_model(HANDLE_GRASP, params[:, :3], half[:, :3], success, [""] * n)
    assert handle.success_model.scales is None

    pulls = experiences(n, rng, distance=rng.uniform(0, 0.3, n), duration=rng.uniform(0.5, 2, n))
    pull_params, pull_half = PULL.parameters_of(pulls)
    modes = PULL.modes_of(pulls)
    ok = pull_params[:, 1] >= 1.0
    model = learn_model(PULL, pull_params, pull_half, ok, modes.tolist())
    assert set(model.preconditions) == {"short", "long"}
    assert model.preconditions["short"].values["short_motion"] is False
