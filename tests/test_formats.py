"""Tests of the file formats (execmodel.formats): experience tables, model files, atomic output."""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from execmodel.core.handle_grasp import HANDLE_GRASP
from execmodel.core.model import ExecutionModel, learn_model
from execmodel.core.preconditions import PreconditionSet
from execmodel.core.relations import centres_of, half_sizes_of
from execmodel.core.success_model import from_inputs
from execmodel.core.world import execute_grasps, random_policy, sample_handles
from execmodel.formats.atomic import atomic_output
from execmodel.formats.errors import InputError
from execmodel.formats.experiences import (
    Experiences,
    experiences_to_table,
    read_parquet_experiences,
    write_parquet,
)
from execmodel.formats.model_file import (
    ARD_FORMAT_VERSION,
    FORMAT,
    FORMAT_VERSION,
    ModelFile,
    provenance,
    read_model,
    write_model,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

# ---------------------------------------------------------------------------------------------
# Experience tables
# ---------------------------------------------------------------------------------------------

BASE_NS = 1_767_603_600_123_456_789  # 2026-01-05T09:00:00.123456789Z


def _experiences() -> Experiences:
    """Six rows that use every corner of the schema."""
    n = 6
    rng = np.random.default_rng(7)
    centres = rng.uniform(-1.0, 1.0, size=(n, 3))
    half = rng.uniform(0.01, 0.1, size=(n, 3))
    return Experiences(
        episode_id=np.array(["a", "b/corrected", "ç-3", "d", "e", "f"], dtype=object),
        stamp=np.array(
            [BASE_NS, BASE_NS + 1, 0, BASE_NS - 10**18, BASE_NS + 7, BASE_NS + 30 * 10**9],
            dtype="datetime64[ns]",
        ),
        action=np.full(n, "grasp_handle", dtype=object),
        object_type=np.array(["DrawerHandle"] * 5 + ["DoorHandle"], dtype=object),
        gripper=rng.normal(size=(n, 3)),
        boxes=np.hstack([centres - half, centres + half]),
        success=np.array([True, False, True, False, True, False]),
        labelled=np.array([True, True, False, True, True, False]),
        mode=np.array(["", "pull", "", "push", "pull", ""], dtype=object),
        failure_relations=(None, ("above", "centered_along_z"), None, (), None, ("behind_y",)),
        synthetic=np.array([False, True, False, False, False, False]),
        source_episode_id=np.array([None, "b", None, None, None, None], dtype=object),
        source=np.full(n, "", dtype=object),
    )


def _assert_same_rows(read: Experiences, written: Experiences) -> None:
    assert read.episode_id.tolist() == written.episode_id.tolist()
    assert read.stamp.dtype == np.dtype("datetime64[ns]")
    assert read.stamp.astype(np.int64).tolist() == written.stamp.astype(np.int64).tolist()
    assert read.action.tolist() == written.action.tolist()
    assert read.object_type.tolist() == written.object_type.tolist()
    np.testing.assert_array_equal(read.gripper, written.gripper)
    np.testing.assert_array_equal(read.boxes, written.boxes)
    assert read.labelled.tolist() == written.labelled.tolist()
    # An unlabelled outcome reads back as "not labelled", with success false.
    assert read.success.tolist() == (written.success & written.labelled).tolist()
    assert read.mode.tolist() == written.mode.tolist()
    assert read.failure_relations == written.failure_relations
    assert read.synthetic.tolist() == written.synthetic.tolist()
    assert read.source_episode_id.tolist() == written.source_episode_id.tolist()


def test_experiences_round_trip_every_field(tmp_path: Path) -> None:
    written = _experiences()
    target = tmp_path / "e.parquet"
    write_parquet(experiences_to_table(written), target)
    schema = pq.read_schema(target)
    assert schema.field("stamp").type == pa.timestamp("ns", tz="UTC")
    assert schema.field("success").nullable
    assert pq.read_table(target).column("success").null_count == 2
    read = read_parquet_experiences(target)
    _assert_same_rows(read, written)
    assert read.failure_relations[0] is None and read.failure_relations[3] == ()
    assert read.source.tolist() == [str(target)] * len(written)


_names = st.sampled_from(sorted(HANDLE_GRASP.names))
_coordinate = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)


