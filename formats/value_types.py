"""The types of value the readers accept: Arrow column types of the tables read, and numbers in
JSON documents (model files, results as MCAP messages)."""

from __future__ import annotations

import pyarrow as pa


def _values_of(kind: pa.DataType) -> pa.DataType:
    """A dictionary-encoded column's value type (pandas' categoricals), any other type itself."""
    return kind.value_type if pa.types.is_dictionary(kind) else kind


def is_string_type(kind: pa.DataType) -> bool:
    """A column of strings (``string``, ``large_string``, or a dictionary of them)."""
    kind = _values_of(kind)
    return pa.types.is_string(kind) or pa.types.is_large_string(kind)


def is_number_type(kind: pa.DataType) -> bool:
    """A column of numbers (floating point, integer, or a dictionary of them) or of nulls only."""
    kind = _values_of(kind)
    return pa.types.is_floating(kind) or pa.types.is_integer(kind) or pa.types.is_null(kind)


def is_json_number(value: object) -> bool:
    """A number as :func:`json.loads` gives it (int or float), never a bool."""
    return isinstance(value, int | float) and not isinstance(value, bool)
