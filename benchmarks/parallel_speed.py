"""`--jobs N` and `--scheduler` against one process, through the CLI, and the bytes compared.

    python benchmarks/parallel_speed.py [--failures 4000] [--jobs 2] [--repeat 2]

Simulates a session with about --failures failures and a folder of robot recordings (MCAP, as
the robot writes them), learns a model, then times `diagnose`, `correct` and `extract` with
`--jobs 1`, `--jobs N` and `--scheduler` on a Dask LocalCluster of N single-threaded worker
processes on loopback (started here; its start-up is not timed). Prints the best wall time of
each, the speed-up over one process, and whether the outputs are byte-identical.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _cli import PAPER_PRECONDITIONS, execmodel  # noqa: E402


def best_of(repeat: int, *args: str) -> float:
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        execmodel(*args)
        times.append(time.perf_counter() - started)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--failures", type=int, default=4000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--recordings", type=int, default=8)
    args = parser.parse_args()
    from distributed import LocalCluster

    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        log = str(work / "session.parquet")
        execmodel("simulate", "-o", log, "--episodes", str(int(args.failures / 0.8)), "--seed", "1")
        model = str(work / "model.json")
        execmodel("learn", log, "-o", model, "--preconditions", PAPER_PRECONDITIONS)
        bags = work / "bags"
        bags.mkdir()
        for day in range(args.recordings):
            execmodel("simulate", "-o", str(bags / f"robot-{day}.mcap"), "--episodes", "400",
                      "--seed", str(day + 10))  # fmt: skip
        commands = {
            "diagnose": ("diagnose", log, "-m", model),
            "correct": ("correct", log, "-m", model, "--method", "paper"),
            "extract": ("extract", str(bags)),
        }
        with LocalCluster(
            n_workers=args.jobs, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster:
            address = cluster.scheduler_address
            for name, command in commands.items():
                outputs, times = [], []
                for label, extra in (
                    ("--jobs 1", ("--jobs", "1")),
                    (f"--jobs {args.jobs}", ("--jobs", str(args.jobs))),
                    ("--scheduler", ("--scheduler", address)),
                ):
                    out = work / f"{name}-{len(outputs)}.parquet"
                    times.append(best_of(args.repeat, *command, *extra, "-o", str(out)))
                    outputs.append(out.read_bytes())
                    print(f"{name:8s} {label:12s} {times[-1]:6.2f} s  ×{times[0] / times[-1]:.2f}")
                same = all(o == outputs[0] for o in outputs)
                print(f"{name:8s} byte-identical outputs: {same}")


if __name__ == "__main__":
    main()
