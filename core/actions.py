"""The registry of relation libraries: one per action, looked up by the action's name.

A model file names its action (``"grasp_handle"``); :func:`action_library` gives the
:class:`~.relations.RelationLibrary` that reads it, with its parameters, relations, causes and
hand-set preconditions. The handle grasp, the object grasp, the pull and the fridge-handle
grasp are registered here; a new action registers its
library with :func:`register` (see docs/architecture.md, "Adding a relation library").
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from .fridge_handle import GRASP_FRIDGE_HANDLE
from .handle_grasp import HANDLE_GRASP
from .object_grasp import GRASP_OBJECT
from .pull import PULL
from .relations import RelationLibrary, check_parameter_map

_REGISTERED: dict[str, RelationLibrary] = {}

#: Action name -> its relation library (read-only: :func:`register` adds to it).
ACTIONS: Mapping[str, RelationLibrary] = MappingProxyType(_REGISTERED)

#: The action of commands and files that name none: the paper's handle grasp.
DEFAULT_ACTION = HANDLE_GRASP.action


class UnknownAction(KeyError, ValueError):
    """An action no library is registered for; the message names the known ones.

    A KeyError (a failed look-up, as from ``ACTIONS[name]``) and a ValueError (a bad name in
    a file or an option), with the message itself as ``str()`` and ``args[0]``.
    """

    def __init__(self, action: str, known: tuple[str, ...] | None = None) -> None:
        self.action = action
        self.known = tuple(sorted(_REGISTERED)) if known is None else tuple(known)
        names = ", ".join(self.known) or "none"
        super().__init__(f"unknown action {action!r} (known: {names})")

    def __str__(self) -> str:
        return str(self.args[0])

    def __reduce__(self):  # pickles with its fields, to cross process boundaries
        return (type(self), (self.action, self.known))


def action_library(action: str) -> RelationLibrary:
    """The relation library registered for ``action``; :class:`UnknownAction` if none is."""
    try:
        return _REGISTERED[action]
    except (KeyError, TypeError):  # TypeError: an unhashable value read from a file
        raise UnknownAction(action) from None


def register(library: RelationLibrary, replace: bool = False) -> RelationLibrary:
    """Register ``library`` under its action name and return it.

    Registering an equal library again does nothing; another library under a registered name is
    a ValueError unless ``replace``. Its declared relation -> parameter map is checked against
    the one its relations' evaluation shows (:func:`.relations.check_parameter_map`): a
    mismatch is a :class:`.relations.LibraryError` naming the relation.
    """
    if not isinstance(library, RelationLibrary):
        raise TypeError(f"expected a RelationLibrary, found {type(library).__name__}")
    check_parameter_map(library)
    known = _REGISTERED.get(library.action)
    if known is not None and known != library and not replace:
        raise ValueError(f"action {library.action!r} already has a library")
    _REGISTERED[library.action] = library
    return library


def unregister(action: str) -> RelationLibrary:
    """Remove and return the library of ``action`` (:class:`UnknownAction` if none)."""
    library = action_library(action)
    del _REGISTERED[action]
    return library


register(HANDLE_GRASP)
register(GRASP_OBJECT)
register(PULL)
register(GRASP_FRIDGE_HANDLE)
