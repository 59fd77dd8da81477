"""Time `execmodel diagnose` on 2,000 simulated failures at the paper's settings, through the CLI,
against the plain per-sample Algorithm 1 of tests/test_diagnosis_oracle.py.

    python benchmarks/diagnose_speed.py [--failures 2000] [--repeat 3] [--plain-failures 50]
        [--action grasp_handle|grasp_object|pull]

Prints the wall time of the whole command (process start, reading, diagnosis, writing), the best
of --repeat runs, and the time per failure; then the time per failure of the plain
implementation (the test's oracle: one sample after the other, n runs and the α vote per
failure) on the first --plain-failures of the same failures, with the same model, R_q, Σ and
settings, and the ratio of the two per-failure times. The paper's implementation needs about
0.9 s per failure on this project's machines; the target is at most 0.95 ms per failure
(1,000 times faster). With --action grasp_object or pull, the session is of that action's
simulated world, learned with its library's hand-set preconditions; the plain implementation
is the handle grasp's alone, so it is not timed then.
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
    args = parser.parse_args()
    from execmodel.core.actions import action_library

    preconditions = ",".join(
        f"{n}={int(v)}" for n, v in action_library(args.action).paper_preconditions
    )
    if args.action == "grasp_handle":
        preconditions = PAPER_PRECONDITIONS
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        log = work / "session.parquet"
        # Simulate enough random-policy attempts for the requested failures.
        episodes = int(args.failures / FAILING[args.action])
        sim = execmodel(
            "simulate",
            "--action",
            args.action,
            "-o",
            str(log),
            "--episodes",
            str(episodes),
            "--seed",
            "1",
        )
        model = str(work / "model.json")
        execmodel("learn", str(log), "-o", model, "--preconditions", preconditions)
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
        plain = None
        if args.action == "grasp_handle" and args.plain_failures > 0:
            plain = plain_ms_per_failure(log, work / "model.json", args.plain_failures, 0)
    best = min(times)
    ours_ms = 1000 * best / result["failures"]
    print(f"attempts simulated:     {sim['episodes']} ({args.action})")
    print(f"failures diagnosed:     {result['failures']} ({result['diagnosed']} with a diagnosis)")
    print("settings:               n=50, alpha=0.8, k_max=200, Σ=anchor, r=0.05")
    print(f"CLI wall time (best):   {best:.2f} s   (all: {', '.join(f'{t:.2f}' for t in times)})")
    print(f"per failure:            {ours_ms:.2f} ms")
    if plain is None:
        return
    plain_ms, plain_n = plain
    print(f"plain Algorithm 1:      {plain_ms:.0f} ms per failure ({plain_n} failures, in process)")
    print(f"ratio plain / ours:     {plain_ms / ours_ms:.0f}×")


if __name__ == "__main__":
    main()
