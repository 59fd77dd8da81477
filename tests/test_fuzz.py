"""Fuzz (hypothesis, bounded, derandomised): the Parquet, MCAP, profile-TOML and
preconditions-TOML readers raise nothing but InputError, and its message is one line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.formats.diagnoses import diagnoses_table, read_diagnoses
from execmodel.formats.errors import InputError
from execmodel.formats.experiences import (
    experiences_to_table,
    read_handle_table,
    read_parquet_experiences,
    synthetic_experiences,
    write_parquet,
)
from execmodel.formats.logs import read_logs
from execmodel.formats.mcap_results import (
    read_diagnoses_mcap,
    read_experiences_mcap,
    write_diagnoses_mcap,
    write_experiences_mcap,
)
from execmodel.formats.mcap_session import write_session_mcap
from execmodel.formats.output_markers import output_kind
from execmodel.formats.preconditions_file import read_preconditions_toml
from execmodel.formats.profile import read_profile
from fixtures import bad_inputs as B
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType
from reliability_helpers import diagnosis_columns, small_experiences

FUZZ = settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.fixture(scope="module")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """Small valid files the fuzzers start from."""
    folder = tmp_path_factory.mktemp("seeds")
    experiences = small_experiences()
    failures = experiences.take(experiences.failed)
    write_parquet(experiences_to_table(experiences), folder / "e.parquet")
    diagnoses = diagnoses_table(diagnosis_columns(failures, "0" * 16))
    write_parquet(diagnoses, folder / "d.parquet")
    write_diagnoses_mcap(folder / "d.mcap", diagnoses, [])
    synthetic = synthetic_experiences(failures, failures.gripper, np.ones(2, dtype=bool))
    write_experiences_mcap(folder / "syn.mcap", experiences_to_table(synthetic), [])
    B.write_session_mcap(folder / "robot.mcap", 3, "odom")
    write_session_mcap(folder / "ros2.mcap", experiences)  # CDR messages, ros2msg schemas
    B.write_session_mcap(
        folder / "robot_zstd.mcap", 3, compression=CompressionType.ZSTD, chunk_size=300
    )
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@st.composite
def mutated(draw, data: bytes) -> bytes:
    """``data`` with a few bytes changed, a piece cut out or repeated, or cut short."""
    out = bytearray(data)
    for _ in range(draw(st.integers(0, 6))):
        at = draw(st.integers(0, len(out) - 1))
        out[at] = draw(st.integers(0, 255))
    how = draw(st.sampled_from(["keep", "truncate", "splice"]))
    if how == "truncate":
        out = out[: draw(st.integers(0, len(out)))]
    elif how == "splice" and len(out) > 2:
        start = draw(st.integers(0, len(out) - 1))
        end = draw(st.integers(start, min(len(out), start + 64)))
        out[start:end] = draw(st.sampled_from([b"", bytes(out[start:end]) * 2, b"\xff" * 8]))
    return bytes(out)


def _only_input_errors(call) -> None:
    try:
        call()
    except InputError as error:
        assert "\n" not in str(error)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.mark.parametrize("seed", ["e.parquet", "d.parquet"])
def test_fuzz_parquet_bytes(seeds: dict[str, bytes], scratch: Path, seed: str) -> None:
    path = scratch / f"bytes-{seed}"

    @FUZZ
    @given(mutated(seeds[seed]))
    def check(data: bytes) -> None:
        path.write_bytes(data)
        _only_input_errors(lambda: read_parquet_experiences(path))
        _only_input_errors(lambda: read_diagnoses(path))
        _only_input_errors(lambda: read_handle_table(path))

    check()


_NAMES = [
    "episode_id",
    "stamp",
    "action",
    "object_type",
    "gripper_x",
    "gripper_y",
    "gripper_z",
    "handle_min_x",
    "handle_min_y",
    "handle_min_z",
    "handle_max_x",
    "handle_max_y",
    "handle_max_z",
    "success",
    "mode",
    "failure_relations",
    "synthetic",
    "source_episode_id",
    "relations",
    "support",
    "falsifying_x",
    "falsifying_y",
    "falsifying_z",
    "other",
]
_INT64 = st.integers(-(2**63), 2**63 - 1)
_TYPES = {
    "string": (pa.string(), st.text(max_size=4)),
    "large_string": (pa.large_string(), st.text(max_size=4)),
    "double": (pa.float64(), st.floats()),
    "float": (pa.float32(), st.floats(width=32)),
    "int64": (pa.int64(), _INT64),
    "bool": (pa.bool_(), st.booleans()),
    "ts_s_utc": (pa.timestamp("s", tz="UTC"), _INT64),
    "ts_ms_utc": (pa.timestamp("ms", tz="UTC"), _INT64),
    "ts_ns_utc": (pa.timestamp("ns", tz="UTC"), _INT64),
    "ts_us": (pa.timestamp("us"), _INT64),
    "list_string": (pa.list_(pa.string()), st.lists(st.none() | st.text(max_size=3), max_size=3)),
    "list_double": (pa.list_(pa.float64()), st.lists(st.none() | st.floats(), max_size=3)),
    "list_int": (pa.list_(pa.int64()), st.lists(_INT64, max_size=3)),
    "null": (pa.null(), st.none()),
    "dictionary": (pa.dictionary(pa.int32(), pa.string()), st.text(max_size=3)),
}


@st.composite
def tables(draw) -> pa.Table:
    """Tables with columns of the experience and diagnoses names (some twice), of any type."""
    rows = draw(st.integers(0, 4))
    names = draw(st.lists(st.sampled_from(_NAMES), min_size=1, max_size=len(_NAMES)))
    arrays = []
    for _ in names:
        kind, values = _TYPES[draw(st.sampled_from(sorted(_TYPES)))]
        column = draw(st.lists(st.none() | values, min_size=rows, max_size=rows))
        if pa.types.is_dictionary(kind):
            arrays.append(pa.array(column, pa.string()).dictionary_encode())
        else:
            arrays.append(pa.array(column, kind))
    return pa.Table.from_arrays(arrays, names=names)


def test_fuzz_parquet_tables(scratch: Path) -> None:
    path = scratch / "table.parquet"

    @FUZZ
    @given(tables())
    def check(table: pa.Table) -> None:
        try:
            pq.write_table(table, path)
        except pa.ArrowException:  # a table Parquet cannot hold (seconds beyond milliseconds')
            reject()
        _only_input_errors(lambda: read_parquet_experiences(path))
        _only_input_errors(lambda: read_diagnoses(path))
        _only_input_errors(lambda: read_handle_table(path))

    check()


@pytest.mark.parametrize(
    "seed", ["robot.mcap", "robot_zstd.mcap", "ros2.mcap", "syn.mcap", "d.mcap"]
)
def test_fuzz_mcap_bytes(seeds: dict[str, bytes], scratch: Path, seed: str) -> None:
    path = scratch / f"bytes-{seed}"

    @FUZZ
    @given(mutated(seeds[seed]), st.booleans())
    def check(data: bytes, salvage: bool) -> None:
        path.write_bytes(data)
        _only_input_errors(lambda: read_logs([path], salvage=salvage))
        if seed == "d.mcap":
            _only_input_errors(lambda: read_diagnoses_mcap(path))
        if seed == "syn.mcap":
            _only_input_errors(lambda: read_experiences_mcap(path))
        _only_input_errors(lambda: output_kind(path))

    check()


_KEYS = [
    "profile",
    "preconditions",
    "goal_topic",
    "frame",
    "tf_topics",
    "tf_tolerance",
    "success_string",
    "name",
    "in_front_of_x",
    "above",
    "mode_a",
    "x",
]


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)  # nan, inf and -inf are TOML too
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"


_SCALARS = st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=6)
_VALUES = st.recursive(
    _SCALARS,
    lambda inner: (
        st.lists(inner, max_size=3)
        | st.dictionaries(st.sampled_from(_KEYS) | st.text(max_size=3), inner, max_size=3)
    ),
    max_leaves=8,
)
_DOCUMENTS = st.dictionaries(st.sampled_from(_KEYS) | st.text(max_size=4), _VALUES, max_size=5)


@st.composite
def toml_files(draw) -> bytes:
    """TOML documents of the keys the readers know (values of any type), or any bytes."""
    if draw(st.integers(0, 4)) == 0:
        return draw(st.binary(max_size=40) | st.text(max_size=40).map(str.encode))
    document = draw(_DOCUMENTS)
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in document.items()]
    return ("\n".join(lines) + "\n").encode("utf-8", "surrogatepass")


def test_fuzz_profile_toml(scratch: Path) -> None:
    path = scratch / "profile.toml"

    @FUZZ
    @given(toml_files())
    def check(data: bytes) -> None:
        path.write_bytes(data)
        _only_input_errors(lambda: read_profile(path))

    check()


def test_fuzz_preconditions_toml(scratch: Path) -> None:
    path = scratch / "preconditions.toml"

    @FUZZ
    @given(toml_files())
    def check(data: bytes) -> None:
        path.write_bytes(data)
        _only_input_errors(lambda: read_preconditions_toml(path, HANDLE_GRASP))

    check()
