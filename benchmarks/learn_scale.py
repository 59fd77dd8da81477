"""`execmodel learn` at scale: time, peak memory, model file size and held-out ranking.

    python benchmarks/learn_scale.py [--sizes 10000 100000 1000000] [--test-episodes 20000]

For each size N: simulate a session of N random-policy attempts (seed 1), run `execmodel learn`
on it as a process, and print its wall time, its peak resident memory (the process's own
rusage), the model file's size, and the ROC AUC on a held-out session (seed 99, the same world)
of the learned F against that of an exact GP fitted on a 2,000-row subsample of the same
experiences. Targets: 100,000 experiences in under 60 s and 2 GB, 1,000,000 in under 10 minutes
and 4 GB; a model file under 20 MB; AUC no worse than the subsample's exact GP.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from execmodel.core.relations import centres_of
from execmodel.core.success_model import SuccessModel, fit_success_model, to_inputs
from execmodel.formats.logs import read_logs
from execmodel.formats.model_file import read_model
from sklearn.metrics import roc_auc_score

sys.path.insert(0, str(Path(__file__).parent))
from _cli import measured  # noqa: E402

SUBSAMPLE = 2000


def simulate(path: Path, episodes: int, seed: int) -> None:
    command = [sys.executable, "-m", "execmodel.cli.app", "simulate", "-o", str(path)]
    options = ["--episodes", str(episodes), "--seed", str(seed), "--force", "-q"]
    subprocess.run([*command, *options], check=True)


def learn(log: Path, model: Path) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MB) of `execmodel learn LOG -o MODEL` as its own process."""
    code, elapsed, peak = measured("learn", str(log), "-o", str(model), "--force", "-q")
    if code != 0:
        raise SystemExit(f"learn failed on {log}")
    return elapsed, peak


def labelled(log: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(N, 3)`` parameters relative to the box centre (metres), ``(N, 3)`` the boxes' half
    sizes (metres; F measures the grasp from the box) and ``(N,)`` bool outcomes."""
    experiences = read_logs([log]).experiences
    experiences = experiences.take(experiences.labelled & ~experiences.synthetic)
    relative = experiences.gripper - centres_of(experiences.boxes)
    return relative, experiences.half_sizes, experiences.success.astype(bool)


def run(sizes: list[int], test_episodes: int, work: Path) -> None:
    held_out = work / "held_out.parquet"
    simulate(held_out, test_episodes, 99)
    test_params, test_halves, test_success = labelled(held_out)
    print(f"held-out session: {len(test_success)} experiences, {test_success.sum()} successes")
    header = ("N", "learn s", "peak MB", "model MB", "kind", "AUC learned", "AUC exact 2k")
    print(" | ".join(header))
    for n in sizes:
        log, model_path = work / f"train_{n}.parquet", work / f"model_{n}.json"
        simulate(log, n, 1)
        elapsed, peak = learn(log, model_path)
        f = read_model(model_path).model.success_model
        params, halves, success = labelled(log)
        rows = np.random.default_rng(0).choice(len(params), min(SUBSAMPLE, len(params)), False)
        # The exact GP in the learned F's inputs (its frame), on a subsample.
        inputs = to_inputs(params[rows], halves[rows], f.frame)
        exact = fit_success_model(inputs, success[rows].astype(float))
        assert isinstance(exact, SuccessModel)
        scores = [
            roc_auc_score(test_success, f.predict(test_params, test_halves)),
            roc_auc_score(
                test_success, exact.predict(to_inputs(test_params, test_halves, f.frame))
            ),
        ]
        kind = "exact" if isinstance(f, SuccessModel) else f"sparse M={len(f.weights)}"
        size = model_path.stat().st_size / 1e6
        figures = (f"{n}", f"{elapsed:.1f}", f"{peak:.0f}", f"{size:.1f}", kind)
        print(" | ".join([*figures, f"{scores[0]:.3f}", f"{scores[1]:.3f}"]), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--test-episodes", type=int, default=20_000)
    parser.add_argument("--work", type=Path, help="scratch folder (default: a temporary one)")
    args = parser.parse_args()
    if args.work is not None:
        args.work.mkdir(parents=True, exist_ok=True)
        run(args.sizes, args.test_episodes, args.work)
        return
    with tempfile.TemporaryDirectory() as work:
        run(args.sizes, args.test_episodes, Path(work))


if __name__ == "__main__":
    main()
