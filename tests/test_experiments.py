"""The paper's experiments as commands: ``sweep`` (Fig. 3) and ``tune`` (search settings).

The commands run through tests/cli_runner.py (in-process by default) on the checked-in sample
session, whose failures carry ground-truth annotations; counts are re-derived here from the
diagnoses that ``diagnose`` writes for the same settings, so the sweep is checked against the
product's own independent path, and the scoring against a plain count written in this file.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from cli_runner import run
from execmodel.core.search_tuning import Counts, count, sweep, tune_search

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs"
PRECONDITIONS = SAMPLE / "paper_preconditions.toml"


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("experiments")
    shutil.copy(SAMPLE / "handle_grasps.parquet", folder / "session.parquet")
    result = run(
        folder, "learn", "session.parquet", "--preconditions", PRECONDITIONS, "-o", "model.json"
    )
    assert result.returncode == 0, result.stderr
    return folder


def summary(result) -> dict:
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("\n") == 1
    return json.loads(result.stdout)


def bad(result) -> str:
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    return lines[0]


def annotations(path: Path) -> dict[str, set[str]]:
    table = pq.read_table(path).to_pydict()
    return {
        e: set(r)
        for e, r, s in zip(
            table["episode_id"], table["failure_relations"], table["success"], strict=True
        )
        if s is False and r is not None
    }


def plain_counts(diagnoses: Path, truth: dict[str, set[str]]) -> tuple[int, int, int]:
    rows = pq.read_table(diagnoses).to_pydict()
    found = dict(zip(rows["episode_id"], rows["relations"], strict=True))
    correct = sum(len(truth[e] & set(found[e])) for e in truth)
    wrong = sum(len(set(found[e]) - truth[e]) for e in truth)
    return correct, wrong, sum(len(t) for t in truth.values())


def test_sweep_counts_match_diagnose_at_the_same_settings(work: Path) -> None:
    result = run(
        work,
        "sweep",
        "session.parquet",
        "-m",
        "model.json",
        "--parameter",
        "sigma-ratio",
        "--values",
        "0.5,1",
        "--repeats",
        "2",
        "--runs",
        "10",
        "--seed",
        "7",
        "-o",
        "sweep.parquet",
        "--plot",
        "sweep.png",
        "--json",
    )
    assert summary(result)["values"] == 2
    table = pq.read_table(work / "sweep.parquet").to_pydict()
    assert table["value"] == [0.5, 0.5, 1.0, 1.0]
    assert table["repeat"] == [0, 1, 0, 1] and table["seed"] == [7, 8, 7, 8]
    truth = annotations(work / "session.parquet")
    # Every failure of the sample session is annotated, so the sweep diagnoses the same batch
    # that diagnose does, and repeat r is `diagnose --seed 7 + r`.
    for k in range(4):
        out = f"d{k}.parquet"
        assert (
            run(
                work,
                "diagnose",
                "session.parquet",
                "-m",
                "model.json",
                "--runs",
                "10",
                "--sigma-ratio",
                str(table["value"][k]),
                "--seed",
                str(table["seed"][k]),
                "-o",
                out,
            ).returncode
            == 0
        )
        c, fp, gt = plain_counts(work / out, truth)
        assert (table["correct"][k], table["false_positives"][k], table["ground_truth"][k]) == (
            c,
            fp,
            gt,
        )
        assert table["recall"][k] == pytest.approx(c / gt)
        assert table["fp_rate"][k] == pytest.approx(fp / gt)
    assert (work / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sweep_of_samples_takes_whole_numbers_and_writes_csv(work: Path) -> None:
    result = run(
        work,
        "sweep",
        "session.parquet",
        "-m",
        "model.json",
        "--parameter",
        "samples",
        "--values",
        "1:1000:4",
        "--repeats",
        "1",
        "--runs",
        "5",
        "-o",
        "k.csv",
    )
    assert result.returncode == 0, result.stderr
    lines = (work / "k.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith('"parameter","value"')
    assert [float(line.split(",")[1]) for line in lines[1:]] == [1.0, 334.0, 667.0, 1000.0]


@pytest.mark.parametrize(
    ("values", "needle"),
    [("1:2:0", "--values"), ("a,b", "--values"), ("0.1:x:3", "--values"), ("", "--values")],
)
def test_sweep_values_that_are_not_numbers_are_bad_input(work: Path, values, needle) -> None:
    line = bad(
        run(
            work,
            "sweep",
            "session.parquet",
            "-m",
            "model.json",
            "--parameter",
            "sigma-ratio",
            "--values",
            values,
            "-o",
            "x.parquet",
        )
    )
    assert needle in line
    assert not (work / "x.parquet").exists()


def test_sweep_and_tune_need_annotations_and_known_relation_names(work: Path) -> None:
    table = pq.read_table(work / "session.parquet")
    index = table.schema.get_field_index("failure_relations")
    empty = pa.nulls(len(table), table.schema.field(index).type)
    pq.write_table(table.set_column(index, "failure_relations", empty), work / "plain.parquet")
    relations = table.column("failure_relations").to_pylist()
    first = next(i for i, r in enumerate(relations) if r)
    relations[first] = ["too_wobbly"]
    typo = table.set_column(index, "failure_relations", pa.array(relations, empty.type))
    pq.write_table(typo, work / "typo.parquet")
    for command in (["sweep", "--parameter", "expansion", "--values", "0.05"], ["tune"]):
        for log in ("plain.parquet", "typo.parquet"):
            line = bad(
                run(
                    work,
                    command[0],
                    log,
                    "-m",
                    "model.json",
                    *command[1:],
                    "-o",
                    "out.json" if command[0] == "tune" else "out.parquet",
                )
            )
            assert log in line
            if log == "typo.parquet":
                assert "too_wobbly" in line and "failure 0 " in line
    assert not (work / "out.json").exists() and not (work / "out.parquet").exists()


def test_tune_stores_settings_that_diagnose_then_uses(work: Path) -> None:
    tuned = summary(
        run(
            work,
            "tune",
            "session.parquet",
            "-m",
            "model.json",
            "--runs",
            "10",
            "-o",
            "tuned.json",
            "--json",
        )
    )
    document = json.loads((work / "tuned.json").read_text())
    anchor = np.array(document["sigma_anchor"])
    np.testing.assert_allclose(document["search"]["sigma"], anchor * tuned["sigma_ratios"])
    assert document["search"]["alpha"] == tuned["alpha"]
    assert document["provenance"]["tuning"]["cross_validated"] == tuned["cross_validated"]
    cv = tuned["cross_validated"]
    assert cv["ground_truth"] == sum(len(t) for t in annotations(work / "session.parquet").values())
    assert (
        run(
            work,
            "diagnose",
            "session.parquet",
            "-m",
            "tuned.json",
            "-o",
            "dt.parquet",
            "--runs",
            "10",
        ).returncode
        == 0
    )
    used = pq.read_table(work / "dt.parquet").to_pydict()
    np.testing.assert_allclose(
        [used["sigma_x"][0], used["sigma_y"][0], used["sigma_z"][0]], document["search"]["sigma"]
    )
    assert used["alpha"][0] == tuned["alpha"]
    # Explicit options still win over the model's settings.
    assert (
        run(
            work,
            "diagnose",
            "session.parquet",
            "-m",
            "tuned.json",
            "-o",
            "de.parquet",
            "--runs",
            "10",
            "--sigma-ratio",
            "1",
            "--alpha",
            "0.8",
        ).returncode
        == 0
    )
    explicit = pq.read_table(work / "de.parquet").to_pydict()
    np.testing.assert_allclose([explicit["sigma_x"][0], explicit["sigma_y"][0]], anchor[:2])
    assert explicit["alpha"][0] == 0.8


def test_counts_and_f1_are_the_papers_accounting() -> None:
    found = np.array([[1, 1, 0], [0, 0, 1]], dtype=bool)
    truth = np.array([[1, 0, 0], [0, 1, 1]], dtype=bool)
    c = count(found, truth)
    assert c == Counts(correct=2, false_positives=1, ground_truth=3)
    assert c.f1 == pytest.approx(2 * (2 / 3) * (2 / 3) / (4 / 3))


def test_sweep_gives_each_repeat_its_seed() -> None:
    seen = []

    def diagnose(search, seed):
        seen.append((search.expansion, seed))
        return np.zeros((2, 3), dtype=bool)

    from execmodel.core.diagnosis import SearchParams

    rows = sweep(
        diagnose,
        np.zeros((2, 3), bool),
        SearchParams(sigma=(1, 1, 1)),
        (1, 1, 1),
        "expansion",
        [0.1, 0.2],
        3,
        seed=10,
    )
    assert seen == [(0.1, 10), (0.1, 11), (0.1, 12), (0.2, 10), (0.2, 11), (0.2, 12)]
    assert [r.repeat for r in rows] == [0, 1, 2] * 2


def test_tuning_finds_the_setting_that_diagnoses_best_and_scores_it_held_out() -> None:
    """Supports built so that one Σ multiple gives exactly the truth; the others add noise."""
    rng = np.random.default_rng(0)
    truth = rng.random((120, 6)) < 0.3
    noise = rng.random((120, 6))

    def support_of(ratios):
        r = ratios[0]
        wrong = noise < abs(r - 0.7)  # 0.7 is right; away from it relations flip
        return np.where(truth ^ wrong, 0.95, 0.05)

    tuned = tune_search(support_of, truth, 3, np.random.default_rng(1))
    assert tuned.ratios == (0.7, 0.7, 0.7)
    assert tuned.chosen.f1 == 1.0
    assert tuned.cross_validated.ground_truth == int(truth.sum())
    # At a precision nobody reaches, the most precise setting is taken.
    strict = tune_search(support_of, truth, 3, np.random.default_rng(1), min_precision=1.0)
    assert strict.chosen.precision == 1.0
