"""What a file holds, like ``mcap info``: logs, recordings, models and our own results.

:func:`describe` returns a plain dictionary (JSON-ready) for one path; it reads as little as it
can (summaries, footers, the profile's topics, the transform tree) and reports a path it cannot
read (missing, a pipe, a truncated bag, a folder without logs) as kind ``unreadable`` with its
``problem`` rather than failing, so that ``execmodel info logs/*`` describes every file;
:func:`unreadable` lists those paths, folders searched.
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .inputs import expand_inputs
from .log_formats import LOG_FORMAT, ROSBAG2, is_bag_folder, sniff_format
from .output_markers import kind_by_columns, output_kind, table_columns
from .profile import HSR_HANDLE_GRASP, TopicProfile, profile_for_topics
from .times import iso_time


def describe(path: str | Path, profile: TopicProfile | None = None) -> dict[str, Any]:
    """A description of the file or folder at ``path``; never raises InputError (a path it
    cannot read is kind ``unreadable``, with its ``problem``). A recording is read through
    ``profile``, or (None) through the built-in profile whose goal topic it holds, as
    ``extract`` reads it."""
    path = Path(path)
    try:
        if not path.exists():
            raise InputError(path, "no such file or folder")
        if path.is_dir():
            if is_bag_folder(path):
                return _recording(path, profile)
            logs = []
            for unit, files in _units(expand_inputs([path])).items():
                split = len(files) > 1 and not is_bag_folder(unit.parent)
                logs.append(_recording(unit, profile, files) if split else describe(unit, profile))
            return {"path": str(path), "kind": "folder", "logs": logs}
        if path.suffix.lower() in (".jsonl", ".csv"):
            return _text_rows(path)
        kind = sniff_format(path) if path.suffix.lower() != ".json" else "json"
        if kind == "json":
            return _layout(path) if path.name.endswith(".layout.json") else _model(path)
        ours = output_kind(path) or (
            kind_by_columns(table_columns(path)) if kind == "parquet" else None
        )
        if ours in ("diagnoses",):
            return _diagnoses(path, kind)
        if ours == "sweep":
            return _sweep(path)
        if ours == "predictions":
            return _rows(path, kind, _columns(path))
        if kind == "parquet":
            return _table(path, ours)
        if kind == "mcap" and ours == "synthetic":
            return _table(path, ours)
        return _recording(path, profile)
    except InputError as error:
        return {"path": str(path), "kind": "unreadable", "problem": error.problem}


def _units(files: list[Path]) -> dict[Path, list[Path]]:
    """The files of a folder scan as the units a reader reads together
    (:func:`~.logs.recording_files`): a rosbag2 folder (by its folder), the files of a split ROS 1
    bag (by its first file in the scan), any other file alone."""
    from .logs import recording_files

    return {
        min(found.files) if found.split else found.source: found.files
        for found in recording_files(files, sniff_format)
    }


def unreadable(descriptions: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """``(path, problem)`` of every path described as unreadable, and of every recording that
    gives no experiences (what ``extract`` would refuse), those inside folders too."""
    out = []
    for d in descriptions:
        if d["kind"] == "unreadable":
            out.append((d["path"], d["problem"]))
        elif d["kind"] == "recording" and d.get("attempts") is None and d.get("problem"):
            out.append((d["path"], d["problem"]))
        elif d["kind"] == "folder":
            out += unreadable(d["logs"])
    return out


def _model(path: Path) -> dict[str, Any]:
    from execmodel.core.success_model import PAPER_KERNEL, SparseSuccessModel, describe_kernel

    from .model_file import read_model

    loaded = read_model(path)
    model = loaded.model
    f = model.success_model
    return {
        "path": str(path),
        "kind": "model",
        "model_id": loaded.model_id,
        "action": model.action,
        "preconditions": {
            mode or "(default)": {name: int(v) for name, v in pre.values.items()}
            for mode, pre in sorted(model.preconditions.items())
        },
        "thresholds": dict(model.thresholds),
        "kernel": {
            **(
                {"kind": "constant * rbf", "length_scale": f.length_scale, "jitter": f.jitter}
                if f.kernel == PAPER_KERNEL
                else {
                    "kind": "constant * ard_rbf + white",
                    "length_scale": list(f.length_scale),
                    "noise_variance": f.jitter,
                    "prior_mean": f.prior_mean,
                    "trend": f.trend is not None,
                }
            ),
            "constant": f.constant,
            "words": describe_kernel(f),
            **({"inducing_points": len(f.weights)} if isinstance(f, SparseSuccessModel) else {}),
        },
        "training": {
            "experiences": int(f.n_experiences),
            "successes": int(f.n_successes),
        },
        "sigma_anchor": list(model.sigma_anchor),
        "search": None
        if model.search is None
        else {"sigma": list(model.search.sigma), "alpha": model.search.alpha},
        "provenance": dict(loaded.provenance),
    }


def _table(path: Path, ours: str | None) -> dict[str, Any]:
    from .logs import read_logs

    experiences = read_logs([path]).experiences
    stamps = experiences.stamp.astype("datetime64[ns]")
    if ours is None and len(experiences) and experiences.synthetic.all():
        ours = "synthetic"
    return {
        "path": str(path),
        "kind": ours or "experiences",
        "format": sniff_format(path),
        "rows": len(experiences),
        "attempts": int((~experiences.synthetic).sum()),
        "synthetic": int(experiences.synthetic.sum()),
        "successes": int((experiences.labelled & experiences.success).sum()),
        "failures": int(experiences.failed.sum()),
        "annotated_failures": int(
            sum(
                r is not None
                for r, f in zip(experiences.failure_relations, experiences.failed, strict=True)
                if f
            )
        ),
        "actions": dict(Counter(experiences.action.tolist())),
        "modes": dict(Counter(m or "(none)" for m in experiences.mode.tolist())),
        "time_range": _time_range(stamps.astype(np.int64)) if len(stamps) else None,
    }


def _diagnoses(path: Path, kind: str) -> dict[str, Any]:
    from .logs import read_diagnoses_file

    records = read_diagnoses_file(path)
    found = [r for r in records.relations if r]
    counts = Counter(name for names in records.relations for name in names)
    out = {
        "path": str(path),
        "kind": "diagnoses",
        "format": kind,
        "failures": len(records.episode_id),
        "diagnosed": len(found),
        "relations": dict(sorted(counts.items())),
    }
    if kind == "parquet" and len(records.episode_id):  # settings to tell only with rows
        import pyarrow.parquet as pq

        table = pq.read_table(path, columns=["model_id", "runs", "alpha", "samples", "seed"])
        out["made_with"] = {
            name: sorted(set(table.column(name).to_pylist()))
            for name in ("model_id", "runs", "alpha", "samples", "seed")
        }
    return out


def _columns(path: Path) -> dict[str, list]:
    from .html_report import result_columns

    return result_columns(path)


def _text_rows(path: Path) -> dict[str, Any]:
    """Results written as JSON Lines or CSV (no marker: their kind is told by their columns)."""
    return _rows(path, path.suffix.lower().lstrip("."), _columns(path))


def _truth(value) -> bool | None:
    """A cell's boolean (CSV holds text)."""
    return {"True": True, "true": True, "False": False, "false": False}.get(value, value)


