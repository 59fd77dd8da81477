"""``report.html``: one self-contained page per night (styles, script, figures and data inline;
nothing is fetched when it is opened), and the tables it is made from.

The page is built from the diagnoses table and, when there is one, the corrections table, as
``diagnose`` / ``correct`` / ``run`` write them; ``run`` passes the tables it has just written,
``execmodel report`` reads them back from any of their formats (:func:`read_result_columns`).

Everything that comes from a log (file names, episode ids, explanations) reaches the page
through Jinja2's autoescaping, or as JSON whose ``<``, ``>`` and ``&`` are escaped and which
the page's script puts into the document as text, never as markup.
"""

from __future__ import annotations

import functools
import io
import json
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError

#: At most this many failures are listed in the page's table (a uniform sample, seeded, in
#: time order, when there are more): 5,000 rows keep the page near 2 MB.
TABLE_ROWS = 5_000

#: At most this many failures of each cause are drawn in its figure (a stated sample).
DRAWN_PER_CAUSE = 400

#: The logs must span at least this long (nanoseconds: two hours) for the failures-over-time
#: figure; a shorter night is one bar.
TIME_FIGURE_SPAN_NS = 2 * 3600 * 10**9

#: The cause of a failure that no cause explains (nothing diagnosed).
UNDIAGNOSED = "undiagnosed"

#: Display units: the factor from the library's unit and the unit shown.
DISPLAY_UNITS = {"m": (1000.0, "mm"), "rad": (180.0 / math.pi, "°"), "s": (1.0, "s")}


@dataclass(frozen=True)
class Night:
    """What one line says about the night.

    ``inputs`` are the file names read; ``attempts`` the experiences read (None when the
    results do not say, as for ``execmodel report``); ``skipped`` attempts by reason (the keys
    of the ``--json`` summaries); ``first_ns``/``last_ns`` the time range of the attempts,
    nanoseconds since the epoch, UTC (None without attempts).
    """

    inputs: tuple[str, ...]
    attempts: int | None
    failures: int
    diagnosed: int
    corrected: int
    skipped: Mapping[str, int]
    first_ns: int | None
    last_ns: int | None


def iso_minute(ns: int) -> str:
    """``2026-01-05 09:00 UTC`` of nanoseconds since the epoch."""
    text = str(np.datetime64(int(ns), "ns").astype("datetime64[m]"))
    return text.replace("T", " ") + " UTC"


def time_range_words(first_ns: int | None, last_ns: int | None) -> str:
    """``2026-01-05 09:00 – 09:49 UTC``, the second date only when the day changes."""
    if first_ns is None or last_ns is None:
        return "no attempts"
    first, last = iso_minute(first_ns), iso_minute(last_ns)
    if first[:10] == last[:10]:
        return f"{first[:-4]} – {last[11:]}"
    return f"{first[:-4]} – {last}"


def night_line(night: Night) -> str:
    """The night in one line: inputs, time range, attempts, failures, diagnosed, corrected,
    skipped and why."""
    from .nightly_report import skipped_words

    names = list(night.inputs)
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    inputs = f"{len(names)} input{'s' if len(names) != 1 else ''} ({shown})" if names else ""
    parts = [
        inputs,
        time_range_words(night.first_ns, night.last_ns),
        f"{night.attempts} attempts" if night.attempts is not None else "",
        f"{night.failures} failures",
        f"{night.diagnosed} diagnosed",
        f"{night.corrected} corrected",
        f"skipped: {skipped_words(night.skipped)}",
    ]
    return " · ".join(p for p in parts if p)


