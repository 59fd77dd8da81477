"""Diagnosis, correction and diagnosis speed of the other actions: object grasps and pulls.

    python benchmarks/other_actions.py [--episodes 1000] [--seeds 11 12 13] [--runs 20]
        [--executions 10] [--actions grasp_object pull] [--jobs 1] [--parallel 2]

For each action and held-out seed, through the command line: `execmodel simulate --action A`
(the random policy of the action's simulated world, ground truth in the log), then twice, once
with the library's hand-set preconditions (`learn --preconditions`, from
`action_library(A).paper_preconditions`) and once with learned ones (`learn` alone):

- `diagnose --runs R` (the paper's α = 0.8, k_max = 200, Σ = anchor, r = 0.05; n = R) and
  `evaluate --truth`: recall and precision at the relation level, as `evaluate` reports them;
  and at the cause level: a cause is found when its first relation is among the diagnosed
  relations (`RelationLibrary.causes_of`), the true causes being the world's own (the session
  regenerated in core from the same seed); recall over all causes and on the key cause (the
  object grasp's `turned`, the pull's `too_fast`, the short motion);
- `correct --diagnoses` (those diagnoses, the default centre method): the share of the failures
  corrected (`correct --json`), and each corrected attempt of the corrections table executed
  --executions times, with fresh arm noise, in the world on its TRUE object
  (`world_object.execute_grasps` with the corrected gripper and `gripper_yaw`;
  `world_pull.execute_pulls` with the corrected goal, distance and duration): the share that
  succeeds. Rows are matched by episode id `<stem>-<index:05d>`. (`correct` without
  `--diagnoses` would diagnose again itself, at α = 0.2 and n = 50: about 30 s more per
  object-grasp session, too slow for the default run.)

The (action, seed) pipelines run --parallel at a time. Then, alone on the machine, the
whole-command wall time per failure of `diagnose` (the paper's preconditions, the same --runs and
--jobs) on the first seed's object-grasp session against a handle-grasp session of that seed with
exactly as many failures (target: at most 1.5×); `python benchmarks/diagnose_speed.py --action
grasp_object` times it at the paper's n = 50.

Targets, for the object grasp: recall >= 0.8 over all causes and >= 0.8 on `turned`, precision
>= 0.55; >= 90% of the failures corrected; >= 80% of the corrected grasps succeed. The pull has
no targets; its figures are printed alone. Nothing here was tuned on seeds 11, 12, 13.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).parent))
from _cli import execmodel  # noqa: E402
from execmodel.core import world, world_object, world_pull  # noqa: E402
from execmodel.core.actions import action_library  # noqa: E402

#: The cause each action's table singles out: the object grasp's yaw, the pull's short motion.
KEY_CAUSE = {"grasp_object": "turned", "pull": "too_fast"}

#: Simulated worlds, by action.
WORLDS = {"grasp_object": world_object, "pull": world_pull}

VARIANTS = ("paper", "learned")

#: Targets of the object grasp: (label, figure key, bound).
TARGETS = (
    ("recall, all causes", "recall", 0.8),
    ("recall, turned", "key_recall", 0.8),
    ("precision", "precision", 0.55),
)


def preconditions_text(action: str) -> str:
    """The library's hand-set preconditions as ``name=0|1,...``."""
    return ",".join(f"{n}={int(v)}" for n, v in action_library(action).paper_preconditions)


@dataclass
class Counts:
    """Pooled counts of one action and preconditions variant (summed over seeds)."""

    failures: int = 0
    rel_truth: int = 0
    rel_correct: int = 0
    rel_fp: int = 0
    key_rel_truth: int = 0
    key_rel_correct: int = 0
    cause_truth: int = 0
    cause_correct: int = 0
    cause_diagnosed: int = 0
    key_truth: int = 0
    key_correct: int = 0
    corrected: int = 0
    executions: int = 0
    executed_successes: int = 0
    #: cause -> [truth, found, truth alone (the failure's only cause), found alone]
    per_cause: dict = field(default_factory=dict)
    fp_by_relation: dict = field(default_factory=dict)
    #: cause -> [false positives, of them with the cause's first relation already violated at
    #: the logged parameters (the diagnoses' already_violated)]
    fp_causes: dict = field(default_factory=dict)

    def add(self, other: Counts) -> None:
        for name, value in vars(other).items():
            if isinstance(value, dict):
                mine = getattr(self, name)
                for k, v in value.items():
                    if isinstance(v, list):
                        old = mine.setdefault(k, [0] * len(v))
                        mine[k] = [a + b for a, b in zip(old, v, strict=True)]
                    else:
                        mine[k] = mine.get(k, 0) + v
            else:
                setattr(self, name, getattr(self, name) + value)

    def figures(self) -> dict[str, float]:
        def ratio(a: int, b: int) -> float:
            return a / b if b else float("nan")

        return {
            "rel_recall": ratio(self.rel_correct, self.rel_truth),
            "rel_key_recall": ratio(self.key_rel_correct, self.key_rel_truth),
            "rel_precision": ratio(self.rel_correct, self.rel_correct + self.rel_fp),
            "recall": ratio(self.cause_correct, self.cause_truth),
            "key_recall": ratio(self.key_correct, self.key_truth),
            "precision": ratio(self.cause_correct, self.cause_diagnosed),
            "corrected": ratio(self.corrected, self.failures),
            "succeed": ratio(self.executed_successes, self.executions),
        }


