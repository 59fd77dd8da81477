"""Results as MCAP (formats.mcap_results): diagnoses and synthetic experiences as JSON messages
plus Foxglove 3D scenes.

Files are read back with the plain ``mcap`` reader, payloads compared with the rows written, and
every message validated (``jsonschema``) against the schema its own channel carries; scenes also
against Foxglove's published SceneUpdate schema.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from execmodel.formats.diagnoses import SCHEMA as DIAGNOSES_SCHEMA
from execmodel.formats.diagnoses import DiagnosisRecords, diagnoses_table, read_diagnoses
from execmodel.formats.errors import InputError
from execmodel.formats.experiences import Experiences, experiences_to_table, write_parquet
from execmodel.formats.mcap_results import (
    DIAGNOSES_TOPIC,
    EXPERIENCES_TOPIC,
    SCENE_TOPIC,
    AttemptScene,
    read_diagnoses_mcap,
    write_diagnoses_mcap,
    write_experiences_mcap,
)
from mcap.reader import make_reader
from mcap.writer import Writer

NS = 1_000_000_000
STAMPS = [1_700_000_000 * NS + 123_456_789, 1_700_000_010 * NS, 1_700_000_020 * NS + 1]
SCENE_SCHEMA_PATH = (
    Path(__file__).resolve().parents[1] / "formats" / "schemas" / "foxglove.SceneUpdate.json"
)
SEARCH = {
    "model_id": "m-1",
    "runs": 50,
    "alpha": 0.8,
    "samples": 200,
    "sigma_x": 0.01,
    "sigma_y": 0.02,
    "sigma_z": 0.03,
    "expansion": 0.05,
    "max_expansions": 20,
    "seed": 7,
}


def _time(ns: int) -> dict:
    return {"sec": ns // NS, "nsec": ns % NS}


def _diagnosis_columns() -> dict[str, list]:
    """Three diagnoses; the second has no relations (nothing found)."""
    n = len(STAMPS)
    return {
        "episode_id": ["ep-0", "ep-1", "ep-2"],
        "stamp": np.array(STAMPS, dtype="datetime64[ns]"),
        "relations": [["in_front_of_x", "centered_along_x"], [], ["above"]],
        "support": [[1.0, 0.86], [], [0.5]],
        "falsifying_x": [0.51, 0.7, -0.25],
        "falsifying_y": [0.02, -0.1, 0.125],
        "falsifying_z": [0.8, 0.75, 1.0e-3],
        "expansions": [0, 3, 1],
        "exhausted_runs": [0, 50, 2],
        "already_violated": [[], ["behind_y"], []],
        "explanation": ["Too close: collided with the drawer.", "No diagnosis.", "Too high."],
        **{name: [value] * n for name, value in SEARCH.items()},
    }


def _expected_rows(columns: dict[str, list]) -> list[dict]:
    rows = []
    for i, stamp in enumerate(STAMPS):
        row = {name: values[i] for name, values in columns.items()}
        row["stamp"] = _time(stamp)
        rows.append(row)
    return rows


def _scenes() -> list[AttemptScene]:
    box = np.array([0.60, -0.05, 0.70, 0.62, 0.05, 0.74])
    return [
        AttemptScene(
            "ep-0",
            STAMPS[0],
            "base_link",
            box,
            np.array([0.55, 0.0, 0.72]),
            np.array([0.51, 0.02, 0.8]),
            np.array([0.58, 0.0, 0.72]),
            "in_front_of_x",
        ),
        AttemptScene(
            "ep-1",
            STAMPS[1],
            "base_link",
            box + 0.1,
            np.array([0.7, 0.1, 0.82]),
            None,
            None,
            "no diagnosis",
        ),
        AttemptScene(
            "ep-2",
            STAMPS[2],
            "base_link",
            box,
            np.array([0.6, 0.0, 0.9]),
            np.array([-0.25, 0.125, 1.0e-3]),
            None,
            "above",
        ),
    ]


def _read(path: Path) -> tuple:
    """Header, summary and every message (schema, channel, message) in file order."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=False))
    return header, summary, messages


