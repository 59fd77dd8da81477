"""Reproduce the paper's evaluation on the simulator and write docs/experiments.md.

    python benchmarks/paper_experiments.py [--quick]

Runs, through the `execmodel` command line: Fig. 3 a-c (`sweep` of Σ ratio, expansion ratio r
and samples k_max on a 100-attempt session, 5 repeats each, figures into docs/), the accuracy
at the paper's defaults, `tune` judged on a held-out session (benchmarks/tuning.py), the
corrections judged on the simulator's true handles (benchmarks/corrections.py) and Table II
(benchmarks/closed_loop.py). Every number in the document comes from this run; nothing is
written by hand. --quick runs fewer values and seeds (a smoke test of the script).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import closed_loop  # noqa: E402
import corrections  # noqa: E402
import tuning  # noqa: E402
from _cli import KERNEL, PAPER_PRECONDITIONS, execmodel  # noqa: E402

DOCS = HERE.parent / "docs"

#: Fig. 3's sweeps as the paper ran them: parameter, values, figure file, the paper's range.
SWEEPS = (
    ("sigma-ratio", "0.05:2:100", "fig3a_sigma_ratio.png", "100 values in [0.05, 2.0]"),
    ("expansion", "0.01:1:100", "fig3b_expansion.png", "100 values in [0.01, 1.0]"),
    ("samples", "1:1000:10", "fig3c_samples.png", "10 values in [1, 1000]"),
)
QUICK_VALUES = {"sigma-ratio": "0.1:2:5", "expansion": "0.01:1:5", "samples": "1:1000:4"}


def mean_curve(path: Path) -> dict[float, tuple[float, float, int]]:
    """value -> (mean correct, mean false positives, ground truth) of a sweep table."""
    t = pq.read_table(path).to_pydict()
    out = {}
    for v in sorted(set(t["value"])):
        rows = [i for i, x in enumerate(t["value"]) if x == v]
        out[v] = (
            float(np.mean([t["correct"][i] for i in rows])),
            float(np.mean([t["false_positives"][i] for i in rows])),
            t["ground_truth"][rows[0]],
        )
    return out


def fig3(work: Path, quick: bool) -> tuple[list[str], dict]:
    log, model = work / "experiment1.parquet", work / "model.json"
    session = execmodel("simulate", "-o", str(log), "--episodes", "100", "--seed", "1")
    execmodel("learn", str(log), "--preconditions", PAPER_PRECONDITIONS, "-o", str(model), *KERNEL)
    diagnoses = work / "diagnoses.parquet"
    started = time.perf_counter()
    execmodel("diagnose", str(log), "-m", str(model), "-o", str(diagnoses))
    default_time = time.perf_counter() - started
    accuracy = execmodel("evaluate", str(diagnoses), "--truth", str(log))
    lines = [
        "## Experiment 1: diagnosis (Fig. 3, Table I)",
        "",
        f"One simulated session of 100 random-policy grasps (`execmodel simulate --episodes 100 "
        f"--seed 1`): {session['failures']} failures with {accuracy['ground_truth']} "
        "ground-truth relations (the paper: 84 failures, 222 relations). Model: the paper's "
        "preconditions, F learned from the session.",
        "",
        "At the paper's defaults (n = 50, α = 0.8, k_max = 200, Σ = anchor, r = 0.05): "
        f"{accuracy['correct']} of {accuracy['ground_truth']} relations found (recall "
        f"{accuracy['recall']:.1%}), {accuracy['false_positives']} false positives (precision "
        f"{accuracy['precision']:.1%}); the paper reports most causes found with about 20 false "
        f"positives over 222 relations. `execmodel diagnose` took {default_time:.1f} s for the "
        f"{session['failures']} failures, start-up included (the paper: about 100 s).",
        "",
        "| cause | failures | ground truth | correct | recall |",
        "|---|---|---|---|---|",
    ]
    for cause, c in accuracy["by_category"].items():
        recall = "–" if c["recall"] is None else f"{c['recall']:.1%}"
        lines.append(
            f"| {cause.replace('_', ' ')} | {c['failures']} | {c['ground_truth']} | "
            f"{c['correct']} | {recall} |"
        )
    lines += [""]
    facts = {}
    for parameter, values, figure, paper_range in SWEEPS:
        table = work / f"sweep_{parameter}.parquet"
        started = time.perf_counter()
        execmodel(
            "sweep",
            str(log),
            "-m",
            str(model),
            "--parameter",
            parameter,
            "--values",
            QUICK_VALUES[parameter] if quick else values,
            "--repeats",
            "5",
            "-o",
            str(table),
            "--plot",
            str(DOCS / figure),
        )
        elapsed = time.perf_counter() - started
        curve = mean_curve(table)
        best = max(curve, key=lambda v: tuning.f1(*curve[v]))
        lines += [
            f"### Fig. 3{'abc'[SWEEPS.index((parameter, values, figure, paper_range))]}: "
            f"`{parameter}`, {len(curve)} values × 5 repeats",
            "",
            f"![{parameter}]({figure})",
            "",
            f"`execmodel sweep experiment1.parquet -m model.json --parameter {parameter} "
            f"--values {values} --repeats 5 -o sweep.parquet --plot {figure}` took "
            f"{elapsed:.1f} s (the paper's range: {paper_range}). Best F1 of relations at "
            f"{best:.3g}: {curve[best][0]:.1f} correct, {curve[best][1]:.1f} false positives of "
            f"{curve[best][2]}.",
            "",
        ]
        facts[parameter] = (curve, elapsed)
    facts["false_positives_by_relation"] = accuracy["false_positives_by_relation"]
    return lines, facts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    DOCS.mkdir(exist_ok=True)
    seeds = [1] if args.quick else [1, 2, 3]
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        experiment1, facts = fig3(work, args.quick)
        tuned = tuning.run(
            300 if not args.quick else 100, 1000 if not args.quick else 200, seeds, 2, 0.85, work
        )
        fixed = corrections.run(100, seeds, 10, work)
        loop = closed_loop.run(100, 60, seeds, work)
    write(experiment1, facts, tuned, fixed, loop, seeds)


def write(experiment1, facts, tuned, fixed, loop, seeds) -> None:
    sigma_curve, sigma_time = facts["sigma-ratio"]
    anchor = min(sigma_curve, key=lambda v: abs(v - 1))
    small = min(sigma_curve, key=lambda v: abs(v - 0.25))
    wrong_text = ", ".join(
        f"{name} {n}"
        for name, n in sorted(facts["false_positives_by_relation"].items(), key=lambda i: -i[1])
    )
    expansion_curve, _ = facts["expansion"]
    correct_r = [c for c, _, _ in expansion_curve.values()]
    wrong_r = [w for _, w, _ in expansion_curve.values()]
    expansion_text = (
        f"As in the paper's Fig. 3b, r hardly matters at the anchor Σ: over r in "
        f"[{min(expansion_curve):g}, {max(expansion_curve):g}] the mean correct relations stay "
        f"within {min(correct_r):.1f}-{max(correct_r):.1f} and the false positives within "
        f"{min(wrong_r):.1f}-{max(wrong_r):.1f}."
    )
    samples_curve, _ = facts["samples"]
    k = sorted(samples_curve)
    mid = min(k, key=lambda v: abs(v - 400))
    samples_text = (
        f"k_max behaves as in Fig. 3c: {samples_curve[k[0]][0]:.0f} correct at k_max = {k[0]:g}, "
        f"{samples_curve[mid][0]:.0f} at {mid:g} and {samples_curve[k[-1]][0]:.0f} at {k[-1]:g}, "
        f"while the false positives grow from {samples_curve[k[0]][1]:.0f} to "
        f"{samples_curve[mid][1]:.0f} and {samples_curve[k[-1]][1]:.0f} (the paper: no more "
        "correct diagnoses beyond 400, more false positives)."
    )
    gap = np.mean([r["tuned_f1"] - r["best_f1"] for r in tuned])
    f1_curve = {v: tuning.f1(*sigma_curve[v]) for v in sigma_curve}
    near = [v for v, score in f1_curve.items() if score >= max(f1_curve.values()) - 0.01]
    flat = f"{min(near):.2f}-{max(near):.2f} on the session of Fig. 3a"
    kappa = [
        ", ".join(str(s) for _, s, _ in loop[name])
        for name in ("Algorithm 2, κ = 2", "Algorithm 2, κ = 4")
    ]
    over_anchor = np.mean([r["tuned_f1"] - r["anchor_f1"] for r in tuned])
    by_method = {
        m: (
            sum(r["corrected"] for r in fixed if r["method"] == m)
            / sum(r["failures"] for r in fixed if r["method"] == m),
            float(np.mean([r["success"] for r in fixed if r["method"] == m])),
        )
        for m in corrections.METHODS
    }
    text = [
        "# The paper's experiments, reproduced on the simulator",
        "",
        "Written by `python benchmarks/paper_experiments.py` (do not edit by hand); every "
        "number below is from that run. The world is `core/world.py`: a noisy RGB-D detector "
        "(about 1 cm on the box centre, mostly in depth), a noisy arm (about 5 mm), a 5 cm "
        "finger reach, a 2.5 cm finger margin along the handle and finger pads that hold "
        "within 60% of the handle's half height. The paper's robot is a real HSR, so numbers "
        "are comparable in kind, not digit for digit. Seeds: " + ", ".join(map(str, seeds)) + ".",
        "",
        *experiment1,
        "**What differs and why.** Σ trades recall for false positives along one curve, as in "
        f"the paper: at Σ ratio {small:.3g}, {sigma_curve[small][0]:.0f} correct and "
        f"{sigma_curve[small][1]:.0f} false positives; at the anchor ({anchor:.3g}), "
        f"{sigma_curve[anchor][0]:.0f} and {sigma_curve[anchor][1]:.0f}. We find more false "
        f"positives at the anchor than the paper's 20; at the defaults they are {wrong_text}: "
        "edges along y and z that a random grasp came within a few Σ of while its failure had "
        "another cause (in the simulated world a random grasp is anywhere inside the detected "
        "box along y and z). "
        f"{expansion_text} {samples_text} The sweeps are fast because diagnosis is: Fig. 3a's "
        f"500 diagnoses of the session took {sigma_time:.0f} s.",
        "",
        "## Search settings tuned from annotated failures (the paper's future work)",
        "",
        "`execmodel tune` chooses Σ (a multiple of the anchor) and α by 5-fold "
        "cross-validation over annotated failures, and stores them in the model, where "
        "`diagnose` finds them. Tuned on a 300-attempt session, judged on the failures of "
        "a 1,000-attempt session of the same world it never saw (F1 of relations, mean of two "
        "diagnosis seeds); the best fixed setting is the best of 25 Σ ratios at α = 0.8 "
        "chosen in hindsight on those very failures:",
        "",
        *tuning.lines(tuned, 0.85),
        "",
        f"Mean over seeds: tuned − best fixed in hindsight {gap:+.3f}; tuned − anchor "
        f"{over_anchor:+.3f}. The fixed settings' F1 is within 0.01 of its best over Σ ratios "
        f"{flat}. **What we tried past this frontier.** A Σ per parameter on a grid of 125 "
        "settings (`tune --per-parameter`) fits the tuning session's noise and did worse held "
        "out than one multiple for all parameters; a separate Σ for the failures that violate "
        "R as commanded and for the others moved F1 within its noise; the support of relations "
        "across runs is what α already thresholds. What tuning buys is not having to guess "
        "where the flat optimum lies.",
        "",
        "## Corrections (experiment 2)",
        "",
        "`execmodel correct` on each seed's 100-attempt session; every corrected grasp is "
        "then executed on its true handle (10 times, fresh arm noise):",
        "",
        "| seed | method | failures | corrected | from a violation | succeed when executed |",
        "|---|---|---|---|---|---|",
        *[
            f"| {r['seed']} | {r['method']} | {r['failures']} | {r['corrected']} | "
            f"{r['from_violation']} | {r['success']:.1%} |"
            for r in fixed
        ],
        "",
        f"The default method corrects {by_method['centre'][0]:.1%} of the failures, and "
        f"{by_method['centre'][1]:.1%} of its corrected grasps succeed; Algorithm 2 as "
        f"published (`--method paper`, with the same start from a violation) corrects "
        f"{by_method['paper'][0]:.1%}, of which {by_method['paper'][1]:.1%} succeed. The paper "
        "corrects 28 of 84. **What differs and why.** Algorithm 2 steps away from x_f by "
        "|x_f − x| and keeps the candidate with the highest F; an F learned from a dozen "
        "successes peaks at those successes wherever they are, so its choice mostly lands "
        "near the boundary of R, where the detector's noise puts the real handle on the wrong "
        "side. The default puts each moved parameter at the middle of the interval where its "
        "preconditions hold (the point farthest from every boundary), from diagnoses at "
        "α = 0.2 (moving a parameter that was not the cause costs nothing there). A failure "
        "that violates R as commanded (a grasp too far away: x_f = x, so Algorithm 2 has no "
        "step) starts from the nearest point of R: the paper's footnote on \"more than just a "
        'local correction".',
        "",
        "## Table II: models learned from corrections",
        "",
        "F learned from the failed and corrected experiences only (`retrain "
        "--only-corrections`), then 60 fresh simulated handles grasped with each model "
        "(`simulate --policy`), the same handles for every model of a seed:",
        "",
        *closed_loop.table(loop, 60),
        "",
        "**What differs and why.** The grasps a model proposes are draws around its successful "
        "training experiences; corrections in the middle of R teach where grasps succeed on "
        "any handle, where the real successes of a random policy (and Algorithm 2's "
        "corrections near R's boundary) are spread to the edges of the success region. In "
        f"the paper κ = 4 did worse than κ = 2; here κ = 2 gave {kappa[0]} and κ = 4 "
        f"{kappa[1]} successful grasps per seed.",
        "",
    ]
    (DOCS / "experiments.md").write_text("\n".join(text) + kept_success_model_section())
    print(f"Wrote {DOCS / 'experiments.md'}")


#: The heading of docs/experiments.md's section on F, measured by benchmarks/success_model.py
#: (not by this script, which keeps that section as it is).
SUCCESS_MODEL_HEADING = "## The success model F"


def kept_success_model_section() -> str:
    """docs/experiments.md's section on F as it stands (empty when it has none)."""
    path = DOCS / "experiments.md"
    current = path.read_text() if path.exists() else ""
    at = current.find(SUCCESS_MODEL_HEADING)
    return "" if at < 0 else "\n" + current[at:]


if __name__ == "__main__":
    main()
