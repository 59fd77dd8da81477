"""Diagnosis accuracy on simulated failures with known causes, the paper's hand-set preconditions.

    python benchmarks/diagnosis_recall.py [--episodes 1000] [--seeds 0 1 2]

For each seed: simulate a random-policy session, learn a model with the paper's preconditions,
diagnose every failure at the default settings (n=50, α=0.8, k_max=200, Σ=anchor, r=0.05), and
compare with the ground-truth relations: recall = correct / ground truth, and false positives.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).parent))
from _cli import PAPER_PRECONDITIONS, execmodel  # noqa: E402


def score(log: Path, diagnoses: Path) -> tuple[int, int, int, int]:
    truth = pq.read_table(log).to_pydict()
    found = pq.read_table(diagnoses).to_pydict()
    relations_of = dict(zip(found["episode_id"], found["relations"], strict=True))
    ground = correct = false_positive = failures = 0
    for eid, ok, rels in zip(
        truth["episode_id"], truth["success"], truth["failure_relations"], strict=True
    ):
        if ok:
            continue
        failures += 1
        expected = set(rels or ())
        got = set(relations_of[eid])
        ground += len(expected)
        correct += len(expected & got)
        false_positive += len(got - expected)
    return failures, ground, correct, false_positive


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    print("seed  failures  ground_truth  correct  recall  false_positives")
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        for seed in args.seeds:
            log, model, out = work / "s.parquet", work / "m.json", work / "d.parquet"
            execmodel(
                "simulate", "-o", str(log), "--episodes", str(args.episodes), "--seed", str(seed)
            )
            execmodel("learn", str(log), "-o", str(model), "--preconditions", PAPER_PRECONDITIONS)
            execmodel("diagnose", str(log), "-m", str(model), "-o", str(out))
            failures, ground, correct, fp = score(log, out)
            print(
                f"{seed:4d}  {failures:8d}  {ground:12d}  {correct:7d}  "
                f"{correct / ground:6.3f}  {fp:15d}"
            )


if __name__ == "__main__":
    main()
