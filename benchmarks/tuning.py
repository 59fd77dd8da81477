"""`execmodel tune` on one session, judged on the annotated failures of another.

    python benchmarks/tuning.py [--tune-episodes 300] [--test-episodes 1000] [--seeds 1 2 3]
                                [--repeats 2] [--min-precision 0.85]

For each seed: simulate a tuning session (seed s) and a held-out session of the same world
(seed s + 50); learn a model on the tuning session (the paper's preconditions); `tune` it there
(F1, and `--min-precision P`); then on the held-out failures only: diagnose with the tuned
settings, and `sweep` the fixed settings (Σ ratio 0.3 .. 1.5, α = 0.8) to find the best one in
hindsight and the anchor's (Σ ratio 1). F1 and precision are means over --repeats seeds.
Targets: tuned F1 within 0.01 of the best fixed setting and above the anchor's; with
`--min-precision P`, held-out precision at least P - 0.03.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).parent))
from _cli import PAPER_PRECONDITIONS, execmodel  # noqa: E402
from execmodel.core.search_tuning import Counts  # noqa: E402

SWEEP = "0.3:1.5:25"


def f1(correct: float, false_positives: float, ground_truth: float) -> float:
    """F1 of relation counts (here means over seeds), as ``execmodel evaluate`` scores them."""
    return Counts(correct, false_positives, ground_truth).f1


def held_out(work: Path, log: Path, model: Path, repeats: int) -> tuple[float, float, float]:
    """(F1, recall, precision) of ``model``'s own settings on ``log``, mean over seeds."""
    out = work / "tuned_sweep.parquet"
    execmodel(
        "sweep",
        str(log),
        "-m",
        str(model),
        "--parameter",
        "expansion",
        "--values",
        "0.05",
        "--repeats",
        str(repeats),
        "-o",
        str(out),
    )
    t = pq.read_table(out).to_pydict()
    c, fp, g = (np.mean(t[k]) for k in ("correct", "false_positives", "ground_truth"))
    scores = Counts(c, fp, g)
    return scores.f1, scores.recall, scores.precision


def run(tune_n: int, test_n: int, seeds: list[int], repeats: int, precision: float, work: Path):
    rows = []
    for seed in seeds:
        a, b = work / f"tune{seed}.parquet", work / f"test{seed}.parquet"
        execmodel("simulate", "-o", str(a), "--episodes", str(tune_n), "--seed", str(seed))
        execmodel("simulate", "-o", str(b), "--episodes", str(test_n), "--seed", str(seed + 50))
        model = work / f"model{seed}.json"
        execmodel("learn", str(a), "--preconditions", PAPER_PRECONDITIONS, "-o", str(model))
        tuned, strict = work / f"tuned{seed}.json", work / f"strict{seed}.json"
        chosen = execmodel("tune", str(a), "-m", str(model), "-o", str(tuned))
        chosen_strict = execmodel(
            "tune", str(a), "-m", str(model), "-o", str(strict), "--min-precision", str(precision)
        )
        sweep = work / f"sweep{seed}.parquet"
        execmodel(
            "sweep",
            str(b),
            "-m",
            str(model),
            "--parameter",
            "sigma-ratio",
            "--values",
            SWEEP,
            "--repeats",
            str(repeats),
            "--alpha",
            "0.8",
            "-o",
            str(sweep),
        )
        t = pq.read_table(sweep).to_pydict()
        values = sorted(set(t["value"]))
        curve = []
        for v in values:
            pick = [i for i, x in enumerate(t["value"]) if x == v]
            c, fp, g = (
                np.mean([t[k][i] for i in pick])
                for k in ("correct", "false_positives", "ground_truth")
            )
            curve.append(f1(c, fp, g))
        best = int(np.argmax(curve))
        anchor = int(np.argmin([abs(v - 1.0) for v in values]))
        tuned_f1, _, _ = held_out(work, b, tuned, repeats)
        _, strict_recall, strict_precision = held_out(work, b, strict, repeats)
        rows.append(
            {
                "seed": seed,
                "ratios": chosen["sigma_ratios"],
                "alpha": chosen["alpha"],
                "cv_f1": chosen["cross_validated"]["f1"],
                "tuned_f1": tuned_f1,
                "best_f1": curve[best],
                "best_ratio": values[best],
                "anchor_f1": curve[anchor],
                "strict_ratios": chosen_strict["sigma_ratios"],
                "strict_alpha": chosen_strict["alpha"],
                "strict_precision": strict_precision,
                "strict_recall": strict_recall,
            }
        )
    return rows


def lines(rows: list[dict], precision: float) -> list[str]:
    out = [
        "| seed | tuned Σ ratios, α | CV F1 (tuning session) | held-out F1 tuned | best fixed "
        "(Σ ratio) | anchor | tuned − best | "
        f"--min-precision {precision:g}: Σ ratios, α | held-out precision, recall |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['seed']} | {', '.join(f'{v:g}' for v in r['ratios'])}; {r['alpha']:g} | "
            f"{r['cv_f1']:.3f} | {r['tuned_f1']:.3f} | {r['best_f1']:.3f} ({r['best_ratio']:.2f})"
            f" | {r['anchor_f1']:.3f} | {r['tuned_f1'] - r['best_f1']:+.3f} | "
            f"{', '.join(f'{v:g}' for v in r['strict_ratios'])}; {r['strict_alpha']:g} | "
            f"{r['strict_precision']:.3f}, {r['strict_recall']:.3f} |"
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tune-episodes", type=int, default=300)
    parser.add_argument("--test-episodes", type=int, default=1000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--min-precision", type=float, default=0.85)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        rows = run(
            args.tune_episodes,
            args.test_episodes,
            args.seeds,
            args.repeats,
            args.min_precision,
            Path(folder),
        )
    print("\n".join(lines(rows, args.min_precision)))


if __name__ == "__main__":
    main()
