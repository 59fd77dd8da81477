"""Writing results in the format the target's ending asks for: ``.parquet`` or ``.mcap``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa

from .experiences import Experiences, experiences_to_table, write_parquet
from .mcap_results import AttemptScene, write_diagnoses_mcap, write_experiences_mcap
from .mcap_session import write_session_mcap


def is_mcap(target: Path) -> bool:
    return Path(target).suffix.lower() == ".mcap"


def write_diagnoses_output(target: Path, table: pa.Table, scenes: Sequence[AttemptScene]) -> None:
    """The diagnoses table as Parquet, or as MCAP with its 3D scenes."""
    if is_mcap(target):
        write_diagnoses_mcap(target, table, scenes)
    else:
        write_parquet(table, target)


def write_synthetic_output(target: Path, table: pa.Table, scenes: Sequence[AttemptScene]) -> None:
    """Synthetic experiences as Parquet, or as MCAP with its 3D scenes."""
    if is_mcap(target):
        write_experiences_mcap(target, table, scenes)
    else:
        write_parquet(table, target)


def write_session_output(
    target: Path, experiences: Experiences, other_boxes: list[np.ndarray] | None = None
) -> None:
    """A (simulated) session as a Parquet experience table, or as a ROS 2 MCAP recording."""
    if is_mcap(target):
        write_session_mcap(target, experiences, other_boxes)
    else:
        write_parquet(experiences_to_table(experiences), target)
