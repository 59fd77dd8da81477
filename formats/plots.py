"""Figures, written as PNG with matplotlib's non-interactive backend (no display needed)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .atomic import atomic_output

#: How each swept parameter is named on the figure's axis.
AXIS_LABELS = {
    "sigma-ratio": "Σ ratio (multiple of the Σ anchor)",
    "expansion": "expansion ratio r",
    "samples": "samples per search region k_max",
}


def write_sweep_figure(
    target: str | Path,
    parameter: str,
    values: Sequence[float],
    correct: np.ndarray,
    false_positives: np.ndarray,
    ground_truth: int,
    title: str = "",
) -> None:
    """The paper's Fig. 3: correct and false-positive relations against the swept value.

    ``correct`` and ``false_positives`` are ``(values, repeats)``; the figure shows their mean
    with a band of one standard deviation, and the ground-truth count as a line.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    x = np.asarray(values, dtype=float)
    figure, axes = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for counts, label, colour in (
        (np.asarray(correct, dtype=float), "correct", "tab:green"),
        (np.asarray(false_positives, dtype=float), "false positives", "tab:red"),
    ):
        mean, std = counts.mean(axis=1), counts.std(axis=1)
        axes.plot(x, mean, color=colour, label=label)
        axes.fill_between(x, mean - std, mean + std, color=colour, alpha=0.25, linewidth=0)
    axes.axhline(ground_truth, color="black", linestyle="--", label="ground truth")
    axes.set_xlabel(AXIS_LABELS.get(parameter, parameter))
    axes.set_ylabel("relations")
    if parameter == "samples":
        axes.set_xscale("log")
    highest = max(ground_truth, float(np.max(correct)), float(np.max(false_positives)))
    axes.set_ylim(0, 1.1 * highest)
    axes.legend(loc="best")
    axes.set_title(title or f"Diagnoses against ground truth, by {parameter}")
    figure.tight_layout()
    with atomic_output(target) as temporary:
        # PNG metadata without the matplotlib version or a date: the same figure, the same bytes.
        figure.savefig(temporary, format="png", metadata={"Software": None})
    plt.close(figure)
