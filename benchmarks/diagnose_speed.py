"""Time `execmodel diagnose` on 1,000 simulated failures at the paper's settings, through the CLI.

    python benchmarks/diagnose_speed.py [--failures 1000] [--repeat 3]

Prints the wall time of the whole command (process start, reading, diagnosis, writing), the best
of --repeat runs, and the time per failure. The paper's implementation needs about 0.9 s per
failure on this project's machines.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _cli import PAPER_PRECONDITIONS, execmodel  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--failures", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        log = work / "session.parquet"
        # About 86% of random-policy attempts fail; simulate enough for the requested failures.
        episodes = int(args.failures / 0.8)
        sim = execmodel("simulate", "-o", str(log), "--episodes", str(episodes), "--seed", "1")
        model = str(work / "model.json")
        execmodel("learn", str(log), "-o", model, "--preconditions", PAPER_PRECONDITIONS)
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            result = execmodel(
                "diagnose",
                str(log),
                "-m",
                str(work / "model.json"),
                "-o",
                str(work / "diagnoses.parquet"),
            )
            times.append(time.perf_counter() - start)
    best = min(times)
    print(f"attempts simulated:     {sim['episodes']}")
    print(f"failures diagnosed:     {result['failures']} ({result['diagnosed']} with a diagnosis)")
    print("settings:               n=50, alpha=0.8, k_max=200, Σ=anchor, r=0.05")
    print(f"CLI wall time (best):   {best:.2f} s   (all: {', '.join(f'{t:.2f}' for t in times)})")
    print(f"per failure:            {1000 * best / result['failures']:.2f} ms")


if __name__ == "__main__":
    main()
