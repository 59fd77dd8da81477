"""Core science on hand-computed cases: relations, entropy, diagnosis, correction, model."""

from __future__ import annotations

import numpy as np
import pytest
from execmodel.core.batch import FailureBatch
from execmodel.core.correction import NO_DIAGNOSIS, CorrectionParams, correct_failures
from execmodel.core.diagnosis import SearchParams, diagnose_failures
from execmodel.core.handle_grasp import HANDLE_GRASP, PAPER_PRECONDITIONS
from execmodel.core.model import learn_model, retrain_model, sigma_anchor
from execmodel.core.preconditions import PreconditionSet, learn_preconditions, relation_entropy
from execmodel.core.relations import (
    Bound,
    Relation,
    RelationLibrary,
    centres_of,
    half_sizes_of,
    positions,
)
from execmodel.core.streams import FailureStreams
from execmodel.core.success_model import fit_success_model

EPS = {"eps": 0.05}
# A handle box 3 cm deep, 12 cm wide, 2 cm high, centred at (0.6, 0.0, 0.7).
BOX = np.array([[0.585, -0.06, 0.69, 0.615, 0.06, 0.71]])
HALF = half_sizes_of(BOX)
CENTRE = centres_of(BOX)
SIGMA = (0.003, 0.012, 0.002)  # 10% of the box size


def relations_at(gripper: list[float]) -> dict[str, bool]:
    params = np.array([gripper]) - CENTRE
    values = HANDLE_GRASP.evaluate(params, HALF, EPS)[0]
    return dict(zip(HANDLE_GRASP.names, values.tolist(), strict=True))


def paper_masks(n: int = 1) -> tuple[np.ndarray, np.ndarray]:
    required, expected = PreconditionSet(PAPER_PRECONDITIONS).masks(HANDLE_GRASP)
    return np.tile(required, (n, 1)), np.tile(expected, (n, 1))


@pytest.mark.parametrize(
    ("gripper", "true_relations"),
    [
        # 2.5 cm in front of the front face, centred: a good grasp.
        ([0.560, 0.0, 0.70], {"in_front_of_x", "centered_along_y", "centered_along_z"}),
        # 8 cm in front: also far in front.
        (
            [0.505, 0.0, 0.70],
            {"in_front_of_x", "far_in_front_of_x", "centered_along_y", "centered_along_z"},
        ),
        # Inside the box along x: centred on it along x (box half depth < eps).
        ([0.600, 0.0, 0.70], {"centered_along_x", "centered_along_y", "centered_along_z"}),
        # Behind the box.
        ([0.630, 0.0, 0.70], {"behind_x", "centered_along_y", "centered_along_z"}),
        # Left of the box (y > max y) and right of it (y < min y).
        ([0.560, 0.07, 0.70], {"in_front_of_x", "behind_y", "centered_along_z"}),
        ([0.560, -0.07, 0.70], {"in_front_of_x", "in_front_of_y", "centered_along_z"}),
        # Inside the box along y (half width 6 cm) but more than eps from its centre.
        ([0.560, 0.055, 0.70], {"in_front_of_x", "centered_along_z"}),
        # Above and below.
        ([0.560, 0.0, 0.72], {"in_front_of_x", "centered_along_y", "above"}),
        ([0.560, 0.0, 0.68], {"in_front_of_x", "centered_along_y", "below"}),
    ],
)
def test_relations_on_hand_computed_boxes(gripper, true_relations) -> None:
    values = relations_at(gripper)
    assert {name for name, v in values.items() if v} == true_relations


def test_centered_along_y_needs_to_be_within_eps_of_the_centre() -> None:
    wide = np.array([[0.585, -0.15, 0.69, 0.615, 0.15, 0.71]])  # 30 cm wide
    params = np.array([[-0.04, 0.10, 0.0], [-0.04, 0.04, 0.0]])
    values = HANDLE_GRASP.evaluate(params, half_sizes_of(wide), EPS)
    j = HANDLE_GRASP.index("centered_along_y")
    assert values[:, j].tolist() == [False, True]


