"""The model file: a versioned JSON document. Loading it never executes code (no pickle)."""

from __future__ import annotations

import base64
import datetime as dt
import hashlib
import itertools
import json
import math
import os
import stat
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
from execmodel.core.actions import UnknownAction, action_library
from execmodel.core.experiences import Experiences
from execmodel.core.model import ExecutionModel, SearchDefaults, success_scales
from execmodel.core.preconditions import PreconditionSet
from execmodel.core.success_model import (
    ARD_KERNEL,
    CONSTANT_BOUNDS,
    FRAMES,
    JITTER_BOUNDS,
    LENGTH_SCALE_BOUNDS,
    PAPER_KERNEL,
    AnySuccessModel,
    SparseSuccessModel,
    SuccessModel,
    SuccessTrend,
    check_frame,
)

from .atomic import write_bytes_atomically
from .errors import InputError
from .value_types import is_json_number

FORMAT = "execmodel-model"
FORMAT_VERSION = 1

#: The version of files whose F is the sparse GP (``success_model.kind`` below); files with the
#: exact GP keep version 1, byte for byte.
SPARSE_FORMAT_VERSION = 2
SPARSE_KIND = "sparse_gaussian_process_regression"
EXACT_KIND = "gaussian_process_regression"

#: The version of files whose F has the ARD kernel (a length scale per parameter and a noise
#: term), exact or sparse by ``success_model.kind``; files of the paper's kernel keep version 1
#: or 2 and their bytes.
ARD_FORMAT_VERSION = 3

#: ``success_model.kernel`` of each kernel, as the file names it.
KERNEL_NAMES = {PAPER_KERNEL: "constant * rbf", ARD_KERNEL: "constant * ard_rbf + white"}

#: The range a stored ARD hyperparameter may have: positive and far from what overflows.
ARD_VALUE_BOUNDS = (1e-12, 1e12)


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


def creation_time() -> str | None:
    """``SOURCE_DATE_EPOCH`` in UTC ISO 8601, or None: a model file holds no wall-clock time
    unless asked for, so that the same inputs and options give the same bytes."""
    pinned = os.environ.get("SOURCE_DATE_EPOCH")
    if not pinned:
        return None
    try:
        moment = dt.datetime.fromtimestamp(int(pinned), dt.UTC)
    except (ValueError, OverflowError, OSError):
        raise InputError(None, f"SOURCE_DATE_EPOCH={pinned!r} is not a Unix time") from None
    return moment.replace(microsecond=0).isoformat().replace("+00:00", "Z")