def session_in_core(action: str, episodes: int, seed: int):
    """The session `execmodel simulate --action A --episodes N --seed S` wrote, regenerated."""
    return WORLDS[action].simulate_session(episodes, seed)


def cause_level(action: str, log: Path, diagnoses: Path, session, counts: Counts) -> None:
    """Cause-level counts: the world's true causes against the causes of the diagnosed
    relations (a cause is found when its first relation is diagnosed)."""
    library = action_library(action)
    key = KEY_CAUSE[action]
    logged = pq.read_table(log, columns=["episode_id", "success"]).to_pydict()
    ids = logged["episode_id"]
    index = np.array([int(e.rsplit("-", 1)[1]) for e in ids])
    if not np.array_equal(np.asarray(logged["success"]), session.outcomes.success[index]):
        raise SystemExit(f"{log}: the regenerated session does not match the simulated log")
    found = pq.read_table(diagnoses, columns=["episode_id", "relations", "already_violated"])
    found = found.to_pydict()
    relations_of = dict(zip(found["episode_id"], found["relations"], strict=True))
    violated_of = dict(zip(found["episode_id"], found["already_violated"], strict=True))
    first = {c.name: c.relations[0] for c in library.causes}
    for eid, i, ok in zip(ids, index, logged["success"], strict=True):
        if ok:
            continue
        truth = set(session.outcomes.causes[i])
        got = set(library.causes_of(relations_of.get(eid, ())))
        counts.cause_truth += len(truth)
        counts.cause_correct += len(truth & got)
        counts.cause_diagnosed += len(got)
        counts.key_truth += key in truth
        counts.key_correct += key in truth and key in got
        for cause in truth:
            tally = counts.per_cause.setdefault(cause, [0, 0, 0, 0])
            alone = len(truth) == 1
            tally[0] += 1
            tally[1] += cause in got
            tally[2] += alone
            tally[3] += alone and cause in got
        for cause in got - truth:
            tally = counts.fp_causes.setdefault(cause, [0, 0])
            tally[0] += 1
            tally[1] += first[cause] in set(violated_of.get(eid, ()))


def executed_success(
    action: str, corrections: Path, session, seed: int, executions: int
) -> tuple[int, int]:
    """``(executions, successes)`` of the corrected attempts, each executed ``executions``
    times on its true object with fresh arm noise."""
    table = pq.read_table(corrections).to_pydict()
    index = np.array([int(e.rsplit("-", 1)[1]) for e in table["source_episode_id"]], dtype=int)
    if len(index) == 0:
        return 0, 0
    gripper = np.column_stack([table["gripper_x"], table["gripper_y"], table["gripper_z"]])
    successes = 0
    for k in range(executions):
        rng = np.random.default_rng([seed, 7, k])
        if action == "grasp_object":
            objects = session.objects
            true = world_object.Objects(
                true_boxes=objects.true_boxes[index],
                true_yaw=objects.true_yaw[index],
                detected_boxes=objects.detected_boxes[index],
                detected_yaw=objects.detected_yaw[index],
            )
            yaw = np.asarray(table["gripper_yaw"], dtype=float)
            outcome = world_object.execute_grasps(true, gripper, yaw, rng)
        else:
            distance = np.asarray(table["distance"], dtype=float)
            duration = np.asarray(table["duration"], dtype=float)
            outcome = world_pull.execute_pulls(
                session.handles.true_boxes[index], gripper, distance, duration, rng
            )
        successes += int(np.count_nonzero(outcome.success))
    return executions * len(index), successes


