"""How many failures `execmodel correct` corrects, and how many corrected grasps then succeed.

    python benchmarks/corrections.py [--episodes 100] [--seeds 1 2 3] [--executions 10]

For each seed: `execmodel simulate` a random-policy session (the paper's experiment 1), learn a
model with the paper's preconditions, and `execmodel correct` its failures with the default
method (moved parameters to the middle of the region where the preconditions hold) and with
`--method paper` (Algorithm 2, κ = 2, s_max = 10). The simulator's true handles of the session
are re-created from the same seed (`core.world.simulate_session`, the function `simulate`
runs), and every corrected grasp is executed on its true handle --executions times with fresh
arm noise: the printed success is the mean. Targets: at least 90% of the failures corrected,
at least 80% of the corrected grasps succeed.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).parent))
from _cli import KERNEL, PAPER_PRECONDITIONS, execmodel  # noqa: E402
from execmodel.core import world  # noqa: E402

METHODS = {"centre": (), "paper": ("--method", "paper")}


def corrected_success(
    corrections: Path, episodes: int, seed: int, executions: int
) -> tuple[int, float]:
    """(corrections, mean success of the corrected grasps on their true handles)."""
    table = pq.read_table(corrections).to_pydict()
    session = world.simulate_session(episodes, seed)
    index = [int(e.rsplit("-", 1)[1]) for e in table["source_episode_id"]]
    if not index:
        return 0, float("nan")
    grasps = np.column_stack([table["gripper_x"], table["gripper_y"], table["gripper_z"]])
    true = session.handles.true_boxes[index]
    rates = [
        world.execute_grasps(true, grasps, np.random.default_rng([seed, 7, k])).success.mean()
        for k in range(executions)
    ]
    return len(index), float(np.mean(rates))


def run(episodes: int, seeds: list[int], executions: int, work: Path) -> list[dict]:
    rows = []
    for seed in seeds:
        log, model = work / f"session{seed}.parquet", work / f"model{seed}.json"
        session = execmodel(
            "simulate", "-o", str(log), "--episodes", str(episodes), "--seed", str(seed)
        )
        execmodel(
            "learn", str(log), "--preconditions", PAPER_PRECONDITIONS, "-o", str(model), *KERNEL
        )
        for method, options in METHODS.items():
            out = work / f"corrections{seed}_{method}.parquet"
            summary = execmodel("correct", str(log), "-m", str(model), "-o", str(out), *options)
            n, success = corrected_success(out, episodes, seed, executions)
            rows.append(
                {
                    "seed": seed,
                    "method": method,
                    "failures": session["failures"],
                    "corrected": summary["corrected"],
                    "from_violation": summary["corrected_from_violation"],
                    "success": success,
                }
            )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--executions", type=int, default=10)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        rows = run(args.episodes, args.seeds, args.executions, Path(folder))
    print("seed  method  failures  corrected  (from violation)  corrected grasps succeed")
    for r in rows:
        print(
            f"{r['seed']:4d}  {r['method']:6s}  {r['failures']:8d}  {r['corrected']:9d}  "
            f"{r['from_violation']:16d}  {r['success']:24.3f}"
        )
    for method in METHODS:
        mine = [r for r in rows if r["method"] == method]
        share = sum(r["corrected"] for r in mine) / sum(r["failures"] for r in mine)
        success = np.mean([r["success"] for r in mine])
        print(f"{method}: {share:.1%} of failures corrected, {success:.1%} of them succeed")


if __name__ == "__main__":
    main()
