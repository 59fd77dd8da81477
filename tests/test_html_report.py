"""report.html opened in a real headless Chromium with the network disabled: no script errors,
the cause counts on the page equal ``run --json``'s, a screenshot that is not blank, log
strings that try to inject markup rendered as text; and report.md a summary at any size."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path
from types import SimpleNamespace
from urllib.parse import parse_qs, urlsplit

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from execmodel.core.actions import action_library
from execmodel.formats.foxglove import foxglove_urls, recording_of_link
from execmodel.formats.html_report import (
    FailureRows,
    Night,
    json_for_script,
    page_html,
    results_page,
)
from execmodel.formats.nightly_report import nightly_markdown
from execmodel.formats.outputs import write_rows
from inprocess import run

SAMPLE = Path(__file__).resolve().parent.parent / "sample_logs"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None,
    reason="Chromium is not installed here (apt-get install chromium; .ci/run installs it)",
)
IMG = "<img src=x onerror=alert(1)>"
BASE = "https://logs.example/night/"
SCRIPT = "</script><script>document.title='injected'</script>"


#: What the page's first script records on <html> when a script fails or logs an error.
ERRORS = re.compile(r'<html[^>]*data-errors="[^"]*"')


def chromium(page: Path, *args: str) -> subprocess.CompletedProcess:
    """Chromium headless on a local page, every connection sent to a closed port."""
    return subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--disable-gpu",
            "--no-sandbox",
            "--proxy-server=127.0.0.1:9",
            "--no-first-run",
            *args,
            page.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def rendered(page: Path) -> str:
    """The DOM after the page's scripts ran."""
    done = chromium(page, "--dump-dom")
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.fixture(scope="module")
def night(tmp_path_factory) -> tuple[Path, dict]:
    """``run`` on a small simulated night: its folder and its --json summary."""
    work = tmp_path_factory.mktemp("night")
    made = run(work, "simulate", "-o", "grasps.parquet", "--episodes", "24", "--seed", "5")
    assert made.returncode == 0, made.stderr
    args = ["grasps.parquet", "--preconditions", str(SAMPLE / "paper_preconditions.toml")]
    done = run(work, "run", *args, "-o", "night", "--foxglove-base", BASE, "--json", "-q")
    assert done.returncode == 0, done.stderr
    return work / "night", json.loads(done.stdout)


@pytest.fixture(scope="module")
def opened(night, tmp_path_factory) -> tuple[str, Path]:
    """The night's page opened once in Chromium: the DOM after its scripts ran, and a
    screenshot (one start of the browser for both, a second a start)."""
    shot = tmp_path_factory.mktemp("chromium") / "page.png"
    done = chromium(
        night[0] / "report.html", "--dump-dom", f"--screenshot={shot}", "--window-size=900,1400"
    )
    assert done.returncode == 0 and shot.exists(), done.stderr[-2000:]
    return done.stdout, shot


@needs_chromium
def test_the_page_runs_without_errors_and_counts_what_run_counts(night, opened) -> None:
    summary = night[1]
    dom = opened[0]
    assert 'data-ready="1"' in dom  # the table's script ran to its end
    assert not ERRORS.search(dom), ERRORS.findall(dom)
    counts = dict(re.findall(r'<tr data-cause="(\w+)">.*?<td class="count">(\d+)</td>', dom))
    assert {c: int(n) for c, n in counts.items()} == summary["causes"]
    rows = re.findall(r"<tbody><tr>|</td></tr><tr>", dom.split('id="failure-table"')[1])
    assert len(rows) == min(summary["failures"], 100)  # the first page of the table
    assert f"{summary['experiences']} attempts" in dom


@needs_chromium
def test_a_screenshot_of_the_page_is_not_blank(opened) -> None:
    from matplotlib.image import imread

    pixels = np.round(imread(opened[1])[..., :3].reshape(-1, 3) * 255).astype(np.int64)
    colours = np.unique(pixels @ np.array([1 << 16, 1 << 8, 1]))  # one integer per RGB colour
    assert len(colours) > 50  # text, bars and figures, not one colour


def test_the_page_fetches_nothing(night) -> None:
    html = (night[0] / "report.html").read_text()
    assert "default-src 'none'" in html
    # No resource from elsewhere: no src, stylesheet or CSS url that leaves the file; the only
    # web addresses are the links to Foxglove (followed by a click, never loaded).
    assert not re.search(r"""\ssrc=["']?(?!data:)""", html)
    assert "<link" not in html and "@import" not in html
    assert not re.search(r"url\((?!#)", html)
    for address in re.findall(r"https?://[^\s\"'<>)]+", html):
        assert address.startswith(("https://app.foxglove.dev/view", "http://www.w3.org/")), address


