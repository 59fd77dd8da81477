"""Object-grasp diagnosis against the simulated world's causes, in process, with the detector's
noise as an option and the Σ anchor of the positions taken two ways.

    python benchmarks/object_diagnosis.py [--seeds 31 32 33] [--episodes 1000] [--runs 20]
        [--centre-noise-mm 5] [--size-noise-mm 5] [--yaw-noise-deg 2]

For each seed: a session of the object world's random policy (``world_object.simulate_session``
with the given detector noise), the library's hand-set preconditions, and Algorithm 1 (α = 0.8,
k_max = 200, r = 0.05, n = --runs) on every failure, once with the Σ anchor ``learn`` gives a
model (10% of the band the preconditions leave each position where it is narrower than the
box: ``model.precondition_extents``) and once with the paper's 10% of the box. Printed per
anchor, pooled over the seeds: relation recall and precision (as ``execmodel evaluate``
counts them, against the world's labels), cause recall and precision (a cause is found when
its first relation is diagnosed), the recall of ``turned`` and of each cause, and the false
positives by relation, split by whether the failed attempt already violated the relation.

No model is learned (Algorithm 1 needs the preconditions and Σ alone), so corrections are not
scored here; ``benchmarks/other_actions.py`` does that through the command line.
"""

from __future__ import annotations

import argparse
import collections
import math
import time
from dataclasses import replace

import numpy as np
from execmodel.core import world_object
from execmodel.core.batch import FailureBatch
from execmodel.core.diagnosis import diagnose_failures
from execmodel.core.experiences import stream_keys
from execmodel.core.model import precondition_extents, sigma_anchor
from execmodel.core.object_grasp import GRASP_OBJECT
from execmodel.core.preconditions import PreconditionSet
from execmodel.core.settings import SearchParams
from execmodel.core.streams import FailureStreams

LIBRARY = GRASP_OBJECT
PAPER = {"": PreconditionSet(dict(LIBRARY.paper_preconditions))}
ANCHORS = ("bands", "boxes")


def diagnosed_session(seed: int, episodes: int, runs: int, world) -> dict:
    """One seed's failures diagnosed with each anchor: ``{anchor: (Diagnoses, Σ)}`` and the
    session's rows and true causes."""
    session = world_object.simulate_session(episodes, seed, world=world)
    rows = world_object.session_experiences(session, 0, 30 * 10**9, "sim")
    params, half = LIBRARY.parameters_of(rows)
    modes = [""] * len(rows)
    extents = precondition_extents(LIBRARY, half, LIBRARY.thresholds(), PAPER, modes)
    sigmas = {"bands": sigma_anchor(LIBRARY, half, extents), "boxes": sigma_anchor(LIBRARY, half)}
    failed = ~rows.success
    required, expected = PAPER[""].masks(LIBRARY)
    batch = FailureBatch(
        LIBRARY, params[failed], half[failed], LIBRARY.thresholds(), required, expected
    )
    streams = FailureStreams(0, stream_keys(rows.take(failed)), "diagnosis")
    out = {}
    for anchor, sigma in sigmas.items():
        out[anchor] = (
            diagnose_failures(batch, SearchParams(sigma=sigma, runs=runs), streams),
            sigma,
        )
    index = np.flatnonzero(failed)
    truth = [tuple(rows.failure_relations[i]) for i in index]
    causes = [tuple(session.outcomes.causes[i]) for i in index]
    return {"diagnosed": out, "truth": truth, "causes": causes}


def tally(counts: collections.Counter, diagnoses, truth, causes) -> None:
    names = np.array(LIBRARY.names)
    for k, (labelled, true_causes) in enumerate(zip(truth, causes, strict=True)):
        found, expected = set(names[diagnoses.relations[k]]), set(labelled)
        counts["rel_truth"] += len(expected)
        counts["rel_correct"] += len(found & expected)
        counts["rel_fp"] += len(found - expected)
        for name in found - expected:
            violated = diagnoses.already_violated[k, LIBRARY.index(name)]
            counts["fp", name, "violated as logged" if violated else "found by the search"] += 1
        got, true_causes = set(LIBRARY.causes_of(found)), set(true_causes)
        counts["cause_truth"] += len(true_causes)
        counts["cause_correct"] += len(got & true_causes)
        counts["cause_diagnosed"] += len(got)
        for cause in true_causes:
            counts["cause", cause] += 1
            counts["cause_found", cause] += cause in got


def report(anchor: str, counts: collections.Counter, sigmas: list) -> None:
    def ratio(a: str, b: int) -> float:
        return counts[a] / b if b else math.nan

    mean_sigma = np.mean(np.array(sigmas), axis=0)
    print(f"\nΣ anchor from the {anchor}: " + ", ".join(f"{s:.4g}" for s in mean_sigma))
    rel_found = counts["rel_correct"] + counts["rel_fp"]
    print(
        f"  relations: recall {ratio('rel_correct', counts['rel_truth']):.3f}, "
        f"precision {ratio('rel_correct', rel_found):.3f} "
        f"({counts['rel_correct']} of {counts['rel_truth']} found, {counts['rel_fp']} false)"
    )
    print(
        f"  causes:    recall {ratio('cause_correct', counts['cause_truth']):.3f}, "
        f"precision {ratio('cause_correct', counts['cause_diagnosed']):.3f}, "
        f"turned {ratio(('cause_found', 'turned'), counts['cause', 'turned']):.3f}"
    )
    per_cause = ", ".join(
        f"{c} {counts['cause_found', c] / counts['cause', c]:.2f}"
        for c in LIBRARY.cause_names
        if counts["cause", c]
    )
    print(f"  recall per cause: {per_cause}")
    fps = sorted(((k[1], k[2], n) for k, n in counts.items() if k[0] == "fp"), key=lambda t: -t[2])
    print("  false positives: " + ", ".join(f"{r} {n} ({how})" for r, how, n in fps[:8]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[31, 32, 33])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--runs", type=int, default=20, help="n of Algorithm 1 (paper: 50)")
    parser.add_argument("--centre-noise-mm", type=float, default=5.0)
    parser.add_argument("--size-noise-mm", type=float, default=5.0)
    parser.add_argument("--yaw-noise-deg", type=float, default=2.0)
    args = parser.parse_args()
    world = replace(
        world_object.WorldParams(),
        detection_centre_noise=args.centre_noise_mm / 1000,
        detection_size_noise=args.size_noise_mm / 1000,
        detection_yaw_noise=math.radians(args.yaw_noise_deg),
    )
    started = time.process_time()
    counts = {anchor: collections.Counter() for anchor in ANCHORS}
    sigmas: dict[str, list] = {anchor: [] for anchor in ANCHORS}
    failures = 0
    for seed in args.seeds:
        result = diagnosed_session(seed, args.episodes, args.runs, world)
        failures += len(result["truth"])
        for anchor, (diagnoses, sigma) in result["diagnosed"].items():
            tally(counts[anchor], diagnoses, result["truth"], result["causes"])
            sigmas[anchor].append(sigma)
    print(
        f"grasp_object, seeds {' '.join(map(str, args.seeds))}: {failures} failures of "
        f"{args.episodes} episodes each; detector noise {args.centre_noise_mm:g} mm (centre), "
        f"{args.size_noise_mm:g} mm (size), {args.yaw_noise_deg:g}° (yaw); n = {args.runs}"
    )
    for anchor in ANCHORS:
        report(anchor, counts[anchor], sigmas[anchor])
    print(f"\nCPU time: {time.process_time() - started:.1f} s")


if __name__ == "__main__":
    main()