def provenance(inputs: Sequence[Path], command: str) -> dict[str, Any]:
    """Where a model came from: each input's file name and SHA-256 (not its path as typed, so
    the bytes do not depend on the working folder), the tool version, the command, and the
    time when ``SOURCE_DATE_EPOCH`` gives one."""
    origin: dict[str, Any] = {
        "inputs": [{"name": Path(p).name, "sha256": sha256_of(p)} for p in inputs],
        "tool_version": tool_version(),
        "command": command,
    }
    created = creation_time()
    if created is not None:
        origin["created"] = created
    return origin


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
    sparse = isinstance(f, SparseSuccessModel)
    if f.kernel == ARD_KERNEL:
        file_version = ARD_FORMAT_VERSION
    else:
        file_version = SPARSE_FORMAT_VERSION if sparse else FORMAT_VERSION
    return {
        "format": FORMAT,
        "version": file_version,
        "action": model.action,
        "parameter_names": list(model.library.parameter_names),
        **_embedded_library(model.library),
        "thresholds": {k: float(v) for k, v in sorted(model.thresholds.items())},
        "preconditions": {
            mode: {name: bool(value) for name, value in sorted(pre.values.items())}
            for mode, pre in sorted(model.preconditions.items())
        },
        "sigma_anchor": [float(v) for v in model.sigma_anchor],
        "success_model": _sparse_document(f) if sparse else _exact_document(f),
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


def _embedded_library(library) -> dict[str, Any]:
    """``{"library": ...}`` for a library execmodel does not ship (a team's own, read from its
    TOML file), so that the model reads back without that file; nothing for a built-in one,
    whose action name suffices (and whose model files keep their bytes)."""
    from .library_file import is_built_in, library_to_document

    return {} if is_built_in(library) else {"library": library_to_document(library)}


def _hyperparameters(f: AnySuccessModel) -> dict[str, Any]:
    """The kernel and its hyperparameters as the file names them: the paper's kernel as
    version 1 and 2 files have them; the ARD kernel with its length scales (one per parameter,
    in the kernel's units), its noise variance (the diagonal added) and its prior mean."""
    if f.kernel == PAPER_KERNEL:
        return {
            "kernel": KERNEL_NAMES[PAPER_KERNEL],
            "constant": f.constant,
            "length_scale": f.length_scale,
            "jitter": f.jitter,
        }
    frame = {} if f.frame is None else {"frame": list(f.frame)}
    trend = {} if f.trend is None else {"trend": _trend_document(f.trend)}
    return {
        "kernel": KERNEL_NAMES[ARD_KERNEL],
        "constant": f.constant,
        "length_scale": list(f.length_scale),
        "noise_variance": f.jitter,
        "prior_mean": f.prior_mean,
        **frame,
        **trend,
    }


def _trend_document(trend: SuccessTrend) -> dict[str, Any]:
    return {
        "degree": trend.degree,
        "knots": [list(row) for row in trend.knots],
        "coefficients": [list(row) for row in trend.coefficients],
        "intercept": trend.intercept,
    }


def _exact_document(f: SuccessModel) -> dict[str, Any]:
    return {
        "kind": EXACT_KIND,
        **_hyperparameters(f),
        "prediction_clip": [0.0, 1.0],
        "train_params": f.train_params.tolist(),
        "train_success": f.train_success.tolist(),
    }


def _sparse_document(f: SparseSuccessModel) -> dict[str, Any]:
    """The sparse F: no training rows; the M × M factor as its lower triangle, row by row."""
    return {
        "kind": SPARSE_KIND,
        "approximation": "dtc",
        **_hyperparameters(f),
        "inducing_jitter": f.inducing_jitter,
        "prediction_clip": [0.0, 1.0],
        "experiences": f.n_experiences,
        "successes": f.n_successes,
        "inducing_params": f.inducing_params.tolist(),
        "weights": f.weights.tolist(),
        "posterior_factor": packed_floats(f.posterior_factor[np.tril_indices(len(f.weights))]),
        "success_sample": f.successes.tolist(),
    }


def packed_floats(values: np.ndarray) -> str:
    """Base64 of the values as little-endian float64: how the model file stores an array too
    large to read fast as JSON numbers (a sparse F's M(M + 1)/2 factor entries)."""
    return base64.b64encode(np.ascontiguousarray(values, dtype="<f8").tobytes()).decode("ascii")


def write_model(target: str | Path, model: ExecutionModel, origin: Mapping[str, Any]) -> str:
    """Write the model file atomically; returns its SHA-256."""
    data = (json.dumps(model_to_document(model, origin), indent=1, allow_nan=False) + "\n").encode()
    write_bytes_atomically(target, data)
    return hashlib.sha256(data).hexdigest()


_KIND_NAMES = {int: "an integer", str: "a string", list: "a list", dict: "an object"}


_NUMBER_TYPES = {int, float}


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
        if not is_json_number(value):
            raise self.fail(key, f"expected a number, found {value!r:.40}")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number) or (positive and number <= 0):
            raise self.fail(key, f"expected a {'positive ' if positive else ''}finite number")
        return number

    def hyperparameter(self, key: str, bounds: tuple[float, float]) -> float:
        """A kernel hyperparameter: within the range the fit searches (a hair beyond, for the
        round trip through its logarithm), so that no file makes F overflow or divide by 0."""
        number = self.number(key, positive=True)
        low, high = bounds
        if not low * (1 - 1e-9) <= number <= high * (1 + 1e-9):
            raise self.fail(key, f"expected a number in [{low:g}, {high:g}], found {number:g}")
        return number

    def packed_floats(self, key: str) -> np.ndarray:
        """An array stored by :func:`packed_floats`: finite numbers only."""
        text = self.get(key, str)
        try:
            data = base64.b64decode(text, validate=True)
        except ValueError:
            raise self.fail(key, "expected base64 (little-endian float64 values)") from None
        if len(data) % 8:
            raise self.fail(key, f"{len(data)} bytes is not a whole number of float64 values")
        array = np.frombuffer(data, dtype="<f8").astype(float)
        if not np.all(np.isfinite(array)):
            raise self.fail(key, "NaN or infinite value")
        return array

    def numbers(self, key: str, columns: int | None) -> np.ndarray:
        """A list of numbers (``columns`` None) or of rows of ``columns`` numbers."""
        value = self.get(key, list)
        rows = value if columns is not None else [value]
        shape_ok = all(
            isinstance(row, list) and (columns is None or len(row) == columns) for row in rows
        )
        if not shape_ok:
            raise self.fail(key, f"expected rows of {columns} numbers")
        # Exact types (bool is not a number here), checked without a Python call per value: a
        # sparse model holds half a million of them.
        if not set(map(type, itertools.chain.from_iterable(rows))) <= _NUMBER_TYPES:
            raise self.fail(key, "expected numbers only")
        try:
            array = np.array(value, dtype=float).reshape(-1, columns or max(len(value), 1))
        except OverflowError:
            raise self.fail(key, "number out of range") from None
        if not np.all(np.isfinite(array)):
            raise self.fail(key, "NaN or infinite value")
        return array if columns is not None else array.reshape(-1)


