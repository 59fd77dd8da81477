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


#: Colours of the causes in the diagnosis figure, in the order of the library's causes (for the
#: handle grasp: too far, collision, too left, too right, too high, too low).
CAUSE_PALETTE = (
    "tab:blue",
    "tab:red",
    "tab:orange",
    "tab:purple",
    "tab:green",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
)

#: The colour of failures without a diagnosis (cause ""), and of causes beyond the palette.
NO_CAUSE_COLOUR = "tab:gray"
OTHER_CAUSE_COLOUR = "black"


def cause_colours(causes: Sequence[str]) -> dict[str, str]:
    """Cause -> colour: the palette's in the order of ``causes`` (a library's cause names),
    :data:`OTHER_CAUSE_COLOUR` beyond it; "" (no diagnosis) is :data:`NO_CAUSE_COLOUR`."""
    colours = {
        c: CAUSE_PALETTE[k] if k < len(CAUSE_PALETTE) else OTHER_CAUSE_COLOUR
        for k, c in enumerate(causes)
    }
    return {**colours, "": NO_CAUSE_COLOUR}


def write_diagnosis_figure(
    target: str | Path,
    params: np.ndarray,
    half_sizes: np.ndarray,
    causes: Sequence[str],
    labels: dict[str, str],
    corrected: np.ndarray | None = None,
    title: str = "",
) -> None:
    """The paper's Fig. 2b: failed grasps around the handle box, by diagnosed cause.

    ``params`` and ``corrected`` are ``(F, 3)`` gripper positions relative to each handle's box
    centre, drawn in units of the box's half size so every handle is the same square (x forward,
    y left, z up): a top view (x, y) and a side view (x, z), corrections as arrows, and a bar
    chart of the causes. ``causes`` holds each failure's first cause ("" for none), ``labels``
    their words (``library.cause_phrases``), in the library's order of causes, which gives
    their colours (:func:`cause_colours`).
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.patches import Rectangle

    colours = cause_colours(list(labels))
    units = np.asarray(params, dtype=float) / np.asarray(half_sizes, dtype=float)
    moved = None if corrected is None else np.asarray(corrected) / np.asarray(half_sizes)
    figure, axes = plt.subplots(
        1, 3, figsize=(13, 4.2), dpi=110, gridspec_kw={"width_ratios": [1, 1, 0.8]}
    )
    limits = (-15.0, 3.0)  # x: a grasp 15 half depths in front is far out of reach
    for ax, (axis, name) in zip(axes[:2], ((1, "y (left)"), (2, "z (up)")), strict=True):
        ax.add_patch(Rectangle((-1, -1), 2, 2, fill=False, color="black", linewidth=1.5))
        for cause in dict.fromkeys(causes):
            rows = [i for i, c in enumerate(causes) if c == cause]
            ax.scatter(
                np.clip(units[rows, 0], *limits),
                np.clip(units[rows, axis], -4, 4),
                s=14,
                color=colours.get(cause, OTHER_CAUSE_COLOUR),
                label=labels.get(cause, cause) or "no diagnosis",
            )
        if moved is not None:
            ok = ~np.isnan(moved).any(axis=1)
            start = np.clip(units[ok][:, [0, axis]], [limits[0], -4], [limits[1], 4])
            end = np.clip(moved[ok][:, [0, axis]], [limits[0], -4], [limits[1], 4])
            ax.quiver(
                start[:, 0],
                start[:, 1],
                *(end - start).T,
                angles="xy",
                scale_units="xy",
                scale=1,
                width=0.002,
                color="tab:gray",
                alpha=0.6,
            )
        ax.set_xlim(limits[0] - 0.3, limits[1] + 0.3)
        ax.set_ylim(-4.3, 4.3)
        ax.set_xlabel("x (forward), box half sizes")
        ax.set_ylabel(f"{name}, box half sizes")
        ax.set_title("top view" if axis == 1 else "side view")
        ax.set_aspect("auto")
    axes[0].legend(loc="upper left", fontsize=7)
    counts = {c: causes.count(c) for c in dict.fromkeys(causes)}
    order = sorted(counts, key=lambda c: -counts[c])
    axes[2].barh(
        [labels.get(c, c) or "no diagnosis" for c in order],
        [counts[c] for c in order],
        color=[colours.get(c, OTHER_CAUSE_COLOUR) for c in order],
    )
    axes[2].invert_yaxis()
    axes[2].set_xlabel("failures")
    axes[2].set_title("causes")
    axes[2].tick_params(axis="y", labelsize=7)
    figure.suptitle(title)
    figure.tight_layout()
    with atomic_output(target) as temporary:
        figure.savefig(temporary, format="png", metadata={"Software": None})
    plt.close(figure)
