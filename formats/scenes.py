"""The 3D scene of each attempt (a ``foxglove.SceneUpdate`` in MCAP results), from the rows."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .experiences import Experiences
from .mcap_results import AttemptScene


def attempt_scenes(
    attempts: Experiences,
    frame: str,
    labels: Sequence[str],
    falsifying: np.ndarray | None = None,
    corrected: np.ndarray | None = None,
) -> list[AttemptScene]:
    """One scene per attempt: its box and grasp, with x_f and the corrected grasp where given.

    ``falsifying`` and ``corrected`` are ``(N, 3)`` absolute positions, metres, in ``frame``;
    a row of NaN draws nothing for that attempt.
    """

    def point(points: np.ndarray | None, i: int) -> np.ndarray | None:
        if points is None or np.isnan(points[i]).any():
            return None
        return points[i]

    return [
        AttemptScene(
            episode_id=str(attempts.episode_id[i]),
            stamp_ns=int(attempts.stamp[i].astype("datetime64[ns]").astype(np.int64)),
            frame=frame,
            box=attempts.boxes[i],
            failed=attempts.gripper[i],
            falsifying=point(falsifying, i),
            corrected=point(corrected, i),
            label=labels[i],
        )
        for i in range(len(attempts))
    ]