#: The largest model file read, bytes: an exact model stores its training set, and 100,000 rows
#: of JSON take about 10 MB (a sparse one, whatever its N, about 5.5 MB).
MAX_MODEL_BYTES = 512 * 2**20

#: The keys a model file may hold, per object; any other key is an error naming it.
KNOWN_KEYS = {
    "": {
        "format",
        "version",
        "action",
        "parameter_names",
        "library",
        "thresholds",
        "preconditions",
        "sigma_anchor",
        "success_model",
        "search",
        "provenance",
    },
    "success_model": {
        "kind",
        "kernel",
        "constant",
        "length_scale",
        "jitter",
        "prediction_clip",
        "train_params",
        "train_success",
    },
    "search": {"sigma", "alpha"},
}

#: The keys of a sparse success model (version 2 files), instead of KNOWN_KEYS' success_model.
SPARSE_KEYS = {
    "kind",
    "approximation",
    "kernel",
    "constant",
    "length_scale",
    "jitter",
    "inducing_jitter",
    "prediction_clip",
    "experiences",
    "successes",
    "inducing_params",
    "weights",
    "posterior_factor",
    "success_sample",
}


def _read_bounded(path: Path) -> bytes:
    """The file's bytes: a regular file no larger than MAX_MODEL_BYTES (never a pipe or a
    device, which could block or never end)."""
    try:
        with open(path, "rb", opener=_no_block) as stream:
            info = os.fstat(stream.fileno())
            if not stat.S_ISREG(info.st_mode):
                raise InputError(path, "not a regular file (a pipe, a device or a folder?)")
            if info.st_size > MAX_MODEL_BYTES:
                raise InputError(path, f"larger than {MAX_MODEL_BYTES >> 20} MiB: not a model")
            return stream.read(MAX_MODEL_BYTES + 1)
    except IsADirectoryError:
        raise InputError(path, "not a regular file (a folder)") from None
    except OSError as error:
        raise InputError(path, f"cannot read the model: {error.strerror}") from None


