"""The search region of the object grasp: Σ anchors from the band the preconditions leave a
position, and failures of the yaw alone blamed on the yaw alone."""

from __future__ import annotations

import numpy as np
import pytest
from execmodel.core import world_object
from execmodel.core.batch import FailureBatch
from execmodel.core.diagnosis import diagnose_failures
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.core.model import learn_model, precondition_extents, sigma_anchor
from execmodel.core.object_grasp import GRASP_OBJECT, YAW_SIGMA_ANCHOR
from execmodel.core.preconditions import PreconditionSet
from execmodel.core.settings import SearchParams
from execmodel.core.streams import FailureStreams

PAPER = {"": PreconditionSet(dict(GRASP_OBJECT.paper_preconditions))}
#: Half sizes (x, y, z, yaw) of a box 10 cm deep, 6 cm wide and 12 cm high, metres.
OBJECT_HALF = (0.05, 0.03, 0.06, 0.0)


def anchors(library, half: np.ndarray, preconditions=PAPER) -> tuple[float, ...]:
    modes = [""] * len(half)
    extents = precondition_extents(library, half, library.thresholds(), preconditions, modes)
    return sigma_anchor(library, half, extents)


def test_a_position_confined_to_a_band_narrower_than_its_box_is_anchored_on_the_band() -> None:
    half = np.tile(OBJECT_HALF, (4, 1))
    # x: the 5 cm reach band in front of the face (in_front_of_x, not far_in_front_of_x);
    # y: nothing bounds it but the box (in_front_of_y and behind_y false); z: within eps = 5 cm
    # of the centre, narrower than the 12 cm box; the yaw: its declared anchor.
    assert anchors(GRASP_OBJECT, half) == pytest.approx((0.005, 0.006, 0.01, YAW_SIGMA_ANCHOR))
    # Without far_in_front_of_x nothing bounds x on the far side: the box's depth again.
    loose = {"": PreconditionSet({"in_front_of_x": True, "centered_along_z": True})}
    assert anchors(GRASP_OBJECT, half, loose)[:2] == pytest.approx((0.01, 0.006))


def test_a_handle_thinner_than_the_reach_band_keeps_the_papers_anchor_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    # 2-4 cm deep, 10-30 cm wide, 1.5-3 cm high handles.
    half = np.column_stack(
        [rng.uniform(0.01, 0.02, 50), rng.uniform(0.05, 0.15, 50), rng.uniform(0.0075, 0.015, 50)]
    )
    paper = {"": PreconditionSet(dict(HANDLE_GRASP.paper_preconditions))}
    assert anchors(HANDLE_GRASP, half, paper) == sigma_anchor(half)


def yaw_failures(yaw: float, n: int) -> FailureBatch:
    """``n`` failures 2 cm in front of the object's face (inside the 5 cm reach band), centred
    along y and z, turned ``yaw`` radians off its grasp axis."""
    params = np.tile([-OBJECT_HALF[0] - 0.02, 0.0, 0.0, yaw], (n, 1))
    required, expected = PAPER[""].masks(GRASP_OBJECT)
    return FailureBatch(
        GRASP_OBJECT,
        params,
        np.tile(OBJECT_HALF, (n, 1)),
        GRASP_OBJECT.thresholds(),
        required,
        expected,
    )


@pytest.mark.parametrize("yaw", [0.7, -0.9])
def test_a_pure_yaw_failure_is_not_also_blamed_on_a_position_relation(yaw: float) -> None:
    batch = yaw_failures(yaw, 30)
    streams = FailureStreams.numbered(4, len(batch))
    sigma = anchors(GRASP_OBJECT, batch.half_sizes)
    found = diagnose_failures(batch, SearchParams(sigma=sigma, runs=20), streams)
    names = [GRASP_OBJECT.names[j] for j in np.flatnonzero(found.relations.any(axis=0))]
    assert names == ["parallel_along_z"]
    assert found.relations[:, GRASP_OBJECT.index("parallel_along_z")].all()
    # A search that starts at a tenth of the box's 10 cm depth reaches the face, 2 Σ away, in
    # nearly every run of its first round: the same failures are then blamed on x as well.
    wide = (0.01, *sigma[1:])
    blamed = diagnose_failures(batch, SearchParams(sigma=wide, runs=20), streams)
    on_x = GRASP_OBJECT.relation_parameters == 0
    assert blamed.relations[:, on_x].any(axis=1).mean() > 0.5


def test_learning_anchors_the_search_on_the_bands_of_the_preconditions() -> None:
    session = world_object.simulate_session(60, 5)
    rows = world_object.session_experiences(session, 0, 30 * 10**9)
    params, half = GRASP_OBJECT.parameters_of(rows)
    model = learn_model(
        GRASP_OBJECT, params, half, rows.success, [""] * len(rows), preconditions=PAPER
    )
    boxes = sigma_anchor(GRASP_OBJECT, half)
    assert model.sigma_anchor == pytest.approx(anchors(GRASP_OBJECT, half))
    assert 0.0049 < model.sigma_anchor[0] <= 0.005  # the 5 cm reach band, or a thinner box
    assert model.sigma_anchor[0] < 0.6 * boxes[0] and model.sigma_anchor[1] == boxes[1]
    assert model.sigma_anchor[2] < boxes[2] and model.sigma_anchor[3] == YAW_SIGMA_ANCHOR


def test_a_mode_without_preconditions_of_its_own_takes_the_default_modes_bands() -> None:
    half = np.tile(OBJECT_HALF, (2, 1))
    thresholds = GRASP_OBJECT.thresholds()
    own = precondition_extents(GRASP_OBJECT, half, thresholds, PAPER, ["", ""])
    fallback = precondition_extents(GRASP_OBJECT, half, thresholds, PAPER, ["left", "right"])
    np.testing.assert_array_equal(fallback, own)
    assert own[0] == pytest.approx((0.05, 0.06, 0.1, np.inf))  # y: the box, the yaw: no band
    none = precondition_extents(GRASP_OBJECT, half, thresholds, {}, ["left", "right"])
    assert np.isinf(none).all()
