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


#: Above this many failures the views draw a seeded sample of them, and say so on the figure
#: (the bars and the histograms count every failure): a night of tens of thousands of
#: failures would otherwise be one mass of overlapping markers.
POINTS_DRAWN = 2000
#: At most this many correction arrows per view, a seeded sample of the failures drawn.
ARROWS_DRAWN = 200
#: The seed of both samples: the same failures give the same figure, byte for byte.
SAMPLE_SEED = 0
#: With more values than this on an axis, its limits hold the central 99% of them (the rest
#: are drawn on the edge, and counted on the figure); with fewer, every value.
ROBUST_LIMITS_FROM = 200

#: The words of the box axes (the profile frame: x forward, y left, z up).
AXIS_WORDS = ("forward", "left", "up")

#: The label of the bar chart's bars, by which tests find them before the figure is saved.
CAUSE_BARS = "causes"


def diagnosis_figure(
    library,
    params: np.ndarray,
    half_sizes: np.ndarray,
    relations: Sequence[Sequence[str]],
    corrected: np.ndarray | None = None,
    title: str = "",
):
    """The paper's Fig. 2b for any action, as a matplotlib ``Figure`` (not saved).

    ``params`` and ``half_sizes`` are ``(N, P)`` in the library's parameters
    (:class:`~execmodel.core.relations.Parameter`): positions in metres relative to the box
    centre (half sizes in metres), angles in radians, scalars in their unit. ``relations``
    holds each failure's diagnosed relation names; ``corrected`` the ``(N, P)`` corrected
    parameters (NaN rows: not corrected), drawn as arrows from the failed grasp.

    Panels: positions in pairs, in mm from the box centre, with the box of median size (top view
    x, y and side view x, z for a grasp); each angle (degrees) and scalar (its unit) as a
    histogram stacked by cause, the corrections as an outline; and a bar chart of every cause
    of every failure, counted as the diagnoses table counts them
    (:func:`~.summaries.cause_counts`). Failures are coloured by their first cause.
    """
    from matplotlib.figure import Figure

    n = len(relations)
    params = np.asarray(params, dtype=float).reshape(n, library.n_parameters)
    half_sizes = np.asarray(half_sizes, dtype=float).reshape(n, library.n_parameters)
    moved = None
    if corrected is not None:
        moved = np.asarray(corrected, dtype=float).reshape(n, library.n_parameters)
    first = np.array([(library.causes_of(names) or [""])[0] for names in relations], dtype=object)
    kinds = [parameter.kind for parameter in library.parameters]
    positions = [p for p, kind in enumerate(kinds) if kind == "position"]
    views = [(positions[0], q) for q in positions[1:]]
    strips = [p for p, kind in enumerate(kinds) if kind != "position" or len(positions) == 1]
    widths = [1.0] * len(views) + [0.8] * len(strips) + [0.9]
    figure = Figure(figsize=(4.3 * sum(widths) + 1.0, 5.2), dpi=110, layout="constrained")
    axes = np.atleast_1d(figure.subplots(1, len(widths), width_ratios=widths))

    drawn = _seeded_sample(np.arange(n), POINTS_DRAWN)
    arrows = np.array([], dtype=int)
    if moved is not None:
        arrows = _seeded_sample(drawn[np.isfinite(moved[drawn]).all(axis=1)], ARROWS_DRAWN)
    colours = cause_colours(library.cause_names)
    phrases = {**dict(library.cause_phrases), "": "no diagnosis"}
    order = [c for c in [*library.cause_names, ""] if np.any(first == c)]
    legend: dict[str, object] = {}
    look = _Look(colours, phrases, order, legend)
    for ax, (a, b) in zip(axes[: len(views)], views, strict=True):
        _position_view(ax, library, params, half_sizes, moved, first, drawn, arrows, (a, b), look)
    for ax, p in zip(axes[len(views) : -1], strips, strict=True):
        _histogram(ax, library.parameters[p], params[:, p], first, moved, p, look)
    _cause_bars(axes[-1], library, relations, look)

    if legend:
        figure.legend(
            list(legend.values()),
            list(legend),
            loc="outside lower center",
            ncol=min(4, len(legend)),
            fontsize=8,
            frameon=False,
        )
    notes = ["colours: each failure's first cause; bars: every cause of every failure"]
    if len(drawn) < n:
        notes.append(
            f"views: a seeded sample of {len(drawn):,} of {n:,} failures (seed {SAMPLE_SEED}); "
            "the histograms and bars count them all"
        )
    if moved is not None and 0 < len(arrows) < np.isfinite(moved).all(axis=1).sum():
        notes.append(f"corrections: {len(arrows):,} arrows drawn, a seeded sample of them")
    heading = title or f"{n:,} failed attempts"
    figure.suptitle("\n".join([heading, *notes]), fontsize=10)
    return figure


