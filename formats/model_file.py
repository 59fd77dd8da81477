"""The model file: a versioned JSON document. Loading it never executes code (no pickle)."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
from execmodel.core.handle_grasp import LIBRARIES
from execmodel.core.model import ExecutionModel, SearchDefaults
from execmodel.core.preconditions import PreconditionSet
from execmodel.core.success_model import SuccessModel

from .atomic import write_bytes_atomically
from .errors import InputError

FORMAT = "execmodel-model"
FORMAT_VERSION = 1


def tool_version() -> str:
    try:
        return version("execmodel")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "unknown"


def sha256_of(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def creation_time() -> str:
    """Now, in UTC ISO 8601; ``SOURCE_DATE_EPOCH`` pins it, for byte-identical model files."""
    pinned = os.environ.get("SOURCE_DATE_EPOCH")
    moment = dt.datetime.fromtimestamp(int(pinned), dt.UTC) if pinned else dt.datetime.now(dt.UTC)
    return moment.replace(microsecond=0).isoformat().replace("+00:00", "Z")


def provenance(inputs: Sequence[Path], command: str) -> dict[str, Any]:
    """Where a model came from: input files with their SHA-256, tool version, time, command."""
    return {
        "inputs": [{"path": str(p), "sha256": sha256_of(p)} for p in inputs],
        "tool_version": tool_version(),
        "created": creation_time(),
        "command": command,
    }


@dataclass(frozen=True)
class ModelFile:
    """A model as stored: the execution model, its provenance, and the file's own SHA-256."""

    model: ExecutionModel
    provenance: Mapping[str, Any]
    sha256: str = ""

    @property
    def model_id(self) -> str:
        """Short id of the model file: the first 16 hex digits of its SHA-256."""
        return self.sha256[:16]


def model_to_document(model: ExecutionModel, origin: Mapping[str, Any]) -> dict[str, Any]:
    f = model.success_model
    return {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "action": model.action,
        "parameter_names": list(model.library.parameter_names),
        "thresholds": {k: float(v) for k, v in sorted(model.thresholds.items())},
        "preconditions": {
            mode: {name: bool(value) for name, value in sorted(pre.values.items())}
            for mode, pre in sorted(model.preconditions.items())
        },
        "sigma_anchor": [float(v) for v in model.sigma_anchor],
        "success_model": {
            "kind": "gaussian_process_regression",
            "kernel": "constant * rbf",
            "constant": f.constant,
            "length_scale": f.length_scale,
            "jitter": f.jitter,
            "prediction_clip": [0.0, 1.0],
            "train_params": f.train_params.tolist(),
            "train_success": f.train_success.tolist(),
        },
        **(
            {}
            if model.search is None
            else {
                "search": {
                    "sigma": [float(v) for v in model.search.sigma],
                    "alpha": float(model.search.alpha),
                }
            }
        ),
        "provenance": dict(origin),
    }


def write_model(target: str | Path, model: ExecutionModel, origin: Mapping[str, Any]) -> str:
    """Write the model file atomically; returns its SHA-256."""
    data = (json.dumps(model_to_document(model, origin), indent=1, allow_nan=False) + "\n").encode()
    write_bytes_atomically(target, data)
    return hashlib.sha256(data).hexdigest()


_KIND_NAMES = {int: "an integer", str: "a string", list: "a list", dict: "an object"}


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class _Reader:
    """Typed access to one JSON object; every problem names the file and the dotted key."""

    def __init__(self, path: Path, document: Mapping[str, Any], prefix: str = "") -> None:
        self.path = path
        self.document = document
        self.prefix = prefix

    def fail(self, key: str, problem: str) -> InputError:
        return InputError(self.path, f"model key {self.prefix + key!r}: {problem}")

    def child(self, key: str) -> _Reader:
        return _Reader(self.path, self.get(key, dict), f"{self.prefix}{key}.")

    def get(self, key: str, kind: type) -> Any:
        if key not in self.document:
            raise self.fail(key, "missing")
        value = self.document[key]
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            expected = _KIND_NAMES.get(kind, kind.__name__)
            raise self.fail(key, f"expected {expected}, found {value!r:.40}")
        return value

    def number(self, key: str, positive: bool = False) -> float:
        if key not in self.document:
            raise self.fail(key, "missing")
        value = self.document[key]
        if not _is_number(value):
            raise self.fail(key, f"expected a number, found {value!r:.40}")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number) or (positive and number <= 0):
            raise self.fail(key, f"expected a {'positive ' if positive else ''}finite number")
        return number

    def numbers(self, key: str, columns: int | None) -> np.ndarray:
        """A list of numbers (``columns`` None) or of rows of ``columns`` numbers."""
        value = self.get(key, list)
        rows = value if columns is not None else [value]
        shape_ok = all(
            isinstance(row, list) and (columns is None or len(row) == columns) for row in rows
        )
        if not shape_ok:
            raise self.fail(key, f"expected rows of {columns} numbers")
        if not all(_is_number(v) for row in rows for v in row):
            raise self.fail(key, "expected numbers only")
        try:
            array = np.array(value, dtype=float).reshape(-1, columns or max(len(value), 1))
        except OverflowError:
            raise self.fail(key, "number out of range") from None
        if not np.all(np.isfinite(array)):
            raise self.fail(key, "NaN or infinite value")
        return array if columns is not None else array.reshape(-1)