def _rows(path: Path, kind: str, columns: dict[str, list]) -> dict[str, Any]:
    """A results table by its columns: diagnoses, predictions or synthetic experiences."""
    n = len(next(iter(columns.values()), []))
    out: dict[str, Any] = {"path": str(path), "format": kind}
    if "explanation" in columns and "relations" in columns:
        from .html_report import names_of

        names = [names_of(r) for r in columns["relations"]]
        counts = Counter(name for r in names for name in r)
        found = {"failures": n, "diagnosed": sum(bool(r) for r in names)}
        return {**out, "kind": "diagnoses", **found, "relations": dict(sorted(counts.items()))}
    synthetic = sum(_truth(v) is True for v in columns.get("synthetic", []))
    if synthetic:  # corrections (they carry a predicted success too)
        return {**out, "kind": "synthetic", "rows": n, "synthetic": synthetic}
    if "predicted_success" in columns:
        hold = sum(_truth(v) is True for v in columns.get("preconditions_hold", []))
        scores = [float(v) for v in columns["predicted_success"] if v is not None]
        mean = float(np.mean(scores)) if scores else None
        return {**out, "kind": "predictions", "rows": n, "preconditions_hold": hold, "mean": mean}
    return {**out, "kind": "rows", "rows": n, "synthetic": 0}


