"""The HTML and Markdown reports at fleet scale: ``execmodel simulate --episodes N`` makes a
night, ``execmodel run`` learns, diagnoses, corrects and writes both reports; printed are the
sizes of report.html and report.md and the CPU time of writing the page from the results
(``execmodel report``), measured in this process.

    python benchmarks/report_size.py --episodes 50000
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=50_000)
    parser.add_argument("--seed", type=int, default=1)
    options = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        night = work / "night"
        execmodel = [sys.executable, "-m", "execmodel.cli.app"]
        subprocess.run(
            [*execmodel, "simulate", "-o", work / "night.parquet", "--episodes",
             str(options.episodes), "--seed", str(options.seed), "-q"],
            check=True,
        )  # fmt: skip
        subprocess.run(
            [*execmodel, "run", work / "night.parquet", "--preconditions",
             ROOT / "sample_logs" / "paper_preconditions.toml", "-o", night, "-q"],
            check=True,
        )  # fmt: skip
        from execmodel.formats.html_report import results_page, write_page

        started, wall = time.process_time(), time.perf_counter()
        page = results_page(night / "diagnoses.parquet", night / "corrections.parquet")
        write_page(work / "again.html", page)
        cpu, elapsed = time.process_time() - started, time.perf_counter() - wall
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        import pyarrow.parquet as pq

        failures = pq.read_metadata(night / "diagnoses.parquet").num_rows
        html = (night / "report.html").stat().st_size
        markdown = (night / "report.md").stat().st_size
        print(f"{options.episodes} attempts, {failures} failures")
        print(f"report.html: {html / 1e6:.2f} MB (limit 10 MB)")
        print(f"report.md:   {markdown / 1e3:.1f} KB (limit 200 KB)")
        print(f"execmodel report: {cpu:.1f} s CPU ({elapsed:.1f} s wall), peak RSS {peak:.0f} MiB")


if __name__ == "__main__":
    main()
