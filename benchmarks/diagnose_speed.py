"""Time `execmodel diagnose` on 2,000 simulated failures at the paper's settings, through the CLI,
against the plain per-sample Algorithm 1 of tests/test_diagnosis_oracle.py.

    python benchmarks/diagnose_speed.py [--failures 2000] [--repeat 3] [--plain-failures 50]
        [--action grasp_handle|grasp_object|pull] [--against grasp_handle|grasp_object|pull]

Prints the wall time of the whole command (process start, reading, diagnosis, writing), the best
of --repeat runs, its CPU time (user + system, which other processes on a shared machine disturb
far less) and the times per failure; then the time per failure of the plain
implementation (the test's oracle: one sample after the other, n runs and the α vote per
failure) on the first --plain-failures of the same failures, with the same model, R_q, Σ and
settings, and the ratio of the two per-failure times. The paper's implementation needs about
0.9 s per failure on this project's machines; the target is at most 0.95 ms per failure
(1,000 times faster). With --action grasp_object or pull, the session is of that action's
simulated world, learned with its library's hand-set preconditions; the plain implementation
is the handle grasp's alone, so it is not timed then. With --against ACTION, a session of that
action's world with about as many failures is timed in the same run, and the ratios of the times
per failure printed (``--action grasp_object --against grasp_handle``: the object grasp's
target is at most 1.5×).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(ROOT / "tests"))  # the plain Algorithm 1: tests/test_diagnosis_oracle.py
from _cli import PAPER_PRECONDITIONS, execmodel  # noqa: E402

#: About this share of random-policy attempts fail in each simulated world.
FAILING = {"grasp_handle": 0.8, "grasp_object": 0.55, "pull": 0.6}


def plain_ms_per_failure(log: Path, model_path: Path, failures: int, seed: int) -> tuple:
    """``(ms per failure, failures timed)`` of the oracle's Algorithm 1 on the log's first
    ``failures`` failures, with the model's library, thresholds, R_q and Σ (the anchor) and
    the paper's search settings, as ``execmodel diagnose`` runs them by default."""
    import numpy as np
    import test_diagnosis_oracle as oracle
    from execmodel.core.settings import SearchParams
    from execmodel.core.workflows import logged_failures, of_action
    from execmodel.formats.experiences import read_parquet_experiences
    from execmodel.formats.model_file import read_model

    model = read_model(model_path).model
    rows = of_action(read_parquet_experiences(log), model.action).rows
    batch = logged_failures(rows, model).batch
    # The oracle reads its library and thresholds from module globals: the model's.
    oracle.LIBRARY, oracle.THRESHOLDS = model.library, dict(model.thresholds)
    search = SearchParams(sigma=tuple(model.sigma_anchor))
    n = min(failures, len(batch.params))
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    for i in range(n):
        x, half = batch.params[i], batch.half_sizes[i]
        runs = [
            oracle.oracle_run(x, half, batch.required[i], batch.expected[i], search, rng)
            for _ in range(search.runs)
        ]
        found = oracle.RunResults(
            found=np.stack([r[0] for r in runs]),
            updates=np.stack([r[1] for r in runs]),
            expansions=np.array([r[2] for r in runs], dtype=np.int64),
            exhausted=np.array([r[3] for r in runs], dtype=bool),
        )
        oracle.oracle_aggregate(found, x, search.runs, search.alpha)
    return 1000 * (time.perf_counter() - start) / n, n


def timed_session(action: str, failures: int, repeat: int, work: Path) -> dict:
    """Simulate about ``failures`` failures of ``action``'s world (seed 1), learn with its
    library's hand-set preconditions and time ``diagnose`` ``repeat`` times: the wall and CPU
    seconds (user + system of the command's process) of each run, and the summaries."""
    import resource

    from execmodel.core.actions import action_library

    preconditions = ",".join(f"{n}={int(v)}" for n, v in action_library(action).paper_preconditions)
    if action == "grasp_handle":
        preconditions = PAPER_PRECONDITIONS
    work.mkdir()
    log = work / "session.parquet"
    # Simulate enough random-policy attempts for the requested failures.
    episodes = int(failures / FAILING[action])
    sim = execmodel(
        "simulate", "--action", action, "-o", str(log), "--episodes", str(episodes), "--seed", "1"
    )
    model = work / "model.json"
    execmodel("learn", str(log), "-o", str(model), "--preconditions", preconditions)
    walls, cpus = [], []
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        result = execmodel(
            "diagnose", str(log), "-m", str(model), "-o", str(work / "diagnoses.parquet")
        )
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return {"sim": sim, "result": result, "walls": walls, "cpus": cpus, "log": log, "model": model}


def report(action: str, timed: dict) -> tuple[float, float]:
    """Print one action's figures; ``(wall ms, CPU ms)`` per failure, the best runs."""
    result, walls, cpus = timed["result"], timed["walls"], timed["cpus"]
    wall_ms = 1000 * min(walls) / result["failures"]
    cpu_ms = 1000 * min(cpus) / result["failures"]
    print(f"attempts simulated:     {timed['sim']['episodes']} ({action})")
    print(f"failures diagnosed:     {result['failures']} ({result['diagnosed']} with a diagnosis)")
    print("settings:               n=50, alpha=0.8, k_max=200, Σ=anchor, r=0.05")
    for label, times in (("wall", walls), ("CPU", cpus)):
        every = ", ".join(f"{t:.2f}" for t in times)
        print(f"CLI {label + ' time (best):':20s}{min(times):.2f} s   (all: {every})")
    print(f"per failure:            {wall_ms:.2f} ms wall, {cpu_ms:.2f} ms CPU")
    return wall_ms, cpu_ms


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--failures", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument(
        "--plain-failures", type=int, default=50, help="failures for the plain implementation"
    )
    parser.add_argument(
        "--action", choices=sorted(FAILING), default="grasp_handle", help="the simulated world"
    )
    parser.add_argument(
        "--against",
        choices=sorted(FAILING),
        default=None,
        help="also time this action's world in the same run, and print the ratios",
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        timed = timed_session(args.action, args.failures, args.repeat, work / "main")
        other = None
        if args.against is not None:
            other = timed_session(args.against, args.failures, args.repeat, work / "against")
        plain = None
        if args.action == "grasp_handle" and args.plain_failures > 0:
            plain = plain_ms_per_failure(timed["log"], timed["model"], args.plain_failures, 0)
    ours_ms, ours_cpu = report(args.action, timed)
    if other is not None:
        print()
        theirs_ms, theirs_cpu = report(args.against, other)
        print(
            f"\n{args.action} / {args.against} per failure: {ours_ms / theirs_ms:.2f}× wall, "
            f"{ours_cpu / theirs_cpu:.2f}× CPU"
        )
    if plain is None:
        return
    plain_ms, plain_n = plain
    print(f"plain Algorithm 1:      {plain_ms:.0f} ms per failure ({plain_n} failures, in process)")
    print(f"ratio plain / ours:     {plain_ms / ours_ms:.0f}×")


if __name__ == "__main__":
    main()
