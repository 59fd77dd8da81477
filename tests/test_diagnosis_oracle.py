"""The fast Algorithm 1 (execmodel.core.diagnosis) against a plain per-sample oracle.

``run_algorithm_1`` skips unproductive search rounds, splits a round per parameter and draws order
statistics instead of samples. The project requires that it keeps the output
distribution of the published algorithm and that a test shows it against the plain one: this is
that test. :func:`oracle_run` below is Algorithm 1 as the paper states it, one sample after the
other, with no shortcut; both are run many times on handle-grasp scenarios and compared with
two-sample statistics:

* frequency of each relation in D, the updates' presence and the exhausted frequency: two-proportion
  z-test, a difference above ``Z_MAX`` = 4 pooled standard errors fails (two-sided p ~ 6e-5);
* the joint distribution of D (which relations together): chi-square contingency test;
* the number of expansions: difference of means above 4 standard errors, and a KS test;
* the falsifying updates X per parameter, among the runs that have one: KS test.

Every p-value test fails below ``P_MIN`` = 1e-3. Seeds are fixed, so the test is deterministic. The
negative controls at the end show that the same statistics detect plausible mistakes (no conflict
rule, conflicts resolved once per round instead of per sample, first instead of smallest update).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from execmodel.core.batch import FailureBatch
from execmodel.core.diagnosis import (
    CHUNK_CELLS,
    RunResults,
    SearchParams,
    diagnose_failures,
    run_algorithm_1,
)
from execmodel.core.handle_grasp import HANDLE_GRASP, PAPER_PRECONDITIONS
from execmodel.core.preconditions import PreconditionSet
from execmodel.core.streams import FailureStreams
from scipy.stats import chi2_contingency, ks_2samp

LIBRARY = HANDLE_GRASP
THRESHOLDS = {"eps": 0.05}
REQUIRED, EXPECTED = PreconditionSet(PAPER_PRECONDITIONS).masks(LIBRARY)
NAMES = LIBRARY.names
#: Half sizes of a 3 cm deep, 12 cm wide, 2 cm high handle box (x, y, z), metres.
HALF = np.array([0.015, 0.06, 0.01])
#: 10% of the box size per axis.
SIGMA = (0.003, 0.012, 0.002)
FRONT = -HALF[0]  # x of the box's front face (relative to its centre)

Z_MAX = 4.0
P_MIN = 1e-3


# --------------------------------------------------------------------------------------------
# The oracle: Algorithm 1 as the paper states it.
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OracleOptions:
    """Switches for the negative controls; the defaults are Algorithm 1."""

    conflicts: bool = True  # apply the disjoint-group rule
    per_sample: bool = True  # apply it after every sample (False: once, after the round)
    smallest_update: bool = True  # X keeps the smallest update (False: the first one)


def oracle_run(
    x: np.ndarray,
    half: np.ndarray,
    required: np.ndarray,
    expected: np.ndarray,
    search: SearchParams,
    rng: np.random.Generator,
    options: OracleOptions = OracleOptions(),  # noqa: B008 (frozen, immutable)
) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """One run of Algorithm 1: ``(D, X, expansions, exhausted)``.

    ``D`` is ``(n_relations,)`` bool, ``X`` ``(n_parameters,)`` with NaN where X has no entry.
    ``expansions`` is the number of growths of Σ before D became non-empty; a run that is still
    empty after the round with Σ (1 + r)^max_expansions is exhausted (D empty, X empty,
    expansions = max_expansions, the growths it made).
    """
    n_rel = len(NAMES)
    n_par = LIBRARY.n_parameters
    parameter_of = LIBRARY.relation_parameters.tolist()
    diagnosed_true = (~expected).tolist()  # the value a diagnosed relation has
    groups = [[LIBRARY.index(name) for name in group] for group in LIBRARY.disjoint_groups]
    sigma = np.asarray(search.sigma, dtype=float)
    k_max = search.samples

    for round_ in range(search.max_expansions + 1):
        sigma_round = sigma * (1.0 + search.expansion) ** round_
        d = [False] * n_rel
        xs: list[float | None] = [None] * n_par
        samples = x[None, :] + sigma_round[None, :] * rng.standard_normal((k_max, n_par))
        # Evaluating the k_max samples in one call is only a faster spelling of evaluating them
        # one at a time: the loop below consumes them strictly in order.
        values = LIBRARY.evaluate(samples, np.broadcast_to(half, samples.shape), THRESHOLDS)
        candidates = (required[None, :] & (values != expected[None, :])).tolist()
        updates = (samples - x[None, :]).tolist()
        for k in range(k_max):
            c = candidates[k]
            if not any(c):
                continue  # C is empty: D and X stay as they are, no conflict can appear
            touched = set()
            for j in range(n_rel):
                if c[j]:
                    d[j] = True
                    touched.add(parameter_of[j])
            for phi in touched:
                update = updates[k][phi]
                current = xs[phi]
                if current is None or (options.smallest_update and abs(update) < abs(current)):
                    xs[phi] = update
            if options.conflicts and options.per_sample:
                _resolve_conflicts(d, xs, groups, diagnosed_true, parameter_of)
        if options.conflicts and not options.per_sample:
            _resolve_conflicts(d, xs, groups, diagnosed_true, parameter_of)
        if any(d):
            return (
                np.array(d),
                np.array([np.nan if v is None else v for v in xs]),
                round_,
                False,
            )
    return np.zeros(n_rel, dtype=bool), np.full(n_par, np.nan), search.max_expansions, True


def _resolve_conflicts(d, xs, groups, diagnosed_true, parameter_of) -> None:
    """Every disjoint group with >= 2 relations of D whose diagnosed value is true loses them,
    and their parameter loses its X entry. Groups are judged on D before any removal."""
    removed = set()
    for group in groups:
        true_in_d = [j for j in group if d[j] and diagnosed_true[j]]
        if len(true_in_d) >= 2:
            removed.update(true_in_d)
    for j in removed:
        d[j] = False
        xs[parameter_of[j]] = None


def oracle_runs(
    x: np.ndarray,
    half: np.ndarray,
    required: np.ndarray,
    expected: np.ndarray,
    search: SearchParams,
    n_runs: int,
    seed: int,
    options: OracleOptions = OracleOptions(),  # noqa: B008
) -> RunResults:
    rng = np.random.default_rng(seed)
    out = [oracle_run(x, half, required, expected, search, rng, options) for _ in range(n_runs)]
    return RunResults(
        found=np.stack([o[0] for o in out]),
        updates=np.stack([o[1] for o in out]),
        expansions=np.array([o[2] for o in out], dtype=np.int64),
        exhausted=np.array([o[3] for o in out], dtype=bool),
    )


def oracle_aggregate(runs: RunResults, x: np.ndarray, n: int, alpha: float) -> dict:
    """The stability wrapper over groups of ``n`` consecutive oracle runs (one failure each):
    relations found in more than α of the runs; x_f per parameter is x plus the mean of that
    parameter's updates over the runs that found an accepted relation on it (and kept an update).
    """
    n_failures = len(runs.found) // n
    parameter_of = LIBRARY.relation_parameters
    support = np.zeros((n_failures, len(NAMES)))
    accepted = np.zeros((n_failures, len(NAMES)), dtype=bool)
    falsifying = np.tile(x, (n_failures, 1)).astype(float)
    expansions = np.zeros(n_failures)
    exhausted = np.zeros(n_failures)
    for f in range(n_failures):
        block = slice(f * n, (f + 1) * n)
        found, updates = runs.found[block], runs.updates[block]
        support[f] = found.mean(axis=0)
        accepted[f] = support[f] > alpha
        for p in range(LIBRARY.n_parameters):
            on_p = accepted[f] & (parameter_of == p)
            values = [
                updates[i, p]
                for i in range(n)
                if found[i, on_p].any() and not np.isnan(updates[i, p])
            ]
            if values:
                falsifying[f, p] = x[p] + float(np.mean(values))
        expansions[f] = np.median(runs.expansions[block])
        exhausted[f] = runs.exhausted[block].sum()
    return {
        "relations": accepted,
        "support": support,
        "falsifying": falsifying,
        "expansions": expansions,
        "exhausted_runs": exhausted,
    }


def test_oracle_by_hand() -> None:
    """The oracle itself on cases whose answer is known without statistics."""
    rng = np.random.default_rng(0)
    # Far in front: every sample violates far_in_front_of_x only.
    x = np.array([FRONT - 0.08, 0.0, 0.0])
    d, xs, e, ex = oracle_run(x, HALF, REQUIRED, EXPECTED, SearchParams(sigma=SIGMA), rng)
    assert [NAMES[j] for j in np.flatnonzero(d)] == ["far_in_front_of_x"]
    assert e == 0 and not ex and np.isnan(xs[1:]).all() and abs(xs[0]) < 0.003
    # Nothing required: exhausted after max_expansions growths.
    none = np.zeros_like(REQUIRED)
    d, xs, e, ex = oracle_run(
        x, HALF, none, EXPECTED, SearchParams(sigma=SIGMA, max_expansions=3), rng
    )
    assert not d.any() and np.isnan(xs).all() and e == 3 and ex
    # Conflict rule: a huge z spread finds above and below and resolves them sample by sample;
    # centered_along_z (diagnosed false) is never removed.
    x = np.array([FRONT - 0.025, 0.0, 0.0])
    search = SearchParams(sigma=(1e-4, 1e-4, 1.0), samples=50)
    for _ in range(20):
        d, xs, e, ex = oracle_run(x, HALF, REQUIRED, EXPECTED, search, rng)
        assert d[LIBRARY.index("centered_along_z")]
        assert not (d[LIBRARY.index("above")] and d[LIBRARY.index("below")])


# --------------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Scenario:
    x: tuple[float, float, float]
    sigma: tuple[float, float, float] = SIGMA
    samples: int = 200
    expansion: float = 0.05
    max_expansions: int = 200
    runs: int = 1000
    required: tuple[bool, ...] = field(default=tuple(REQUIRED.tolist()))
    half: tuple[float, float, float] = tuple(HALF.tolist())

    def search(self, runs: int | None = None) -> SearchParams:
        return SearchParams(
            sigma=self.sigma,
            samples=self.samples,
            expansion=self.expansion,
            max_expansions=self.max_expansions,
            runs=self.runs if runs is None else runs,
        )

    @property
    def params(self) -> np.ndarray:
        return np.array(self.x, dtype=float)

    @property
    def half_sizes(self) -> np.ndarray:
        return np.array(self.half, dtype=float)

    @property
    def required_mask(self) -> np.ndarray:
        return np.array(self.required, dtype=bool)


CENTRED_X = FRONT - 0.025  # 2.5 cm in front of the front face: inside (-0.065, -0.015)

SCENARIOS: dict[str, Scenario] = {
    # 1. 8 cm in front of the front face: far_in_front_of_x already violated.
    "far_in_front": Scenario(x=(FRONT - 0.08, 0.0, 0.0)),
    # 2. 2 cm below the bottom at a proper x: below + centered_along_z already violated.
    "below": Scenario(x=(CENTRED_X, 0.0, -HALF[2] - 0.02)),
    # 3. Inside, but 5 mm from the front face, 1 cm from the left end, 2 mm from the top.
    "near_edges": Scenario(x=(FRONT - 0.005, HALF[1] - 0.01, HALF[2] - 0.002)),
    # ... and the same on a smaller box (8 mm from its front face, 5 mm from its right end).
    "small_box_near_edges": Scenario(
        x=(-0.01 - 0.008, -0.04 + 0.005, 0.0), half=(0.01, 0.04, 0.008), runs=600
    ),
    "near_edges_k10": Scenario(x=(FRONT - 0.005, HALF[1] - 0.01, HALF[2] - 0.002), samples=10),
    # 4. Comfortably inside with half the anchor Σ: about 20-28 expansions.
    "comfortable": Scenario(x=(CENTRED_X, 0.0, 0.0), sigma=(0.0015, 0.006, 0.001), runs=600),
    "comfortable_bounded": Scenario(
        x=(CENTRED_X, 0.0, 0.0), sigma=(0.0015, 0.006, 0.001), max_expansions=22, runs=600
    ),
    "nothing_required": Scenario(
        x=(CENTRED_X, 0.0, 0.0), max_expansions=5, runs=200, required=(False,) * len(NAMES)
    ),
    # 5. Conflicts: σ_z twice the handle height (above/below found and removed in one round;
    #    centered_along_z stays), and a wide σ_y, whose conflicts can empty D.
    "conflict_z": Scenario(x=(CENTRED_X, 0.0, 0.0), sigma=(0.003, 0.012, 0.02)),
    "conflict_z_near_front": Scenario(x=(FRONT - 0.005, 0.0, 0.0), sigma=(0.003, 0.012, 0.02)),
    "conflict_y": Scenario(x=(CENTRED_X, 0.0, 0.0), sigma=(0.003, 0.1, 0.002)),
    # 6. Small k_max: order effects and round skipping.
    "conflict_y_k2": Scenario(x=(CENTRED_X, 0.0, 0.0), sigma=(0.003, 0.1, 0.002), samples=2),
    "near_edges_k1": Scenario(
        x=(FRONT - 0.005, HALF[1] - 0.01, HALF[2] - 0.002), samples=1, runs=2000
    ),
    "mixed_k5": Scenario(
        x=(FRONT - 0.01, 0.0, 0.0), sigma=(0.02, 0.05, 0.004), samples=5, runs=2000
    ),
}

#: Scenarios with the same search parameters, diagnosed together as several failures.
BATCH = ("far_in_front", "below", "near_edges", "small_box_near_edges")


def _seed(name: str, salt: int) -> int:
    return (sum((i + 1) * ord(ch) for i, ch in enumerate(name)) * 7919 + salt) % (2**31)


#: Oracle samples made before the module's tests run, by a process of its own (see
#: tests/conftest.py and ``__main__`` below): the same calls, seeds and results as here.
_PRECOMPUTED: dict[tuple[str, OracleOptions, int], RunResults] = {}


@functools.cache
def oracle_of(
    name: str,
    options: OracleOptions = OracleOptions(),  # noqa: B008
    salt: int = 1,
) -> RunResults:
    if (name, options, salt) in _PRECOMPUTED:
        return _PRECOMPUTED[name, options, salt]
    s = SCENARIOS[name]
    return oracle_runs(
        s.params,
        s.half_sizes,
        s.required_mask,
        EXPECTED,
        s.search(),
        s.runs,
        _seed(name, salt),
        options,
    )


@functools.cache
def fast_of(name: str) -> RunResults:
    s = SCENARIOS[name]
    return run_algorithm_1(
        FailureBatch(
            LIBRARY,
            s.params[None, :],
            s.half_sizes[None, :],
            THRESHOLDS,
            s.required_mask[None, :],
            EXPECTED[None, :],
        ),
        s.search(),
        FailureStreams.numbered(_seed(name, 2), 1).pool(),
    )


# --------------------------------------------------------------------------------------------
# Two-sample comparison
# --------------------------------------------------------------------------------------------


def _proportions_differ(a: np.ndarray, b: np.ndarray) -> tuple[bool, float]:
    """Two-proportion z-test with the pooled standard error: (differ, z)."""
    n1, n2 = len(a), len(b)
    p1, p2 = a.mean(), b.mean()
    pooled = (a.sum() + b.sum()) / (n1 + n2)
    se = math.sqrt(pooled * (1 - pooled) * (1 / n1 + 1 / n2))
    if se == 0:
        return bool(p1 != p2), 0.0 if p1 == p2 else math.inf
    z = abs(p1 - p2) / se
    return z > Z_MAX, z


def _means_differ(a: np.ndarray, b: np.ndarray) -> tuple[bool, float]:
    """Difference of means against its standard error (Welch): (differ, z)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    se = math.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
    if se == 0:
        return bool(a.mean() != b.mean()), 0.0 if a.mean() == b.mean() else math.inf
    z = abs(a.mean() - b.mean()) / se
    return z > Z_MAX, z