@dataclass(frozen=True)
class FailureRows:
    """The failures a report shows: N failures, P action parameters.

    Attributes
    ----------
    stamp_ns : ndarray
        ``(N,)`` int64, the attempt's time, nanoseconds since the epoch, UTC.
    episode_id, recording, explanation, correction, link : list[str]
        per failure; ``recording`` the file it was read from (or its episode id without the
        attempt's number), ``correction`` what the correction moved ("" when not corrected),
        ``link`` its Foxglove URL ("" without one).
    causes : list[tuple[str, ...]]
        per failure, the causes of its diagnosis (``(UNDIAGNOSED,)`` when nothing was found).
    failed, corrected : ndarray
        ``(N, P)`` the failed and the corrected parameters relative to the object's box, in
        the library's units (metres, radians, seconds); NaN where the results do not hold
        them (a failure without a correction).
    half_sizes : ndarray
        ``(N, P)`` the box's half size along each position parameter's axis, metres; NaN
        where unknown, 0 for angles and scalars.
    predicted : ndarray
        ``(N,)`` F at the correction, NaN when not corrected.
    """

    stamp_ns: np.ndarray
    episode_id: list[str]
    recording: list[str]
    causes: list[tuple[str, ...]]
    explanation: list[str]
    failed: np.ndarray
    corrected: np.ndarray
    half_sizes: np.ndarray
    correction: list[str]
    predicted: np.ndarray
    link: list[str]

    def __len__(self) -> int:
        return len(self.episode_id)


def cause_counts(rows: FailureRows) -> dict[str, int]:
    """Failures each cause explains (a failure may have several, as in the ``--json``
    summaries), most frequent first; undiagnosed failures last."""
    counts = Counter(c for causes in rows.causes for c in causes if c != UNDIAGNOSED)
    ordered = dict(counts.most_common())
    missing = sum(1 for causes in rows.causes if causes == (UNDIAGNOSED,))
    if missing:
        ordered[UNDIAGNOSED] = missing
    return ordered


def recording_of_episode(episode_id: str) -> str:
    """``grasps-20260210T140014`` of ``grasps-20260210T140014-00001``: the episode id without
    the attempt's number, which is what names the recording when the results do not."""
    stem, dash, number = episode_id.rpartition("-")
    return stem if dash and number.isdigit() else episode_id


def failure_rows(
    diagnoses: Mapping[str, Sequence], corrections: Mapping[str, Sequence] | None, library
) -> FailureRows:
    """The report's rows from the columns of a diagnoses table and of a corrections table
    (``None``: not given), by column name as :func:`read_result_columns` gives them (stamps as
    int64 nanoseconds, lists as lists). Corrections are matched to failures by
    ``source_episode_id``."""
    from .foxglove import COLUMN, recording_of_link

    names = library.parameter_names
    episode = [str(e) for e in diagnoses["episode_id"]]
    n, p = len(episode), len(names)
    links = [str(u or "") for u in diagnoses.get(COLUMN, [""] * n)]
    recordings = [
        recording_of_link(url) or recording_of_episode(e)
        for url, e in zip(links, episode, strict=True)
    ]
    causes = [
        tuple(library.causes_of(list(r or ()))) or (UNDIAGNOSED,) for r in diagnoses["relations"]
    ]
    failed = np.full((n, p), np.nan)
    corrected = np.full((n, p), np.nan)
    half_sizes = np.full((n, p), np.nan)
    predicted = np.full(n, np.nan)
    moved = [""] * n
    if corrections is not None:
        row_of = {e: i for i, e in enumerate(episode)}
        box = _box_columns(library)
        for k, source in enumerate(corrections.get("source_episode_id", [])):
            i = row_of.get(str(source))
            if i is None:
                continue
            failed[i] = [_number(corrections, f"failed_{name}", k) for name in names]
            corrected[i] = [_number(corrections, f"corrected_{name}", k) for name in names]
            predicted[i] = _number(corrections, "predicted_success", k)
            moved[i] = str(corrections.get("explanation", [""] * (k + 1))[k] or "")
            for j, parameter in enumerate(library.parameters):
                if parameter.kind != "position":
                    half_sizes[i, j] = 0.0
                    continue
                low = _number(corrections, box[parameter.axis], k)
                high = _number(corrections, box[3 + parameter.axis], k)
                half_sizes[i, j] = (high - low) / 2.0
    return FailureRows(
        stamp_ns=np.asarray(diagnoses["stamp"], dtype=np.int64).reshape(n),
        episode_id=episode,
        recording=recordings,
        causes=causes,
        explanation=[str(x or "") for x in diagnoses.get("explanation", [""] * n)],
        failed=failed,
        corrected=corrected,
        half_sizes=half_sizes,
        correction=moved,
        predicted=predicted,
        link=links,
    )