def write_diagnosis_figure(
    target: str | Path,
    library,
    params: np.ndarray,
    half_sizes: np.ndarray,
    relations: Sequence[Sequence[str]],
    corrected: np.ndarray | None = None,
    title: str = "",
) -> None:
    """:func:`diagnosis_figure` written as PNG, atomically, with no date or tool version in it
    (the same inputs, the same bytes)."""
    figure = diagnosis_figure(library, params, half_sizes, relations, corrected, title)
    with atomic_output(target) as temporary:
        figure.savefig(temporary, format="png", metadata={"Software": None})


class _Look:
    """What every panel shares: colours and words of causes, their order, the legend's marks
    by label (each mark once, whichever panel drew it first)."""

    def __init__(self, colours, phrases, order, legend) -> None:
        self.colours, self.phrases, self.order, self.legend = colours, phrases, order, legend

    def colour(self, cause: str) -> str:
        return self.colours.get(cause, OTHER_CAUSE_COLOUR)

    def mark(self, label: str, artist) -> None:
        self.legend.setdefault(label, artist)


def _seeded_sample(rows: np.ndarray, most: int) -> np.ndarray:
    """``rows`` when there are at most ``most``, else ``most`` of them drawn without
    replacement by a Generator seeded with :data:`SAMPLE_SEED`, in their order."""
    if len(rows) <= most:
        return rows
    generator = np.random.default_rng(SAMPLE_SEED)
    return np.sort(generator.choice(rows, size=most, replace=False))


def _limits(values: np.ndarray, half: float) -> tuple[float, float]:
    """Axis limits fitted to the values (mm) and the box's half size ``half`` (mm): every value,
    or the central 99% of them when there are many, with a margin."""
    values = values[np.isfinite(values)]
    low, high = -half, half
    if len(values) > ROBUST_LIMITS_FROM:
        low, high = min(low, np.percentile(values, 0.5)), max(high, np.percentile(values, 99.5))
    elif len(values):
        low, high = min(low, values.min()), max(high, values.max())
    span = (high - low) or 1.0
    return float(low - 0.06 * span), float(high + 0.06 * span)


def _axis_label(parameter) -> str:
    return f"{parameter.name} ({AXIS_WORDS[parameter.axis]}), mm from the box centre"