def test_every_row_links_its_recording_at_its_time(night) -> None:
    for name in ("diagnoses", "corrections"):
        table = pq.read_table(night[0] / f"{name}.parquet").to_pydict()
        for link, stamp in zip(table["foxglove_url"], table["stamp"], strict=True):
            query = parse_qs(urlsplit(link).query)
            assert query["ds.url"] == [BASE + "grasps.parquet"]
            assert query["time"][0].startswith(stamp.strftime("%Y-%m-%dT%H:%M:%S."))
    assert "https://app.foxglove.dev/view?ds=remote-file" in (night[0] / "report.html").read_text()
    stamps = np.array([1_767_603_600_123_456_789], dtype=np.int64)
    (url,) = foxglove_urls("https://logs.example/night", [f"/data/{IMG}.mcap"], stamps)
    query = parse_qs(urlsplit(url).query)
    assert urlsplit(url).netloc == "app.foxglove.dev" and query["ds"] == ["remote-file"]
    assert query["ds.url"] == [
        "https://logs.example/night/%3Cimg%20src%3Dx%20onerror%3Dalert%281%29%3E.mcap"
    ]
    assert query["time"] == ["2026-01-05T09:00:00.123456789Z"]
    assert recording_of_link(url) == f"{IMG}.mcap"


@needs_chromium
def test_log_strings_render_as_text(night, tmp_path) -> None:
    folder = night[0]
    table = pq.read_table(folder / "diagnoses.parquet")
    ids = table.column("episode_id").to_pylist()
    words = table.column("explanation").to_pylist()
    ids[0], words[0] = f"{IMG}-00000", f"{SCRIPT} & more"
    for name, values in (("episode_id", ids), ("explanation", words)):
        table = table.set_column(table.column_names.index(name), name, pa.array(values))
    links = pa.array(
        foxglove_urls("https://x.example/", [f"{IMG}.mcap"] * len(ids), np.zeros(len(ids)))
    )
    table = table.set_column(table.column_names.index("foxglove_url"), "foxglove_url", links)
    pq.write_table(table, tmp_path / "d.parquet")
    made = run(tmp_path, "report", "d.parquet", str(folder / "corrections.parquet"), "-o", "r.html")
    assert made.returncode == 0, made.stderr
    html = (tmp_path / "r.html").read_text()
    assert SCRIPT not in html and IMG not in html  # neither in the markup nor in the JSON
    dom = rendered(tmp_path / "r.html")
    assert "<title>execmodel report</title>" in dom  # the injected script did not run
    assert "<img" not in dom and not ERRORS.search(dom)
    assert "&lt;img src=x onerror=alert(1)&gt;-00000" in dom  # shown, as text
    assert "&lt;/script&gt;&lt;script&gt;document.title" in dom


def test_json_in_a_script_cannot_close_it() -> None:
    text = json_for_script({"a": "</script><!-- & >"})
    assert "<" not in text and ">" not in text and "&" not in text
    assert json.loads(text) == {"a": "</script><!-- & >"}


def _empty_rows(parameters: int) -> FailureRows:
    nothing = np.zeros((0, parameters))
    return FailureRows(
        np.zeros(0, np.int64), [], [], [], [], nothing, nothing, nothing, [], np.zeros(0), []
    )


@pytest.mark.parametrize(
    ("attempts", "skipped", "words"),
    [
        (12, {}, "No failures in these results"),
        (
            0,
            {"without_outcome": 7},
            "every attempt was skipped (7 attempts (7 without an outcome))",
        ),
    ],
)
def test_a_night_without_failures_says_so(attempts, skipped, words) -> None:
    library = action_library("grasp_handle")
    night = Night(("a.mcap",), attempts, 0, 0, 0, skipped, None, None)
    html = page_html(night, _empty_rows(library.n_parameters), library)
    assert words in html


def test_every_results_format_gives_the_same_page(night, tmp_path) -> None:
    folder = night[0]
    pages = []
    for ending in ("parquet", "jsonl", "csv"):
        for name in ("diagnoses", "corrections"):
            write_rows(tmp_path / f"{name}.{ending}", pq.read_table(folder / f"{name}.parquet"))
        pages.append(
            results_page(tmp_path / f"diagnoses.{ending}", tmp_path / f"corrections.{ending}")
        )
    counts = [re.findall(r'data-cause="(\w+)">.*?class="count">(\d+)<', p) for p in pages]
    assert counts[0] == counts[1] == counts[2]
    assert {c: int(n) for c, n in counts[0]} == night[1]["causes"]
    for page in pages:  # the corrections matched to their failures, in every format
        assert f"{night[1]['corrected']} corrected" in page


def test_report_md_stays_small_at_fifty_thousand_failures() -> None:
    n = 50_000
    generator = np.random.default_rng(3)
    explanations = [
        f"The gripper was too high ({d:.1f} mm from the handle's top edge)."
        for d in generator.uniform(0, 9, n)
    ]
    columns = SimpleNamespace(
        episode_id=[f"grasps-{i:05d}" for i in range(n)], explanation=explanations
    )
    summary = {
        "experiences": 60_000,
        "skipped": {"without_outcome": 0},
        "failures": n,
        "diagnosed": n,
        "corrected": n,
        "corrected_from_violation": 0,
        "training_experiences": 110_000,
        "causes": {"too_high": n},
    }
    text = nightly_markdown(summary, columns, [Path("a.mcap")], figure="night.png")
    assert len(text.encode()) < 200_000
    assert f"| {n} | The gripper was too high (… mm from the handle's top edge). |" in text
    assert "[![the failures by cause](night.png)](night.png)" in text
