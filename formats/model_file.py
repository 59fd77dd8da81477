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
from execmodel.core.model import ExecutionModel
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
    moment = (
        dt.datetime.fromtimestamp(int(pinned), dt.UTC) if pinned else dt.datetime.now(dt.UTC)
    )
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
        "provenance": dict(origin),
    }


def write_model(target: str | Path, model: ExecutionModel, origin: Mapping[str, Any]) -> str:
    """Write the model file atomically; returns its SHA-256."""
    data = (json.dumps(model_to_document(model, origin), indent=1, allow_nan=False) + "\n").encode()
    write_bytes_atomically(target, data)
    return hashlib.sha256(data).hexdigest()


class _Reader:
    """Typed access to a JSON document; every problem names the file and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, problem: str) -> InputError:
        return InputError(self.path, f"model key {key!r}: {problem}")

    def get(self, document: Mapping[str, Any], key: str, kind: type | tuple[type, ...]) -> Any:
        if key not in document:
            raise self.fail(key, "missing")
        value = document[key]
        if isinstance(value, bool) and kind in (int, float, (int, float)):
            raise self.fail(key, f"expected a number, found {value!r}")
        if not isinstance(value, kind):
            raise self.fail(key, f"expected {getattr(kind, '__name__', kind)}, found {value!r}")
        return value

    def number(self, document: Mapping[str, Any], key: str, positive: bool = False) -> float:
        value = float(self.get(document, key, (int, float)))
        if not math.isfinite(value) or (positive and value <= 0):
            raise self.fail(key, f"expected a {'positive ' if positive else ''}finite number")
        return value

    def matrix(self, document: Mapping[str, Any], key: str, columns: int | None) -> np.ndarray:
        value = self.get(document, key, list)
        try:
            array = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(key, "expected numbers") from None
        if columns is not None and (array.ndim != 2 or array.shape[1] != columns):
            raise self.fail(key, f"expected rows of {columns} numbers")
        if columns is None and array.ndim != 1:
            raise self.fail(key, "expected a list of numbers")
        if not np.all(np.isfinite(array)):
            raise self.fail(key, "NaN or infinite value")
        return array


def read_model(path: str | Path) -> ModelFile:
    """Load and validate a model file written by :func:`write_model`."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise InputError(path, f"cannot read the model: {error.strerror}") from None
    try:
        document = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise InputError(path, "not a model file (not JSON)") from None
    reader = _Reader(path)
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise InputError(path, f"not a model file (no \"format\": \"{FORMAT}\")")
    file_version = reader.get(document, "version", int)
    if file_version != FORMAT_VERSION:
        raise reader.fail("version", f"unsupported version {file_version}")
    action = reader.get(document, "action", str)
    if action not in LIBRARIES:
        raise reader.fail("action", f"unknown action {action!r}")
    library = LIBRARIES[action]
    n_params = library.n_parameters
    if reader.get(document, "parameter_names", list) != list(library.parameter_names):
        raise reader.fail("parameter_names", f"expected {list(library.parameter_names)}")

    thresholds_doc = reader.get(document, "thresholds", dict)
    thresholds = {k: reader.number(thresholds_doc, k) for k in thresholds_doc}
    try:
        thresholds = library.thresholds(thresholds)
    except KeyError as error:
        raise reader.fail("thresholds", str(error)) from None

    preconditions: dict[str, PreconditionSet] = {}
    for mode, values in reader.get(document, "preconditions", dict).items():
        if not isinstance(values, dict):
            raise reader.fail("preconditions", f"mode {mode!r}: expected an object")
        for name, value in values.items():
            if name not in library.names or not isinstance(value, bool):
                raise reader.fail("preconditions", f"mode {mode!r}: bad entry {name!r}: {value!r}")
        preconditions[mode] = PreconditionSet(dict(values))

    anchor = reader.matrix(document, "sigma_anchor", None)
    if anchor.shape != (n_params,) or np.any(anchor <= 0):
        raise reader.fail("sigma_anchor", f"expected {n_params} positive numbers")

    gp = reader.get(document, "success_model", dict)
    if gp.get("kernel") != "constant * rbf":
        raise reader.fail("success_model.kernel", "expected \"constant * rbf\"")
    train_params = reader.matrix(gp, "train_params", n_params)
    train_success = reader.matrix(gp, "train_success", None)
    if len(train_success) != len(train_params):
        raise reader.fail("success_model.train_success", "length differs from train_params")
    success_model = SuccessModel(
        constant=reader.number(gp, "constant", positive=True),
        length_scale=reader.number(gp, "length_scale", positive=True),
        jitter=reader.number(gp, "jitter", positive=True),
        train_params=train_params,
        train_success=train_success,
    )
    origin = document.get("provenance", {})
    model = ExecutionModel(
        action=action,
        thresholds=thresholds,
        preconditions=preconditions,
        success_model=success_model,
        sigma_anchor=tuple(float(v) for v in anchor),
    )
    return ModelFile(
        model=model,
        provenance=origin if isinstance(origin, dict) else {},
        sha256=hashlib.sha256(raw).hexdigest(),
    )
