"""Peak memory of `execmodel diagnose` against --max-expansions and --runs.

    python benchmarks/diagnosis_memory.py [--failures 3200]

Simulates about --failures failures, learns a model, and runs `diagnose` as a process with
(runs, max expansions) = (50, 200) (the paper's), (1, 1000), (1, 5000) and (10, 2000), printing
each run's peak resident memory (its own, from getrusage) and wall time. Chunks hold at most
core.diagnosis.CHUNK_CELLS failures × runs × rounds, so the peak should not grow with the
number of rounds.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _cli import PAPER_PRECONDITIONS, execmodel, measured  # noqa: E402

SETTINGS = ((50, 200), (1, 1000), (1, 5000), (10, 2000))


def peak_of(command: list[str]) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MB) of one command run as a process of its own."""
    code, wall, peak = measured(*command)
    if code != 0:
        raise SystemExit(f"failed: {command}")
    return wall, peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--failures", type=int, default=3200)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        log = str(work / "session.parquet")
        sim = execmodel("simulate", "-o", log, "--episodes", str(int(args.failures / 0.8)))
        model = str(work / "model.json")
        execmodel("learn", log, "-o", model, "--preconditions", PAPER_PRECONDITIONS)
        print(f"attempts: {sim['episodes']}")
        for runs, rounds in SETTINGS:
            command = ["diagnose", log, "-m", model, "-o", str(work / "d.parquet"), "--force",
                       "--quiet", "--runs", str(runs), "--max-expansions", str(rounds)]  # fmt: skip
            wall, peak = peak_of(command)
            print(f"--runs {runs:3d} --max-expansions {rounds:5d}: {peak:6.0f} MB, {wall:6.1f} s")
        baseline = ["info", model]
        print(f"baseline (info on the model): {peak_of(baseline)[1]:.0f} MB")


if __name__ == "__main__":
    main()
