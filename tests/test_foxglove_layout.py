"""``NAME.layout.json`` beside every ``.mcap`` output: a Foxglove layout whose 3D panel shows a
topic the MCAP holds, in the frame its messages are in, and whose text panel reads a field the
messages have. The MCAP files are read back with the ``mcap`` library's own readers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from execmodel.formats.errors import InputError
from execmodel.formats.foxglove_layout import SCENE_PANEL, TEXT_PANEL, layout_path
from execmodel.formats.mcap_results import SCENE_TOPIC, AttemptScene
from execmodel.formats.outputs import write_diagnoses_output, write_synthetic_output
from execmodel.formats.profile import HSR_HANDLE_GRASP
from execmodel.formats.summaries import layout_entry
from inprocess import run
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

NS = 1_000_000_000
STAMPS = [1_700_000_000 * NS, 1_700_000_005 * NS]


def layout_of(path: Path) -> dict:
    """The layout beside ``path``, parsed, with the shape the app exports."""
    layout = json.loads(layout_path(path).read_text())
    assert {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"} <= set(layout)
    panels = {layout["layout"]["first"], layout["layout"]["second"]}
    assert panels == set(layout["configById"]) == {SCENE_PANEL, TEXT_PANEL}
    assert SCENE_PANEL.startswith("3D!") and TEXT_PANEL.startswith("RawMessages!")
    return layout


def json_messages(path: Path) -> dict[str, list[dict]]:
    """Topic -> the decoded JSON messages of an MCAP file of ours."""
    found: dict[str, list[dict]] = {}
    with open(path, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            found.setdefault(channel.topic, []).append(json.loads(message.data))
    return found


def scenes(frame: str) -> list[AttemptScene]:
    box = np.array([0.60, -0.05, 0.70, 0.62, 0.05, 0.74])
    return [
        AttemptScene(f"ep-{k}", s, frame, box + k * 0.1, box[:3] - 0.05, None, None, "too low")
        for k, s in enumerate(STAMPS)
    ]


def table() -> pa.Table:
    return pa.table(
        {
            "episode_id": ["ep-0", "ep-1"],
            "stamp": pa.array(np.array(STAMPS, dtype="datetime64[ns]")),
            "explanation": ["The gripper was too low.", "The gripper was too low."],
        }
    )


@pytest.mark.parametrize("writer", [write_diagnoses_output, write_synthetic_output])
def test_a_results_layout_follows_the_scene_topic_in_the_scene_frame(writer, tmp_path) -> None:
    target = tmp_path / "results.mcap"
    writer(target, table(), scenes("odom"), "odom")
    layout = layout_of(target)
    assert layout_path(target) == tmp_path / "results.layout.json"
    messages = json_messages(target)
    scene = layout["configById"][SCENE_PANEL]
    assert list(scene["topics"]) == [SCENE_TOPIC] and SCENE_TOPIC in messages
    frames = {e["frame_id"] for m in messages[SCENE_TOPIC] for e in m["entities"]}
    assert scene["followTf"] == "odom" and frames == {"odom"}
    # The camera looks at the boxes' median centre.
    np.testing.assert_allclose(scene["cameraState"]["targetOffset"], [0.66, 0.05, 0.77], atol=1e-3)
    topic, field = layout["configById"][TEXT_PANEL]["topicPath"].rsplit(".", 1)
    assert field == "explanation"
    assert [m[field] for m in messages[topic]] == table().column("explanation").to_pylist()


def test_a_failed_write_leaves_neither_the_mcap_nor_its_layout(tmp_path) -> None:
    target = tmp_path / "results.mcap"
    early = table().set_column(1, "stamp", pa.array(np.array([-NS, 0], dtype="datetime64[ns]")))
    with pytest.raises(InputError):
        write_diagnoses_output(target, early, [], "base_link")
    assert sorted(tmp_path.iterdir()) == []


def test_a_simulated_session_layout_names_its_topics_and_frame(tmp_path) -> None:
    result = run(tmp_path, "simulate", "-o", "s.mcap", "-o", "s.parquet", "--episodes", "8")
    assert result.returncode == 0, result.stderr
    assert "s.mcap, s.layout.json, s.parquet" in result.stderr
    assert not (tmp_path / "s.parquet.layout.json").exists()
    scene = layout_of(tmp_path / "s.mcap")["configById"][SCENE_PANEL]
    with open(tmp_path / "s.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        topic = HSR_HANDLE_GRASP.goal_topic
        goals = [decoded for *_, decoded in reader.iter_decoded_messages(topics=[topic])]
    assert HSR_HANDLE_GRASP.goal_topic in scene["topics"] and len(goals) == 8
    assert scene["followTf"] == HSR_HANDLE_GRASP.frame == goals[0].header.frame_id


def test_commands_name_the_layout_and_check_it_before_any_work(tmp_path) -> None:
    assert run(tmp_path, "simulate", "-o", "s.parquet", "--episodes", "40").returncode == 0
    learned = run(tmp_path, "learn", "s.parquet", "-o", "m.json")
    assert learned.returncode == 0, learned.stderr
    done = run(tmp_path, "diagnose", "s.parquet", "-m", "m.json", "-o", "d.mcap", "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["layout"] == "d.layout.json"
    assert "Wrote d.mcap, d.layout.json" in done.stderr
    assert layout_of(tmp_path / "d.mcap")["configById"][SCENE_PANEL]["followTf"] == "base_link"
    # A layout left beside a missing MCAP is not replaced without --force, and nothing is written.
    (tmp_path / "d.mcap").unlink()
    again = run(tmp_path, "diagnose", "s.parquet", "-m", "m.json", "-o", "d.mcap")
    assert again.returncode == 2 and "d.layout.json" in again.stderr
    assert again.stderr.count("\n") == 1 and not (tmp_path / "d.mcap").exists()
    assert layout_entry(Path("d.parquet")) == {} and layout_entry(Path("-")) == {}
