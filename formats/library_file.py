"""Relation libraries as data: TOML files, and the JSON object a model file embeds.

A library (:class:`~execmodel.core.relations.RelationLibrary`) is written and read by one walk
over the fields of its dataclasses (``RelationLibrary``, ``Parameter``, ``Relation``, ``Bound``,
``Cause``, ``ModeRule``: :func:`dataclasses.fields` and their type hints), so that a field the
core adds is carried without a change here:

- a dataclass is a table of its fields; a field equal to its default is left out (TOML has no
  null: a field that is None is always its default);
- a ``tuple[X, ...]`` is an array (an array of tables ``[[parameters]]`` at the top level);
  a ``tuple[tuple[str, V], ...]`` of pairs (``paper_preconditions``) and a ``Mapping[str, V]``
  (``default_thresholds``) are tables of ``name = value``, in order;
- a ``Literal`` (a parameter's ``kind``, a bound's ``op`` and ``anchor``) is one of its strings;
- a relation names its parameter by the parameter's name (``parameter = "x"``), not by its
  index.

Conditions are the declared kinds with numbers; nothing in a file is evaluated as code
(``tomllib`` and ``json`` only). Every problem is an :class:`~.errors.InputError` naming the file
and the key (``relations[2].bounds[0].anchor: ...``); see docs/formats.md, "Relation libraries
(TOML)".
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from execmodel.core.relations import KIND_ANCHORS, LibraryError, RelationLibrary

from .errors import InputError
from .files import read_toml

#: Fields whose numbers must be positive and finite (class name, field name); every other
#: number must be finite.
POSITIVE = {
    ("Parameter", "period"),
    ("Parameter", "sigma_anchor"),
    ("RelationLibrary", "default_thresholds"),
}

#: The range those positive numbers must lie in (in the parameter's units).
POSITIVE_RANGE = (1e-9, 1e9)

#: Fields whose strings must not be empty.
NAMES = {
    ("RelationLibrary", "action"),
    ("Parameter", "name"),
    ("Relation", "name"),
    ("Cause", "name"),
}


class LibraryDocumentError(ValueError):
    """A problem with one key of a library document: ``key`` (dotted, with indices) and
    ``problem`` (words), for the reader to name its file."""

    def __init__(self, key: str, problem: str) -> None:
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}" if key else problem)


# ---- the walk ---------------------------------------------------------------------------------


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _optional(hint: Any) -> tuple[Any, bool]:
    """``(the hint without None, whether None was allowed)``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) != 1:
            raise TypeError(f"unsupported field type {hint}")
        return args[0], len(args) < len(typing.get_args(hint))
    return hint, False


def _is_pairs(hint: Any) -> bool:
    """``tuple[tuple[str, V], ...]``: name -> value pairs, stored as a table."""
    if typing.get_origin(hint) is not tuple:
        return False
    args = typing.get_args(hint)
    if len(args) != 2 or args[1] is not Ellipsis or typing.get_origin(args[0]) is not tuple:
        return False
    inner = typing.get_args(args[0])
    return len(inner) == 2 and inner[0] is str and inner[1] is not Ellipsis


def _default(field: dataclasses.Field) -> Any:
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return dataclasses.MISSING


def library_to_document(library: RelationLibrary) -> dict[str, Any]:
    """The library as plain data (tables, arrays, strings, numbers, booleans), as the TOML file
    and a model file's ``library`` object hold it."""
    names = library.parameter_names
    return _encode(library, type(library), {"parameter_names": names})