def test_thresholds_are_configurable() -> None:
    params = np.array([[-0.015 - 0.03, 0.0, 0.0]])  # 3 cm in front of the front face
    j = HANDLE_GRASP.index("far_in_front_of_x")
    assert not HANDLE_GRASP.evaluate(params, HALF, {"eps": 0.05})[0, j]
    assert HANDLE_GRASP.evaluate(params, HALF, {"eps": 0.02})[0, j]
    with pytest.raises(KeyError):
        HANDLE_GRASP.thresholds({"nonsense": 1.0})


def test_library_rejects_groups_across_parameters() -> None:
    with pytest.raises(ValueError, match="spans several parameters"):
        RelationLibrary(
            action="bad",
            parameters=positions("xy"),
            relations=(
                Relation("a", 0, (Bound("<", "min"),), "a"),
                Relation("b", 1, (Bound("<", "min"),), "b"),
            ),
            disjoint_groups=(("a", "b"),),
        )


def test_entropy_learner_on_a_hand_made_table() -> None:
    names = HANDLE_GRASP.names
    n = 20
    values = np.zeros((n, len(names)), dtype=bool)
    values[:, names.index("in_front_of_x")] = True  # always true in successes: entropy 0
    values[:10, names.index("behind_y")] = True  # half the time: entropy 1 bit
    values[:1, names.index("above")] = True  # 1 in 20: entropy 0.286 bits, above 0.1
    success = np.ones(n, dtype=bool)
    bits = relation_entropy(values)
    assert bits[names.index("in_front_of_x")] == pytest.approx(0.0)
    assert bits[names.index("behind_y")] == pytest.approx(1.0)
    assert bits[names.index("above")] == pytest.approx(0.2864, abs=1e-4)
    learned = learn_preconditions(HANDLE_GRASP, values, success, [""] * n)
    pre = learned[""].values
    assert pre["in_front_of_x"] is True
    assert pre["below"] is False  # never true: a precondition with value 0
    assert "behind_y" not in pre and "above" not in pre


def test_entropy_learner_uses_only_successes_and_one_set_per_mode() -> None:
    names = HANDLE_GRASP.names
    values = np.zeros((6, len(names)), dtype=bool)
    values[:3, names.index("above")] = True  # mode "top": above in every success
    success = np.array([True, True, False, True, True, False])
    values[2, names.index("below")] = True  # a failure: must not matter
    modes = ["top", "top", "top", "side", "side", "side"]
    learned = learn_preconditions(HANDLE_GRASP, values, success, modes)
    assert learned["top"].values["above"] is True
    assert learned["side"].values["above"] is False
    assert learned["top"].values["below"] is False


def diagnose(gripper: list[list[float]], seed: int = 0, **search):
    params = np.array(gripper) - CENTRE
    required, expected = paper_masks(len(params))
    return diagnose_failures(
        FailureBatch(
            HANDLE_GRASP, params, np.tile(HALF, (len(params), 1)), EPS, required, expected
        ),
        SearchParams(sigma=SIGMA, **search),
        FailureStreams.numbered(seed, len(params)),
    )


def found(d, i: int = 0) -> set[str]:
    return {HANDLE_GRASP.names[j] for j in np.flatnonzero(d.relations[i])}


def test_grasp_8cm_in_front_is_diagnosed_far_in_front() -> None:
    d = diagnose([[0.585 - 0.08, 0.0, 0.70]])
    assert found(d) == {"far_in_front_of_x"}
    assert d.support[0, HANDLE_GRASP.index("far_in_front_of_x")] == 1.0
    assert d.already_violated[0, HANDLE_GRASP.index("far_in_front_of_x")]
    # x_f keeps far_in_front_of_x true: it stays more than eps in front.
    assert d.falsifying[0, 0] + CENTRE[0, 0] < 0.585 - 0.05


