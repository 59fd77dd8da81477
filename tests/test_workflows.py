"""The commands' workflows, called directly in core on experiences in memory (no files, no CLI).

The experiences are a simulated session of the world in ``core.world`` (its ground truth known),
built into ``Experiences`` by hand here.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from execmodel.core import workflows as W
from execmodel.core.correction import CorrectionParams
from execmodel.core.errors import DataError
from execmodel.core.experiences import Experiences, concatenate_rows, episode_key, stream_keys
from execmodel.core.settings import SearchParams, SettingError
from execmodel.core.world import simulate_session

N = 160
FAST = W.SearchOptions(runs=8, samples=60, max_expansions=60)


def _experiences(n: int = N, seed: int = 3, action: str = "grasp_handle") -> Experiences:
    session = simulate_session(n, seed, None, None)
    boxes = np.asarray(session.handles.detected_boxes, dtype=float)
    success = np.asarray(session.outcomes.success, dtype=bool)
    return Experiences(
        episode_id=np.array([f"sim-{i:05d}" for i in range(n)], dtype=object),
        stamp=(10**18 + np.arange(n, dtype=np.int64) * 10**9).astype("datetime64[ns]"),
        action=np.full(n, action, dtype=object),
        object_type=np.full(n, "DrawerHandle", dtype=object),
        gripper=np.asarray(session.commanded, dtype=float),
        boxes=boxes,
        success=success,
        labelled=np.ones(n, dtype=bool),
        mode=np.full(n, "", dtype=object),
        failure_relations=tuple(
            None if ok else tuple(rels)
            for ok, rels in zip(success, session.outcomes.failure_relations, strict=True)
        ),
        synthetic=np.zeros(n, dtype=bool),
        source_episode_id=np.full(n, None, dtype=object),
        source=np.full(n, "day.parquet", dtype=object),
    )


@pytest.fixture(scope="module")
def experiences() -> Experiences:
    return _experiences()


@pytest.fixture(scope="module")
def learned(experiences):
    library = W.library_of(experiences)
    return W.learn(experiences, library)


def test_learn_uses_the_labelled_real_experiences(experiences, learned) -> None:
    assert len(learned.labelled) == N
    assert learned.model.action == "grasp_handle"
    assert learned.model.success_model.n_experiences == N


def test_of_action_leaves_out_other_actions_and_counts_them(experiences) -> None:
    mixed = _concat(experiences, _experiences(20, 4, "place_object"))
    selected = W.of_action(mixed, "grasp_handle")
    assert len(selected.rows) == N and selected.left_out == {"place_object": 20}
    with pytest.raises(DataError) as error:
        W.of_action(_experiences(5, 4, "place_object"), "grasp_handle")
    assert error.value.source == "day.parquet" and "place_object" in error.value.problem


def test_library_of_names_the_unknown_action_and_several_actions(experiences) -> None:
    with pytest.raises(DataError, match="place_object"):
        W.library_of(_experiences(5, 4, "place_object"), "grasp_handle")
    mixed = _concat(experiences, _experiences(5, 4, "place_object"))
    with pytest.raises(DataError, match="several actions .grasp_handle, place_object.: choose"):
        W.library_of(mixed)


def test_search_settings_take_the_models_tuned_values_unless_given(learned) -> None:
    from execmodel.core.model import SearchDefaults

    model = learned.model
    plain = W.search_settings(model)
    assert plain.sigma == tuple(model.sigma_anchor) and plain.alpha == SearchParams.alpha
    tuned = replace(model, search=SearchDefaults(sigma=(0.01, 0.02, 0.03), alpha=0.6))
    assert W.search_settings(tuned).sigma == (0.01, 0.02, 0.03)
    assert W.search_settings(tuned).alpha == 0.6
    given = W.search_settings(tuned, W.SearchOptions(alpha=0.9, sigma_ratio=2.0))
    assert given.alpha == 0.9
    assert given.sigma == tuple(2.0 * s for s in model.sigma_anchor)
    with pytest.raises(SettingError) as error:
        W.search_settings(model, W.SearchOptions(runs=0))
    assert error.value.field == "runs"


def test_a_failures_diagnosis_does_not_depend_on_the_others(experiences, learned) -> None:
    """Each failure's stream is keyed by its stamp and id: half the failures alone get the rows
    they get among all."""
    model = learned.model
    everything = W.diagnose(model, experiences, FAST, seed=5)
    failed = np.flatnonzero(experiences.failed)
    half = experiences.take(failed[::2])
    alone = W.diagnose(model, half, FAST, seed=5)
    rows = np.arange(len(everything.failures))[::2]
    assert np.array_equal(alone.diagnoses.relations, everything.diagnoses.relations[rows])
    assert np.array_equal(alone.diagnoses.falsifying, everything.diagnoses.falsifying[rows])


def test_nightly_is_the_composition_of_learn_diagnose_correct_retrain(experiences) -> None:
    library = W.library_of(experiences)
    night = W.nightly(experiences, library, seed=2)
    model = W.learn(experiences, library).model
    found = W.diagnose(model, experiences, W.PAPER_SEARCH, seed=2)
    assert np.array_equal(night.diagnosed.diagnoses.relations, found.diagnoses.relations)
    moved = found.diagnoses.relations | (found.diagnoses.support > 0.2)
    fixed = W.correct_logged(model, found.failures, moved, found.diagnoses.falsifying, None, seed=2)
    assert np.array_equal(night.corrected.corrections.corrected, fixed.corrected)
    assert night.retrained.success_model.n_experiences == N + int(fixed.ok.sum())


def test_correct_from_given_diagnoses_uses_them(experiences, learned) -> None:
    model = learned.model
    found = W.diagnose(model, experiences, FAST, seed=1)
    given = (found.diagnoses.relations, found.diagnoses.falsifying)
    done = W.correct(model, experiences, CorrectionParams(), seed=1, given=lambda f: given)
    assert np.array_equal(done.diagnosed, given[0])
    assert len(done.words) == len(found.failures)
    assert all(
        word.startswith("moved")
        for word, ok in zip(done.words, done.corrections.ok, strict=True)
        if ok
    )


def test_retrain_needs_synthetic_experiences(experiences, learned) -> None:
    with pytest.raises(DataError, match="no synthetic experiences"):
        W.retrain(learned.model, experiences)


def test_annotated_failures_name_the_row_of_an_unknown_relation(experiences, learned) -> None:
    model = learned.model
    failures = W.logged_failures(experiences, model)
    kept, truth = W.annotated_failures(failures, model.library)
    assert len(kept) == len(failures) and truth.any(axis=1).all()
    relations = list(experiences.failure_relations)
    first = int(np.flatnonzero(experiences.failed)[0])
    relations[first] = ("sideways",)
    bad = replace(experiences, failure_relations=tuple(relations))
    with pytest.raises(DataError, match="unknown relation 'sideways'") as error:
        W.annotated_failures(W.logged_failures(bad, model), model.library)
    assert error.value.source == "day.parquet"


def test_score_flags_the_preconditions_and_measures_F(experiences, learned) -> None:
    scores = W.score(learned.model, experiences)
    assert scores.holds.shape == (N,) and scores.auc is not None and 0.5 < scores.auc <= 1.0


def test_stream_keys_ignore_a_recordings_start_in_the_id() -> None:
    assert episode_key("grasps-20260210T140014-00001") == "grasps-00001"
    assert episode_key("grasps-1a2b3c4d-00001") == "grasps-00001"
    assert episode_key("handle_grasps-00003") == "handle_grasps-00003"
    e = _experiences(4)
    renamed = replace(
        e, episode_id=np.array([f"sim-20260210T140014-{i:05d}" for i in range(4)], dtype=object)
    )
    assert stream_keys(e) == stream_keys(renamed)


def _concat(a: Experiences, b: Experiences) -> Experiences:
    merged = concatenate_rows([a, b])
    ids = np.array([f"e{i}" for i in range(len(merged))], dtype=object)
    return replace(merged, episode_id=ids)


def test_a_column_the_mode_rule_needs_is_a_data_error_naming_the_file() -> None:
    """A pull's modes come from its distance: rows without it are bad data, not a KeyError."""
    from execmodel.core import world_pull
    from execmodel.core.pull import PULL

    session = world_pull.simulate_session(5, 1, None)
    rows = world_pull.session_experiences(session, 0, 10**9, "p")
    rows = replace(rows, extra={}, source=np.full(len(rows), "p.parquet", dtype=object))
    with pytest.raises(DataError) as raised:
        W.modes_of(PULL, rows)
    assert raised.value.source == "p.parquet" and "'distance'" in raised.value.problem
    assert "the pull action needs it" in raised.value.problem
