"""Actions a user declares in TOML (``--action FILE.toml``): a library whose positions come in
another order than x, y, z (``fixtures/libraries/grasp_zyx.toml``, the handle grasp with its
parameters reversed) and one of two positions (``press_zx.toml``: the height along z, the depth
along x) go through sample, diagnose, correct and their MCAP scenes like the built-in ones; a
library's phrases and numbers are checked when it is read; what report cannot draw is said."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_runner import bad_input, job, ok, only_json_line, run, run_process

LIBRARIES = Path(__file__).parent / "fixtures" / "libraries"
SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs"


def _as_action(source: Path, target: Path, action: str) -> None:
    table = pq.read_table(source)
    column = pa.array([action] * table.num_rows)
    pq.write_table(
        table.set_column(table.schema.get_field_index("action"), "action", column), target
    )


@pytest.fixture(scope="module")
def custom(tmp_path_factory) -> Path:
    """A simulated handle session as the rows of each library, and a model of each."""
    folder = tmp_path_factory.mktemp("custom")
    ok(folder, "simulate", "--episodes", "120", "--seed", "5", "-o", "h.parquet")
    preconditions = {
        "grasp_zyx": str(SAMPLE / "paper_preconditions.toml"),
        "press_zx": "above=0,below=0,in_reach=1",
    }
    for action, chosen in preconditions.items():
        _as_action(folder / "h.parquet", folder / f"{action}.parquet", action)
        library = str(LIBRARIES / f"{action}.toml")
        learn = ("learn", f"{action}.parquet", "--action", library, "--preconditions", chosen)
        ok(folder, *learn, "-o", f"{action}.json")
    return folder


def test_proposals_of_positions_in_another_order_hold_the_preconditions(custom: Path) -> None:
    sample = ("sample", "-m", "grasp_zyx.json", "--handles", "grasp_zyx.parquet")
    proposed = only_json_line(ok(custom, *sample, "-o", "p.parquet", "--json"))
    assert proposed["proposals"] > 100
    predict = ("predict", "p.parquet", "-m", "grasp_zyx.json", "-o", "s.parquet", "--json")
    assert only_json_line(ok(custom, *predict))["preconditions_hold"] == proposed["proposals"]


def test_two_positions_correct_from_their_diagnoses_and_draw_their_scenes(custom: Path) -> None:
    model = ("-m", "press_zx.json")
    for ending in ("parquet", "mcap"):
        ok(custom, "diagnose", "press_zx.parquet", *model, "-o", f"d.{ending}")
        fixed = ("correct", "press_zx.parquet", *model, "--diagnoses", f"d.{ending}")
        ok(custom, *fixed, "-o", f"c-{ending}.parquet")
    assert (custom / "c-mcap.parquet").read_bytes() == (custom / "c-parquet.parquet").read_bytes()
    ok(custom, "correct", "press_zx.parquet", *model, "-o", "c.mcap")
    described = only_json_line(ok(custom, "info", "d.mcap", "c.mcap", "--json"))["files"]
    assert [d["kind"] for d in described] == ["diagnoses", "synthetic"]


def test_report_says_what_it_cannot_draw(custom: Path) -> None:
    if not (custom / "c-parquet.parquet").exists():
        ok(custom, "diagnose", "press_zx.parquet", "-m", "press_zx.json", "-o", "d.parquet")
        fixed = ("--diagnoses", "d.parquet", "-o", "c-parquet.parquet")
        ok(custom, "correct", "press_zx.parquet", "-m", "press_zx.json", *fixed)
    # As processes: in this one, learning from a library's file has registered it.
    alone = bad_input(run_process(custom, job("report", "d.parquet", "-o", "r.html")))
    assert alone.endswith("d.parquet: x_f in falsifying_depth, falsifying_height: the diagnoses of "
                          "no built-in action (report draws those)")  # fmt: skip
    both = bad_input(
        run_process(custom, job("report", "d.parquet", "c-parquet.parquet", "-o", "r.html"))
    )
    assert "c-parquet.parquet: unknown action 'press_zx'" in both
    assert both.endswith("report draws built-in actions only") and not (custom / "r.html").exists()


@pytest.mark.parametrize(
    ("line", "replaced", "named"),
    [
        ('beyond = "too high by {d}"', 'beyond = "too high by {x}"', "above: beyond '"),
        ('beyond = "too low by {d}"', 'beyond = "too low by {d"', "below: beyond '"),
        ("axis = 2", "axis = 2\nsigma_anchor = 1e-300", "parameters[0].sigma_anchor: expected"),
    ],
)
def test_a_librarys_phrases_and_numbers_are_checked_when_it_is_read(
    tmp_path: Path, line: str, replaced: str, named: str
) -> None:
    text = (LIBRARIES / "press_zx.toml").read_text()
    assert text.count(line) == 1
    (tmp_path / "bad.toml").write_text(text.replace(line, replaced))
    _as_action(SAMPLE / "handle_grasps.parquet", tmp_path / "s.parquet", "press_zx")
    message = bad_input(run(tmp_path, "learn", "s.parquet", "--action", "bad.toml", "-o", "m.json"))
    assert message.startswith("execmodel: error: bad.toml: ") and named in message


def test_a_sweep_of_failures_annotated_with_no_relation_has_no_recall(tmp_path: Path) -> None:
    table = pq.read_table(SAMPLE / "handle_grasps.parquet")
    none = [None if ok else [] for ok in table["success"].to_pylist()]
    index = table.schema.get_field_index("failure_relations")
    column = pa.array(none, table.schema.field("failure_relations").type)
    pq.write_table(table.set_column(index, "failure_relations", column), tmp_path / "s.parquet")
    ok(tmp_path, "learn", "s.parquet", "-o", "m.json")
    sweep = ("sweep", "s.parquet", "-m", "m.json", "--parameter", "samples", "--values", "50")
    done = ok(tmp_path, *sweep, "--runs", "3", "-o", "sw.parquet")
    assert "–" in done.stderr and pq.read_table(tmp_path / "sw.parquet").num_rows > 0


def test_extract_of_a_users_action_asks_for_its_library(custom: Path) -> None:
    """Without the library a user's action's own columns are unknown: refused, not dropped. As a
    process: in this one, learning from the library's file has registered it."""
    refused = run_process(custom, job("extract", "press_zx.parquet", "-o", "e.parquet"))
    assert bad_input(refused) == (
        "execmodel: error: press_zx.parquet: the rows are of press_zx, not a built-in action: "
        "give its library with --action FILE.toml (its columns are read by it)"
    )
    library = str(LIBRARIES / "press_zx.toml")
    kept = run_process(
        custom, job("extract", "press_zx.parquet", "-o", "e.parquet", "--action", library)
    )
    assert kept.returncode == 0, kept.stderr
    assert set(pq.read_table(custom / "e.parquet")["action"].to_pylist()) == {"press_zx"}
