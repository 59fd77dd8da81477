"""Links that open a recording in Foxglove at the moment of an attempt.

``foxglove_url`` is ``https://app.foxglove.dev/view?ds=remote-file&ds.url=<URL>&time=<T>``: URL
is the base the recordings are served from plus the recording's file name, T the attempt's
time in RFC 3339. The diagnoses, the corrections and both reports carry it when a command is
given ``--foxglove-base URL``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import PurePath
from urllib.parse import quote, unquote, urlsplit

import numpy as np
import pyarrow as pa

from .errors import InputError
from .tables import rfc3339

#: Foxglove's web app; ``ds=remote-file`` opens the file at ``ds.url``.
FOXGLOVE_VIEW = "https://app.foxglove.dev/view"

#: The column that holds the links.
COLUMN = "foxglove_url"


def check_base(base: str | None) -> str | None:
    """``--foxglove-base``: the base as given if it is an http(s) URL (Foxglove fetches a
    remote file over HTTP, so a local path cannot be opened from it); None stays None;
    anything else is an InputError saying what is wrong."""
    if base is None:
        return None
    parts = urlsplit(base)
    if parts.scheme not in ("http", "https") or not parts.netloc or parts.query:
        raise InputError(
            None,
            f"--foxglove-base {base!r}: expected an http:// or https:// URL, without a query, "
            "that the recordings are served from",
        )
    return base


def recording_name(source: str) -> str:
    """The file name a row was read from (``/data/night/grasps.mcap`` -> ``grasps.mcap``)."""
    return PurePath(str(source)).name


def foxglove_urls(base: str, sources: Sequence[str], stamps_ns: np.ndarray) -> list[str]:
    """One link per row: ``sources`` ``(N,)`` the files the rows were read from, ``stamps_ns``
    ``(N,)`` int64 nanoseconds since the epoch, UTC."""
    prefix = base if base.endswith("/") else base + "/"
    times = rfc3339(np.asarray(stamps_ns, dtype=np.int64))
    return [
        f"{FOXGLOVE_VIEW}?ds=remote-file"
        f"&ds.url={quote(prefix + quote(recording_name(source)), safe='')}"
        f"&time={quote(str(time), safe='')}"
        for source, time in zip(sources, times, strict=True)
    ]


def with_links(table: pa.Table, base: str | None, sources: Sequence[str]) -> pa.Table:
    """The table with a ``foxglove_url`` column from its ``stamp`` column and the rows'
    ``sources``; the table as it is when ``base`` is None."""
    if base is None:
        return table
    from .tables import timestamp_ns

    stamps = timestamp_ns(table.column("stamp")).to_numpy()
    return table.append_column(COLUMN, pa.array(foxglove_urls(base, sources, stamps), pa.string()))


def recording_of_link(url: str) -> str:
    """The recording's file name a link opens, or "" when it is not one of ours."""
    for part in urlsplit(url).query.split("&"):
        key, _, value = part.partition("=")
        if key == "ds.url":
            return unquote(PurePath(unquote(value)).name)
    return ""
