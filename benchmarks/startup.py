"""Start-up time of the command line against the cost of importing typer and numpy.

    python benchmarks/startup.py [--repeats 10]

Prints the best wall time of `python -c "import typer, numpy"`, `execmodel --help`, an
argument error (`execmodel diagnose --runs abc ...`) and an input error (`execmodel learn` of a
missing file), each over --repeats runs, and the ratio to the import baseline (target: at most
1.3 for the first two). Heavy libraries (scipy, scikit-learn, pyarrow,
mcap, rosbags, matplotlib) are imported where a command uses them, so a cron job that calls the
tool per file does not pay for all of them on every call.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time


def best(command: list[str], repeats: int, cwd: str | None = None) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run(command, capture_output=True, check=False, cwd=cwd)
        times.append(time.perf_counter() - started)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    cli = [sys.executable, "-m", "execmodel.cli.app"]
    baseline = best([sys.executable, "-c", "import typer, numpy"], args.repeats)
    print(f"python -c 'import typer, numpy': {baseline * 1000:.0f} ms")
    with tempfile.TemporaryDirectory() as empty:  # no x.parquet, no missing.parquet there
        for label, command in (
            ("execmodel --help", [*cli, "--help"]),
            (
                "argument error",
                [*cli, "diagnose", "x.parquet", "-m", "m.json", "-o", "d.parquet", "--runs", "abc"],
            ),
            ("input error", [*cli, "learn", "missing.parquet", "-o", "m.json"]),
        ):
            elapsed = best(command, args.repeats, cwd=empty)
            print(f"{label}: {elapsed * 1000:.0f} ms ({elapsed / baseline:.2f}× the baseline)")


if __name__ == "__main__":
    main()