@st.composite
def _random_experiences(draw: st.DrawFn) -> Experiences:
    n = draw(st.integers(1, 8))
    ids = draw(st.lists(st.text(min_size=1, max_size=6), min_size=n, max_size=n, unique=True))
    stamps = draw(st.lists(st.integers(-(2**62), 2**62), min_size=n, max_size=n))
    gripper = draw(st.lists(_coordinate, min_size=3 * n, max_size=3 * n))
    low = np.array(draw(st.lists(_coordinate, min_size=3 * n, max_size=3 * n))).reshape(n, 3)
    size = draw(st.lists(st.floats(0.0, 1.0), min_size=3 * n, max_size=3 * n))
    outcome = draw(st.lists(st.sampled_from([True, False, None]), min_size=n, max_size=n))
    relations = draw(
        st.lists(st.none() | st.lists(_names, max_size=3).map(tuple), min_size=n, max_size=n)
    )
    modes = draw(st.lists(st.sampled_from(["", "pull", "push"]), min_size=n, max_size=n))
    synthetic = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    sources = draw(st.lists(st.none() | st.text(max_size=4), min_size=n, max_size=n))
    return Experiences(
        episode_id=np.array(ids, dtype=object),
        stamp=np.array(stamps, dtype=np.int64).astype("datetime64[ns]"),
        action=np.full(n, "grasp_handle", dtype=object),
        object_type=np.full(n, "DrawerHandle", dtype=object),
        gripper=np.array(gripper).reshape(n, 3),
        boxes=np.hstack([low, low + np.array(size).reshape(n, 3)]),
        success=np.array([bool(o) for o in outcome]),
        labelled=np.array([o is not None for o in outcome]),
        mode=np.array(modes, dtype=object),
        failure_relations=tuple(relations),
        synthetic=np.array(synthetic),
        source_episode_id=np.array(sources, dtype=object),
        source=np.full(n, "", dtype=object),
    )


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_random_experiences())
def test_experiences_round_trip_property(written: Experiences) -> None:
    with tempfile.TemporaryDirectory() as folder:
        target = Path(folder) / "e.parquet"
        write_parquet(experiences_to_table(written), target)
        _assert_same_rows(read_parquet_experiences(target), written)


def _table() -> pa.Table:
    return experiences_to_table(_experiences())


def _write(tmp_path: Path, table: pa.Table, name: str = "e.parquet") -> Path:
    target = tmp_path / name
    pq.write_table(table, target)
    return target


def _set(table: pa.Table, name: str, values: pa.Array) -> pa.Table:
    return table.set_column(table.schema.get_field_index(name), name, values)


def test_extra_columns_are_ignored(tmp_path: Path) -> None:
    table = _table()
    table = table.append_column("operator_note", pa.array(["x"] * table.num_rows))
    table = table.append_column("predicted_success", pa.array(np.linspace(0, 1, table.num_rows)))
    table = table.append_column("mode_extra", pa.array([[1]] * table.num_rows))
    _assert_same_rows(read_parquet_experiences(_write(tmp_path, table)), _experiences())


def test_column_order_does_not_matter(tmp_path: Path) -> None:
    table = _table()
    table = table.select(list(reversed(table.column_names)))
    _assert_same_rows(read_parquet_experiences(_write(tmp_path, table)), _experiences())


@pytest.mark.parametrize(
    "dropped",
    [
        ["mode"],
        ["failure_relations"],
        ["synthetic"],
        ["source_episode_id"],
        ["mode", "failure_relations", "synthetic", "source_episode_id"],
    ],
)
def test_optional_columns_may_be_missing(tmp_path: Path, dropped: list[str]) -> None:
    read = read_parquet_experiences(_write(tmp_path, _table().drop(dropped)))
    written = _experiences()
    n = len(written)
    assert read.episode_id.tolist() == written.episode_id.tolist()
    np.testing.assert_array_equal(read.gripper, written.gripper)
    assert read.labelled.tolist() == written.labelled.tolist()
    if "mode" in dropped:
        assert read.mode.tolist() == [""] * n
    else:
        assert read.mode.tolist() == written.mode.tolist()
    if "failure_relations" in dropped:
        assert read.failure_relations == (None,) * n
    else:
        assert read.failure_relations == written.failure_relations
    if "synthetic" in dropped:
        assert read.synthetic.tolist() == [False] * n
    else:
        assert read.synthetic.tolist() == written.synthetic.tolist()
    if "source_episode_id" in dropped:
        assert read.source_episode_id.tolist() == [None] * n
    else:
        assert read.source_episode_id.tolist() == written.source_episode_id.tolist()