def _encode(value: Any, hint: Any, context: Mapping[str, Any], owner: str = "", name: str = ""):
    hint, _ = _optional(hint)
    if dataclasses.is_dataclass(hint):
        out: dict[str, Any] = {}
        hints = _hints(hint)
        for field in dataclasses.fields(hint):
            item = getattr(value, field.name)
            if item is None or item == _default(field):
                continue
            if hint.__name__ == "Relation" and field.name == "parameter":
                out[field.name] = context["parameter_names"][item]
                continue
            out[field.name] = _encode(item, hints[field.name], context, hint.__name__, field.name)
        return out
    if _is_pairs(hint):
        value_hint = typing.get_args(typing.get_args(hint)[0])[1]
        return {str(k): _encode(v, value_hint, context, owner, name) for k, v in value}
    origin = typing.get_origin(hint)
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return [_encode(v, args[0], context, owner, name) for v in value]
        return [_encode(v, a, context, owner, name) for v, a in zip(value, args, strict=True)]
    if origin in (Mapping, dict) or hint in (Mapping, dict):
        value_hint = typing.get_args(hint)[1]
        return {str(k): _encode(v, value_hint, context, owner, name) for k, v in value.items()}
    if hint is float:
        number = float(value)
        if not math.isfinite(number):
            raise ValueError(f"{owner}.{name}: {number} is not a finite number")
        return number
    if hint is int:
        return int(value)
    if hint is bool:
        return bool(value)
    return str(value)  # str and Literal


def library_from_document(document: Any) -> RelationLibrary:
    """A library from :func:`library_to_document`'s data, checked key by key.

    Raises :class:`LibraryDocumentError` naming the key: an unknown or missing key, a value of
    the wrong type, an unknown kind, op or anchor, a number that is not finite (a period, a
    threshold, a Σ anchor that is not positive), duplicate names, a relation on a parameter the
    library does not declare, a bound on an unknown threshold or with an anchor its
    parameter's kind has not, a disjoint group, cause or precondition naming an unknown
    relation, a cause naming none; and what the core refuses in building the library
    (:class:`~execmodel.core.relations.LibraryError`, ValueError), under the key of the object
    it refused (the empty key for the library as a whole).
    """
    if not isinstance(document, dict):
        raise LibraryDocumentError("", "expected a table of keys")
    hints = _hints(RelationLibrary)
    fields = {f.name: f for f in dataclasses.fields(RelationLibrary)}
    _check_keys(document, fields, "")
    values: dict[str, Any] = {}
    context: dict[str, Any] = {}
    # Parameters first: relations name them.
    order = ["parameters", *[name for name in fields if name != "parameters"]]
    for name in order:
        if name not in document:
            if _default(fields[name]) is dataclasses.MISSING:
                raise LibraryDocumentError(name, "missing")
            continue
        values[name] = _decode(document[name], hints[name], name, context, "RelationLibrary", name)
        if name == "parameters":
            context["parameter_names"] = tuple(p.name for p in values[name])
            context["parameters"] = values[name]
            _unique([p.name for p in values[name]], "parameters", "name")
    _check_references(values)
    try:
        return RelationLibrary(**values)
    except (LibraryError, ValueError, TypeError) as error:
        raise LibraryDocumentError("", str(error)) from None


def _check_keys(document: Mapping[str, Any], fields: Mapping[str, Any], where: str) -> None:
    for key in document:
        if key not in fields:
            known = ", ".join(fields)
            raise LibraryDocumentError(_join(where, str(key)), f"unknown key (known: {known})")


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


_TYPE_WORDS = {str: "a string", int: "an integer", float: "a number", bool: "true or false"}


