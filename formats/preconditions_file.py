"""Hand-set preconditions in TOML: a ``[preconditions]`` table (relation = 0 or 1), or one table
per mode (``[preconditions.MODE]``)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from execmodel.core.preconditions import DEFAULT_MODE, PreconditionSet
from execmodel.core.relations import RelationLibrary

from .errors import InputError


def read_preconditions_toml(path: Path, library: RelationLibrary) -> dict[str, PreconditionSet]:
    """Mode -> preconditions from a TOML file; keys must be the library's relations."""
    try:
        document = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise InputError(path, f"cannot read preconditions: {error}") from None
    table = document.get("preconditions", document)
    if table and all(isinstance(v, dict) for v in table.values()):
        modes = {mode: checked_preconditions(v, library, path) for mode, v in table.items()}
    else:
        modes = {DEFAULT_MODE: checked_preconditions(table, library, path)}
    return {mode: PreconditionSet(values) for mode, values in modes.items()}


def checked_preconditions(
    values: dict, library: RelationLibrary, path: Path | None
) -> dict[str, bool]:
    """Relation name -> required value, every name a relation of the library, values 0/1."""
    checked = {}
    for name, value in values.items():
        if name not in library.names:
            raise InputError(path, f"--preconditions: unknown relation {name!r}")
        if isinstance(value, bool) or value in (0, 1):
            checked[name] = bool(value)
        else:
            raise InputError(path, f"--preconditions: {name} must be 0 or 1, found {value!r}")
    return checked