def _box_columns(library) -> tuple[str, ...]:
    from .experiences import layout_of

    return layout_of(library.action).box


def _number(columns: Mapping[str, Sequence], name: str, row: int) -> float:
    values = columns.get(name)
    if values is None or values[row] is None:
        return math.nan
    return float(values[row])


# --- reading results back, whatever their format


def read_result_columns(path: Path, kind: str) -> dict[str, list]:
    """The columns of a diagnoses (``kind="diagnoses"``) or corrections (``"synthetic"``)
    file by name: Parquet and MCAP recognised by their leading bytes, JSON Lines by
    ``.jsonl``, CSV by ``.csv``. Stamps become int64 nanoseconds, CSV's ``;``-joined lists
    lists. Anything else is an InputError naming the file."""
    path = Path(path)
    columns = result_columns(path, kind)
    needed = ("episode_id", "stamp", "relations") if kind == "diagnoses" else ("episode_id",)
    if not columns:  # no rows (an MCAP's or a JSON Lines file's rows name the columns)
        columns = {name: [] for name in needed}
    for name in needed:
        if name not in columns:
            what = "diagnoses" if kind == "diagnoses" else "corrections"
            raise InputError(path, f"column {name!r}: missing (not a {what} table?)")
    try:
        columns["stamp"] = [_stamp_ns(v) for v in columns.get("stamp", [])]
    except (TypeError, ValueError) as error:
        raise InputError(path, f"column 'stamp': not a time ({error})") from None
    if "relations" in columns:
        columns["relations"] = [names_of(v) for v in columns["relations"]]
    return columns


def result_columns(path: Path, kind: str = "diagnoses") -> dict[str, list]:
    """The columns of a results file as they are (Parquet and MCAP recognised by their leading
    bytes, JSON Lines by ``.jsonl``, CSV by ``.csv``; an MCAP's topic by ``kind``), or an
    InputError naming the file."""
    from .files import open_regular

    with open_regular(path, None) as stream:
        head = stream.read(8)
    if head.startswith(b"\x89MCAP"):
        return _mcap_columns(path, kind)
    if head.startswith(b"PAR1"):
        return _parquet_columns(path)
    if path.suffix.lower() == ".jsonl":
        return _jsonl_columns(path)
    if path.suffix.lower() == ".csv":
        return _csv_columns(path)
    raise InputError(path, "not a results file (Parquet, MCAP, .jsonl or .csv)")


def _parquet_columns(path: Path) -> dict[str, list]:

    from .experiences import read_parquet_table

    return columns_of_table(read_parquet_table(path, "Parquet results table"))


def _mcap_columns(path: Path, kind: str) -> dict[str, list]:
    from .mcap_results import _read_topic
    from .output_markers import DIAGNOSES_TOPIC, EXPERIENCES_TOPIC

    topic = DIAGNOSES_TOPIC if kind == "diagnoses" else EXPERIENCES_TOPIC
    messages = enumerate(_read_topic(path, topic))
    return _columns_of_rows([_object(path, f"message {i} on {topic}", d) for i, (_, d) in messages])


def _object(path: Path, where: str, text: str | bytes) -> dict:
    """One JSON object of a results file; anything else is bad input naming ``where``."""
    try:
        row = json.loads(text)
    except ValueError:
        raise InputError(path, f"{where}: not valid JSON") from None
    if not isinstance(row, dict):
        raise InputError(path, f"{where}: expected a JSON object")
    return row


