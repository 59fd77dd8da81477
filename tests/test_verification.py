"""The promotion gate's parts, on numbers worked by hand, and the gate on simulated sessions: a
model retrained on flipped outcomes is refused, one learned from more clean data is promoted."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from execmodel.core.actions import action_library
from execmodel.core.errors import DataError
from execmodel.core.experiences import concatenate_rows
from execmodel.core.settings import SettingError
from execmodel.core.verification import (
    GateThresholds,
    HeldOutScores,
    calibration_error,
    gate_reasons,
    held_out_scores,
    lost_preconditions,
    precondition_changes,
)
from execmodel.core.workflows import learn, simulated_session, verify


def test_calibration_error_weights_each_bin_by_its_size():
    # Bin [0.2, 0.3): predictions 0.25 ×4, one success: gap |0.25 - 0.25| = 0.
    # Bin [0.9, 1.0]: predictions 0.95 ×2 and 1.0, no success: gap 0.9667, weight 3/7.
    predicted = np.array([0.25, 0.25, 0.25, 0.25, 0.95, 0.95, 1.0])
    outcome = np.array([1, 0, 0, 0, 0, 0, 0], dtype=bool)
    assert calibration_error(predicted, outcome) == pytest.approx((0.95 + 0.95 + 1.0) / 7)
    assert calibration_error(np.array([0.0, 1.0]), np.array([False, True])) == 0.0
    assert math.isnan(calibration_error(np.array([]), np.array([], dtype=bool)))


def test_held_out_scores_count_an_attempt_outside_r_as_predicted_to_fail():
    success = np.array([0.9, 0.9, 0.2, 0.8])
    holds = np.array([True, False, True, True])
    outcome = np.array([True, True, False, False])
    scores = held_out_scores(success, holds, outcome)
    # Predicted: 0.9, 0 (R false), 0.2, 0.8; the successes rank 1st and 4th of 4.
    assert scores.auc == pytest.approx(0.5)
    assert scores.brier == pytest.approx((0.1**2 + 1.0 + 0.2**2 + 0.8**2) / 4)
    assert scores.rejected_successes == pytest.approx(0.5)  # the one outside R


def test_precondition_changes_per_mode():
    new = {"default": {"in_front_of_x": True, "above": False}, "fast": {"above": True}}
    current = {"default": {"in_front_of_x": True, "centered_along_z": True}}
    changes = precondition_changes(new, current)
    assert [(c.mode, c.added, c.removed) for c in changes] == [
        ("default", ("above=0",), ("centered_along_z=1",)),
        ("fast", ("above=1",), ()),
    ]
    assert precondition_changes(current, current) == ()


def test_a_precondition_is_lost_only_when_it_held_for_every_success_of_its_mode():
    names = ["a", "b"]
    values = np.array([[True, True], [True, False], [False, False]])
    outcome = np.array([True, True, False])
    modes = ["m", "m", "m"]
    current = {"m": {"a": True, "b": True}}
    # a held for both successes (the failure does not count); b did not.
    assert lost_preconditions({"m": {}}, current, names, values, modes, outcome) == ("a=1 (m)",)
    # Kept with the same value: not lost; with the other value: lost.
    assert lost_preconditions({"m": {"a": True}}, current, names, values, modes, outcome) == ()
    assert lost_preconditions({"m": {"a": False}}, current, names, values, modes, outcome) == (
        "a=1 (m)",
    )
    # A mode without held-out successes says nothing.
    assert lost_preconditions({}, current, names, values, modes, ~outcome) == ()


def _scores(auc, ece):
    return HeldOutScores(auc=auc, brier=0.1, calibration_error=ece, rejected_successes=0.0)


def test_gate_reasons_at_and_past_each_threshold():
    limits = GateThresholds(auc_drop=0.02, calibration_rise=0.02, max_rejected=0.05)
    same = _scores(0.90, 0.05)
    assert gate_reasons(_scores(0.88, 0.07), same, 0.05, (), (0.80, 0.85), limits) == ()
    reasons = gate_reasons(_scores(0.87, 0.08), same, 0.06, ("a=1 (m)",), (0.79, 0.85), limits)
    assert len(reasons) == 5
    assert reasons[0].startswith("held-out AUC fell from 0.900 to 0.870")
    assert reasons[1].startswith("calibration error rose from 0.050 to 0.080")
    assert "6.0% of the recorded successes" in reasons[2]
    assert "a=1 (m)" in reasons[3]
    assert reasons[4].startswith("simulated closed-loop success fell from 0.850 to 0.790")
    # Without both outcomes there is no AUC to compare: no reason from it.
    assert gate_reasons(_scores(None, 0.05), same, 0.0, (), None, limits) == ()


@pytest.mark.parametrize("field", ["auc_drop", "calibration_rise", "max_rejected"])
def test_thresholds_are_shares(field):
    with pytest.raises(SettingError, match=field):
        GateThresholds(**{field: 1.5})


def _session(seed: int, episodes: int):
    return simulated_session("grasp_handle", episodes, seed, None, None, 0, f"s{seed}")[0]


@pytest.fixture(scope="module")
def sessions():
    return _session(101, 100), _session(102, 200), _session(103, 400)


@pytest.fixture(scope="module")
def current(sessions):
    """The model in use: learned from the first session."""
    return learn(sessions[0], action_library("grasp_handle")).model


def test_the_gate_refuses_a_model_retrained_on_flipped_outcomes(sessions, current):
    first, second, held_out = sessions
    library = action_library("grasp_handle")
    flipped = replace(second, success=~second.success)
    bad = learn(concatenate_rows([first, flipped]), library).model
    verdict = verify(bad, current, held_out)
    assert not verdict.promote
    assert any(reason.startswith("held-out AUC fell") for reason in verdict.reasons)
    assert verdict.attempts == len(held_out)
    assert verdict.successes == int(held_out.success.sum())


def test_the_gate_promotes_a_model_learned_from_more_clean_data(sessions, current):
    first, second, held_out = sessions
    library = action_library("grasp_handle")
    better = learn(concatenate_rows([first, second]), library).model
    verdict = verify(better, current, held_out)
    assert verdict.promote, verdict.reasons
    assert verdict.new.auc >= verdict.current.auc - 0.02


def test_models_of_different_actions_are_not_compared(sessions, current):
    _, _, held_out = sessions
    objects = simulated_session("grasp_object", 200, 5, None, None, 0, "o")[0]
    other = learn(objects, action_library("grasp_object")).model
    with pytest.raises(DataError, match="different actions"):
        verify(other, current, held_out)


def test_logs_without_outcomes_are_refused(sessions, current):
    _, _, held_out = sessions
    unlabelled = replace(held_out, labelled=np.zeros(len(held_out), dtype=bool))
    with pytest.raises(DataError, match="no recorded grasp_handle attempt with an outcome"):
        verify(current, current, unlabelled)