def _decode(raw: Any, hint: Any, key: str, context: Mapping[str, Any], owner: str, name: str):
    hint, optional = _optional(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(raw, dict):
            raise LibraryDocumentError(key, "expected a table")
        fields = {f.name: f for f in dataclasses.fields(hint)}
        hints = _hints(hint)
        _check_keys(raw, fields, key)
        values = {}
        for field_name, field in fields.items():
            where = _join(key, field_name)
            if field_name not in raw:
                if _default(field) is dataclasses.MISSING:
                    raise LibraryDocumentError(where, "missing")
                continue
            item = raw[field_name]
            if hint.__name__ == "Relation" and field_name == "parameter":
                values[field_name] = _parameter_index(item, where, context)
                continue
            values[field_name] = _decode(
                item, hints[field_name], where, context, hint.__name__, field_name
            )
        _check_object(hint.__name__, values, key, context)
        try:
            return hint(**values)
        except (LibraryError, ValueError, TypeError) as error:
            raise LibraryDocumentError(key, str(error)) from None
    if _is_pairs(hint):
        if not isinstance(raw, dict):
            raise LibraryDocumentError(key, "expected a table of name = value")
        value_hint = typing.get_args(typing.get_args(hint)[0])[1]
        return tuple(
            (k, _decode(v, value_hint, _join(key, k), context, owner, name)) for k, v in raw.items()
        )
    origin = typing.get_origin(hint)
    if origin is tuple:
        if not isinstance(raw, list):
            raise LibraryDocumentError(key, "expected an array")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                _decode(v, args[0], f"{key}[{i}]", context, owner, name) for i, v in enumerate(raw)
            )
        if len(raw) != len(args):
            raise LibraryDocumentError(key, f"expected an array of {len(args)}")
        return tuple(
            _decode(v, a, f"{key}[{i}]", context, owner, name)
            for i, (v, a) in enumerate(zip(raw, args, strict=True))
        )
    if origin in (Mapping, dict) or hint in (Mapping, dict):
        if not isinstance(raw, dict):
            raise LibraryDocumentError(key, "expected a table of name = value")
        value_hint = typing.get_args(hint)[1]
        return {
            k: _decode(v, value_hint, _join(key, k), context, owner, name) for k, v in raw.items()
        }
    if typing.get_origin(hint) is typing.Literal:
        allowed = typing.get_args(hint)
        if raw not in allowed or not isinstance(raw, str):
            known = ", ".join(repr(a) for a in allowed)
            raise LibraryDocumentError(key, f"unknown {name} {raw!r:.40} (known: {known})")
        return raw
    if hint is float:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise LibraryDocumentError(key, f"expected a number, found {raw!r:.40}")
        number = float(raw)
        positive = (owner, name) in POSITIVE
        if not math.isfinite(number) or (positive and number <= 0):
            what = "a positive finite number" if positive else "a finite number"
            raise LibraryDocumentError(key, f"expected {what}, found {raw!r:.40}")
        if positive and not POSITIVE_RANGE[0] <= number <= POSITIVE_RANGE[1]:
            # A Σ anchor of 1e-300 overflows 1/Σ; no length, angle or duration is that small.
            low, high = POSITIVE_RANGE
            raise LibraryDocumentError(key, f"expected {low:g} to {high:g}, found {raw!r:.40}")
        return number
    if hint in _TYPE_WORDS:
        if not isinstance(raw, hint) or (hint is int and isinstance(raw, bool)):
            raise LibraryDocumentError(key, f"expected {_TYPE_WORDS[hint]}, found {raw!r:.40}")
        if hint is str and (owner, name) in NAMES and not raw:
            raise LibraryDocumentError(key, "expected a name, found an empty string")
        return raw
    if optional and raw is None:  # pragma: no cover - TOML has no null; JSON's null
        return None
    raise LibraryDocumentError(key, f"unsupported value {raw!r:.40}")  # pragma: no cover


def _parameter_index(raw: Any, key: str, context: Mapping[str, Any]) -> int:
    names = context.get("parameter_names", ())
    if not isinstance(raw, str):
        raise LibraryDocumentError(key, f"expected a parameter's name, found {raw!r:.40}")
    if raw not in names:
        declared = ", ".join(names) or "none"
        raise LibraryDocumentError(
            key, f"{raw!r} is not a parameter the library declares (declared: {declared})"
        )
    return names.index(raw)