def _layout(path: Path) -> dict[str, Any]:
    """A Foxglove layout written beside an MCAP file: the topics its panels show."""
    import json

    from .files import read_regular_text

    try:
        layout = json.loads(read_regular_text(path))
    except ValueError:
        raise InputError(path, "not valid JSON") from None
    panels = layout.get("configById") if isinstance(layout, dict) else None
    if not isinstance(panels, dict):
        raise InputError(path, 'not a Foxglove layout (no "configById")')
    found = json.dumps(panels)
    topics = sorted(set(re.findall(r'"(/[^"\s]+?)(?:\.[a-z_]+)?"', found)))
    return {"path": str(path), "kind": "layout", "panels": len(panels), "topics": topics}


def _sweep(path: Path) -> dict[str, Any]:
    import pyarrow.parquet as pq

    table = pq.read_table(path).to_pydict()
    return {
        "path": str(path),
        "kind": "sweep",
        "parameter": sorted(set(table["parameter"])),
        "values": len(set(table["value"])),
        "rows": len(table["value"]),
    }


def _recording(
    path: Path, profile: TopicProfile | None, files: list[Path] | None = None
) -> dict[str, Any]:
    """A recording's description: of the file or bag folder ``path``, or of ``files`` read
    together (a split bag)."""
    from .logs import group_recordings

    if files is None:
        files = [path] if path.is_file() else expand_inputs([path])
    kinds = {p: sniff_format(p) for p in files}
    (recording, group), *_ = group_recordings(files, kinds)
    with recording:  # released at the end (a staged copy of a bag)
        if profile is None:  # as the readers choose it (formats.logs.read_unit)
            profile = profile_for_topics(recording.topic_types()) or HSR_HANDLE_GRASP
        return _described_recording(path, kinds, recording, group, profile)


def _described_recording(path: Path, kinds, recording, group, profile) -> dict[str, Any]:
    """A recording's description: topics, frames, transform tree, attempts.

    The attempts are extracted once, and the frames and the transform tree are taken from
    what the extraction read; only what it did not read (the messages, when reading them
    failed; the transforms, when no attempt needed one) is read here."""
    from .recording import ReadTrace, read_recording_experiences

    out: dict[str, Any] = {
        "path": str(path),
        "kind": "recording",
        "format": _recording_format(path, kinds),
        "files": [str(p) for p in group],
        **_topics(recording, group),
    }
    trace = ReadTrace()
    problems: list[str] = []
    try:
        experiences, report = read_recording_experiences(recording, profile, True, trace)
        counts = {
            "attempts": len(experiences),
            "failures": int(experiences.failed.sum()),
            "skipped": report.skipped(),
        }
        if report.salvage:
            counts["damage"] = report.salvage
    except InputError as error:
        problems.append(error.problem)
        counts = {"attempts": None}
    if trace.streams is not None:  # else reading the messages failed: nothing more to say
        out["frames"] = _frames(trace.streams, [profile.goal_topic, profile.detections_topic])
        tree_problems: list[str] = []
        out["transforms"] = _transforms(recording, profile, tree_problems, trace.collector)
        problems[:0] = tree_problems  # the tree's problem first, as tf2 would say it
    out.update(counts)
    if problems:
        out["problem"] = "; ".join(dict.fromkeys(problems))  # the tree's problem once
    return out


def _frames(streams, topics: list[str]) -> dict[str, dict[str, int]]:
    """The header frames of each topic's messages and their counts, topics in the order of
    their first message."""
    frames: dict[str, Counter] = {}
    present = [t for t in topics if streams[t].times]
    for topic in sorted(present, key=lambda t: streams[t].times[0]):
        for message in streams[topic].messages:
            header = getattr(message, "header", None)
            if isinstance(message, dict):
                header = message.get("header")
            frame = (
                getattr(header, "frame_id", None)
                if not isinstance(header, dict)
                else header.get("frame_id")
            )
            frames.setdefault(topic, Counter())[str(frame)] += 1
    return {topic: dict(c) for topic, c in frames.items()}


