"""Times in messages: a log time or header stamp (ns since the epoch, UTC) as ISO 8601 text,
the way ``execmodel info`` and the tables show them, so that an error can be matched with both."""

from __future__ import annotations

import numpy as np


def iso_time(ns: int) -> str:
    """``2026-02-10T14:00:14.012999999Z``: ISO 8601 UTC to the nanosecond."""
    return str(np.datetime64(int(ns), "ns")) + "Z"
