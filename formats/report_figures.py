"""The figures of ``report.html``, as inline SVG drawn by matplotlib: per cause the paper's
Fig. 2b views (the failures around the object's box, their corrections as arrows) in display
units (mm, degrees), and the failures by cause over time.

SVG text stays text (``svg.fonttype = none``, escaped by matplotlib) and the ids inside it
are salted by a constant, so the same rows give the same bytes.
"""

from __future__ import annotations

import io
import re
from collections.abc import Mapping, Sequence

import numpy as np

from .plots import correction_arrows

#: A colour per cause, in the order of the counts (matplotlib's tab10, without grey).
COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#bcbd22",
    "#17becf",
)

#: The display factor and unit of each library unit.
_UNITS = {"m": (1000.0, "mm"), "rad": (180.0 / np.pi, "°"), "s": (1.0, "s")}


def _svg(figure) -> str:
    """The figure as an SVG element that scales with the page (no XML prolog, no fixed
    size), deterministic."""
    import matplotlib

    buffer = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "execmodel"}):
        figure.savefig(buffer, format="svg", metadata={"Date": None, "Creator": None})
    text = buffer.getvalue()
    text = text[text.index("<svg") :]
    # The metadata block names RDF vocabularies by URL; the page needs none of it.
    text = re.sub(r"<metadata>.*?</metadata>\s*", "", text, flags=re.DOTALL)
    head, rest = text.split(">", 1)
    head = re.sub(r'\s(width|height)="[^"]*"', "", head)
    return f'{head} class="figure" role="img">{rest}'


def _figure(width: float, height: float):
    from matplotlib.figure import Figure

    # A fixed layout: the constrained one draws every figure several times.
    figure = Figure(figsize=(width, height), dpi=100)
    figure.subplots_adjust(left=0.1, right=0.98, top=0.9, bottom=0.27, wspace=0.3)
    return figure


def views(library) -> list[tuple[str, int, int]]:
    """The views of a cause's figure: ``(name, horizontal parameter, vertical parameter)``.
    Positions along box x and y make the top view, x and z the side view; a library without
    them is drawn in its first two parameters (or its one parameter against the attempt)."""
    axis_of = {
        p.axis: j for j, p in enumerate(library.parameters) if p.kind == "position"
    }  # box axis -> parameter
    found = []
    if 0 in axis_of and 1 in axis_of:
        found.append(("top view", axis_of[0], axis_of[1]))
    if 0 in axis_of and 2 in axis_of:
        found.append(("side view", axis_of[0], axis_of[2]))
    if not found and library.n_parameters >= 2:
        found.append(("", 0, 1))
    if not found:
        found.append(("", 0, -1))
    return found


def _label(parameter) -> str:
    factor, unit = _UNITS.get(parameter.unit, (1.0, parameter.unit))
    where = {
        "position": "from the box centre",
        "angle": "relative to the object",
        "scalar": "",
    }[parameter.kind]
    return f"{parameter.name} ({unit}{', ' + where if where else ''})"


def cause_figures(
    rows, library, counts: Mapping[str, int], phrases: Mapping[str, str], limit: int, seed: int
) -> list[dict]:
    """Per cause (in the order of ``counts``): ``cause``, ``phrase``, ``count``, ``drawn``
    (failures drawn: those with parameters in the results, at most ``limit``, a seeded
    sample) and ``svg`` ("" when none can be drawn)."""
    out = []
    finite = np.isfinite(rows.failed).all(axis=1) if len(rows) else np.zeros(0, dtype=bool)
    canvas = None
    for k, (cause, count) in enumerate(counts.items()):
        members = np.array([cause in causes for causes in rows.causes], dtype=bool)
        drawable = np.flatnonzero(members & finite)
        if len(drawable) > limit:
            generator = np.random.default_rng([seed, k])
            drawable = np.sort(generator.choice(drawable, size=limit, replace=False))
        svg = ""
        if len(drawable):
            canvas = canvas or _CauseCanvas(library)
            svg = canvas.svg(rows, drawable, COLOURS[k % len(COLOURS)])
        out.append(
            {
                "cause": cause,
                "phrase": phrases.get(cause, cause),
                "count": count,
                "drawn": len(drawable),
                "svg": svg,
            }
        )
    return out