def _jsonl_columns(path: Path) -> dict[str, list]:
    from .files import read_regular_text

    lines = enumerate(read_regular_text(path).splitlines(), start=1)
    return _columns_of_rows([_object(path, f"line {n}", line) for n, line in lines if line.strip()])


def _csv_columns(path: Path) -> dict[str, list]:
    import csv

    from .files import read_regular_text

    reader = csv.DictReader(io.StringIO(read_regular_text(path)))
    columns: dict[str, list] = {name: [] for name in reader.fieldnames or ()}
    for row in reader:
        for name in columns:
            columns[name].append(_csv_value(row.get(name)))
    return columns


def _csv_value(text: str | None):
    if text is None or text == "":
        return None
    try:
        return float(text)
    except ValueError:
        return text


def _columns_of_rows(rows: list[dict]) -> dict[str, list]:
    names = list(dict.fromkeys(k for row in rows for k in row))
    return {name: [row.get(name) for row in rows] for name in names}


def _stamp_ns(value) -> int:
    """A stamp as int64 nanoseconds: from an int (already ns), an MCAP ``{sec, nsec}`` or
    RFC 3339 text."""
    if isinstance(value, bool):
        raise TypeError(f"{value!r}")
    if isinstance(value, int):
        return value
    if isinstance(value, dict) and {"sec", "nsec"} <= set(value):
        return int(value["sec"]) * 10**9 + int(value["nsec"])
    if isinstance(value, str):
        text = value.strip().removesuffix("Z").removesuffix("+00:00")
        return int(np.datetime64(text, "ns").astype(np.int64))
    if isinstance(value, float) and math.isfinite(value):
        return int(value)
    raise TypeError(f"{value!r}")


def names_of(value) -> list[str]:
    """A cell of relation names as a list: a list as it is, CSV's ``;``-joined text split,
    None empty."""
    if value is None:
        return []
    if isinstance(value, str):
        return [name for name in value.split(";") if name]
    return [str(name) for name in value]


def library_of_results(diagnoses: Mapping[str, Sequence], corrections=None):
    """The relation library the results were made with: the corrections' ``action``, else the
    first registered library whose parameters name the diagnoses' ``falsifying_*`` columns."""
    from execmodel.core.actions import action_library

    from .diagnoses import library_of_points

    actions = [a for a in (corrections or {}).get("action", []) if a]
    if actions:
        return action_library(str(actions[0]))  # UnknownAction for a library not built in
    return library_of_points(list(diagnoses))


# --- the page


def json_for_script(value) -> str:
    """JSON that can sit inside ``<script type="application/json">``: ``<``, ``>`` and ``&``
    as ``\\u`` escapes, so that no ``</script>`` or comment opener appears in the page."""
    text = json.dumps(value, ensure_ascii=False, separators=(",", ":"), allow_nan=False)
    return text.replace("&", "\\u0026").replace("<", "\\u003c").replace(">", "\\u003e")


def _display(library) -> list[dict]:
    """Per parameter: its name, the factor to its display unit and the unit."""
    out = []
    for parameter in library.parameters:
        factor, unit = DISPLAY_UNITS.get(parameter.unit, (1.0, parameter.unit))
        out.append({"name": parameter.name, "factor": factor, "unit": unit})
    return out


def _sample(n: int, limit: int, seed: int) -> np.ndarray:
    """Indices of at most ``limit`` of ``n`` rows, uniform without replacement from a seeded
    generator, in order."""
    if n <= limit:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=limit, replace=False))


