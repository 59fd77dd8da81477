"""The ``--plot`` figure: bars that count what the diagnoses table counts, views in mm with
limits fitted to the data, corrections as arrows, angles and scalars in panels of their own, a
stated sample at fleet scale, and ``docs/failures.png`` as its documented command draws it.

The figure's matplotlib objects are read before it is saved; one ``run`` on the sample logs
(in-process) serves the tests of the committed PNG and of the sample's counts.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from execmodel.core.actions import action_library
from execmodel.formats.plots import (
    ARROWS_DRAWN,
    CAUSE_BARS,
    POINTS_DRAWN,
    diagnosis_figure,
)
from inprocess import run

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "docs" / "failures.png"


def documented_command() -> list[str]:
    """The line of CONTRIBUTING.md that draws docs/failures.png, as arguments."""
    lines = [
        line.strip()
        for line in (ROOT / "CONTRIBUTING.md").read_text().splitlines()
        if "--plot docs/failures.png" in line
    ]
    assert len(lines) == 1, "CONTRIBUTING.md names one command that draws docs/failures.png"
    words = shlex.split(lines[0])
    assert words[0] == "execmodel"
    return words[1:]


@pytest.fixture(scope="module")
def sample_run(tmp_path_factory) -> dict:
    """The documented command, its outputs moved to a temporary folder, with --json."""
    folder = tmp_path_factory.mktemp("figure")
    args = documented_command()
    args[args.index("-o") + 1] = str(folder / "nightly")
    args[args.index("--plot") + 1] = str(folder / "failures.png")
    result = run(ROOT, *args, "--json")
    assert result.returncode == 0, result.stderr
    return {"folder": folder, "summary": json.loads(result.stdout)}


def bar_counts(figure) -> dict[str, int]:
    """Cause words -> bar length, read from the figure's bar chart."""
    (ax,) = [ax for ax in figure.axes if any(c.get_label() == CAUSE_BARS for c in ax.containers)]
    (bars,) = [c for c in ax.containers if c.get_label() == CAUSE_BARS]
    words = [label.get_text() for label in ax.get_yticklabels()]
    return dict(zip(words, (int(v) for v in bars.datavalues), strict=True))


def views(figure) -> dict[str, object]:
    return {ax.get_title(): ax for ax in figure.axes}


def drawn_points(ax) -> np.ndarray:
    """Every scatter point of a view, (N, 2) in data units (mm)."""
    from matplotlib.collections import PathCollection

    parts = [c.get_offsets() for c in ax.collections if isinstance(c, PathCollection)]
    return np.concatenate(parts) if parts else np.empty((0, 2))


def legend_labels(figure) -> list[str]:
    return [text.get_text() for legend in figure.legends for text in legend.get_texts()]


def test_committed_figure_is_what_its_documented_command_draws(sample_run) -> None:
    from matplotlib.image import imread

    drawn = sample_run["folder"] / "failures.png"
    if drawn.read_bytes() == COMMITTED.read_bytes():
        return
    ours, committed = imread(drawn), imread(COMMITTED)
    message = "docs/failures.png is stale: draw it again with the command in CONTRIBUTING.md"
    assert ours.shape == committed.shape, message
    assert np.array_equal(ours, committed), message


def test_bars_of_the_sample_count_every_cause_as_the_table(sample_run) -> None:
    library = action_library("grasp_handle")
    diagnoses = pq.read_table(sample_run["folder"] / "nightly" / "diagnoses.parquet")
    relations = diagnoses.column("relations").to_pylist()
    n = len(relations)
    figure = diagnosis_figure(library, np.zeros((n, 3)), np.full((n, 3), 0.01), relations)
    phrases = dict(library.cause_phrases)
    table = {phrases[c]: k for c, k in sample_run["summary"]["causes"].items()}
    assert bar_counts(figure) == table
    # What the first cause alone counted: 2 and 6.
    assert table["too low"] == 25 and table["too far right"] == 22
    # The run's report table says the same.
    report = (sample_run["folder"] / "nightly" / "report.md").read_text()
    assert re.search(r"\| too low\s+\|\s+25 \|", report)


def test_failures_without_a_cause_get_a_bar_of_their_own() -> None:
    library = action_library("grasp_handle")
    relations = [("below", "behind_y"), (), ("below",), ("centered_along_z",)]
    figure = diagnosis_figure(library, np.zeros((4, 3)), np.full((4, 3), 0.01), relations)
    phrases = dict(library.cause_phrases)
    assert bar_counts(figure) == {phrases["too_low"]: 2, phrases["too_left"]: 1, "no diagnosis": 2}