def test_grasp_2cm_under_is_diagnosed_below_and_not_centred() -> None:
    d = diagnose([[0.560, 0.0, 0.69 - 0.02]])
    assert found(d) == {"below", "centered_along_z"}
    assert d.expansions[0] == 0


def test_grasp_just_inside_the_bottom_edge_is_diagnosed_below() -> None:
    # 1 mm above the bottom of the box (0.5 σ): not violated yet, but close to it.
    d = diagnose([[0.560, 0.0, 0.691]])
    assert "below" in found(d)
    assert "above" not in found(d)
    assert not d.already_violated[0].any()
    # x_f lies below the box: it falsifies "below = 0".
    assert d.falsifying[0, 2] + CENTRE[0, 2] < 0.69


def test_comfortable_grasp_needs_expansions_and_is_bounded() -> None:
    d = diagnose([[0.560, 0.0, 0.70]], max_expansions=200)
    assert d.expansions[0] > 0
    bounded = diagnose([[0.560, 0.0, 0.70]], max_expansions=0, runs=20)
    assert bounded.exhausted_runs[0] == 20
    assert not bounded.found[0]


def test_disjoint_group_rule_removes_both_relations() -> None:
    # A search region much taller than the handle: above and below are both found in the first
    # round and leave D together whenever both are in it; centered_along_z (diagnosed false,
    # in no conflict) stays. A later sample may bring one of them back, never both.
    params = np.array([[0.560, 0.0, 0.70]]) - CENTRE
    required, expected = paper_masks()
    d = diagnose_failures(
        FailureBatch(HANDLE_GRASP, params, HALF, EPS, required, expected),
        SearchParams(sigma=(0.0005, 0.0005, 0.05), samples=200, runs=50),
        FailureStreams.numbered(1, 1),
    )
    assert found(d) == {"centered_along_z"}
    assert d.support[0, HANDLE_GRASP.index("centered_along_z")] == 1.0
    above = d.support[0, HANDLE_GRASP.index("above")]
    below = d.support[0, HANDLE_GRASP.index("below")]
    assert above + below <= 1.0  # never both at the end of a run
    assert 0 < above < 0.8 and 0 < below < 0.8


def test_same_seed_same_diagnoses_different_seed_differs() -> None:
    grasps = [[0.560, 0.0, 0.691], [0.560, 0.055, 0.705], [0.50, 0.0, 0.70]]
    a, b, c = diagnose(grasps, seed=4), diagnose(grasps, seed=4), diagnose(grasps, seed=5)
    np.testing.assert_array_equal(a.support, b.support)
    np.testing.assert_array_equal(a.falsifying, b.falsifying)
    assert not np.array_equal(a.falsifying, c.falsifying)


def test_search_params_are_validated() -> None:
    with pytest.raises(ValueError):
        SearchParams(sigma=(0.0, 1.0, 1.0))
    with pytest.raises(ValueError):
        SearchParams(sigma=SIGMA, alpha=1.0)
    with pytest.raises(ValueError):
        SearchParams(sigma=SIGMA, samples=0)


def test_correction_moves_away_from_x_f_and_satisfies_the_preconditions() -> None:
    grasps = np.array([[0.560, 0.0, 0.691], [0.560, -0.058, 0.70]]) - CENTRE
    required, expected = paper_masks(2)
    d = diagnose((grasps + CENTRE).tolist())
    model = fit_success_model(
        np.array([[-0.04, 0.0, 0.0], [-0.04, 0.0, -0.01], [-0.08, 0.0, 0.0], [-0.04, -0.06, 0.0]]),
        np.array([1.0, 0.0, 0.0, 0.0]),
    )
    c = correct_failures(
        FailureBatch(HANDLE_GRASP, grasps, np.tile(HALF, (2, 1)), EPS, required, expected),
        d.relations,
        d.falsifying,
        model.predict,
        CorrectionParams(kappa=2, candidates=10, method="paper"),
        FailureStreams.numbered(0, 2),
    )
    assert c.ok.all()
    delta_f = d.falsifying - grasps
    step = c.corrected - grasps
    moved = np.abs(delta_f) > 0
    # Every moved parameter goes the opposite way of x_f, and the rest stay put.
    assert np.all(np.sign(step[moved]) == -np.sign(delta_f[moved]))
    assert np.all(step[~moved] == 0)
    values = HANDLE_GRASP.evaluate(c.corrected, np.tile(HALF, (2, 1)), EPS)
    assert not np.any(required & (values != expected))
    np.testing.assert_allclose(c.predicted_success, model.predict(c.corrected))


