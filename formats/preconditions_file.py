"""Hand-set preconditions in TOML: a ``[preconditions]`` table (relation = 0 or 1), or one table
per mode (``[preconditions.MODE]``)."""

from __future__ import annotations

from pathlib import Path

from execmodel.core.preconditions import DEFAULT_MODE, PreconditionSet
from execmodel.core.relations import RelationLibrary

from .errors import InputError, one_line
from .files import read_toml


def read_preconditions_toml(path: Path, library: RelationLibrary) -> dict[str, PreconditionSet]:
    """Mode -> preconditions from a TOML file; keys must be the library's relations.

    Either one table of relations (the default mode) or tables of them, one per mode, never a
    mix. The file must be a regular file of at most 64 MiB (``inputs.READ_WHOLE_LIMIT``).
    """
    path = Path(path)
    document = read_toml(path, "preconditions")
    table = document.get("preconditions", document)
    if not isinstance(table, dict):
        raise InputError(
            path, f"--preconditions: 'preconditions' must be a table, found {_kind(table)}"
        )
    nested = [isinstance(v, dict) for v in table.values()]
    if table and all(nested):
        modes = {mode: checked_preconditions(v, library, path) for mode, v in table.items()}
    elif any(nested):
        mode = next(k for k, v in table.items() if isinstance(v, dict))
        problem = f"[{mode}] is a mode table beside relations (use one or the other)"
        raise InputError(path, f"--preconditions: {problem}")
    else:
        modes = {DEFAULT_MODE: checked_preconditions(table, library, path)}
    return {mode: PreconditionSet(values) for mode, values in modes.items()}


def _kind(value: object) -> str:
    names = {int: "a number", float: "a number", str: "a string", list: "a list", bool: "a boolean"}
    return names.get(type(value), type(value).__name__)


def checked_preconditions(
    values: dict, library: RelationLibrary, path: Path | None
) -> dict[str, bool]:
    """Relation name -> required value, every name a relation of the library, values 0/1."""
    checked = {}
    for name, value in values.items():
        if name not in library.names:
            raise InputError(path, f"--preconditions: unknown relation {name!r}")
        if isinstance(value, bool) or (isinstance(value, int | float) and value in (0, 1)):
            checked[name] = bool(value)
        else:
            shown = one_line(repr(value), 40)
            raise InputError(path, f"--preconditions: {name} must be 0 or 1, found {shown}")
    return checked


def parse_preconditions_option(
    text: str | None, library: RelationLibrary
) -> dict[str, PreconditionSet] | None:
    """``--preconditions``: ``name=0|1,...``, or a TOML file (:func:`read_preconditions_toml`)."""
    if text is None:
        return None
    from execmodel.core.preconditions import DEFAULT_MODE

    path = Path(text)
    if text.endswith(".toml") or path.is_file():
        return read_preconditions_toml(path, library)
    values: dict[str, object] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or value.strip() not in ("0", "1"):
            raise InputError(None, f"--preconditions: expected name=0|1, found {item!r}")
        values[name.strip()] = value.strip() == "1"
    return {DEFAULT_MODE: PreconditionSet(checked_preconditions(values, library, None))}