def _validate(schema_bytes: bytes, payload: bytes) -> dict:
    schema = json.loads(schema_bytes)
    jsonschema.Draft202012Validator.check_schema(schema)
    value = json.loads(payload)
    jsonschema.Draft202012Validator(schema).validate(value)
    return value


def _on(messages: list, topic: str) -> list:
    return [(s, c, m) for s, c, m in messages if c.topic == topic]


@pytest.fixture
def diagnoses_file(tmp_path: Path) -> Path:
    path = tmp_path / "d.mcap"
    write_diagnoses_mcap(path, diagnoses_table(_diagnosis_columns()), _scenes())
    return path


def test_one_diagnosis_message_per_row_equal_to_the_row(diagnoses_file: Path) -> None:
    header, summary, messages = _read(diagnoses_file)
    assert header.profile == ""
    assert header.library == "execmodel"
    rows = _on(messages, DIAGNOSES_TOPIC)
    assert len(rows) == len(STAMPS)
    for (schema, channel, message), expected, stamp in zip(
        rows, _expected_rows(_diagnosis_columns()), STAMPS, strict=True
    ):
        assert schema.name == "execmodel.Diagnosis"
        assert schema.encoding == "jsonschema"
        assert channel.message_encoding == "json"
        assert message.log_time == message.publish_time == stamp
        assert _validate(schema.data, message.data) == expected
    assert [m.sequence for _, _, m in rows] == [0, 1, 2]
    assert set(json.loads(rows[0][0].data)["required"]) == set(DIAGNOSES_SCHEMA.names)


def test_the_derived_schema_follows_the_arrow_types(diagnoses_file: Path) -> None:
    _, _, messages = _read(diagnoses_file)
    properties = json.loads(_on(messages, DIAGNOSES_TOPIC)[0][0].data)["properties"]
    assert properties["episode_id"] == {"type": "string"}
    assert properties["falsifying_x"] == {"type": "number"}
    assert properties["seed"] == {"type": "integer"}
    assert properties["relations"] == {"type": "array", "items": {"type": "string"}}
    assert properties["support"] == {"type": "array", "items": {"type": "number"}}
    stamp = properties["stamp"]
    assert stamp["type"] == "object" and set(stamp["properties"]) == {"sec", "nsec"}


def test_messages_are_in_log_time_order(diagnoses_file: Path) -> None:
    _, summary, messages = _read(diagnoses_file)
    times = [m.log_time for _, _, m in messages]
    assert times == sorted(times)
    assert len(messages) == 2 * len(STAMPS)
    assert summary.statistics.message_start_time == STAMPS[0]
    assert summary.statistics.message_end_time == STAMPS[-1]