def test_correction_scores_the_corrected_point_not_the_step() -> None:
    # F is high near the good grasp (x_rel = -0.04) and zero near the origin, so scoring the
    # step Q instead of x + Q (the published bug) would pick a different candidate.
    grasp = np.array([[-0.04, 0.0, -0.0095]])
    required, expected = paper_masks()
    xs = np.linspace(-0.06, -0.02, 9)
    train = np.array([[x, 0.0, z] for x in xs for z in (-0.004, 0.0, 0.004)])
    model = fit_success_model(
        np.vstack([train, [[0.0, 0.0, 0.0]]]), np.r_[np.ones(len(train)), 0.0]
    )
    diagnosed = np.zeros((1, len(HANDLE_GRASP.names)), dtype=bool)
    diagnosed[0, HANDLE_GRASP.index("below")] = True
    falsifying = grasp + np.array([[0.0, 0.0, -0.002]])
    c = correct_failures(
        FailureBatch(HANDLE_GRASP, grasp, HALF, EPS, required, expected),
        diagnosed,
        falsifying,
        model.predict,
        CorrectionParams(kappa=2, candidates=50, method="paper"),
        FailureStreams.numbered(3, 1),
    )
    assert c.ok[0]
    # The best-scoring candidate by F(x + Q), re-derived from the failure's own stream.
    rng = FailureStreams.numbered(3, 1).generator(0)
    draws = rng.gamma(2.0, 1.0, size=(50, 3))[:, 2] * 0.002
    candidates = np.tile(grasp, (50, 1))
    candidates[:, 2] += draws
    values = HANDLE_GRASP.evaluate(candidates, np.tile(HALF, (50, 1)), EPS)
    ok = ~np.any(required & (values != expected), axis=1)
    scores = np.where(ok, model.predict(candidates), -np.inf)
    np.testing.assert_allclose(c.corrected[0], candidates[np.argmax(scores)])


def test_no_diagnosis_means_no_correction() -> None:
    grasp = np.array([[-0.04, 0.0, 0.0]])
    required, expected = paper_masks()
    model = fit_success_model(np.array([[-0.04, 0, 0], [0.0, 0, 0]]), np.array([1.0, 0.0]))
    c = correct_failures(
        FailureBatch(HANDLE_GRASP, grasp, HALF, EPS, required, expected),
        np.zeros((1, len(HANDLE_GRASP.names)), dtype=bool),
        grasp,
        model.predict,
        CorrectionParams(),
        FailureStreams.numbered(0, 1),
    )
    assert not c.ok[0]
    assert c.reason[0] == NO_DIAGNOSIS
    assert np.isnan(c.corrected[0]).all()


def test_kappa_is_validated() -> None:
    with pytest.raises(ValueError):
        CorrectionParams(kappa=0.5)


def test_success_model_predictions_are_clipped_and_learned() -> None:
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.05, 0.05, size=(60, 3))
    y = (np.abs(x[:, 2]) < 0.02).astype(float)
    model = fit_success_model(x, y)
    p = model.predict(rng.uniform(-0.2, 0.2, size=(500, 3)))
    assert np.all((p >= 0) & (p <= 1))
    assert model.predict(np.array([[0.0, 0.0, 0.0]]))[0] > 0.5
    assert model.predict(np.array([[0.0, 0.0, 0.045]]))[0] < 0.5


