"""The TF of a recording as tf2 keeps it, on recordings written by rosbags (``tf_fixtures``).

Each case is a ROS 1 ``.bag``, a sqlite3 rosbag2 folder and an MCAP rosbag2 folder of the moving
HSR's session with some TF traffic added: a frame with two parents and a cycle are bad input
(exit 2, one line naming the recording and the frames); samples tf2 ignores (a zero quaternion,
a NaN, a 1e308 translation) are dropped and counted, and the experiences are those of the
recording without them; a /tf_static republished with a new camera calibration applies from its
stamp. Expected values come from the analytic motion (``hsr_fixtures.expected_rows``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cli_runner import bad_input, only_json_line, run
from execmodel.formats.logs import read_logs
from fixtures import hsr_fixtures as H
from fixtures import tf_fixtures as T

TOLERANCE = 1e-6  # metres: the extracted values against the analytic motion


@pytest.fixture(scope="module")
def recordings(
    tmp_path_factory: pytest.TempPathFactory, fixture_files
) -> dict[tuple[str, str], Path]:
    """(case, storage) -> the recording of each of ``T.CASES`` (the sqlite3 recalibration
    stamps the new calibration 0: it applies from its log time)."""
    paths = fixture_files(T, tmp_path_factory.mktemp("tf_rules"))  # T.write_all, in the background
    return {(case, s): paths[f"{case}_{s}"] for case in T.CASES for s in T.STORAGES}


def experiences_of(path: Path):
    logs = read_logs([path])
    (report,) = logs.reports
    return logs.experiences, report


def expected_arrays() -> tuple[np.ndarray, np.ndarray]:
    """Gripper (n, 3) and handle box (n, 6: min xyz, max xyz) of each attempt with an outcome,
    in goal order, in base_link, from the analytic motion."""
    rows, untransformable = H.expected_rows(T.SESSION, "session")
    assert untransformable == 0
    gripper = np.array([[r[f"gripper_{a}"] for a in "xyz"] for r in rows])
    boxes = np.array([[r[f"handle_{e}_{a}"] for e in ("min", "max") for a in "xyz"] for r in rows])
    return gripper, boxes


@pytest.mark.parametrize("storage", T.STORAGES)
def test_a_frame_with_two_parents_is_bad_input_naming_the_frame_and_both(
    recordings, tmp_path, storage
) -> None:
    path = recordings["two_parents", storage]
    result = run(tmp_path, "extract", path, "-o", tmp_path / "e.parquet")
    line = bad_input(result)
    assert line.startswith(f"execmodel: error: {path}")  # the folder, or its MCAP file
    assert f"frame {T.TWO_PARENT_CHILD!r} has two parents" in line
    assert f"{T.STRAY_PARENT!r} (static" in line and "'torso_lift_link' (moving" in line
    assert not (tmp_path / "e.parquet").exists()


@pytest.mark.parametrize("storage", T.STORAGES)
def test_a_cycle_is_bad_input_naming_its_frames_in_order(recordings, tmp_path, storage) -> None:
    path = recordings["cycle", storage]
    line = bad_input(run(tmp_path, "extract", path, "-o", tmp_path / "e.parquet", "--json"))
    assert str(path) in line
    assert "cycle: 'map' -> 'utm' -> 'world' -> 'map'" in line


@pytest.mark.parametrize("storage", T.STORAGES)
def test_samples_tf2_ignores_are_dropped_counted_and_change_nothing(recordings, storage) -> None:
    experiences, report = experiences_of(recordings["bad_samples", storage])
    clean, clean_report = experiences_of(recordings["clean", storage])
    assert report.dropped_transforms == sum(T.BAD_REASONS.values()) == 3
    assert clean_report.dropped_transforms == 0 and clean_report.dropped_transforms_why == ""
    why = report.dropped_transforms_why
    assert why.startswith("3 TF samples dropped")
    for words in ("NaN or infinity", "a translation longer than 1e9 m", "a quaternion whose"):
        assert f"1 with {words}" in why
    assert "'odom' -> 'base_footprint'" in why
    # Bit for bit the experiences of the recording without those samples ...
    np.testing.assert_array_equal(experiences.gripper, clean.gripper)
    np.testing.assert_array_equal(experiences.boxes, clean.boxes)
    # ... which are the robot's motion.
    gripper, boxes = expected_arrays()
    np.testing.assert_allclose(experiences.gripper, gripper, atol=TOLERANCE, rtol=0)
    np.testing.assert_allclose(experiences.boxes, boxes, atol=TOLERANCE, rtol=0)


def test_each_bad_sample_would_bracket_its_goal_if_it_were_used() -> None:
    """What makes the test above able to fail: each bad sample lies between the last base
    sample before its goal's stamp and the stamp itself, where it would be interpolated from."""
    for i in T.BAD_SAMPLES:
        query = H.goal_query_ns(i)
        previous = query - (query - H.BASE_START_NS) % H.BASE_PERIOD_NS
        assert previous < T.bad_sample_stamp(i) < query


@pytest.mark.parametrize("storage", T.STORAGES)
def test_a_recalibrated_camera_gives_each_attempt_the_calibration_of_its_time(
    recordings, tmp_path, storage
) -> None:
    """Attempts before the new /tf_static keep the old calibration, those after get the new:
    both give the handles where they are. The CLI agrees, and does not fail."""
    experiences, report = experiences_of(recordings["recalibrated", storage])
    gripper, boxes = expected_arrays()
    np.testing.assert_allclose(experiences.gripper, gripper, atol=TOLERANCE, rtol=0)
    np.testing.assert_allclose(experiences.boxes, boxes, atol=TOLERANCE, rtol=0)
    assert report.dropped_transforms == 0
    path = recordings["recalibrated", storage]
    summary = only_json_line(run(tmp_path, "extract", path, "-o", tmp_path / "e.parquet", "--json"))
    assert summary["experiences"] == len(gripper)


def test_one_calibration_for_all_attempts_would_be_centimetres_off() -> None:
    """What makes the test above able to fail: the detections after the recalibration, moved
    with the old calibration, or those before with the new one, miss the handle by > 1 cm."""
    grasps = T.SESSION.grasps
    for i, grasp in enumerate(grasps):
        stamp = H.detection_stamp_ns(grasps, i)
        assert (stamp < T.recalibration_ns()) == (i < T.FIRST_RECALIBRATED)
        handle = grasp.handles[H.nearest_index(grasp)]
        old = H.lookup(T.SESSION, "base_link", H.CAMERA_FRAME, stamp, H.DEFAULT_TF_TOLERANCE)
        new = T.base_link_to_camera_recalibrated(stamp)
        if i >= T.FIRST_RECALIBRATED:  # written as the recalibrated camera saw it
            box = T._box_seen_recalibrated(handle, stamp)
            wrong = old
        else:
            box = H.written_box(handle, H.CAMERA_FRAME, stamp)
            wrong = new
        assert np.linalg.norm(H.apply(wrong, box.centre) - handle.centre) > 0.01
