"""The checked-in sample logs: every subcommand runs on the .mcap as on the .parquet.

The two files are the same simulated session (one `execmodel simulate` command wrote both), so
the robot recording must give the same experiences, diagnoses, corrections and model as the
table, and `diagnose -o X.mcap` must give one diagnosis message and one scene per failure.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from cli_runner import job, only_json_line, run_all
from fixtures.recording_copies import mcap_start, start_stamp
from mcap.reader import make_reader

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs"
PARQUET = SAMPLES / "handle_grasps.parquet"
MCAP = SAMPLES / "handle_grasps.mcap"
PAPER = SAMPLES / "paper_preconditions.toml"


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    folder = tmp_path_factory.mktemp("samples")
    first = {
        f"learn_{kind}": job(
            "learn",
            str(log),
            "--preconditions",
            str(PAPER),
            "-o",
            f"m_{kind}.json",
            "--json",
            SOURCE_DATE_EPOCH="0",
        )
        for kind, log in (("parquet", PARQUET), ("mcap", MCAP))
    }
    first["extract"] = job("extract", str(MCAP), "-o", "extracted.parquet", "--json")
    results = run_all(folder, first)
    second = {}
    for kind, log in (("parquet", PARQUET), ("mcap", MCAP)):
        model = f"m_{kind}.json"
        second[f"diagnose_{kind}"] = job(
            "diagnose", str(log), "-m", model, "-o", f"d_{kind}.parquet", "--runs", "20", "--json"
        )
        second[f"diagnose_{kind}_mcap"] = job(
            "diagnose", str(log), "-m", model, "-o", f"d_{kind}.mcap", "--runs", "20", "--json"
        )
    results.update(run_all(folder, second))
    third = {}
    for kind, log in (("parquet", PARQUET), ("mcap", MCAP)):
        model = f"m_{kind}.json"
        third[f"correct_{kind}"] = job(
            "correct",
            str(log),
            "-m",
            model,
            "--diagnoses",
            f"d_{kind}.mcap",
            "-o",
            f"c_{kind}.parquet",
            "--json",
        )
        third[f"evaluate_{kind}"] = job("evaluate", f"d_{kind}.mcap", "--truth", str(log), "--json")
    results.update(run_all(folder, third))
    fourth = {
        f"retrain_{kind}": job(
            "retrain",
            str(log),
            f"c_{kind}.parquet",
            "-m",
            f"m_{kind}.json",
            "-o",
            f"r_{kind}.json",
            "--json",
            SOURCE_DATE_EPOCH="0",
        )
        for kind, log in (("parquet", PARQUET), ("mcap", MCAP))
    }
    results.update(run_all(folder, fourth))
    return folder, {name: only_json_line(result) for name, result in results.items()}


def _with_start(ids: list[str]) -> list[str]:
    """The table's ids (``handle_grasps-00007``) as the recording names them: with its start."""
    start = start_stamp(mcap_start(MCAP))
    return [i.replace("handle_grasps-", f"handle_grasps-{start}-", 1) for i in ids]


def test_the_recording_holds_the_table(runs) -> None:
    folder, summaries = runs
    assert summaries["extract"]["experiences"] == 100
    extracted = pq.read_table(folder / "extracted.parquet").to_pydict()
    table = pq.read_table(PARQUET).to_pydict()
    for name in ("stamp", "success", "failure_relations", "synthetic"):
        assert extracted[name] == table[name], name
    # The recording's ids carry its start (``mcap info``'s); the table's were made without it.
    assert extracted["episode_id"] == _with_start(table["episode_id"])
    for name in [n for n in table if n.startswith(("gripper_", "handle_"))]:
        # The recording stores boxes as centre and size: equal to rounding.
        np.testing.assert_allclose(extracted[name], table[name], rtol=0, atol=1e-12)


def test_every_subcommand_gives_the_same_results_on_both(runs) -> None:
    folder, summaries = runs
    for command in ("learn", "diagnose", "diagnose_{}_mcap", "correct", "evaluate", "retrain"):
        a = summaries[command.format("parquet") if "{}" in command else f"{command}_parquet"]
        b = summaries[command.format("mcap") if "{}" in command else f"{command}_mcap"]
        strip = {"output", "layout", "model", "files"}  # the paths written and read
        assert {k: v for k, v in a.items() if k not in strip} == {
            k: v for k, v in b.items() if k not in strip
        }, command
    d_parquet = pq.read_table(folder / "d_parquet.parquet").to_pydict()
    d_mcap = pq.read_table(folder / "d_mcap.parquet").to_pydict()
    # The same failures, keyed the same way for their random streams: the same diagnoses.
    assert _with_start(d_parquet["episode_id"]) == d_mcap["episode_id"]
    assert d_parquet["relations"] == d_mcap["relations"]
    for axis in "xyz":
        np.testing.assert_allclose(
            d_parquet[f"falsifying_{axis}"], d_mcap[f"falsifying_{axis}"], atol=1e-9
        )
    models = [json.loads((folder / f"r_{k}.json").read_text()) for k in ("parquet", "mcap")]
    for model in models:
        model.pop("provenance")
    assert models[0]["preconditions"] == models[1]["preconditions"]
    assert len(models[0]["success_model"]["train_success"]) == len(
        models[1]["success_model"]["train_success"]
    )


def test_diagnoses_as_mcap_hold_one_diagnosis_and_one_scene_per_failure(runs) -> None:
    folder, summaries = runs
    failures = summaries["diagnose_mcap_mcap"]["failures"]
    outcomes = pq.read_table(PARQUET).column("success").to_pylist()
    assert failures == outcomes.count(False)
    with open(folder / "d_mcap.mcap", "rb") as stream:
        reader = make_reader(stream)
        counts: dict[str, int] = {}
        schemas = {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema.name
            if channel.topic == "/execmodel/scene":
                scene = json.loads(message.data)
                entity = scene["entities"][0]
                assert entity["frame_id"] == "base_link"
                assert len(entity["cubes"]) == 1 and len(entity["spheres"]) >= 1
    assert counts == {"/execmodel/diagnoses": failures, "/execmodel/scene": failures}
    assert schemas["/execmodel/scene"] == "foxglove.SceneUpdate"