def test_views_are_in_mm_around_the_box_with_limits_fitted_to_the_data() -> None:
    library = action_library("grasp_handle")
    rng = np.random.default_rng(3)
    params = rng.normal(0.0, 0.004, size=(40, 3))  # within about ±12 mm of the centre
    half_sizes = np.tile([0.010, 0.050, 0.008], (40, 1))
    relations = [("below",)] * 20 + [("far_in_front_of_x",)] * 20
    figure = diagnosis_figure(library, params, half_sizes, relations)
    top = views(figure)["top view"]
    np.testing.assert_allclose(np.sort(drawn_points(top)[:, 0]), np.sort(params[:, 0] * 1000))
    assert "mm" in top.get_xlabel() and "mm" in top.get_ylabel()
    low, high = top.get_xlim()
    # The box (±10 mm along x) and every failure are inside; nothing like 15 half depths.
    assert low < min(-10.0, params[:, 0].min() * 1000) and high > 10.0
    assert high - low < 40.0
    low, high = top.get_ylim()
    assert low < -50.0 < 50.0 < high and high - low < 120.0
    labels = legend_labels(figure)
    assert "detected box (median size)" in labels
    assert {"too low", "too far in front of the handle to reach it"} <= set(labels)


def test_corrections_are_arrows_from_the_failed_to_the_corrected_grasp() -> None:
    from matplotlib.quiver import Quiver

    library = action_library("grasp_handle")
    params = np.array([[-0.05, 0.0, 0.0], [-0.04, 0.02, 0.005], [-0.03, -0.01, 0.0]])
    corrected = np.array([[-0.02, 0.0, 0.0], [np.nan] * 3, [-0.02, 0.0, -0.002]])
    relations = [("far_in_front_of_x",)] * 3
    figure = diagnosis_figure(library, params, np.full((3, 3), 0.01), relations, corrected)
    side = views(figure)["side view"]
    (arrows,) = [c for c in side.collections if isinstance(c, Quiver)]
    np.testing.assert_allclose(arrows.get_offsets(), params[[0, 2]][:, [0, 2]] * 1000)
    steps = np.column_stack([arrows.U, arrows.V])
    np.testing.assert_allclose(steps, (corrected - params)[[0, 2]][:, [0, 2]] * 1000)
    assert "correction: from the failed to the corrected grasp" in legend_labels(figure)


def test_an_angle_is_in_degrees_and_a_scalar_in_its_unit_in_panels_of_their_own() -> None:
    rng = np.random.default_rng(4)
    grasp = action_library("grasp_object")
    params = np.column_stack([rng.normal(0, 0.01, (30, 3)), np.full(30, np.radians(30.0))])
    figure = diagnosis_figure(grasp, params, np.full((30, 4), 0.02), [("parallel_along_z",)] * 30)
    yaw = views(figure)["yaw"]
    assert "degrees" in yaw.get_xlabel()
    heights = sum(p.get_height() for p in yaw.patches)
    assert heights == 30
    low, high = yaw.get_xlim()
    assert low < 30.0 < high and high < 60.0  # degrees, not radians

    pull = action_library("pull")
    durations = rng.uniform(0.8, 1.4, 25)
    params = np.column_stack([rng.normal(0, 0.01, (25, 3)), np.full(25, 0.2), durations])
    figure = diagnosis_figure(pull, params, np.full((25, 5), 0.02), [("short_motion",)] * 25)
    duration = views(figure)["duration"]
    assert duration.get_xlabel() == "duration, s"
    assert duration.get_xlim()[0] < durations.min() < durations.max() < duration.get_xlim()[1]


def test_a_fleet_night_draws_a_stated_seeded_sample_and_counts_every_failure() -> None:
    library = action_library("grasp_handle")
    n = 8_000  # four times what the views draw; a 42,918-failure night is drawn the same way
    rng = np.random.default_rng(5)
    params = rng.normal([-0.05, 0.0, 0.0], [0.03, 0.03, 0.006], size=(n, 3))
    corrected = params + 0.01
    causes = ["below", "above", "behind_y"]
    relations = [(causes[k % 3],) for k in range(n)]
    args = (library, params, np.full((n, 3), 0.01), relations, corrected)
    figure = diagnosis_figure(*args)
    top = views(figure)["top view"]
    assert len(drawn_points(top)) == POINTS_DRAWN
    assert sum(len(c.get_offsets()) for c in top.collections if hasattr(c, "U")) == ARROWS_DRAWN
    heading = figure.get_suptitle()
    assert f"seeded sample of {POINTS_DRAWN:,} of {n:,} failures" in heading
    assert sum(bar_counts(figure).values()) == n
    # The same failures, the same sample.
    np.testing.assert_array_equal(
        drawn_points(views(diagnosis_figure(*args))["top view"]), drawn_points(top)
    )


def test_no_failures_still_draw() -> None:
    library = action_library("grasp_handle")
    figure = diagnosis_figure(library, np.empty((0, 3)), np.empty((0, 3)), [])
    assert bar_counts(figure) == {}
    assert figure.get_suptitle().startswith("0 failed attempts")
