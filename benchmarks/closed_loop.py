"""Experiment 2 in the simulator: grasp success of the random policy vs a learned model's policy.

    python benchmarks/closed_loop.py [--train 500] [--episodes 500] [--seeds 0 1 2]

For each seed: learn a model from a random-policy session of --train attempts, then run
--episodes attempts on the same handles (--handles-seed) with the random policy and with
--policy MODEL, and print both success rates and their ratio.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _cli import execmodel  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--train", type=int, default=500)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    print("seed  random_success  model_success  ratio")
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        for seed in args.seeds:
            train, model = work / "train.parquet", work / "model.json"
            execmodel("simulate", "-o", str(train), "--episodes", str(args.train),
                      "--seed", str(100 + seed))  # fmt: skip
            execmodel("learn", str(train), "-o", str(model))
            common = ["--episodes", str(args.episodes), "--seed", str(seed),
                      "--handles-seed", str(200 + seed)]  # fmt: skip
            rnd = execmodel("simulate", "-o", str(work / "r.parquet"), *common)
            pol = execmodel("simulate", "-o", str(work / "p.parquet"), *common,
                            "--policy", str(model))  # fmt: skip
            r = rnd["successes"] / rnd["episodes"]
            p = pol["successes"] / pol["episodes"]
            print(f"{seed:4d}  {r:14.3f}  {p:13.3f}  {p / r:5.2f}")


if __name__ == "__main__":
    main()