def _patterns_p(a: np.ndarray, b: np.ndarray) -> float:
    """Chi-square p-value of the joint D patterns (rows of bool), rare patterns pooled."""
    weights = 1 << np.arange(a.shape[1])
    ca, cb = a.astype(np.int64) @ weights, b.astype(np.int64) @ weights
    keys, counts = np.unique(np.concatenate([ca, cb]), return_counts=True)
    common = keys[counts >= 10]
    table = [[np.sum(ca == k), np.sum(cb == k)] for k in common]
    rest = [np.sum(~np.isin(ca, common)), np.sum(~np.isin(cb, common))]
    if sum(rest):
        table.append(rest)
    if len(table) < 2:
        return 1.0
    return float(chi2_contingency(np.array(table).T)[1])


def compare_runs(fast: RunResults, oracle: RunResults) -> list[str]:
    """Discrepancies between two samples of runs of Algorithm 1 (empty: consistent)."""
    problems = []
    for j, name in enumerate(NAMES):
        differ, z = _proportions_differ(fast.found[:, j], oracle.found[:, j])
        if differ:
            problems.append(
                f"{name} in D: fast {fast.found[:, j].mean():.3f} vs oracle "
                f"{oracle.found[:, j].mean():.3f} (z = {z:.1f})"
            )
    p = _patterns_p(fast.found, oracle.found)
    if p < P_MIN:
        problems.append(f"joint distribution of D differs (chi-square p = {p:.2g})")
    differ, z = _proportions_differ(fast.exhausted, oracle.exhausted)
    if differ:
        problems.append(
            f"exhausted: fast {fast.exhausted.mean():.3f} vs oracle "
            f"{oracle.exhausted.mean():.3f} (z = {z:.1f})"
        )
    differ, z = _means_differ(fast.expansions, oracle.expansions)
    if differ:
        problems.append(
            f"mean expansions: fast {fast.expansions.mean():.2f} vs oracle "
            f"{oracle.expansions.mean():.2f} (z = {z:.1f})"
        )
    if np.ptp(np.concatenate([fast.expansions, oracle.expansions])) > 0:
        # Discrete values: the asymptotic KS test is conservative with ties.
        p = ks_2samp(fast.expansions, oracle.expansions, method="asymp").pvalue
        if p < P_MIN:
            problems.append(f"expansions distribution differs (KS p = {p:.2g})")
    for p_idx, pname in enumerate(LIBRARY.parameter_names):
        has_f = ~np.isnan(fast.updates[:, p_idx])
        has_o = ~np.isnan(oracle.updates[:, p_idx])
        differ, z = _proportions_differ(has_f, has_o)
        if differ:
            problems.append(
                f"X has an entry for {pname}: fast {has_f.mean():.3f} vs oracle "
                f"{has_o.mean():.3f} (z = {z:.1f})"
            )
        if has_f.sum() >= 20 and has_o.sum() >= 20:
            a, b = fast.updates[has_f, p_idx], oracle.updates[has_o, p_idx]
            p = ks_2samp(a, b).pvalue
            if p < P_MIN:
                problems.append(
                    f"X[{pname}] distribution differs (KS p = {p:.2g}; medians "
                    f"{np.median(a):.5f} vs {np.median(b):.5f})"
                )
    return problems