def test_one_valid_foxglove_scene_per_attempt(diagnoses_file: Path) -> None:
    _, _, messages = _read(diagnoses_file)
    scenes = _on(messages, SCENE_TOPIC)
    assert len(scenes) == len(_scenes())
    foxglove = SCENE_SCHEMA_PATH.read_bytes()
    for (schema, channel, message), scene in zip(scenes, _scenes(), strict=True):
        assert schema.name == "foxglove.SceneUpdate"
        assert schema.encoding == "jsonschema"
        assert schema.data == foxglove
        assert channel.message_encoding == "json"
        assert message.log_time == message.publish_time == scene.stamp_ns
        update = _validate(foxglove, message.data)

        assert update["deletions"] == [{"timestamp": _time(scene.stamp_ns), "type": 1, "id": ""}]
        (entity,) = update["entities"]
        assert entity["id"] == scene.episode_id
        assert entity["frame_id"] == "base_link"
        assert entity["timestamp"] == _time(scene.stamp_ns)
        assert entity["lifetime"] == {"sec": 0, "nsec": 0}
        assert entity["frame_locked"] is False
        assert {kv["key"]: kv["value"] for kv in entity["metadata"]} == {
            "episode_id": scene.episode_id,
            "label": scene.label,
        }

        (cube,) = entity["cubes"]
        low, high = scene.box[:3], scene.box[3:]
        np.testing.assert_allclose([cube["size"][a] for a in "xyz"], high - low)
        np.testing.assert_allclose([cube["pose"]["position"][a] for a in "xyz"], (low + high) / 2)
        assert cube["pose"]["orientation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
        assert 0 < cube["color"]["a"] < 1

        points = [("failed", scene.failed), ("x_f", scene.falsifying), ("fix", scene.corrected)]
        present = [(name, p) for name, p in points if p is not None]
        spheres = entity["spheres"]
        assert len(spheres) == len(present)
        for sphere, (_, p) in zip(spheres, present, strict=True):
            np.testing.assert_allclose([sphere["pose"]["position"][a] for a in "xyz"], p)
            assert sphere["size"] == {"x": 0.015, "y": 0.015, "z": 0.015}
        colours = [tuple(s["color"].values()) for s in spheres]
        assert len(set(colours)) == len(colours)
        for colour in colours + [tuple(cube["color"].values())]:
            assert all(0 <= c <= 1 for c in colour)

        lines = entity["lines"]
        assert len(lines) == len(present) - 1
        for line, sphere, (_, p) in zip(lines, spheres[1:], present[1:], strict=True):
            ends = [[point[a] for a in "xyz"] for point in line["points"]]
            np.testing.assert_allclose(ends, [scene.failed, p])
            assert line["color"] == sphere["color"]

        (text,) = entity["texts"]
        assert text["text"] == scene.label
        assert text["billboard"] is True
        assert text["pose"]["position"]["z"] > scene.box[5]


def test_scene_colours_are_the_same_for_the_same_role(diagnoses_file: Path) -> None:
    _, _, messages = _read(diagnoses_file)
    spheres = [
        json.loads(m.data)["entities"][0]["spheres"] for _, _, m in _on(messages, SCENE_TOPIC)
    ]
    failed = {tuple(s[0]["color"].values()) for s in spheres}
    x_f = {tuple(spheres[0][1]["color"].values()), tuple(spheres[2][1]["color"].values())}
    corrected = tuple(spheres[0][2]["color"].values())
    assert len(failed) == 1 and len(x_f) == 1
    assert len(failed | x_f | {corrected}) == 3


def test_read_diagnoses_mcap_round_trips(diagnoses_file: Path, tmp_path: Path) -> None:
    columns = _diagnosis_columns()
    read = read_diagnoses_mcap(diagnoses_file)
    assert isinstance(read, DiagnosisRecords)
    assert read.source == str(diagnoses_file)
    assert read.episode_id.tolist() == columns["episode_id"]
    assert read.relations == tuple(tuple(r) for r in columns["relations"])
    assert read.support == tuple(tuple(s) for s in columns["support"])
    expected = np.column_stack([columns[f"falsifying_{a}"] for a in "xyz"])
    np.testing.assert_array_equal(read.falsifying, expected)

    parquet = tmp_path / "d.parquet"
    write_parquet(diagnoses_table(columns), parquet)
    same = read_diagnoses(parquet)
    assert read.episode_id.tolist() == same.episode_id.tolist()
    assert (read.relations, read.support) == (same.relations, same.support)
    np.testing.assert_array_equal(read.falsifying, same.falsifying)


def test_no_diagnoses_and_no_scenes(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    empty = {name: [] for name in DIAGNOSES_SCHEMA.names}
    write_diagnoses_mcap(path, diagnoses_table(empty), [])
    _, summary, messages = _read(path)
    assert messages == []
    assert [c.topic for c in summary.channels.values()] == [DIAGNOSES_TOPIC]
    read = read_diagnoses_mcap(path)
    assert read.episode_id.shape == (0,) and read.falsifying.shape == (0, 3)
    assert read.relations == () and read.support == ()


def test_same_input_gives_identical_bytes(tmp_path: Path) -> None:
    paths = [tmp_path / "a.mcap", tmp_path / "b.mcap"]
    for path in paths:
        write_diagnoses_mcap(path, diagnoses_table(_diagnosis_columns()), _scenes())
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_unsorted_rows_are_written_in_log_time_order(tmp_path: Path) -> None:
    columns = _diagnosis_columns()
    order = [2, 0, 1]
    shuffled = {
        name: (values[order] if isinstance(values, np.ndarray) else [values[i] for i in order])
        for name, values in columns.items()
    }
    path = tmp_path / "d.mcap"
    write_diagnoses_mcap(path, diagnoses_table(shuffled), list(reversed(_scenes())))
    _, _, messages = _read(path)
    assert [m.log_time for _, _, m in messages] == sorted(STAMPS + STAMPS)
    assert read_diagnoses_mcap(path).episode_id.tolist() == ["ep-0", "ep-1", "ep-2"]


def test_a_failed_write_leaves_nothing(tmp_path: Path) -> None:
    path = tmp_path / "d.mcap"
    bad = AttemptScene("ep-0", STAMPS[0], "base_link", np.zeros(5), np.zeros(3), None, None, "")
    with pytest.raises(ValueError, match="box"):
        write_diagnoses_mcap(path, diagnoses_table(_diagnosis_columns()), [bad])
    assert list(tmp_path.iterdir()) == []


# --- Bad files are InputErrors naming the file, in one line


def _one_line_error(path: Path, match: str) -> InputError:
    with pytest.raises(InputError, match=match) as caught:
        read_diagnoses_mcap(path)
    assert "\n" not in str(caught.value)
    assert str(caught.value).startswith(str(path))
    return caught.value


@pytest.mark.parametrize("keep", [0.3, 0.6, 0.9, 0.99])
def test_a_truncated_file_is_an_input_error(diagnoses_file: Path, keep: float) -> None:
    data = diagnoses_file.read_bytes()
    diagnoses_file.write_bytes(data[: int(len(data) * keep)])
    _one_line_error(diagnoses_file, "not a readable MCAP file")


def test_files_that_are_not_mcap_are_input_errors(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    _one_line_error(empty, "not a readable MCAP file")
    text = tmp_path / "text.mcap"
    text.write_text("episode_id,stamp\n")
    _one_line_error(text, "not a readable MCAP file")
    _one_line_error(tmp_path / "missing.mcap", "cannot read")


def test_a_file_without_the_diagnoses_topic_is_an_input_error(tmp_path: Path) -> None:
    path = tmp_path / "e.mcap"
    write_experiences_mcap(path, experiences_to_table(_experiences()), [])
    _one_line_error(path, f"no {DIAGNOSES_TOPIC} topic")


def _hand_written(path: Path, payloads: list[bytes], encoding: str = "json") -> Path:
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema("execmodel.Diagnosis", "jsonschema", b"{}")
        channel = writer.register_channel(DIAGNOSES_TOPIC, encoding, schema)
        for i, payload in enumerate(payloads):
            writer.add_message(channel, log_time=i, data=payload, publish_time=i)
        writer.finish()
    return path


GOOD = {
    "episode_id": "ep-0",
    "relations": ["above"],
    "support": [0.5],
    "falsifying_x": 0.1,
    "falsifying_y": 0.2,
    "falsifying_z": 0.3,
}


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b"{not json", "message 1 .*not valid JSON"),
        (b'{"episode_id": "a", "falsifying_x": NaN}', "not valid JSON"),
        (b"[1, 2]", "expected a JSON object"),
        (
            json.dumps({k: v for k, v in GOOD.items() if k != "support"}).encode(),
            "field 'support' missing",
        ),
        (json.dumps({**GOOD, "falsifying_z": "high"}).encode(), "'falsifying_z': expected"),
        (json.dumps({**GOOD, "relations": "above"}).encode(), "'relations': expected"),
        (json.dumps({**GOOD, "support": [0.5, 0.5]}).encode(), "'support': expected"),
        (json.dumps({**GOOD, "episode_id": 3}).encode(), "'episode_id': expected"),
        (json.dumps({**GOOD, "falsifying_x": True}).encode(), "'falsifying_x': expected"),
    ],
)
def test_bad_diagnosis_messages_are_input_errors(
    tmp_path: Path, payload: bytes, match: str
) -> None:
    path = _hand_written(tmp_path / "bad.mcap", [json.dumps(GOOD).encode(), payload])
    _one_line_error(path, match)


