"""Experiment 2 of the paper (Table II) in the simulator: models learned from corrections.

    python benchmarks/closed_loop.py [--episodes 100] [--grasps 60] [--seeds 1 2 3]

For each seed: a random-policy session of --episodes attempts (`execmodel simulate`), a model
with the paper's preconditions (`learn`); its failures corrected (`correct`) by Algorithm 2 as
published (`--method paper`) with κ = 2 and κ = 4, and by the default method; for each, F
learned from the failed and corrected experiences only (`retrain --only-corrections`), then
--grasps fresh simulated handles grasped with that model (`simulate --policy MODEL`, the same
handles for every model); and the model learned from all the real experiences on the same
handles. Prints the table beside the paper's (28 corrected -> 37/60 with κ = 2, 27 -> 22/60
with κ = 4). Target: the default-method model succeeds in at least 80% of the grasps and at
least as often as the model learned from the real experiences.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _cli import KERNEL, PAPER_PRECONDITIONS, execmodel  # noqa: E402

#: Rows of Table II: name -> options of `correct` (None: the model of all real experiences).
ROWS = {
    "Algorithm 2, κ = 2": ("--method", "paper", "--kappa", "2"),
    "Algorithm 2, κ = 4": ("--method", "paper", "--kappa", "4"),
    "execmodel correct (middle of R)": (),
    "all real experiences": None,
}
PAPER = {"Algorithm 2, κ = 2": (28, 37), "Algorithm 2, κ = 4": (27, 22)}


def run(episodes: int, grasps: int, seeds: list[int], work: Path) -> dict[str, list]:
    results: dict[str, list] = {name: [] for name in ROWS}
    for seed in seeds:
        log, model = work / f"session{seed}.parquet", work / f"model{seed}.json"
        execmodel("simulate", "-o", str(log), "--episodes", str(episodes), "--seed", str(seed))
        execmodel(
            "learn", str(log), "--preconditions", PAPER_PRECONDITIONS, "-o", str(model), *KERNEL
        )
        fresh = ("--episodes", str(grasps), "--seed", str(seed), "--handles-seed", str(1000 + seed))
        for name, options in ROWS.items():
            corrected, policy = None, model
            if options is not None:
                out, policy = work / f"c{seed}.parquet", work / f"m{seed}.json"
                corrected = execmodel(
                    "correct", str(log), "-m", str(model), "-o", str(out), *options
                )["corrected"]
                execmodel(
                    "retrain",
                    str(log),
                    str(out),
                    "-m",
                    str(model),
                    "-o",
                    str(policy),
                    "--only-corrections",
                )
            grasped = execmodel(
                "simulate", "-o", str(work / "g.parquet"), *fresh, "--policy", str(policy)
            )
            results[name].append((corrected, grasped["successes"], grasped["no_proposal"]))
    return results


def table(results: dict[str, list], grasps: int) -> list[str]:
    lines = [
        "| model | corrected (mean) | successful grasps (mean of seeds) | per seed | paper |",
        "|---|---|---|---|---|",
    ]
    for name, runs in results.items():
        corrected = [c for c, _, _ in runs if c is not None]
        successes = [s for _, s, _ in runs]
        paper = PAPER.get(name)
        lines.append(f"| {name} | {np.mean(corrected):.1f} | " if corrected else f"| {name} | – | ")
        lines[-1] += (
            f"{np.mean(successes):.1f}/{grasps} ({np.mean(successes) / grasps:.0%}) | "
            f"{', '.join(str(s) for s in successes)} | "
            + (f"{paper[0]} → {paper[1]}/60 ({paper[1] / 60:.0%})" if paper else "–")
            + " |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--grasps", type=int, default=60)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        results = run(args.episodes, args.grasps, args.seeds, Path(folder))
    print("\n".join(table(results, args.grasps)))


if __name__ == "__main__":
    main()
