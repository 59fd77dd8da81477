"""``execmodel info``'s text: the lines and tables that describe each file, from the
descriptions :func:`.info.describe` makes (rich markup; the command prints them on stdout)."""

from __future__ import annotations

from typing import Any


def description_lines(d: dict[str, Any]) -> list:
    """What to print for one description (not a folder's, whose files are described each):
    its heading, its problem, then what its kind holds (markup strings and rich tables)."""
    kind = f" ({d['format']})" if "format" in d else ""
    out: list = [f"[bold]{_escape(d['path'])}[/bold]: {d['kind']}{kind}"]
    if "problem" in d:
        out.append(f"  [yellow]{_escape(d['problem'])}")
    if d["kind"] not in ("folder", "unreadable"):
        _DESCRIBE.get(d["kind"], _describe_table)(d, out)
    return out


def _table(title: str):
    from rich.table import Table

    return Table(title=title)


def _escape(text: str) -> str:
    from rich.markup import escape

    return escape(str(text))


def _describe_model(d: dict, out: list) -> None:
    training, kernel = d["training"], d["kernel"]
    inducing = kernel.get("inducing_points")
    sparse = f"sparse GP on {inducing} inducing points, " if inducing else ""
    out.append(
        f"  {d['action']}, model id {d['model_id']}; F from {training['experiences']} "
        f"experiences ({training['successes']} successes), {sparse}{kernel['words']}"
    )
    for mode, values in d["preconditions"].items():
        required = ", ".join(f"{k}={v}" for k, v in values.items())
        out.append(f"  preconditions {mode}: {required}")
    if d["search"]:
        sigma = ", ".join(f"{1000 * v:.1f}" for v in d["search"]["sigma"])
        out.append(f"  tuned search: Σ = {sigma} mm, α = {d['search']['alpha']:g}")
    out.append(f"  made by: {_escape(d['provenance'].get('command', '?'))}")


def _describe_recording(d: dict, out: list) -> None:
    if d.get("time_range"):
        span = f"{d['time_range']['start']} to {d['time_range']['end']}"
        out.append(f"  {span} ({d['duration_s']:.3f} s)" if d.get("duration_s") else f"  {span}")
    table = _table("topics")
    for name in ("topic", "type", "messages", "rate (Hz)"):
        table.add_column(name, justify="left" if name in ("topic", "type") else "right")
    for t in d["topics"]:
        rate = t.get("rate_hz")
        table.add_row(
            _escape(t["topic"]),
            _escape(t["type"]),
            str(t["messages"]),
            "–" if rate is None else f"{rate:.3g}",
        )
    out.append(table)
    for topic, frames in (d.get("frames") or {}).items():
        out.append(f"  frames on {_escape(topic)}: {_escape(', '.join(frames))}")
    if d.get("transforms") is not None:
        _describe_transforms(d["transforms"], out)
    if d.get("attempts") is not None:
        skipped = ", ".join(f"{n} {why}" for why, n in d["skipped"].items() if n)
        out.append(
            f"  {d['attempts']} attempts, {d['failures']} failures"
            + (f"; skipped: {skipped}" if skipped else "")
        )


def _describe_transforms(tf: dict, out: list) -> None:
    """The transform tree: each frame's parent, static or moving, whether it reaches the
    profile frame; the static edges that changed; the samples dropped."""
    topics = ", ".join(tf["topics"])
    if not tf["frames"]:
        out.append(f"  no transforms on {_escape(topics)}")
    else:
        target = tf["profile_frame"]
        table = _table(f"transform tree ({topics})")
        for name in ("frame", "parent", "kind", "samples", f"reaches {target}"):
            table.add_column(_escape(name), justify="right" if name == "samples" else "left")
        for link in tf["frames"]:
            table.add_row(
                _escape(link["frame"]),
                "(root)" if link["parent"] is None else _escape(link["parent"]),
                link["kind"],
                str(link["samples"]) if link["parent"] is not None else "",
                "yes" if link["reaches_profile_frame"] else "no",
            )
        out.append(table)
    for change in tf["static_changes"]:
        first, *later = change["from"]
        out.append(
            f"  static {_escape(change['parent'])} -> {_escape(change['child'])} changed at "
            f"{', '.join(later)} (first published {first})"
        )
    if tf["dropped"]["samples"]:
        out.append(f"  [yellow]{_escape(tf['dropped']['why'])}")


def _describe_diagnoses(d: dict, out: list) -> None:
    out.append(f"  {d['failures']} failures, {d['diagnosed']} diagnosed")
    if "made_with" in d:
        made = "; ".join(f"{k} {', '.join(map(str, v))}" for k, v in d["made_with"].items())
        out.append(f"  made with {made}")


def _describe_sweep(d: dict, out: list) -> None:
    swept = ", ".join(d["parameter"])
    out.append(f"  {d['rows']} rows: {d['values']} values of {swept}")


def _describe_predictions(d: dict, out: list) -> None:
    mean = "" if d["mean"] is None else f", mean F {d['mean']:.3f}"
    out.append(f"  {d['rows']} rows, preconditions hold for {d['preconditions_hold']}{mean}")


def _describe_layout(d: dict, out: list) -> None:
    out.append(f"  Foxglove layout: {d['panels']} panels, topics {', '.join(d['topics'])}")


def _describe_rows(d: dict, out: list) -> None:
    out.append(f"  {d['rows']} rows, {d['synthetic']} synthetic")


def _describe_table(d: dict, out: list) -> None:
    if "successes" not in d:  # synthetic rows read back from text
        _describe_rows(d, out)
        return
    out.append(
        f"  {d['rows']} rows: {d['successes']} successes, {d['failures']} failures "
        f"({d['annotated_failures']} annotated), {d['synthetic']} synthetic"
    )


_DESCRIBE = {
    "model": _describe_model,
    "recording": _describe_recording,
    "diagnoses": _describe_diagnoses,
    "sweep": _describe_sweep,
    "predictions": _describe_predictions,
    "layout": _describe_layout,
    "rows": _describe_rows,
}
