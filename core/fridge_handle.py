"""The fridge-handle grasp library, registered in :mod:`.actions`, and the handle grasp's
relations and causes in the words of other objects (:func:`handle_relations`,
:func:`handle_causes`), which the object grasp and the pull reuse.

``grasp_fridge_handle`` is the handle grasp's parameters, relations, thresholds, disjoint
groups, causes and hand-set preconditions under its own action name, with words about a fridge
door where the handle grasp's speak of a drawer.
"""

from __future__ import annotations

from dataclasses import replace

from .handle_grasp import HANDLE_GRASP
from .relations import Cause, Relation

# The handle grasp's words about what the handle is fixed to, for an object fixed to nothing.
_FREE_STANDING = (
    ("into the handle or the drawer", "into the handle"),
    ("behind the handle, inside the drawer", "behind the handle"),
)


def reworded(text: str, noun: str, support: str | None) -> str:
    """The handle grasp's ``text`` about another object: "handle" becomes ``noun`` and "the
    drawer" "the ``support``" (what the object is fixed to); with ``support`` None (an object
    fixed to nothing), the words about the drawer are left out and its ends are its sides."""
    if support is None:
        for old, new in _FREE_STANDING:
            text = text.replace(old, new)
        text = text.replace("right end", "right side").replace("left end", "left side")
    else:
        text = text.replace("inside the drawer", f"against the {support}")
        text = text.replace("the drawer", f"the {support}")
    return text.replace("handle", noun)


def handle_relations(
    names: tuple[str, ...] | None = None,
    *,
    noun: str = "handle",
    support: str | None = "drawer",
) -> tuple[Relation, ...]:
    """The handle grasp's relations (``names`` of them, in the handle library's order; None:
    all ten) on the parameters x, y, z (indices 0, 1, 2), with their words about ``noun``
    fixed to ``support`` (:func:`reworded`). Bounds and thresholds are the handle grasp's."""
    chosen = HANDLE_GRASP.relations
    if names is not None:
        unknown = set(names) - set(HANDLE_GRASP.names)
        if unknown:
            raise KeyError(f"the handle grasp has no relations {sorted(unknown)}")
        chosen = tuple(r for r in chosen if r.name in names)
    return tuple(
        replace(
            r,
            phrase=reworded(r.phrase, noun, support),
            beyond=reworded(r.beyond, noun, support),
            close=reworded(r.close, noun, support),
        )
        for r in chosen
    )


def handle_causes(
    names: tuple[str, ...] | None = None,
    *,
    noun: str = "handle",
    support: str | None = "drawer",
) -> tuple[Cause, ...]:
    """The handle grasp's causes (``names`` of them; None: all), with their words about
    ``noun`` fixed to ``support``."""
    chosen = HANDLE_GRASP.causes
    if names is not None:
        chosen = tuple(c for c in chosen if c.name in names)
    return tuple(replace(c, phrase=reworded(c.phrase, noun, support)) for c in chosen)


GRASP_FRIDGE_HANDLE = replace(
    HANDLE_GRASP,
    action="grasp_fridge_handle",
    relations=handle_relations(support="fridge door"),
    causes=handle_causes(support="fridge door"),
)