def test_required_columns_are_required(tmp_path: Path) -> None:
    for name in (
        "episode_id",
        "stamp",
        "action",
        "object_type",
        "gripper_z",
        "handle_max_y",
        "success",
    ):
        path = _write(tmp_path, _table().drop([name]), f"no_{name}.parquet")
        with pytest.raises(InputError) as caught:
            read_parquet_experiences(path)
        assert caught.value.path == str(path)
        assert f"'{name}'" in str(caught.value) and "missing" in str(caught.value)


def test_a_time_zone_other_than_utc_is_converted(tmp_path: Path) -> None:
    table = _table()
    berlin = pc.cast(table.column("stamp"), pa.timestamp("ns", tz="Europe/Berlin"))
    read = read_parquet_experiences(_write(tmp_path, _set(table, "stamp", berlin)))
    assert read.stamp.astype(np.int64).tolist() == _experiences().stamp.astype(np.int64).tolist()


def test_coarser_timestamp_units_are_read_as_ns(tmp_path: Path) -> None:
    seconds = pa.array([1_767_603_600 + i for i in range(6)], pa.timestamp("s", tz="UTC"))
    read = read_parquet_experiences(_write(tmp_path, _set(_table(), "stamp", seconds)))
    assert read.stamp.astype(np.int64).tolist() == [(1_767_603_600 + i) * 10**9 for i in range(6)]


def test_tz_naive_timestamps_are_an_error_naming_the_column(tmp_path: Path) -> None:
    table = _table()
    naive = pc.cast(table.column("stamp"), pa.timestamp("ns"))
    path = _write(tmp_path, _set(table, "stamp", naive))
    with pytest.raises(InputError) as caught:
        read_parquet_experiences(path)
    message = str(caught.value)
    assert caught.value.path == str(path) and message.startswith(str(path))
    assert "'stamp'" in message and "\n" not in message


def _replace(table: pa.Table, name: str, rows: dict[int, object]) -> pa.Table:
    values = table.column(name).to_pylist()
    for row, value in rows.items():
        values[row] = value
    return _set(table, name, pa.array(values, table.schema.field(name).type))


@pytest.mark.parametrize(
    "column, rows, row, words",
    [
        ("gripper_x", {3: math.nan, 5: math.nan}, 3, "NaN"),
        ("handle_max_z", {4: math.inf}, 4, "infinite"),
        ("gripper_y", {2: None, 4: None}, 2, "null"),
        ("episode_id", {1: None}, 1, "null"),
        ("handle_min_y", {2: 50.0, 5: 60.0}, 2, "min > max"),
        ("episode_id", {4: "a"}, None, "duplicate episode_id 'a'"),
    ],
)
def test_errors_name_file_column_and_first_bad_row(
    tmp_path: Path, column: str, rows: dict[int, object], row: int | None, words: str
) -> None:
    path = _write(tmp_path, _replace(_table(), column, rows))
    with pytest.raises(InputError) as caught:
        read_parquet_experiences(path)
    message = str(caught.value)
    assert caught.value.path == str(path) and message.startswith(f"{path}: ")
    assert words in message and "\n" not in message
    if row is not None:
        assert f"'{column}'" in message and f"row {row}" in message
        # Only the first bad row is named.
        assert all(f"row {r}" not in message for r in rows if r != row)


@pytest.mark.parametrize(
    "column, values",
    [
        ("gripper_x", pa.array(["0.1"] * 6)),
        ("gripper_x", pa.array(list(range(6)), pa.int64())),
        ("success", pa.array([1, 0, 1, 0, 1, 0], pa.int8())),
        ("episode_id", pa.array(list(range(6)))),
        ("failure_relations", pa.array([[1]] * 6)),
        ("stamp", pa.array(["2026-01-05T09:00:00Z"] * 6)),
    ],
)
def test_wrong_column_types_are_errors(tmp_path: Path, column: str, values: pa.Array) -> None:
    path = _write(tmp_path, _set(_table(), column, values))
    with pytest.raises(InputError) as caught:
        read_parquet_experiences(path)
    assert caught.value.path == str(path) and f"'{column}'" in str(caught.value)