def _check_object(cls: str, values: Mapping[str, Any], key: str, context: Mapping[str, Any]):
    """What one relation's bounds need of its parameter: anchors of its kind."""
    if cls != "Relation" or "parameter" not in values:
        return
    parameter = context["parameters"][values["parameter"]]
    fits = KIND_ANCHORS.get(parameter.kind, ())
    for i, bound in enumerate(values.get("bounds", ())):
        if bound.anchor not in fits:
            raise LibraryDocumentError(
                f"{key}.bounds[{i}].anchor",
                f"anchor {bound.anchor!r} does not fit the {parameter.kind} {parameter.name!r} "
                f"(its anchors: {', '.join(fits)})",
            )


def _unique(names: list[str], where: str, field: str) -> None:
    seen: set[str] = set()
    for i, name in enumerate(names):
        if name in seen:
            raise LibraryDocumentError(f"{where}[{i}].{field}", f"duplicate name {name!r}")
        seen.add(name)


def _check_references(values: Mapping[str, Any]) -> None:
    """Names: unique relations and causes; groups, causes, preconditions and bounds that name
    what the library declares."""
    relations = values.get("relations", ())
    _unique([r.name for r in relations], "relations", "name")
    known = {r.name for r in relations}
    thresholds = dict(values.get("default_thresholds", {}))
    for i, relation in enumerate(relations):
        for j, bound in enumerate(relation.bounds):
            if bound.threshold is not None and bound.threshold not in thresholds:
                declared = ", ".join(thresholds) or "none"
                raise LibraryDocumentError(
                    f"relations[{i}].bounds[{j}].threshold",
                    f"unknown threshold {bound.threshold!r} (declared: {declared})",
                )
    for i, group in enumerate(values.get("disjoint_groups", ())):
        for name in group:
            if name not in known:
                raise LibraryDocumentError(f"disjoint_groups[{i}]", f"unknown relation {name!r}")
    causes = values.get("causes", ())
    _unique([c.name for c in causes], "causes", "name")
    for i, cause in enumerate(causes):
        if not cause.relations:
            raise LibraryDocumentError(f"causes[{i}].relations", "names no relation")
        for name in cause.relations:
            if name not in known:
                raise LibraryDocumentError(f"causes[{i}].relations", f"unknown relation {name!r}")
    for name, _ in values.get("paper_preconditions", ()):
        if name not in known:
            raise LibraryDocumentError(f"paper_preconditions.{name}", "unknown relation")


# ---- TOML -------------------------------------------------------------------------------------


def write_library_toml(library: RelationLibrary) -> str:
    """The library as a TOML document (see :func:`read_library_toml`): the top-level values,
    then its tables (``[default_thresholds]``, ``[paper_preconditions]``, ``[mode_rule]``), then
    its arrays of tables (``[[parameters]]``, ``[[relations]]``, ``[[causes]]``)."""
    document = library_to_document(library)
    plain = {k: v for k, v in document.items() if not _is_table(v) and not _is_tables(v)}
    lines = [f"{_key(k)} = {_value(v, multiline=True)}" for k, v in plain.items()]
    for key, value in document.items():
        if _is_table(value):
            lines += ["", f"[{_key(key)}]", *(f"{_key(k)} = {_value(v)}" for k, v in value.items())]
    for key, value in document.items():
        if _is_tables(value):
            for item in value:
                lines += ["", f"[[{_key(key)}]]"]
                lines += [f"{_key(k)} = {_value(v, multiline=True)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"


def _is_table(value: Any) -> bool:
    return isinstance(value, dict)


def _is_tables(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _key(key: str) -> str:
    if key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key):
        return key
    return _string(key)


def _string(text: str) -> str:
    out = []
    for c in text:
        if c == '"':
            out.append('\\"')
        elif c == "\\":
            out.append("\\\\")
        elif c == "\n":
            out.append("\\n")
        elif c == "\t":
            out.append("\\t")
        elif ord(c) < 0x20 or ord(c) == 0x7F or not c.isprintable():
            out.append(f"\\u{ord(c):04x}" if ord(c) <= 0xFFFF else f"\\U{ord(c):08x}")
        else:
            out.append(c)
    return '"' + "".join(out) + '"'


def _value(value: Any, multiline: bool = False) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # finite (checked); always with "." or "e": a float in TOML too
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, dict):
        inner = ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items())
        return "{ " + inner + " }" if inner else "{}"
    items = [_value(v) for v in value]
    if multiline and any(isinstance(v, dict | list) for v in value):
        return "[\n" + "".join(f"    {item},\n" for item in items) + "]"
    return "[" + ", ".join(items) + "]"