# --------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_run_algorithm_1_matches_oracle(name: str) -> None:
    problems = compare_runs(fast_of(name), oracle_of(name))
    assert not problems, f"{name}: " + "; ".join(problems)


def test_batched_failures_match_oracle() -> None:
    """Several failures in one call (one Σ): each failure's runs match its own oracle."""
    scenarios = [SCENARIOS[name] for name in BATCH]
    n = min(s.runs for s in scenarios)
    fast = run_algorithm_1(
        FailureBatch(
            LIBRARY,
            np.stack([s.params for s in scenarios]),
            np.stack([s.half_sizes for s in scenarios]),
            THRESHOLDS,
            np.stack([s.required_mask for s in scenarios]),
            np.tile(EXPECTED, (len(scenarios), 1)),
        ),
        scenarios[0].search(runs=n),
        FailureStreams.numbered(12345, len(scenarios)).pool(),
    )
    problems = []
    for i, name in enumerate(BATCH):
        rows = slice(i * n, (i + 1) * n)
        mine = RunResults(
            fast.found[rows], fast.updates[rows], fast.expansions[rows], fast.exhausted[rows]
        )
        problems += [f"{name}: {p}" for p in compare_runs(mine, oracle_of(name))]
    assert not problems, "; ".join(problems)


@pytest.mark.parametrize("source", ["oracle", "fast"])
def test_scenario_expectations(source: str) -> None:
    """What the scenarios are meant to exercise actually happens (in both implementations)."""

    def runs(name: str) -> RunResults:
        return oracle_of(name) if source == "oracle" else fast_of(name)

    def column(name: str) -> int:
        return LIBRARY.index(name)

    assert runs("far_in_front").found[:, column("far_in_front_of_x")].all()
    assert runs("below").found[:, [column("below"), column("centered_along_z")]].all()
    edges = runs("near_edges")
    assert (~np.isnan(edges.updates)).mean(axis=0).min() > 0.9  # all three axes contribute
    comfortable = runs("comfortable")
    assert comfortable.expansions.mean() > 10 and not comfortable.exhausted.any()
    assert 0.1 < runs("comfortable_bounded").exhausted.mean() < 0.9
    nothing = runs("nothing_required")
    assert nothing.exhausted.all() and (nothing.expansions == 5).all()
    assert not nothing.found.any() and np.isnan(nothing.updates).all()
    # Conflicts on z: centered_along_z (diagnosed false) always stays; above and below are
    # often both removed (a Markov chain over {none, above, below}: about 1/3 of the time).
    z = runs("conflict_z")
    assert z.found[:, column("centered_along_z")].all()
    assert not (z.found[:, column("above")] & z.found[:, column("below")]).any()
    neither = 1 - z.found[:, [column("above"), column("below")]].any(axis=1).mean()
    assert 0.2 < neither < 0.5
    # Conflicts on y can empty D: the search continues with the next round.
    assert 0.2 < (runs("conflict_y").expansions > 0).mean() < 0.5
    assert (runs("conflict_y_k2").expansions > 0).mean() > 0.2