def _position_view(ax, library, params, half_sizes, moved, first, drawn, arrows, pair, look):
    """One view of two positions (mm): the box of median size, the failures drawn by first
    cause, the correction arrows; points beyond the fitted limits on the edge, counted."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Rectangle

    a, b = pair
    mm = 1000.0
    half = [float(np.median(half_sizes[:, p])) * mm if len(half_sizes) else 0.0 for p in pair]
    ends = np.empty((0, 2)) if moved is None else moved[arrows][:, [a, b]] * mm
    points = params[drawn][:, [a, b]] * mm
    limits = [_limits(np.concatenate([points[:, k], ends[:, k]]), half[k]) for k in (0, 1)]
    low, high = np.array([lim[0] for lim in limits]), np.array([lim[1] for lim in limits])
    beyond = int(((points < low) | (points > high)).any(axis=1).sum())
    box = Rectangle(
        (-half[0], -half[1]), 2 * half[0], 2 * half[1], fill=False, edgecolor="black", lw=1.5
    )
    ax.add_patch(box)
    look.mark("detected box (median size)", box)
    size, alpha = (16, 0.85) if len(drawn) <= 300 else (6, 0.6)
    for cause in look.order:
        rows = np.flatnonzero(first[drawn] == cause)
        if len(rows):
            shown = ax.scatter(
                *np.clip(points[rows], low, high).T,
                s=size,
                color=look.colour(cause),
                alpha=alpha,
                linewidths=0,
                zorder=2,
            )
            look.mark(look.phrases.get(cause, cause), shown)
    if len(arrows):
        start = np.clip(params[arrows][:, [a, b]] * mm, low, high)
        end = np.clip(ends, low, high)
        correction_arrows(ax, start, end, color="black", alpha=0.55, zorder=3)
        proxy = Line2D([], [], color="black", alpha=0.55, marker=">", markersize=5)
        look.mark("correction: from the failed to the corrected grasp", proxy)
    if beyond:
        ax.text(
            0.01,
            0.01,
            f"{beyond} beyond the limits, drawn on the edge",
            transform=ax.transAxes,
            fontsize=7,
            color="dimgray",
        )
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    first_axis, second_axis = (library.parameters[p] for p in pair)
    ax.set_xlabel(_axis_label(first_axis), fontsize=8)
    ax.set_ylabel(_axis_label(second_axis), fontsize=8)
    views = {(0, 1): "top view", (0, 2): "side view"}
    ax.set_title(
        views.get((first_axis.axis, second_axis.axis), f"{first_axis.name}, {second_axis.name}")
    )


def correction_arrows(ax, start: np.ndarray, end: np.ndarray, **style):
    """Arrows from each failed grasp ``start`` to its correction ``end`` (``(N, 2)``, in the
    view's units), drawn to the axes' scale; ``style``: matplotlib's (colour, alpha, ...)."""
    return ax.quiver(
        *start.T,
        *(end - start).T,
        angles="xy",
        scale_units="xy",
        scale=1,
        width=0.004,
        **style,
    )


def _in_unit(parameter, values: np.ndarray) -> tuple[np.ndarray, str]:
    """Values of an angle in degrees, of a position in mm, of a scalar in its unit; the label."""
    if parameter.kind == "angle":
        half = np.degrees(parameter.period) / 2
        return np.degrees(values), f"{parameter.name}, degrees (gripper − object, ±{half:g}°)"
    if parameter.kind == "position":
        return values * 1000.0, _axis_label(parameter)
    return values, f"{parameter.name}, {parameter.unit}"


def _histogram(ax, parameter, values, first, moved, column, look) -> None:
    """One angle or scalar: its failed values stacked by first cause, the corrected values as
    an outline over the same bins."""
    failed, label = _in_unit(parameter, values)
    after = np.empty(0)
    if moved is not None:
        after, _ = _in_unit(parameter, moved[:, column])
        after = after[np.isfinite(after)]
    both = np.concatenate([failed[np.isfinite(failed)], after])
    count = int(np.clip(np.sqrt(max(len(failed), 1)), 10, 40))
    bins = np.histogram_bin_edges(both, bins=count) if len(both) else np.linspace(-1, 1, 11)
    groups = [c for c in look.order if np.any(first == c)]
    if groups:
        from matplotlib.patches import Patch

        ax.hist(
            [failed[first == c] for c in groups],
            bins=bins,
            stacked=True,
            color=[look.colour(c) for c in groups],
        )
        for cause in groups:  # the views' markers stand for the cause where there are views
            look.mark(look.phrases.get(cause, cause), Patch(color=look.colour(cause)))
    if len(after):
        from matplotlib.lines import Line2D

        ax.hist(after, bins=bins, histtype="step", color="black", lw=1.4, linestyle="--")
        look.mark("corrected values (dashed outline)", Line2D([], [], color="black", ls="--"))
    ax.set_xlabel(label, fontsize=8)
    ax.set_ylabel("failures", fontsize=8)
    ax.set_title(parameter.name)


def _cause_bars(ax, library, relations, look) -> None:
    """Failures per cause, every cause of every failure (as the diagnoses table counts them),
    most frequent first; failures without a diagnosis last, in grey."""
    from .summaries import cause_counts

    counts = cause_counts(relations, library)
    undiagnosed = sum(1 for names in relations if not library.causes_of(names))
    causes = list(counts) + ([""] if undiagnosed else [])
    heights = [counts[c] for c in counts] + ([undiagnosed] if undiagnosed else [])
    bars = ax.barh(
        range(len(causes)), heights, color=[look.colour(c) for c in causes], label=CAUSE_BARS
    )
    ax.set_yticks(range(len(causes)), [look.phrases.get(c, c) for c in causes], fontsize=7)
    ax.invert_yaxis()
    ax.bar_label(bars, padding=2, fontsize=7)
    ax.set_xlim(0, 1.15 * max(heights, default=1))
    ax.set_xlabel("failures (a failure may have several causes)", fontsize=8)
    ax.set_title("causes, as the table counts them", fontsize=10)