def test_learn_and_retrain_model() -> None:
    rng = np.random.default_rng(1)
    half = np.tile(HALF, (40, 1))
    params = np.column_stack(
        [rng.uniform(-0.06, -0.02, 40), rng.uniform(-0.05, 0.05, 40), rng.uniform(-0.01, 0.01, 40)]
    )
    success = params[:, 0] > -0.045
    model = learn_model(HANDLE_GRASP, params, half, success, [""] * 40)
    assert model.preconditions[""].values["in_front_of_x"] is True
    # Every success is within eps of the centre along y: centered_along_y is learned, and the
    # 10 cm band it leaves y, narrower than the 12 cm handle, anchors Σ_y; x and z keep 10% of
    # the box (a 5 cm reach band, a 2 cm high handle).
    assert model.preconditions[""].values["centered_along_y"] is True
    assert model.sigma_anchor == pytest.approx((SIGMA[0], 0.01, SIGMA[2]))
    assert sigma_anchor(half) == pytest.approx(SIGMA)
    # F measures the handle grasp from the box (success_model.frame): retraining needs the
    # half sizes of the failures' and corrections' boxes.
    halves = {"failed_half_sizes": HALF, "synthetic_half_sizes": HALF}
    new = retrain_model(model, params[~success][:3], params[success][:2], **halves)
    # The three failures are already in the training set: only the two corrections are added.
    assert len(new.success_model.train_success) == 40 + 2
    unseen = np.array([[-0.05, 0.0, 0.0]])
    again = retrain_model(model, unseen, params[success][:2], **halves)
    assert len(again.success_model.train_success) == 43
    only = retrain_model(
        model, params[~success][:3], params[success][:2], only_corrections=True, **halves
    )
    assert only.success_model.train_success.tolist() == [0, 0, 0, 1, 1]
    assert only.preconditions == model.preconditions


def test_given_preconditions_replace_the_learned_ones() -> None:
    params = np.array([[-0.04, 0.0, 0.0], [-0.03, 0.01, 0.0], [-0.09, 0.0, 0.0]])
    given = {"": PreconditionSet({"above": True})}
    model = learn_model(
        HANDLE_GRASP,
        params,
        np.tile(HALF, (3, 1)),
        np.array([True, True, False]),
        [""] * 3,
        preconditions=given,
    )
    assert model.preconditions == given


def test_runs_times_search_rounds_is_bounded() -> None:
    """One failure's runs are never split between chunks, so n × (max_expansions + 1) is
    bounded: memory then has a bound whatever the settings."""
    SearchParams(sigma=SIGMA, runs=1000, max_expansions=1999)  # 2,000,000 cells: allowed
    with pytest.raises(ValueError, match="runs"):
        SearchParams(sigma=SIGMA, runs=1000, max_expansions=2000)


@pytest.mark.parametrize(
    ("kind", "values", "field"),
    [
        ("search", {"samples": 0}, "samples"),
        ("search", {"samples": 2.5}, "samples"),  # k_max is a whole number
        ("search", {"alpha": 1.0}, "alpha"),
        ("search", {"expansion": float("nan")}, "expansion"),
        ("correction", {"kappa": 0.5}, "kappa"),
        ("correction", {"method": "nearest"}, "method"),
    ],
)
def test_settings_errors_name_their_field(kind: str, values: dict, field: str) -> None:
    """Each field's bounds are declared once; an error carries the field (the command line
    turns it into the option's name)."""
    from execmodel.core.settings import CorrectionParams, SettingError

    with pytest.raises(SettingError) as raised:
        if kind == "search":
            SearchParams(sigma=SIGMA, **values)
        else:
            CorrectionParams(**values)
    assert raised.value.field == field and str(raised.value).startswith(field)