def _no_block(path: str, flags: int) -> int:
    # O_NONBLOCK: opening a named pipe with no writer returns at once instead of waiting.
    return os.open(path, flags | os.O_NONBLOCK)


#: What the ARD kernel's files hold instead of the paper kernel's ``jitter``; ``frame`` (how F
#: measures each parameter, ``core.success_model.FRAMES``; its rows are then F's inputs) only
#: in files of an F that measures the parameters from the box: a file without it is F on the
#: parameters relative to the box centre, as every file before frames.
ARD_KEYS = {"noise_variance", "prior_mean", "frame", "trend"}
#: ``trend`` (F's prior mean, ``core.success_model.SuccessTrend``) only in files of an F that
#: has one: a file without it has the constant ``prior_mean``, as every file before trends.
TREND_KEYS = {"degree", "knots", "coefficients", "intercept"}


def _is_sparse(document: Mapping[str, Any]) -> bool:
    """Whether the file's F is the sparse GP: version 2, or version 3 of the sparse kind."""
    version = document.get("version")
    if version == ARD_FORMAT_VERSION:
        f = document.get("success_model")
        return isinstance(f, dict) and f.get("kind") == SPARSE_KIND
    return version == SPARSE_FORMAT_VERSION


def _check_keys(path: Path, document: Mapping[str, Any]) -> None:
    known_keys = dict(KNOWN_KEYS)
    if _is_sparse(document):
        known_keys["success_model"] = SPARSE_KEYS
    if document.get("version") == ARD_FORMAT_VERSION:
        known_keys["success_model"] = (known_keys["success_model"] - {"jitter"}) | ARD_KEYS
    for prefix, known in known_keys.items():  # "library" is checked by its own reader
        part = document if not prefix else document.get(prefix, {})
        if not isinstance(part, dict):
            continue
        unknown = sorted(set(part) - known)
        if unknown:
            name = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
            raise InputError(
                path, f"model key {name!r}: unknown (known: {', '.join(sorted(known))})"
            )


def read_usable_model(path: str | Path) -> ModelFile:
    """A model file whose F can be evaluated (F's own check after :func:`read_model`);
    otherwise bad input naming the file."""
    model_file = read_model(path)
    try:
        model_file.model.success_model.check()
    except ValueError as error:
        raise InputError(Path(path), f"unusable success model: {error}") from None
    return model_file


def read_model(path: str | Path) -> ModelFile:
    """Load and validate a model file written by :func:`write_model`."""
    path = Path(path)
    raw = _read_bounded(path)
    try:
        document = json.loads(raw)
    except (UnicodeDecodeError, ValueError, RecursionError):
        # ValueError: not JSON, or an integer of more digits than Python converts.
        raise InputError(path, "not a model file (not JSON, or numbers out of range)") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise InputError(path, f'not a model file (no "format": "{FORMAT}")')
    _check_keys(path, document)
    reader = _Reader(path, document)
    library = _library(reader)
    n_params = library.n_parameters
    anchor = reader.numbers("sigma_anchor", None)
    if anchor.shape != (n_params,) or np.any(anchor <= 0):
        raise reader.fail("sigma_anchor", f"expected {n_params} positive numbers")
    origin = document.get("provenance", {})
    # F measures parameters in units of their Σ anchors unless every one is a position: the
    # scales are the anchors' (core.model.success_scales), so the file need not repeat them.
    scales = success_scales(library, tuple(float(v) for v in anchor))
    ard = document["version"] == ARD_FORMAT_VERSION
    model = ExecutionModel(
        action=library.action,
        thresholds=_thresholds(reader, library),
        preconditions=_preconditions(reader, library),
        success_model=(
            _sparse_success_model(reader.child("success_model"), n_params, scales, ard)
            if _is_sparse(document)
            else _success_model(reader.child("success_model"), n_params, scales, ard)
        ),
        sigma_anchor=tuple(float(v) for v in anchor),
        search=_search(reader.child("search"), n_params) if "search" in document else None,
    )
    return ModelFile(
        model=model,
        provenance=origin if isinstance(origin, dict) else {},
        sha256=hashlib.sha256(raw).hexdigest(),
    )