def test_a_non_json_channel_is_an_input_error(tmp_path: Path) -> None:
    path = _hand_written(tmp_path / "cdr.mcap", [b"\x00\x01"], encoding="cdr")
    _one_line_error(path, "message encoding 'cdr', expected json")


def test_a_hand_written_file_is_read(tmp_path: Path) -> None:
    path = _hand_written(tmp_path / "ok.mcap", [json.dumps(GOOD).encode()])
    read = read_diagnoses_mcap(path)
    assert read.relations == (("above",),) and read.support == ((0.5,),)
    np.testing.assert_array_equal(read.falsifying, [[0.1, 0.2, 0.3]])


# --- Synthetic experiences


def _experiences() -> Experiences:
    n = 3
    return Experiences(
        episode_id=np.array(["fix-0", "fix-1", "fix-2"], dtype=object),
        stamp=np.array(STAMPS, dtype="datetime64[ns]"),
        action=np.array(["grasp_handle"] * n, dtype=object),
        object_type=np.array(["DrawerHandle"] * n, dtype=object),
        gripper=np.array([[0.58, 0.0, 0.72], [0.6, 0.01, 0.7], [0.61, -0.02, 0.73]]),
        boxes=np.tile([0.60, -0.05, 0.70, 0.62, 0.05, 0.74], (n, 1)),
        success=np.array([True, False, True]),
        labelled=np.array([True, False, True]),
        mode=np.array(["", "open", ""], dtype=object),
        failure_relations=(None, ("above",), ()),
        synthetic=np.array([True, True, False]),
        source_episode_id=np.array(["ep-0", "ep-1", None], dtype=object),
        source=np.array(["x"] * n, dtype=object),
    )