def _transforms(
    recording, profile: TopicProfile, problems: list[str], collector=None
) -> dict[str, Any]:
    """The recording's transform tree: from ``collector`` when the extraction read the TF
    topics (it keeps per edge its first and last samples and per static edge its changes),
    else read in full here (one streamed pass): each frame's parent, static or moving,
    whether it reaches the profile frame; the static edges that changed; the samples dropped;
    a tree tf2 would not keep goes to ``problems``."""
    from .recording import _read_transforms
    from .transforms import TransformCollector, normalise_frame

    if collector is None:
        none = np.array([], dtype=np.int64)
        collector = TransformCollector(none)
        try:
            _read_transforms(recording, profile, none, True, collector)
        except InputError as error:  # a tree tf2 would not keep, or a sample that is no transform
            problems.append(error.problem)
    tree = collector.summary(profile.frame)
    return {
        "topics": list(profile.tf_topics),
        "profile_frame": normalise_frame(profile.frame),
        "frames": [
            {
                "frame": link.frame,
                "parent": link.parent,
                "kind": link.kind,
                "samples": link.samples,
                "first": None if link.first is None else _iso(link.first),
                "last": None if link.last is None else _iso(link.last),
                "reaches_profile_frame": link.reaches,
            }
            for link in tree.links
        ],
        "static_changes": [
            {"parent": c.parent, "child": c.child, "from": [_iso(t) for t in c.stamps]}
            for c in tree.static_changes
        ],
        "dropped": {
            "samples": sum(tree.dropped.values()),
            "reasons": dict(sorted(tree.dropped.items())),
            "why": tree.dropped_why,
        },
        "problem": tree.problem,
    }


def _topics(recording, files: list[Path]) -> dict[str, Any]:
    """Topics with types and message counts, and the time range of the messages."""
    from .mcap_reader import McapRecording, topic_type

    counts: Counter = Counter()
    types: dict[str, str] = {}
    start, end = None, None
    if isinstance(recording, McapRecording):
        from mcap.reader import make_reader

        for path in files:
            with open(path, "rb") as stream:
                summary = make_reader(stream).get_summary()
            if summary is None:
                continue
            statistics = summary.statistics
            for cid, channel in summary.channels.items():
                types[channel.topic] = topic_type(summary, channel)
                if statistics is not None:
                    counts[channel.topic] += statistics.channel_message_counts.get(cid, 0)
            if statistics is not None and statistics.message_count:
                start = min(filter(None, (start, statistics.message_start_time)))
                end = max(filter(None, (end, statistics.message_end_time)))
    else:
        for unit in recording._units():  # each file of a split ROS 1 bag, else the recording
            with recording._opened(unit) as reader:
                for connection in reader.connections:
                    types[connection.topic] = connection.msgtype
                    counts[connection.topic] += connection.msgcount
                if reader.message_count:  # rosbags' end_time is 1 ns after the last message
                    start = min(filter(None, (start, reader.start_time)))
                    end = max(filter(None, (end, reader.end_time - 1)))
    seconds = None if start is None else (end - start) / 1e9
    return {
        "topics": [
            {
                "topic": topic,
                "type": types[topic],
                "messages": counts.get(topic),
                # Messages per second over the whole recording (as `rosbag info` gives it).
                "rate_hz": round(counts[topic] / seconds, 4)
                if seconds and counts.get(topic)
                else None,
            }
            for topic in sorted(types)
        ],
        "time_range": None if start is None else _time_range(np.array([start, end])),
        "duration_s": seconds,
    }


def _recording_format(path: Path, kinds: dict[Path, str]) -> str:
    """A rosbag2 folder's storage formats, or what a file is (:data:`~.log_formats.LOG_FORMATS`'
    ``words``)."""
    if path.is_dir():
        return f"{ROSBAG2} ({', '.join(sorted(set(kinds.values())))})"
    return LOG_FORMAT[kinds[path]].words


def _iso(ns: int) -> str:
    """A stamp (ns) as ISO 8601 UTC, to the millisecond."""
    return iso_time(ns, "ms")


def _time_range(stamps_ns: np.ndarray) -> dict[str, str]:
    return {"start": _iso(stamps_ns.min()), "end": _iso(stamps_ns.max())}