def test_a_file_that_is_not_parquet_is_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "e.parquet"
    path.write_bytes(b"PAR1 but not really")
    with pytest.raises(InputError) as caught:
        read_parquet_experiences(path)
    assert caught.value.path == str(path)


# ---------------------------------------------------------------------------------------------
# Model files
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def model() -> ExecutionModel:
    rng = np.random.default_rng(11)
    handles = sample_handles(80, rng)
    commanded = random_policy(handles.detected_boxes, rng)
    outcomes = execute_grasps(handles.true_boxes, commanded, rng)
    boxes = handles.detected_boxes
    params = commanded - centres_of(boxes)
    learned = learn_model(HANDLE_GRASP, params, half_sizes_of(boxes), outcomes.success, [""] * 80)
    assert 0 < outcomes.success.sum() < 80
    return learned


@pytest.fixture
def model_path(tmp_path: Path, model: ExecutionModel) -> Path:
    source = tmp_path / "input.parquet"
    source.write_bytes(b"some input bytes")
    target = tmp_path / "m.json"
    write_model(target, model, provenance([source], "learn"))
    return target


def _assert_same_model(loaded: ExecutionModel, model: ExecutionModel) -> None:
    assert loaded.action == model.action
    assert dict(loaded.thresholds) == dict(model.thresholds)
    assert {m: dict(p.values) for m, p in loaded.preconditions.items()} == {
        m: dict(p.values) for m, p in model.preconditions.items()
    }
    assert loaded.sigma_anchor == model.sigma_anchor
    f, g = loaded.success_model, model.success_model
    assert (f.constant, f.length_scale, f.jitter) == (g.constant, g.length_scale, g.jitter)
    np.testing.assert_array_equal(f.train_params, g.train_params)
    np.testing.assert_array_equal(f.train_success, g.train_success)
    assert f.frame == g.frame
    # F may measure the grasp from the box (success_model.frame): points on boxes of these
    # half sizes, the training rows (F's inputs) put back on them.
    half = np.array([0.015, 0.07, 0.0115])
    points = np.random.default_rng(5).normal(scale=0.1, size=(500, 3))
    points = np.vstack([points, from_inputs(g.train_params[:20], half, g.frame)])
    predicted = f.predict(points, half)
    assert np.array_equal(predicted, g.predict(points, half))
    assert np.array_equal(f.predict_std(points, half), g.predict_std(points, half))
    assert 0.0 < predicted.max() and predicted.min() >= 0.0 and predicted.max() <= 1.0


def test_model_round_trip_gives_identical_predictions(
    model_path: Path, model: ExecutionModel
) -> None:
    loaded = read_model(model_path)
    assert isinstance(loaded, ModelFile)
    _assert_same_model(loaded.model, model)


def test_model_round_trip_with_several_modes(tmp_path: Path, model: ExecutionModel) -> None:
    modes = ExecutionModel(
        action=model.action,
        thresholds={"eps": 0.03},
        preconditions={
            "": PreconditionSet({"above": False}),
            "pull": PreconditionSet({"in_front_of_x": True, "centered_along_z": True}),
            "push": PreconditionSet({}),
        },
        success_model=model.success_model,
        sigma_anchor=(0.001, 0.02, 0.3),
    )
    target = tmp_path / "modes.json"
    write_model(target, modes, provenance([], "test"))
    _assert_same_model(read_model(target).model, modes)


def test_model_file_is_versioned_json(model_path: Path) -> None:
    document = json.loads(model_path.read_text())
    assert document["format"] == FORMAT == "execmodel-model"
    # Version 3: F of the ARD kernel (the paper's kernel keeps writing version 1).
    assert document["version"] == ARD_FORMAT_VERSION == 3 and FORMAT_VERSION == 1
    assert document["success_model"]["kernel"] == "constant * ard_rbf + white"
    assert isinstance(document["provenance"], dict)


def test_model_file_hash_and_id(tmp_path: Path, model: ExecutionModel) -> None:
    target = tmp_path / "m.json"
    returned = write_model(target, model, provenance([], "learn"))
    expected = hashlib.sha256(target.read_bytes()).hexdigest()
    assert returned == expected
    loaded = read_model(target)
    assert loaded.sha256 == expected and loaded.model_id == expected[:16]