def read_library_toml(path: str | Path) -> RelationLibrary:
    """A relation library from a TOML file written by :func:`write_library_toml` or by hand.

    Every problem is an InputError naming the file and the key (exit 2): an unknown key, kind,
    op or anchor, a relation on a parameter the library does not declare, duplicate names, a
    group or cause naming an unknown relation, a period or threshold that is not a positive
    finite number; what the core refuses in building the library, and a relation whose
    declared parameter its bounds contradict
    (:func:`~execmodel.core.relations.check_parameter_map`), name the file. The library is not
    registered (:func:`~execmodel.core.actions.register` does that).
    """
    path = Path(path)
    document = read_toml(path, "the relation library")
    return _built(path, document, lambda key, problem: InputError(path, f"{key}: {problem}"))


def _built(path: Path, document: Any, fail: Callable[[str, str], InputError]) -> RelationLibrary:
    from execmodel.core.relations import check_parameter_map

    try:
        library = library_from_document(document)
        check_parameter_map(library)
    except LibraryDocumentError as error:
        if not error.key:
            raise InputError(path, error.problem) from None
        raise fail(error.key, error.problem) from None
    except (LibraryError, ValueError) as error:
        raise InputError(path, str(error)) from None
    return library


def library_from_model(path: Path, document: Any, prefix: str) -> RelationLibrary:
    """A model file's embedded library (:func:`library_to_document`'s object under key
    ``prefix``); problems are InputError ``model key '<prefix>.<key>': ...``."""
    return _built(
        path,
        document,
        lambda key, problem: InputError(path, f"model key {prefix + '.' + key!r}: {problem}"),
    )


# ---- built-in libraries -----------------------------------------------------------------------


def built_in_libraries() -> tuple[RelationLibrary, ...]:
    """The libraries execmodel ships (:mod:`execmodel.core.actions` registers them on import):
    a model of one of them names its action alone; any other carries its library."""
    from execmodel.core.fridge_handle import GRASP_FRIDGE_HANDLE
    from execmodel.core.handle_grasp import HANDLE_GRASP
    from execmodel.core.object_grasp import GRASP_OBJECT
    from execmodel.core.pull import PULL

    return (HANDLE_GRASP, GRASP_OBJECT, PULL, GRASP_FRIDGE_HANDLE)


def is_built_in(library: RelationLibrary) -> bool:
    """Whether ``library`` is one execmodel ships, as it ships it."""
    return any(
        library is known or (library.action == known.action and library == known)
        for known in built_in_libraries()
    )


def action_option(text: str | None) -> RelationLibrary | None:
    """``--action``: a built-in library by name, or a relation library in TOML (registered
    under its action name); None when not given. An unknown name or a library that clashes
    with a registered one is bad input."""
    if text is None:
        return None
    from execmodel.core.actions import UnknownAction, action_library, register

    if text.endswith(".toml") or Path(text).is_file():
        try:
            return register(read_library_toml(Path(text)))
        except ValueError as error:
            raise InputError(text, str(error)) from None
    try:
        return action_library(text)
    except UnknownAction as error:
        raise InputError(None, f"--action: {error}") from None


def built_in_toml(name: str) -> str:
    """``actions show NAME``: a built-in library as TOML; an unknown name is bad input."""
    from execmodel.core.actions import UnknownAction, action_library

    try:
        return write_library_toml(action_library(name))
    except UnknownAction as error:
        raise InputError(None, str(error)) from None