def read_model(path: str | Path) -> ModelFile:
    """Load and validate a model file written by :func:`write_model`."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise InputError(path, f"cannot read the model: {error.strerror}") from None
    try:
        document = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        raise InputError(path, "not a model file (not JSON)") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise InputError(path, f'not a model file (no "format": "{FORMAT}")')
    reader = _Reader(path, document)
    file_version = reader.get("version", int)
    if file_version != FORMAT_VERSION:
        raise reader.fail("version", f"unsupported version {file_version}")
    action = reader.get("action", str)
    if action not in LIBRARIES:
        raise reader.fail("action", f"unknown action {action!r}")
    library = LIBRARIES[action]
    n_params = library.n_parameters
    if reader.get("parameter_names", list) != list(library.parameter_names):
        raise reader.fail("parameter_names", f"expected {list(library.parameter_names)}")

    threshold_reader = reader.child("thresholds")
    thresholds = {k: threshold_reader.number(k, positive=True) for k in threshold_reader.document}
    try:
        thresholds = library.thresholds(thresholds)
    except KeyError as error:
        raise reader.fail("thresholds", str(error)) from None

    preconditions: dict[str, PreconditionSet] = {}
    for mode, values in reader.get("preconditions", dict).items():
        if not isinstance(values, dict):
            raise reader.fail("preconditions", f"mode {mode!r}: expected an object")
        for name, value in values.items():
            if name not in library.names or not isinstance(value, bool):
                raise reader.fail("preconditions", f"mode {mode!r}: bad entry {name!r}: {value!r}")
        preconditions[mode] = PreconditionSet(dict(values))

    anchor = reader.numbers("sigma_anchor", None)
    if anchor.shape != (n_params,) or np.any(anchor <= 0):
        raise reader.fail("sigma_anchor", f"expected {n_params} positive numbers")

    gp = reader.child("success_model")
    if gp.document.get("kernel") != "constant * rbf":
        raise gp.fail("kernel", 'expected "constant * rbf"')
    train_params = gp.numbers("train_params", n_params)
    train_success = gp.numbers("train_success", None)
    if len(train_success) != len(train_params) or len(train_params) < 2:
        raise gp.fail("train_success", "expected one label per training row (at least two)")
    if not np.all((train_success == 0) | (train_success == 1)):
        raise gp.fail("train_success", "labels must be 0 or 1")
    success_model = SuccessModel(
        constant=gp.number("constant", positive=True),
        length_scale=gp.number("length_scale", positive=True),
        jitter=gp.number("jitter", positive=True),
        train_params=train_params,
        train_success=train_success,
    )
    search = None
    if "search" in document:
        settings = reader.child("search")
        sigma = settings.numbers("sigma", None)
        if sigma.shape != (n_params,) or np.any(sigma <= 0):
            raise settings.fail("sigma", f"expected {n_params} positive numbers")
        alpha = settings.number("alpha")
        if not 0 <= alpha < 1:
            raise settings.fail("alpha", "expected a fraction in [0, 1)")
        search = SearchDefaults(sigma=tuple(float(v) for v in sigma), alpha=alpha)
    origin = document.get("provenance", {})
    model = ExecutionModel(
        action=action,
        thresholds=thresholds,
        preconditions=preconditions,
        success_model=success_model,
        sigma_anchor=tuple(float(v) for v in anchor),
        search=search,
    )
    return ModelFile(
        model=model,
        provenance=origin if isinstance(origin, dict) else {},
        sha256=hashlib.sha256(raw).hexdigest(),
    )