def test_experiences_round_trip_with_nulls(tmp_path: Path) -> None:
    predicted = np.array([0.93, 0.81, 0.5])
    table = experiences_to_table(_experiences(), {"predicted_success": predicted})
    path = tmp_path / "s.mcap"
    write_experiences_mcap(path, table, _scenes())
    _, _, messages = _read(path)
    rows = _on(messages, EXPERIENCES_TOPIC)
    assert len(rows) == 3 and len(_on(messages, SCENE_TOPIC)) == 3
    expected = table.drop_columns(["stamp"]).to_pylist()  # ns stamps: compared as {sec, nsec}
    for (schema, channel, message), row, stamp in zip(rows, expected, STAMPS, strict=True):
        assert schema.name == "execmodel.Experience"
        assert channel.message_encoding == "json"
        assert message.log_time == message.publish_time == stamp
        value = _validate(schema.data, message.data)
        # Null values are left out of the message (Foxglove takes one type per field).
        present = {k: v for k, v in {**row, "stamp": _time(stamp)}.items() if v is not None}
        assert list(value) == [name for name in table.column_names if name in present]
        assert value == present
    first, second, third = (json.loads(m.data) for _, _, m in rows)
    assert "success" not in second and second["failure_relations"] == ["above"]
    assert "mode" not in first and "failure_relations" not in first
    assert "source_episode_id" not in third and third["failure_relations"] == []
    assert [r["predicted_success"] for r in (first, second, third)] == predicted.tolist()

    schema = json.loads(rows[0][0].data)
    properties = schema["properties"]
    assert properties["success"] == {"type": "boolean"}
    assert properties["synthetic"] == {"type": "boolean"}
    assert properties["failure_relations"] == {"type": "array", "items": {"type": "string"}}
    assert "synthetic" in schema["required"] and "success" not in schema["required"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**first, "synthetic": None}, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({k: v for k, v in first.items() if k != "synthetic"}, schema)


def test_experience_files_are_deterministic(tmp_path: Path) -> None:
    table = experiences_to_table(_experiences(), {"predicted_success": np.ones(3)})
    paths = [tmp_path / "a.mcap", tmp_path / "b.mcap"]
    for path in paths:
        write_experiences_mcap(path, table, _scenes())
    assert paths[0].read_bytes() == paths[1].read_bytes()
