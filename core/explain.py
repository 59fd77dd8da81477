"""One human sentence per diagnosis, from the relation library's phrases."""

from __future__ import annotations

import numpy as np

from .relations import RelationLibrary


def describe(library: RelationLibrary, relation: str, value: bool) -> str:
    """ "below the handle" for a true relation, "not centred on ..." for a false one."""
    phrase = library.relations[library.index(relation)].phrase
    return phrase if value else f"not {phrase}"


def explain_diagnosis(
    library: RelationLibrary,
    diagnosed: np.ndarray,
    expected: np.ndarray,
    already_violated: np.ndarray,
    expansions: int,
    support: np.ndarray | None = None,
    alpha: float = 0.8,
) -> str:
    """The explanation of one failure.

    ``diagnosed``, ``expected`` and ``already_violated`` are ``(n_relations,)`` bool: D, the
    precondition values of the failure's mode, and the preconditions the grasp violated as
    commanded; ``support`` the fraction of runs that found each relation, α the threshold.
    """
    names = library.names
    picked = np.flatnonzero(diagnosed)
    if len(picked) == 0:
        if support is not None and np.max(support, initial=0.0) > 0:
            best = int(np.argmax(support))
            return (
                f"No diagnosis: no violation was found in more than {alpha:.0%} of the runs "
                f"(most often {names[best]}, in {support[best]:.0%})."
            )
        return (
            "No diagnosis: no precondition violation was found near the grasp "
            f"(search region grown {expansions} times)."
        )
    # A diagnosed relation has the opposite of its precondition value.
    parts = [describe(library, names[j], not expected[j]) for j in picked]
    sentence = "The gripper was " + _join(parts)
    standing = [names[j] for j in picked if already_violated[j]]
    if standing:
        sentence += " (already so as commanded: " + ", ".join(standing) + ")"
    elif expansions:
        sentence += f" (close to it: found after {expansions} search-region expansions)"
    return sentence + "."


def _join(parts: list[str]) -> str:
    if len(parts) == 1:
        return parts[0]
    return ", ".join(parts[:-1]) + " and " + parts[-1]
