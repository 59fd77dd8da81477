"""Precondition learning by relation entropy over successful experiences (one set per mode)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .relations import RelationLibrary

#: Relations whose entropy over successes is below this many bits become preconditions.
ENTROPY_THRESHOLD = 0.1

#: Mode used for experiences without one.
DEFAULT_MODE = ""


@dataclass(frozen=True)
class PreconditionSet:
    """The preconditions R_q of one mode q: relation name -> required value."""

    values: Mapping[str, bool]

    def masks(self, library: RelationLibrary) -> tuple[np.ndarray, np.ndarray]:
        """``(required, expected)``: two ``(n_relations,)`` bool arrays in library order."""
        required = np.zeros(len(library.relations), dtype=bool)
        expected = np.zeros(len(library.relations), dtype=bool)
        for name, value in self.values.items():
            j = library.index(name)
            required[j] = True
            expected[j] = bool(value)
        return required, expected


def relation_entropy(values: np.ndarray) -> np.ndarray:
    """Entropy in bits of each column of a ``(N, n_relations)`` bool array (0 for N = 0)."""
    values = np.asarray(values, dtype=bool)
    if values.shape[0] == 0:
        return np.zeros(values.shape[1])
    from scipy.special import entr  # here: importing scipy.special takes 0.3 s at start

    p_true = values.mean(axis=0)
    # entr(p) = -p ln p
    return (entr(p_true) + entr(1.0 - p_true)) / np.log(2.0)


def learn_preconditions(
    library: RelationLibrary,
    relation_values: np.ndarray,
    success: np.ndarray,
    modes: Sequence[str],
    threshold: float = ENTROPY_THRESHOLD,
) -> dict[str, PreconditionSet]:
    """Learn one precondition set per mode.

    Parameters
    ----------
    relation_values : ndarray
        ``(N, n_relations)`` bool relation values of the experiences.
    success : ndarray
        ``(N,)`` bool outcome; only successful experiences are used.
    modes : Sequence[str]
        ``(N,)`` mode of each experience (:data:`DEFAULT_MODE` when none).
    threshold : float
        entropy threshold in bits.

    Returns
    -------
    mode -> preconditions: every relation whose entropy over that mode's successes is below
    ``threshold``, with its majority value. A mode with no successes gets no preconditions.
    """
    relation_values = np.asarray(relation_values, dtype=bool)
    success = np.asarray(success, dtype=bool)
    modes = np.asarray(modes, dtype=object)
    learned: dict[str, PreconditionSet] = {}
    for mode in sorted(set(modes.tolist())):
        rows = relation_values[(modes == mode) & success]
        if rows.shape[0] == 0:
            learned[mode] = PreconditionSet({})
            continue
        bits = relation_entropy(rows)
        majority = rows.mean(axis=0) >= 0.5
        learned[mode] = PreconditionSet(
            {name: bool(majority[j]) for j, name in enumerate(library.names) if bits[j] < threshold}
        )
    return learned
