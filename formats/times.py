"""Times in messages: a log time or header stamp (ns since the epoch, UTC) as ISO 8601 text,
the way ``execmodel info`` and the tables show them, so that an error can be matched with both."""

from __future__ import annotations

import numpy as np


def iso_time(ns: int, unit: str = "ns") -> str:
    """``2026-02-10T14:00:14.012999999Z``: ISO 8601 UTC to the nanosecond (``unit``: cut to
    ``"ms"``, ``"s"``, ... as numpy's datetime units)."""
    return str(np.datetime64(int(ns), "ns").astype(f"datetime64[{unit}]")) + "Z"