def _library(reader: _Reader):
    """The relation library of the file's action (from the registry, core.actions), checked
    against its parameter names."""
    file_version = reader.get("version", int)
    if file_version not in (FORMAT_VERSION, SPARSE_FORMAT_VERSION, ARD_FORMAT_VERSION):
        raise reader.fail("version", f"unsupported version {file_version}")
    action = reader.get("action", str)
    if "library" in reader.document:
        library = _registered_embedded(reader, action)
    else:
        try:
            library = action_library(action)
        except UnknownAction:
            raise reader.fail("action", f"unknown action {action!r}") from None
    if reader.get("parameter_names", list) != list(library.parameter_names):
        raise reader.fail("parameter_names", f"expected {list(library.parameter_names)}")
    return library


def _registered_embedded(reader: _Reader, action: str):
    """The model's embedded library (a team's own action), registered under its action name
    (:func:`~execmodel.core.actions.register`) so that the model's ``library`` finds it; an
    action already registered with another library is refused."""
    from execmodel.core.actions import ACTIONS, register

    from .library_file import library_from_model

    library = library_from_model(reader.path, reader.get("library", dict), "library")
    if library.action != action:
        raise reader.fail("library", f"is the library of {library.action!r}, not of {action!r}")
    known = ACTIONS.get(action)
    if known is not None and known == library:
        return known  # the registered object itself, not an equal copy
    if known is not None:
        raise reader.fail(
            "library",
            f"differs from the library registered for action {action!r} (read with another "
            "library of that name)",
        )
    try:
        return register(library)
    except ValueError as error:  # LibraryError too
        raise reader.fail("library", str(error)) from None


def _thresholds(reader: _Reader, library) -> dict[str, float]:
    threshold_reader = reader.child("thresholds")
    values = {k: threshold_reader.number(k, positive=True) for k in threshold_reader.document}
    try:
        return library.thresholds(values)
    except KeyError as error:
        raise reader.fail("thresholds", str(error)) from None


def _preconditions(reader: _Reader, library) -> dict[str, PreconditionSet]:
    preconditions: dict[str, PreconditionSet] = {}
    for mode, values in reader.get("preconditions", dict).items():
        if not isinstance(values, dict):
            raise reader.fail("preconditions", f"mode {mode!r}: expected an object")
        for name, value in values.items():
            if name not in library.names or not isinstance(value, bool):
                raise reader.fail("preconditions", f"mode {mode!r}: bad entry {name!r}: {value!r}")
        preconditions[mode] = PreconditionSet(dict(values))
    return preconditions