def _table_data(rows: FailureRows, library, chosen: np.ndarray, phrases) -> dict:
    """The table's rows as JSON-ready lists (values in display units, rounded)."""
    display = _display(library)
    factors = np.array([d["factor"] for d in display])
    failed = np.round(rows.failed[chosen] * factors, 2)
    corrected = np.round(rows.corrected[chosen] * factors, 2)
    times = np.datetime_as_string(rows.stamp_ns[chosen].astype("datetime64[ms]"), "ms")

    def finite(values) -> list:
        return [None if not math.isfinite(v) else float(v) for v in values]

    data = []
    for k, i in enumerate(chosen.tolist()):
        data.append(
            [
                str(times[k]).replace("T", " "),
                rows.recording[i],
                rows.episode_id[i],
                [phrases.get(c, c) for c in rows.causes[i]],
                rows.explanation[i],
                finite(failed[k]),
                finite(corrected[k]),
                None if math.isnan(rows.predicted[i]) else round(float(rows.predicted[i]), 3),
                rows.link[i],
            ]
        )
    return {"parameters": display, "rows": data}


def page_html(
    night: Night,
    rows: FailureRows,
    library,
    title: str = "execmodel nightly report",
    seed: int = 0,
    full_tables: Sequence[str] = (),
) -> str:
    """The page's text. ``full_tables``: the files the full results are in (named on the
    page); ``seed`` seeds the samples of the table and the figures."""
    from . import report_figures

    phrases = {**dict(library.cause_phrases), UNDIAGNOSED: "not diagnosed"}
    counts = cause_counts(rows)
    chosen = _sample(len(rows), TABLE_ROWS, seed)
    table = _table_data(rows, library, chosen, phrases)
    recordings = sorted(set(rows.recording))
    template = _page_template()
    by_recording = []
    if len(recordings) > 1:
        for name in recordings:
            mine = [c for r, c in zip(rows.recording, rows.causes, strict=True) if r == name]
            tally = Counter(c for causes in mine for c in causes)
            by_recording.append((name, len(mine), [tally.get(c, 0) for c in counts]))
    span = 0 if not len(rows) else int(rows.stamp_ns.max() - rows.stamp_ns.min())
    return template.render(
        title=title,
        line=night_line(night),
        night=night,
        causes=[(c, phrases.get(c, c), n) for c, n in counts.items()],
        most=max(counts.values(), default=1),
        by_recording=by_recording,
        time_figure=(
            report_figures.time_figure(rows, counts, phrases) if span >= TIME_FIGURE_SPAN_NS else ""
        ),
        cause_figures=report_figures.cause_figures(
            rows, library, counts, phrases, DRAWN_PER_CAUSE, seed
        ),
        table_json=json_for_script(table),
        listed=len(chosen),
        total=len(rows),
        sampled=len(chosen) < len(rows),
        seed=seed,
        full_tables=list(full_tables),
        script=_asset("report.js"),
        style=_asset("report.css"),
    )


@functools.cache
def _page_template():
    """The page's jinja template, compiled (to Python code, some 20 ms) once a process."""
    from jinja2 import Environment, PackageLoader, select_autoescape

    environment = Environment(
        loader=PackageLoader("execmodel.formats", "templates"),
        autoescape=select_autoescape(default=True, default_for_string=True),
        trim_blocks=True,
        lstrip_blocks=True,
    )
    return environment.get_template("report.html.j2")


def _asset(name: str) -> str:
    from importlib import resources

    return resources.files(__package__).joinpath("templates", name).read_text()


def write_page(target: Path, text: str) -> None:
    """The page, atomically (a temporary file beside the target, renamed)."""
    from .atomic import write_bytes_atomically

    write_bytes_atomically(target, text.encode())


def columns_of_table(table) -> dict[str, list]:
    """A pyarrow table's columns as :func:`read_result_columns` gives them (stamps as int64
    nanoseconds)."""
    import pyarrow as pa

    from .tables import timestamp_ns

    columns = {}
    for name in table.column_names:
        column = table.column(name)
        if pa.types.is_timestamp(column.type):
            column = timestamp_ns(column)
        columns[name] = column.to_pylist()
    return columns