def run_seed(action: str, seed: int, args, work: Path) -> tuple[dict[str, Counts], str]:
    """Simulate, learn (both ways), diagnose, evaluate, correct and execute one seed: the
    counts of each variant, and the learned preconditions."""
    work = work / f"{action}{seed}"
    work.mkdir()
    log = work / "s.parquet"
    execmodel(
        "simulate",
        "--action",
        action,
        "-o",
        str(log),
        "--episodes",
        str(args.episodes),
        "--seed",
        str(seed),
    )
    session = session_in_core(action, args.episodes, seed)
    jobs = ("-j", str(args.jobs))
    out: dict[str, Counts] = {}
    for variant in VARIANTS:
        model = work / f"{variant}.json"
        given = ("--preconditions", preconditions_text(action)) if variant == "paper" else ()
        learned = execmodel("learn", str(log), *given, "-o", str(model))
        if variant == "learned":
            by_mode = learned["preconditions_by_mode"]
            text = "; ".join(
                (f"{mode}: " if mode else "")
                + ",".join(f"{n}={v}" for n, v in sorted(by_mode[mode].items()))
                for mode in sorted(by_mode)
            )
        diagnoses = work / f"{variant}_d.parquet"
        execmodel(
            "diagnose",
            str(log),
            "-m",
            str(model),
            "-o",
            str(diagnoses),
            "--runs",
            str(args.runs),
            *jobs,
        )
        scored = execmodel("evaluate", str(diagnoses), "--truth", str(log))
        counts = Counts(
            failures=scored["failures"],
            rel_truth=scored["ground_truth"],
            rel_correct=scored["correct"],
            rel_fp=scored["false_positives"],
            fp_by_relation=dict(scored["false_positives_by_relation"]),
        )
        key = scored["by_category"].get(KEY_CAUSE[action], {})
        counts.key_rel_truth = key.get("ground_truth", 0)
        counts.key_rel_correct = key.get("correct", 0)
        cause_level(action, log, diagnoses, session, counts)
        corrections = work / f"{variant}_c.parquet"
        fixed = execmodel(
            "correct",
            str(log),
            "-m",
            str(model),
            "--diagnoses",
            str(diagnoses),
            "-o",
            str(corrections),
            *jobs,
        )
        counts.corrected = fixed["corrected"]
        counts.executions, counts.executed_successes = executed_success(
            action, corrections, session, seed, args.executions
        )
        out[variant] = counts
    return out, text


def handle_session_with(failures: int, seed: int) -> int:
    """Episodes of a handle-grasp session of ``seed`` with exactly ``failures`` failures (the
    nearest count when none has exactly as many)."""
    guess = round(failures / 0.86)
    best, best_gap = guess, None
    for n in sorted(range(max(1, guess - 80), guess + 81), key=lambda n: abs(n - guess)):
        gap = abs(
            int(np.count_nonzero(~world.simulate_session(n, seed).outcomes.success)) - failures
        )
        if best_gap is None or gap < best_gap:
            best, best_gap = n, gap
        if gap == 0:
            break
    return best


def handle_session(episodes: int, seed: int, work: Path) -> tuple[Path, Path]:
    """A handle-grasp session and its model with the paper's preconditions."""
    work = work / "grasp_handle"
    work.mkdir()
    log, model = work / "s.parquet", work / "paper.json"
    execmodel("simulate", "-o", str(log), "--episodes", str(episodes), "--seed", str(seed))
    pre = preconditions_text("grasp_handle")
    execmodel("learn", str(log), "--preconditions", pre, "-o", str(model))
    return log, model