AGGREGATED = ("near_edges_k10", "conflict_z_near_front", "mixed_k5")
AGG_RUNS = 10
#: A smaller chunk for this test, so that 80 failures cross several chunk boundaries (the real
#: CHUNK_CELLS would need thousands of oracle runs): 320 runs of every search round.
AGG_CHUNK_RUNS = 320
AGG_FAILURES = AGG_CHUNK_RUNS // AGG_RUNS * 2 + 16
assert AGG_CHUNK_RUNS * 201 < CHUNK_CELLS


@pytest.mark.parametrize("name", AGGREGATED)
def test_diagnose_failures_matches_oracle(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The stability wrapper: accepted relations, support, x_f, expansions, exhausted runs."""
    s = SCENARIOS[name]
    search = s.search(runs=AGG_RUNS)
    chunk_cells = AGG_CHUNK_RUNS * (search.max_expansions + 1)
    monkeypatch.setattr("execmodel.core.diagnosis.CHUNK_CELLS", chunk_cells)
    n_runs = AGG_RUNS * AGG_FAILURES
    assert s.runs >= n_runs
    oracle_runs_ = oracle_of(name)
    oracle = oracle_aggregate(
        RunResults(*(getattr(oracle_runs_, f)[:n_runs] for f in RunResults.__dataclass_fields__)),
        s.params,
        AGG_RUNS,
        search.alpha,
    )
    fast = diagnose_failures(
        FailureBatch(
            LIBRARY,
            np.tile(s.params, (AGG_FAILURES, 1)),
            s.half_sizes,
            THRESHOLDS,
            s.required_mask,
            EXPECTED,
        ),
        search,
        FailureStreams.numbered(_seed(name, 3), AGG_FAILURES),
    )
    problems = []
    for j, rel in enumerate(NAMES):
        differ, z = _proportions_differ(fast.relations[:, j], oracle["relations"][:, j])
        if differ:
            problems.append(f"{rel} accepted (z = {z:.1f})")
        differ, z = _means_differ(fast.support[:, j], oracle["support"][:, j])
        if differ:
            problems.append(f"{rel} support (z = {z:.1f})")
    for p, pname in enumerate(LIBRARY.parameter_names):
        a, b = fast.falsifying[:, p], oracle["falsifying"][:, p]
        if np.ptp(np.concatenate([a, b])) > 0:
            pvalue = ks_2samp(a, b).pvalue
            if pvalue < P_MIN:
                problems.append(
                    f"x_f[{pname}] (KS p = {pvalue:.2g}; means {a.mean():.5f} vs {b.mean():.5f})"
                )
    for key in ("expansions", "exhausted_runs"):
        differ, z = _means_differ(getattr(fast, key), oracle[key])
        if differ:
            problems.append(f"{key} (z = {z:.1f})")
    assert not problems, f"{name}: " + "; ".join(problems)


# Negative controls: the comparison must detect plausible departures from Algorithm 1.


WRONG_ALGORITHMS = [
    (OracleOptions(conflicts=False), "conflict_z"),
    (OracleOptions(per_sample=False), "conflict_z"),
    (OracleOptions(conflicts=False), "conflict_y_k2"),
    (OracleOptions(smallest_update=False), "near_edges_k10"),
]
SECOND_SAMPLES = ["conflict_z", "conflict_y_k2", "near_edges_k10"]


@pytest.mark.parametrize(
    ("options", "name"),
    WRONG_ALGORITHMS,
    ids=["no-conflict-rule", "conflicts-once-per-round", "no-conflict-small-k", "first-update"],
)
def test_comparison_detects_wrong_algorithm(options: OracleOptions, name: str) -> None:
    assert compare_runs(oracle_of(name, options, salt=4), oracle_of(name))


@pytest.mark.parametrize("name", SECOND_SAMPLES)
def test_comparison_accepts_the_oracle_itself(name: str) -> None:
    """The other side of the controls: two independent oracle samples are not told apart."""
    assert not compare_runs(oracle_of(name, salt=4), oracle_of(name))


# --------------------------------------------------------------------------------------------
# The oracle samples, made ahead in a process of their own.
# --------------------------------------------------------------------------------------------

#: Every ``oracle_of`` call of the tests above: (scenario, options, salt).
ORACLE_CALLS = (
    [(name, OracleOptions(), 1) for name in SCENARIOS]
    + [(name, options, 4) for options, name in WRONG_ALGORITHMS]
    + [(name, OracleOptions(), 4) for name in SECOND_SAMPLES]
)
FIELDS = ("found", "updates", "expansions", "exhausted")


def save_oracle_samples(path: str) -> None:
    """``python tests/test_diagnosis_oracle.py OUT.npz``: every oracle sample of the tests."""
    arrays = {}
    for i, call in enumerate(ORACLE_CALLS):
        runs = oracle_of(*call)
        arrays |= {f"{i}.{field}": getattr(runs, field) for field in FIELDS}
    np.savez(path, **arrays)


@pytest.fixture(scope="module", autouse=True)
def _oracle_samples_made_ahead(oracle_samples) -> None:
    path = oracle_samples()
    if path is not None:
        with np.load(path) as saved:
            for i, call in enumerate(ORACLE_CALLS):
                _PRECOMPUTED[call] = RunResults(*(saved[f"{i}.{field}"] for field in FIELDS))
    oracle_of.cache_clear()
    yield
    _PRECOMPUTED.clear()


if __name__ == "__main__":
    import sys

    save_oracle_samples(sys.argv[1])