class _CauseCanvas:
    """The views of a cause's figure, drawn once per page and filled with each cause's
    failures in turn: the axes, their labels and ticks are made once (making them was a
    third of drawing a page's figures)."""

    def __init__(self, library) -> None:
        self.library = library
        self.shown = views(library)
        self.factors = np.array([_UNITS.get(p.unit, (1.0, p.unit))[0] for p in library.parameters])
        # Per view: whether both its parameters are box positions (the box is drawn then).
        self.boxed = [
            library.parameters[across].kind == "position"
            and up >= 0
            and library.parameters[up].kind == "position"
            for _, across, up in self.shown
        ]
        self.figure = _figure(3.6 * len(self.shown), 3.5)
        for v, (name, across, up) in enumerate(self.shown):
            axes = self.figure.add_subplot(1, len(self.shown), v + 1)
            axes.set_xlabel(_label(library.parameters[across]), fontsize=8)
            if up >= 0:
                axes.set_ylabel(_label(library.parameters[up]), fontsize=8)
            else:
                axes.set_yticks([])
            # At most 4 ticks an axis: enough on a view 3.6 inches wide, and each tick is text
            # matplotlib lays out.
            axes.locator_params(nbins=4)
            axes.tick_params(labelsize=7)
            axes.grid(alpha=0.3)
            if name:
                # At y = 1: where matplotlib would put it (nothing is drawn above the axes),
                # without its search for a place, a quarter of drawing a figure.
                axes.set_title(name, fontsize=9, y=1.0)

    def svg(self, rows, chosen: np.ndarray, colour: str) -> str:
        """The cause's views of the failures ``chosen`` (indices into ``rows``)."""
        from matplotlib.patches import Rectangle
        from matplotlib.transforms import Bbox

        failed = rows.failed[chosen] * self.factors
        corrected = rows.corrected[chosen] * self.factors
        half = rows.half_sizes[chosen] * self.factors
        moved = np.isfinite(corrected).all(axis=1)
        drawn = []
        views_drawn = zip(self.figure.axes, self.shown, self.boxed, strict=True)
        for axes, (_, across, up), boxed in views_drawn:
            # The limits fitted to this cause's artists alone, as on new axes.
            axes.dataLim.set(Bbox.null())
            axes.ignore_existing_data_limits = True
            x = failed[:, across]
            y = failed[:, up] if up >= 0 else np.zeros(len(chosen))
            if boxed:
                h = np.nanmedian(half[:, [across, up]], axis=0)
                if np.all(np.isfinite(h)):
                    drawn.append(
                        axes.add_patch(
                            Rectangle(
                                (-h[0], -h[1]),
                                2 * h[0],
                                2 * h[1],
                                fill=False,
                                edgecolor="black",
                                linewidth=1.2,
                                label="the object's box (median size)",
                            )
                        )
                    )
            if moved.any():
                cx = corrected[moved, across]
                cy = corrected[moved, up] if up >= 0 else np.zeros(int(moved.sum()))
                drawn.append(
                    correction_arrows(
                        axes,
                        np.column_stack([x[moved], y[moved]]),
                        np.column_stack([cx, cy]),
                        color="#777777",
                        alpha=0.6,
                        label="correction",
                    )
                )
                drawn.append(
                    axes.scatter(cx, cy, s=9, color="#222222", label="corrected grasp", zorder=3)
                )
            drawn.append(
                axes.scatter(x, y, s=12, marker="x", color=colour, label="failed grasp", zorder=4)
            )
            axes.autoscale_view()  # limits fitted to the failures, the corrections and the box
        handles, labels = self.figure.axes[0].get_legend_handles_labels()
        legend = self.figure.legend(
            handles, labels, fontsize=7, loc="lower center", ncols=len(labels), frameon=False
        )
        try:
            return _svg(self.figure)
        finally:
            legend.remove()
            for artist in drawn:
                artist.remove()


def time_figure(rows, counts: Mapping[str, int], phrases: Mapping[str, str]) -> str:
    """Failures by cause per hour (per day when the logs span more than two days), stacked."""
    stamps = rows.stamp_ns
    hourly = int(stamps.max() - stamps.min()) <= 2 * 86_400 * 10**9
    unit = "h" if hourly else "D"
    bins = stamps.astype("datetime64[ns]").astype(f"datetime64[{unit}]")
    edges = np.arange(bins.min(), bins.max() + np.timedelta64(1, unit), dtype=f"datetime64[{unit}]")
    causes = list(counts)
    figure = _figure(7.2, 2.8)
    axes = figure.add_subplot(1, 1, 1)
    position = (edges - edges[0]).astype(int)
    bottom = np.zeros(len(edges))
    index = (bins - edges[0]).astype(int)
    for k, cause in enumerate(causes):
        members = np.array([cause in c for c in rows.causes], dtype=bool)
        per_bin = np.bincount(index[members], minlength=len(edges)).astype(float)
        axes.bar(
            position,
            per_bin,
            bottom=bottom,
            width=0.9,
            color=COLOURS[k % len(COLOURS)],
            label=phrases.get(cause, cause),
        )
        bottom += per_bin
    step = max(1, len(edges) // 8)
    axes.set_xticks(position[::step])
    axes.set_xticklabels(
        [str(e).replace("T", " ") + (":00" if hourly else "") for e in edges[::step]],
        fontsize=7,
        rotation=20,
    )
    axes.set_ylabel("failures (each cause counted)", fontsize=8)
    axes.set_xlabel("hour (UTC)" if hourly else "day (UTC)", fontsize=8)
    axes.tick_params(labelsize=7)
    axes.legend(fontsize=7, ncols=2, loc="upper left", framealpha=0.8)
    return _svg(figure)


def palette(causes: Sequence[str]) -> dict[str, str]:
    """The colour of each cause, as the figures draw it."""
    return {c: COLOURS[k % len(COLOURS)] for k, c in enumerate(causes)}