def timed_diagnose(log: Path, model: Path, args) -> tuple[float, int]:
    """``(wall s, failures)`` of `diagnose` (--runs, --jobs) of the log with the model: the
    whole command, alone on the machine's cores."""
    work = log.parent
    started = time.perf_counter()
    found = execmodel(
        "diagnose",
        str(log),
        "-m",
        str(model),
        "-o",
        str(work / "timed_d.parquet"),
        "--runs",
        str(args.runs),
        "-j",
        str(args.jobs),
    )
    return time.perf_counter() - started, found["failures"]


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def print_action(action: str, seeds, per_seed: dict, learned: dict, args) -> dict[str, dict]:
    key = KEY_CAUSE[action]
    print(f"\n{action}: {args.episodes} episodes per seed, diagnose --runs {args.runs}")
    header = (
        f"{'preconditions':13s} {'seed':>5s} {'failures':>8s} | relations: {'recall':>6s} "
        f"{key:>9s} {'precision':>9s} | causes: {'recall':>6s} {key:>9s} {'precision':>9s} | "
        f"{'corrected':>9s} {'succeed':>7s}"
    )
    print(header)
    print("-" * len(header))
    pooled = {}
    for variant in VARIANTS:
        total = Counts()
        for seed in seeds:
            total.add(per_seed[seed][variant])
        for label, counts in [*((s, per_seed[s][variant]) for s in seeds), ("all", total)]:
            f = counts.figures()
            print(
                f"{variant:13s} {label!s:>5s} {counts.failures:8d} | {'':11s}"
                f"{f['rel_recall']:6.3f} {f['rel_key_recall']:9.3f} {f['rel_precision']:9.3f} | "
                f"{'':8s}{f['recall']:6.3f} {f['key_recall']:9.3f} {f['precision']:9.3f} | "
                f"{f['corrected']:9.1%} {f['succeed']:7.1%}"
            )
        pooled[variant] = {"figures": total.figures(), "counts": total}
    for seed in seeds:
        print(f"  learned preconditions, seed {seed}: {learned[seed]}")
    for variant in VARIANTS:
        total = pooled[variant]["counts"]
        print(
            f"  {variant}, relations: {total.rel_correct} of {total.rel_truth} found, "
            f"{total.rel_fp} false positives"
        )
        recall = ", ".join(
            f"{c} {found / n:.2f} of {n} (alone {fa / na if na else float('nan'):.2f} of {na})"
            for c, (n, found, na, fa) in sorted(total.per_cause.items())
        )
        fps = ", ".join(
            f"{r} {n}" for r, n in sorted(total.fp_by_relation.items(), key=lambda kv: -kv[1])
        )
        wrong = ", ".join(
            f"{c} {n} ({v} already violated)"
            for c, (n, v) in sorted(total.fp_causes.items(), key=lambda kv: -kv[1][0])
        )
        print(f"  {variant}, cause recall (true causes): {recall}")
        print(f"  {variant}, causes diagnosed wrongly: {wrong}")
        print(f"  {variant}, false positives by relation: {fps}")
    return pooled


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[11, 12, 13])
    parser.add_argument("--runs", type=int, default=20, help="n of `diagnose` (paper: 50)")
    parser.add_argument("--executions", type=int, default=10)
    parser.add_argument("--actions", nargs="+", default=["grasp_object", "pull"])
    parser.add_argument("--jobs", type=int, default=1, help="-j of `diagnose` and `correct`")
    parser.add_argument(
        "--parallel", type=int, default=2, help="seeds run at once (the timing runs alone)"
    )
    args = parser.parse_args()
    for action in args.actions:
        if action not in WORLDS:
            parser.error(f"no simulated world with ground truth for {action!r}")
    started = time.perf_counter()
    tasks = [(action, seed) for action in args.actions for seed in args.seeds]
    results = {}
    speed = None
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        with ThreadPoolExecutor(max_workers=args.parallel) as pool:
            done = dict(
                zip(tasks, pool.map(lambda t: run_seed(*t, args, work), tasks), strict=True)
            )
        for action in args.actions:
            per_seed = {seed: done[action, seed][0] for seed in args.seeds}
            learned = {seed: done[action, seed][1] for seed in args.seeds}
            results[action] = print_action(action, args.seeds, per_seed, learned, args)
        if "grasp_object" in args.actions:
            seed = args.seeds[0]
            mine = work / f"grasp_object{seed}"
            seconds, failures = timed_diagnose(mine / "s.parquet", mine / "paper.json", args)
            handle = handle_session(handle_session_with(failures, seed), seed, work)
            handle_s, handle_f = timed_diagnose(*handle, args)
            speed = (seconds, failures, handle_s, handle_f)
    if speed is not None:
        seconds, failures, handle_s, handle_f = speed
        ours, theirs = 1000 * seconds / failures, 1000 * handle_s / handle_f
        print(
            f"\ndiagnose wall time per failure (seed {args.seeds[0]}, --runs {args.runs}, "
            f"-j {args.jobs}, whole command):"
        )
        print(f"  grasp_object: {ours:7.2f} ms  ({failures} failures, {seconds:.1f} s)")
        print(f"  grasp_handle: {theirs:7.2f} ms  ({handle_f} failures, {handle_s:.1f} s)")
        print(f"  ratio:        {ours / theirs:7.2f}×")
    if "grasp_object" in results:
        print("\nTargets (object grasp)")
        for variant in VARIANTS:
            f = results["grasp_object"][variant]["figures"]
            for label, key, bound in TARGETS:
                for level, name in (("causes", key), ("relations", f"rel_{key}")):
                    value = f[name]
                    print(
                        f"  {variant:7s} {label:18s} ({level:9s}) >= {bound:.2f}: "
                        f"{value:.3f}  {verdict(value >= bound)}"
                    )
            corrected, succeed = f["corrected"], f["succeed"]
            print(
                f"  {variant:7s} failures corrected            >= 90%:  {corrected:.1%}  "
                f"{verdict(corrected >= 0.9)}"
            )
            print(
                f"  {variant:7s} corrected grasps succeed      >= 80%:  {succeed:.1%}  "
                f"{verdict(succeed >= 0.8)}"
            )
        if speed is not None:
            ratio = (speed[0] / speed[1]) / (speed[2] / speed[3])
            print(
                f"  diagnose time per failure vs grasp_handle <= 1.5×: {ratio:.2f}×  "
                f"{verdict(ratio <= 1.5)}"
            )
    print(f"\nTotal wall time: {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