def test_provenance_hashes_the_inputs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1767603600")
    first, second = tmp_path / "a.parquet", tmp_path / "b.parquet"
    first.write_bytes(os.urandom(3 << 20))  # more than one read block
    second.write_bytes(b"")
    origin = provenance([first, second], "learn")
    assert origin["inputs"] == [
        {"name": "a.parquet", "sha256": hashlib.sha256(first.read_bytes()).hexdigest()},
        {"name": "b.parquet", "sha256": hashlib.sha256(b"").hexdigest()},
    ]
    assert origin["created"] == "2026-01-05T09:00:00Z"
    monkeypatch.delenv("SOURCE_DATE_EPOCH")
    assert "created" not in provenance([first], "learn")  # no wall clock unless asked for
    assert origin["command"] == "learn" and isinstance(origin["tool_version"], str)


def test_provenance_survives_the_round_trip(tmp_path: Path, model: ExecutionModel) -> None:
    source = tmp_path / "in.parquet"
    source.write_bytes(b"abc")
    origin = provenance([source], "learn")
    target = tmp_path / "m.json"
    write_model(target, model, origin)
    assert read_model(target).provenance == origin


class _Marker:
    """Unpickling this creates a folder: proof that a loader executed the payload."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return (os.mkdir, (str(self.path),))


@pytest.mark.parametrize("protocol", [0, pickle.HIGHEST_PROTOCOL])
@pytest.mark.parametrize("name", ["m.json", "m.pkl"])
def test_a_pickle_payload_is_rejected_without_running_it(
    tmp_path: Path, protocol: int, name: str
) -> None:
    marker = tmp_path / "executed"
    payload = pickle.dumps({"format": FORMAT, "hook": _Marker(marker)}, protocol=protocol)
    pickle.loads(payload)  # the payload really does run code when unpickled
    assert marker.exists()
    marker.rmdir()
    path = tmp_path / name
    path.write_bytes(payload)
    with pytest.raises(InputError) as caught:
        read_model(path)
    assert caught.value.path == str(path)
    assert not marker.exists()


def _document(model_path: Path) -> dict:
    return json.loads(model_path.read_text())


def _reject(tmp_path: Path, document: object, raw: str | None = None) -> InputError:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(document) if raw is None else raw)
    with pytest.raises(InputError) as caught:
        read_model(path)
    assert caught.value.path == str(path)
    assert "\n" not in str(caught.value)
    return caught.value


@pytest.mark.parametrize("value", [0, 2, 99, "1", 1.5, True, None])
def test_an_unknown_version_is_an_input_error(
    tmp_path: Path, model_path: Path, value: object
) -> None:
    document = _document(model_path)
    document["version"] = value
    assert "version" in str(_reject(tmp_path, document))


def _set_path(document: dict, key: str, value: object) -> None:
    *parents, last = key.split(".")
    for parent in parents:
        document = document[parent]
    if value is _DELETE:
        del document[last]
    else:
        document[last] = value


_DELETE = object()

WRONG_FIELDS = [
    ("format", "execmodel-model-2"),
    ("format", _DELETE),
    ("version", _DELETE),
    ("action", 5),
    ("action", "open_door"),
    ("parameter_names", ["y", "x", "z"]),
    ("thresholds", [0.05]),
    ("thresholds.eps", "0.05"),
    ("thresholds.eps", math.nan),
    ("thresholds.wobble", 0.1),
    ("preconditions", ["above"]),
    ("preconditions.", {"above": 0}),
    ("preconditions.", ["above"]),
    ("preconditions.", {"floating": True}),
    ("sigma_anchor", "0.01"),
    ("sigma_anchor", [0.01, 0.02]),
    ("sigma_anchor", [0.01, 0.02, -0.03]),
    ("sigma_anchor", [[0.01, 0.02, 0.03]]),
    ("sigma_anchor", [0.01, 0.02, math.inf]),
    ("success_model", "gp"),
    ("success_model.kernel", "matern"),
    ("success_model.constant", "1.0"),
    ("success_model.constant", -1.0),
    ("success_model.length_scale", None),
    ("success_model.length_scale", 0),
    ("success_model.jitter", [1e-6]),
    ("success_model.train_params", [[0.0, 0.0], [1.0, 1.0]]),
    ("success_model.train_params", [[0.0, 0.0, 0.0], [1.0, 1.0]]),
    ("success_model.train_params", [[0.0, 0.0, {"x": 1}]]),
    ("success_model.train_params", "[[0, 0, 0]]"),
    ("success_model.train_params", [[0.0, 0.0, math.nan]]),
    ("success_model.train_success", [1.0]),
    ("success_model.train_success", None),
]


@pytest.mark.parametrize(
    "key, value",
    WRONG_FIELDS,
    ids=[f"{k}={'deleted' if v is _DELETE else repr(v)}" for k, v in WRONG_FIELDS],
)
def test_wrong_fields_are_input_errors(
    tmp_path: Path, model_path: Path, key: str, value: object
) -> None:
    document = _document(model_path)
    _set_path(document, key, value)
    _reject(tmp_path, document)


def test_strings_in_train_params_are_input_errors(tmp_path: Path, model_path: Path) -> None:
    document = _document(model_path)
    gp = document["success_model"]
    gp["train_params"] = [[str(v) for v in row] for row in gp["train_params"]]
    _reject(tmp_path, document)


@pytest.mark.parametrize("key", ["success_model.constant", "sigma_anchor"])
def test_huge_integers_are_input_errors(tmp_path: Path, model_path: Path, key: str) -> None:
    document = _document(model_path)
    _set_path(document, key, 10**400 if key != "sigma_anchor" else [10**400, 1, 1])
    _reject(tmp_path, document)


def test_deeply_nested_json_is_an_input_error(tmp_path: Path) -> None:
    _reject(tmp_path, None, raw="[" * 100_000 + "]" * 100_000)


@pytest.mark.parametrize(
    "raw",
    ["", "{", "[1, 2]", '"execmodel-model"', "null", '{"format": "execmodel-model"}', "\udcff"],
)
def test_documents_that_are_not_models_are_input_errors(tmp_path: Path, raw: str) -> None:
    path = tmp_path / "bad.json"
    path.write_bytes(raw.encode("utf-8", "surrogateescape"))
    with pytest.raises(InputError) as caught:
        read_model(path)
    assert caught.value.path == str(path)


def test_a_missing_model_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError) as caught:
        read_model(tmp_path / "nowhere.json")
    assert caught.value.path == str(tmp_path / "nowhere.json")


# ---------------------------------------------------------------------------------------------
# Atomic output
# ---------------------------------------------------------------------------------------------


class _Boom(Exception):
    pass


@pytest.mark.parametrize("error", [_Boom, KeyboardInterrupt])
def test_a_failing_body_leaves_the_target_untouched(tmp_path: Path, error: type) -> None:
    target = tmp_path / "out.parquet"
    target.write_bytes(b"the previous result")
    with pytest.raises(error):
        with atomic_output(target) as temporary:
            assert temporary.parent == tmp_path and temporary != target
            temporary.write_bytes(b"half a new fi")
            raise error()
    assert target.read_bytes() == b"the previous result"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.parquet"]


def test_a_failing_body_creates_no_target(tmp_path: Path) -> None:
    target = tmp_path / "new.json"
    with pytest.raises(_Boom):
        with atomic_output(target) as temporary:
            temporary.write_text("{")
            raise _Boom()
    assert list(tmp_path.iterdir()) == []


def test_a_writer_failing_midway_leaves_no_partial_parquet(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def disk_full(table: pa.Table, where: object, **kwargs: object) -> None:
        Path(str(where)).write_bytes(b"PAR1 half a file")
        raise OSError(28, "No space left on device")

    target = tmp_path / "e.parquet"
    target.write_bytes(b"old")
    monkeypatch.setattr(pq, "write_table", disk_full)
    with pytest.raises(OSError):
        write_parquet(_table(), target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["e.parquet"]


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_success_writes_the_content_with_normal_permissions(
    tmp_path: Path, umask: int, mode: int
) -> None:
    target = tmp_path / "out.json"
    previous = os.umask(umask)
    try:
        target.write_text("old")  # made under the umask: replacing it keeps its mode
        with atomic_output(target) as temporary:
            temporary.write_text("new content")
            assert target.read_text() == "old"  # nothing replaced before the body is done
    finally:
        os.umask(previous)
    assert target.read_text() == "new content"
    assert target.stat().st_mode & 0o777 == mode
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_relative_target_in_the_current_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    with atomic_output("plain.txt") as temporary:
        temporary.write_text("x")
    assert (tmp_path / "plain.txt").read_text() == "x"
    assert [p.name for p in tmp_path.iterdir()] == ["plain.txt"]