def _kernel_of(gp: _Reader, n_params: int, ard: bool) -> dict[str, Any]:
    """The kernel's fields of :class:`SuccessModel` (or the sparse one) from the file: the
    paper's (versions 1 and 2) or the ARD kernel (version 3), each value in a range that keeps
    F finite."""
    expected = KERNEL_NAMES[ARD_KERNEL if ard else PAPER_KERNEL]
    if gp.document.get("kernel") != expected:
        raise gp.fail("kernel", f"expected {expected!r}")
    if not ard:
        return {
            "kernel": PAPER_KERNEL,
            "constant": gp.hyperparameter("constant", CONSTANT_BOUNDS),
            "length_scale": gp.hyperparameter("length_scale", LENGTH_SCALE_BOUNDS),
            "jitter": gp.hyperparameter("jitter", JITTER_BOUNDS),
        }
    length_scale = gp.numbers("length_scale", None)
    low, high = ARD_VALUE_BOUNDS
    if len(length_scale) != n_params or not np.all((length_scale >= low) & (length_scale <= high)):
        raise gp.fail("length_scale", f"expected {n_params} numbers in [{low:g}, {high:g}]")
    prior_mean = gp.number("prior_mean")
    if not 0 <= prior_mean <= 1:
        raise gp.fail("prior_mean", "expected a success probability in [0, 1]")
    frame = gp.document.get("frame")
    if frame is not None:
        try:
            frame = check_frame(frame if isinstance(frame, list) else None, n_params)
        except ValueError:
            frame = None
        if frame is None:
            raise gp.fail("frame", f"expected {n_params} of {', '.join(FRAMES)}")
    return {
        "kernel": ARD_KERNEL,
        "constant": gp.hyperparameter("constant", ARD_VALUE_BOUNDS),
        "length_scale": tuple(float(v) for v in length_scale),
        "jitter": gp.hyperparameter("noise_variance", JITTER_BOUNDS),
        "prior_mean": prior_mean,
        "frame": frame,
        "trend": _trend_of(gp.child("trend"), n_params) if "trend" in gp.document else None,
    }


def _trend_of(trend: _Reader, n_params: int) -> SuccessTrend:
    """F's prior-mean trend: a spline per parameter, each of finite numbers, its knots
    non-decreasing with a base interval of positive length, as many coefficients as its knots
    and degree make."""
    unknown = sorted(set(trend.document) - TREND_KEYS)
    if unknown:
        known = ", ".join(sorted(TREND_KEYS))
        raise trend.fail(unknown[0], f"unknown (known: {known})")
    degree = trend.get("degree", int)
    if not 1 <= degree <= 5:
        raise trend.fail("degree", "expected 1 to 5")
    rows = {}
    for key in ("knots", "coefficients"):
        rows[key] = trend.get(key, list)
        if len(rows[key]) != n_params:
            raise trend.fail(key, f"expected {n_params} rows, one per parameter")
        rows[key] = [
            _Reader(trend.path, {key: row}, trend.prefix).numbers(key, None) for row in rows[key]
        ]
    for knots, coefficients in zip(rows["knots"], rows["coefficients"], strict=True):
        if len(knots) != len(coefficients) + degree + 1:
            raise trend.fail("coefficients", "expected len(knots) - degree - 1 per row")
        if np.any(np.diff(knots) < 0) or not knots[-degree - 1] > knots[degree]:
            raise trend.fail("knots", "expected non-decreasing knots around an interval")
    return SuccessTrend(
        knots=tuple(tuple(float(v) for v in row) for row in rows["knots"]),
        coefficients=tuple(tuple(float(v) for v in row) for row in rows["coefficients"]),
        intercept=trend.number("intercept"),
        degree=degree,
    )


def _success_model(gp: _Reader, n_params: int, scales=None, ard=False) -> SuccessModel:
    if ard and gp.document.get("kind") != EXACT_KIND:
        raise gp.fail("kind", f"expected {EXACT_KIND!r} or {SPARSE_KIND!r}")
    kernel = _kernel_of(gp, n_params, ard)
    train_params = gp.numbers("train_params", n_params)
    train_success = gp.numbers("train_success", None)
    if len(train_success) != len(train_params) or len(train_params) < 2:
        raise gp.fail("train_success", "expected one label per training row (at least two)")
    if not np.all((train_success == 0) | (train_success == 1)):
        raise gp.fail("train_success", "labels must be 0 or 1")
    return SuccessModel(
        **kernel, train_params=train_params, train_success=train_success, scales=scales
    )