def night_of_results(
    inputs: Sequence[str], rows: FailureRows, attempts: int | None = None, skipped=None
) -> Night:
    """The night as far as its results tell: their file names, the failures' time range, the
    failures diagnosed (any cause) and corrected (a correction in the results)."""
    stamps = rows.stamp_ns
    return Night(
        inputs=tuple(inputs),
        attempts=attempts,
        failures=len(rows),
        diagnosed=sum(1 for causes in rows.causes if causes != (UNDIAGNOSED,)),
        corrected=int(np.isfinite(rows.corrected).all(axis=1).sum()) if len(rows) else 0,
        skipped=dict(skipped or {}),
        first_ns=int(stamps.min()) if len(stamps) else None,
        last_ns=int(stamps.max()) if len(stamps) else None,
    )


def results_page(
    diagnoses: Path, corrections: Path | None, seed: int = 0, foxglove_base: str | None = None
) -> str:
    """``execmodel report``: the page of a diagnoses file and, optionally, a corrections
    file. With ``foxglove_base``, links are made (or remade) from the recordings the rows name
    and their stamps."""
    found = read_result_columns(diagnoses, "diagnoses")
    fixed = read_result_columns(corrections, "synthetic") if corrections is not None else None
    from execmodel.core.actions import UnknownAction

    try:
        library = library_of_results(found, fixed)
    except UnknownAction as error:
        raise InputError(
            corrections, f"{error.args[0]}: report draws built-in actions only"
        ) from None
    from .diagnoses import falsifying_columns

    points = {str(c) for c in found if str(c).startswith("falsifying_")}
    expected = set(falsifying_columns(library.parameter_names))
    if points and points != expected:
        words = ", ".join(sorted(points))
        if fixed is None:
            problem = f"x_f in {words}: the diagnoses of no built-in action (report draws those)"
        else:
            action = library.action
            problem = f"diagnoses of another action than the corrections' {action} (x_f in {words})"
        raise InputError(diagnoses, problem)
    if foxglove_base is not None:
        from .foxglove import foxglove_urls

        # The recording each link names (an .mcap named after the episode ids when the
        # results carry no link to take the file name from).
        base_rows = failure_rows(found, None, library)
        files = [name if "." in name else f"{name}.mcap" for name in base_rows.recording]
        found["foxglove_url"] = foxglove_urls(foxglove_base, files, base_rows.stamp_ns)
    rows = failure_rows(found, fixed, library)
    names = [Path(diagnoses).name] + ([Path(corrections).name] if corrections else [])
    night = night_of_results(names, rows)
    return page_html(night, rows, library, title="execmodel report", seed=seed, full_tables=names)


def night_of_run(summary: Mapping, logs) -> Night:
    """``run``'s night: from its ``--json`` summary and the logs read (``files``,
    ``experiences``)."""
    stamps = np.asarray(logs.experiences.stamp).astype("datetime64[ns]").astype(np.int64)
    return Night(
        inputs=tuple(Path(f).name for f in logs.files),
        attempts=int(summary["experiences"]),
        failures=int(summary["failures"]),
        diagnosed=int(summary["diagnosed"]),
        corrected=int(summary["corrected"]),
        skipped=dict(summary["skipped"]),
        first_ns=int(stamps.min()) if len(stamps) else None,
        last_ns=int(stamps.max()) if len(stamps) else None,
    )


def nightly_page(diagnoses_table, corrections_table, library, night: Night, seed: int) -> str:
    """``run``'s page: its diagnoses and corrections tables as written (pyarrow tables)."""
    rows = failure_rows(
        columns_of_table(diagnoses_table), columns_of_table(corrections_table), library
    )
    tables = ("diagnoses.parquet", "corrections.parquet")
    return page_html(night, rows, library, seed=seed, full_tables=tables)