def _sparse_success_model(gp: _Reader, n_params: int, scales=None, ard=False) -> AnySuccessModel:
    """A version 2 file's F; every array checked against M, the inducing points' count."""
    if gp.document.get("kind") != SPARSE_KIND:
        raise gp.fail("kind", f"expected {SPARSE_KIND!r}")
    if gp.document.get("approximation") != "dtc":
        raise gp.fail("approximation", 'expected "dtc"')
    kernel = _kernel_of(gp, n_params, ard)
    inducing = gp.numbers("inducing_params", n_params)
    m = len(inducing)
    if m == 0:
        raise gp.fail("inducing_params", "expected at least one inducing point")
    weights = gp.numbers("weights", None)
    if len(weights) != m:
        raise gp.fail("weights", f"expected {m} numbers, one per inducing point")
    packed = gp.packed_floats("posterior_factor")
    if len(packed) != m * (m + 1) // 2:
        raise gp.fail("posterior_factor", f"expected {m * (m + 1) // 2} numbers (M = {m})")
    factor = np.zeros((m, m))
    factor[np.tril_indices(m)] = packed
    if np.any(np.diag(factor) <= 0):
        raise gp.fail("posterior_factor", "not a Cholesky factor (a diagonal entry <= 0)")
    experiences = gp.get("experiences", int)
    if experiences < 2:
        raise gp.fail("experiences", "expected at least two")
    successes = gp.get("successes", int)
    if not 0 <= successes <= experiences:
        raise gp.fail("successes", f"expected 0 to {experiences}")
    sample = gp.numbers("success_sample", n_params)
    if len(sample) > successes:
        raise gp.fail("success_sample", f"more rows than the {successes} successes")
    return SparseSuccessModel(
        **kernel,
        inducing_jitter=gp.hyperparameter("inducing_jitter", JITTER_BOUNDS),
        inducing_params=inducing,
        weights=weights,
        posterior_factor=factor,
        n_experiences=experiences,
        n_successes=successes,
        successes=sample,
        scales=scales,
    )


def _search(settings: _Reader, n_params: int) -> SearchDefaults:
    sigma = settings.numbers("sigma", None)
    if sigma.shape != (n_params,) or np.any(sigma <= 0):
        raise settings.fail("sigma", f"expected {n_params} positive numbers")
    alpha = settings.number("alpha")
    if not 0 <= alpha < 1:
        raise settings.fail("alpha", "expected a fraction in [0, 1)")
    return SearchDefaults(sigma=tuple(float(v) for v in sigma), alpha=alpha)


def trained_inputs(model_files: Sequence[ModelFile]) -> set[str]:
    """The SHA-256 of every input file these models were made from (their provenance)."""
    return {
        entry.get("sha256")
        for model_file in model_files
        for entry in model_file.provenance.get("inputs", [])
    }


def held_out(
    experiences: Experiences, files: Sequence[Path], model_files: Sequence[ModelFile]
) -> tuple[Experiences, int]:
    """The experiences of the files none of the models was made from (by SHA-256), and how
    many were left out; none left is bad input naming the first file."""
    known = trained_inputs(model_files)
    trained = [Path(path) for path in files if sha256_of(path) in known]
    sources = {str(path) for path in trained} | {str(path.parent) for path in trained}
    out = np.isin(experiences.source.astype(str), sorted(sources))
    if len(experiences) and out.all():
        raise InputError(
            files[0] if files else None,
            "every attempt in the logs is in a file the models were made from: "
            "give logs neither model was trained on",
        )
    return experiences.take(~out), int(out.sum())


def learned_from(model_file: ModelFile, paths: Sequence[Path]) -> bool:
    """Whether the model's F already counts the experiences of these files, for retraining.

    An exact F keeps its rows and skips the failures among them itself, so the answer does not
    matter and no file is hashed; a sparse F keeps none, and counts them when every file is one
    the model was made from (its SHA-256 in the provenance).
    """
    if not isinstance(model_file.model.success_model, SparseSuccessModel):
        return True
    known = {entry.get("sha256") for entry in model_file.provenance.get("inputs", [])}
    return all(sha256_of(path) in known for path in paths)
