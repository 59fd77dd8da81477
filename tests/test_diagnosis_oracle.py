"""The fast Algorithm 1 (execmodel.core.diagnosis) against a plain per-sample oracle.

``run_algorithm_1`` skips unproductive search rounds, splits a round per parameter and draws order
statistics instead of samples. The project requires that it keeps the output
distribution of the published algorithm and that a test shows it against the plain one: this is
that test. :func:`oracle_run` below is Algorithm 1 as the paper states it, one sample after the
other, with no shortcut, and with relations, preconditions, M and disjoint groups of its own
(``tests/plain_handle_grasp.py``), not the product's. Both are run many times on handle-grasp
scenarios and compared with two-sample statistics:

* frequency of each relation in D, the updates' presence and the exhausted frequency: two-proportion
  z-test, a difference above ``Z_MAX`` = 4 pooled standard errors fails (two-sided p ~ 6e-5);
* the joint distribution of D (which relations together): chi-square contingency test;
* the number of expansions: difference of means above 4 standard errors, and a KS test;
* the falsifying updates X per parameter, among the runs that have one: KS test;
* what one run returns, taken together: the (D, expansions) pairs (chi-square), and X given D
  (presence and KS, per D pattern seen 20 times on both sides).

Besides, every single fast run must satisfy what Algorithm 1 guarantees of any run
(:func:`run_inconsistencies`: X's entries violate relations of D, D's diagnosed-true relations
have their X entry), and the stability wrapper must be, failure by failure and exactly, the plain
aggregate of the runs it made (:func:`oracle_aggregate`, the reported expansions a median).

Every p-value test fails below ``P_MIN`` = 1e-3. Seeds are fixed, so the test is deterministic. The
negative controls at the end show that the same statistics detect plausible mistakes (no conflict
rule, conflicts resolved once per round instead of per sample, first instead of smallest update,
each run given another run's X).
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import plain_handle_grasp as plain
import pytest
from execmodel.core.batch import FailureBatch
from execmodel.core.diagnosis import (
    CHUNK_CELLS,
    Diagnoses,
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
THRESHOLDS = {"eps": plain.EPS}
#: Columns of D: the product's relation order (names only; the oracle's relations, M, groups
#: and masks are its own, tests/plain_handle_grasp.py).
NAMES = LIBRARY.names
#: The paper's preconditions: the oracle's masks, and the product's own for the fast side.
REQUIRED, EXPECTED = plain.masks(plain.PAPER_PRECONDITIONS, NAMES)
PRODUCT_REQUIRED, PRODUCT_EXPECTED = PreconditionSet(PAPER_PRECONDITIONS).masks(LIBRARY)
N_PARAMETERS = 3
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
    n_par = N_PARAMETERS
    parameter_of = [plain.PARAMETER[name] for name in NAMES]
    diagnosed_true = (~expected).tolist()  # the value a diagnosed relation has
    groups = [[NAMES.index(name) for name in group] for group in plain.GROUPS]
    sigma = np.asarray(search.sigma, dtype=float)
    k_max = search.samples

    for round_ in range(search.max_expansions + 1):
        sigma_round = sigma * (1.0 + search.expansion) ** round_
        d = [False] * n_rel
        xs: list[float | None] = [None] * n_par
        samples = x[None, :] + sigma_round[None, :] * rng.standard_normal((k_max, n_par))
        # Evaluating the k_max samples in one call is only a faster spelling of evaluating them
        # one at a time: the loop below consumes them strictly in order.
        values = plain.relations(samples, half, NAMES)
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
    parameter's updates over the runs that found an accepted relation on it (and kept an update);
    the expansions are the median over the runs.
    """
    n_failures = len(runs.found) // n
    parameter_of = np.array([plain.PARAMETER[name] for name in NAMES])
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
        for p in range(N_PARAMETERS):
            on_p = accepted[f] & (parameter_of == p)
            values = [
                updates[i, p]
                for i in range(n)
                if found[i, on_p].any() and not np.isnan(updates[i, p])
            ]
            if values:
                falsifying[f, p] = x[p] + float(np.mean(values))
        # Diagnoses stores whole growths: a median between two counts is rounded down.
        expansions[f] = math.floor(np.median(runs.expansions[block]))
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
    #: Which relations are preconditions (their values the paper's); None: the paper's.
    required: tuple[bool, ...] | None = None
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
        """The oracle's precondition mask (its expected values: ``EXPECTED``)."""
        return REQUIRED if self.required is None else np.array(self.required, dtype=bool)

    def product_masks(self, n: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """``(required, expected)`` of the fast side, ``(n, n_relations)``: the product's own
        masks of the paper's preconditions (PreconditionSet.masks)."""
        required = (
            PRODUCT_REQUIRED if self.required is None else np.array(self.required, dtype=bool)
        )
        return np.tile(required, (n, 1)), np.tile(PRODUCT_EXPECTED, (n, 1))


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
    # 6. A handle 16 cm high, the gripper 6.5 cm above its centre (centered_along_z already
    #    violated): some rounds also reach above its top. Two patterns on one side of z whose
    #    relations cannot clash, drawn without a replay.
    "tall_off_centre": Scenario(
        x=(CENTRED_X, 0.0, 0.065), half=(0.015, 0.06, 0.08), sigma=(0.003, 0.012, 0.005)
    ),
    # 7. Small k_max: order effects and round skipping.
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
    return run_oracle(name, options, salt)


def run_oracle(name: str, options: OracleOptions, salt: int) -> RunResults:
    """The oracle's runs of a scenario, computed now (:func:`oracle_of` takes the samples
    made ahead when there are any)."""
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
            *s.product_masks(),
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


def _codes(found: np.ndarray) -> np.ndarray:
    """Integer code of each run's D (rows of bool)."""
    return found.astype(np.int64) @ (1 << np.arange(found.shape[1]))


def _keys_p(ca: np.ndarray, cb: np.ndarray) -> float:
    """Chi-square p-value of two samples of discrete keys, keys seen fewer than 10 times pooled."""
    keys, counts = np.unique(np.concatenate([ca, cb]), return_counts=True)
    common = keys[counts >= 10]
    table = [[np.sum(ca == k), np.sum(cb == k)] for k in common]
    rest = [np.sum(~np.isin(ca, common)), np.sum(~np.isin(cb, common))]
    if sum(rest):
        table.append(rest)
    if len(table) < 2:
        return 1.0
    return float(chi2_contingency(np.array(table).T)[1])


def _patterns_p(a: np.ndarray, b: np.ndarray) -> float:
    """Chi-square p-value of the joint D patterns (rows of bool), rare patterns pooled."""
    return _keys_p(_codes(a), _codes(b))


def _pattern_words(code: int) -> str:
    return "{" + ", ".join(n for j, n in enumerate(NAMES) if code >> j & 1) + "}"


def compare_runs(fast: RunResults, oracle: RunResults, joint: bool = True) -> list[str]:
    """Discrepancies between two samples of runs of Algorithm 1 (empty: consistent).

    The marginals (each relation in D, exhausted, expansions, each parameter's X), the joint
    distribution of D, and, with ``joint``, what a run returns taken together: the (D,
    expansions) pairs, and X given D (whether each parameter has an entry, and its value).
    """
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
        problems += _updates_differ(fast.updates[:, p_idx], oracle.updates[:, p_idx], pname)
    if joint:
        problems += _joint_differs(fast, oracle)
    return problems


def _updates_differ(a: np.ndarray, b: np.ndarray, what: str) -> list[str]:
    """Two samples of one parameter's X (NaN: no entry): how often it has one, and its value."""
    problems = []
    has_a, has_b = ~np.isnan(a), ~np.isnan(b)
    differ, z = _proportions_differ(has_a, has_b)
    if differ:
        problems.append(
            f"X has an entry for {what}: fast {has_a.mean():.3f} vs oracle "
            f"{has_b.mean():.3f} (z = {z:.1f})"
        )
    if has_a.sum() >= 20 and has_b.sum() >= 20:
        p = ks_2samp(a[has_a], b[has_b]).pvalue
        if p < P_MIN:
            problems.append(
                f"X[{what}] distribution differs (KS p = {p:.2g}; medians "
                f"{np.median(a[has_a]):.5f} vs {np.median(b[has_b]):.5f})"
            )
    return problems


def _joint_differs(fast: RunResults, oracle: RunResults) -> list[str]:
    """The (D, expansions) pairs, and X given D, of two samples of runs."""
    problems = []
    codes_f, codes_o = _codes(fast.found), _codes(oracle.found)
    width = int(max(fast.expansions.max(), oracle.expansions.max())) + 1
    p = _keys_p(codes_f * width + fast.expansions, codes_o * width + oracle.expansions)
    if p < P_MIN:
        problems.append(f"joint distribution of (D, expansions) differs (chi-square p = {p:.2g})")
    keys, counts_f = np.unique(codes_f, return_counts=True)
    for code, count in zip(keys, counts_f, strict=True):
        in_o = codes_o == code
        if count < 20 or in_o.sum() < 20 or code == 0:
            continue
        in_f = codes_f == code
        for p_idx, pname in enumerate(LIBRARY.parameter_names):
            problems += _updates_differ(
                fast.updates[in_f, p_idx],
                oracle.updates[in_o, p_idx],
                f"{pname} given D = {_pattern_words(int(code))}",
            )
    return problems


def run_inconsistencies(
    runs: RunResults,
    x: np.ndarray,
    half: np.ndarray,
    required: np.ndarray,
    max_expansions: int,
) -> list[str]:
    """What every single run of Algorithm 1 returns, whatever the draws (empty: all hold).

    With the oracle's relations (the paper's expected values, ``required`` preconditions):

    * X's entry for φ is an update whose point x + X_φ (φ changed alone) violates some
      preconditions on φ, all of them in D: the sample that set it added them to D, and
      nothing removed them since (removing relations of φ removes X_φ too);
    * where X has no entry for φ, D holds no relation of φ whose diagnosed value is true
      (relations enter D with an update; the conflict rule removes the update with the
      diagnosed-true relations of its groups, which on the handle-grasp library are all of
      φ's diagnosed-true relations in D), so D empty means X empty;
    * exhausted exactly when D is empty, and then after max_expansions growths.
    """
    problems = []
    parameter_of = np.array([plain.PARAMETER[name] for name in NAMES])
    diagnosed_true = required & ~EXPECTED
    found, updates = runs.found, runs.updates
    for p, pname in enumerate(LIBRARY.parameter_names):
        on_p = parameter_of == p
        has = ~np.isnan(updates[:, p])
        points = np.tile(x, (len(found), 1))
        points[has, p] += updates[has, p]
        violated = required & (plain.relations(points, half, NAMES) != EXPECTED) & on_p
        bad = has & (~violated.any(axis=1) | (violated & ~found).any(axis=1))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            problems.append(
                f"{bad.sum()} runs whose X[{pname}] is not a violation of D's relations on "
                f"{pname} (run {i}: X[{pname}] = {updates[i, p]!r} violates "
                f"{_pattern_words(int(_codes(violated[i : i + 1])[0]))}, D = "
                f"{_pattern_words(int(_codes(found[i : i + 1])[0]))})"
            )
        orphans = ~has & (found & diagnosed_true & on_p).any(axis=1)
        if orphans.any():
            problems.append(f"{orphans.sum()} runs with D's relations on {pname} but no X")
    empty = ~found.any(axis=1)
    if (empty != runs.exhausted).any():
        problems.append(f"{(empty != runs.exhausted).sum()} runs exhausted but D, or not but no D")
    if (runs.expansions[runs.exhausted] != max_expansions).any():
        problems.append("exhausted runs with fewer than max_expansions growths")
    if ((runs.expansions < 0) | (runs.expansions > max_expansions)).any():
        problems.append("expansions outside 0..max_expansions")
    return problems


def scenario_problems(name: str, fast: RunResults) -> list[str]:
    """``fast``'s runs of scenario ``name`` against Algorithm 1: each run on its own
    (:func:`run_inconsistencies`) and the sample against the oracle's (:func:`compare_runs`)."""
    s = SCENARIOS[name]
    problems = run_inconsistencies(fast, s.params, s.half_sizes, s.required_mask, s.max_expansions)
    return problems + compare_runs(fast, oracle_of(name))


# --------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_run_algorithm_1_matches_oracle(name: str) -> None:
    problems = scenario_problems(name, fast_of(name))
    assert not problems, f"{name}: " + "; ".join(problems)


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_oracle_run_is_consistent(name: str) -> None:
    """The per-run rules hold for Algorithm 1 as the paper states it (a check of the check)."""
    s = SCENARIOS[name]
    runs = oracle_of(name)
    problems = run_inconsistencies(runs, s.params, s.half_sizes, s.required_mask, s.max_expansions)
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
            np.concatenate([s.product_masks()[0] for s in scenarios]),
            np.concatenate([s.product_masks()[1] for s in scenarios]),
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
        problems += [f"{name}: {p}" for p in scenario_problems(name, mine)]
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
    tall = runs("tall_off_centre")
    assert tall.found[:, column("centered_along_z")].all() and not tall.exhausted.any()
    assert 0.1 < tall.found[:, column("above")].mean() < 0.5
    # Conflicts on y can empty D: the search continues with the next round.
    assert 0.2 < (runs("conflict_y").expansions > 0).mean() < 0.5
    assert (runs("conflict_y_k2").expansions > 0).mean() > 0.2


#: Scenarios of the stability wrapper: the last two have expansions spread over many values
#: within a failure (skewed: near_edges_k1 to the right, comfortable_bounded, capped at
#: max_expansions, to the left), so that the median of a failure's runs is not their mean.
AGGREGATED = (
    "near_edges_k10",
    "conflict_z_near_front",
    "mixed_k5",
    "near_edges_k1",
    "comfortable_bounded",
)
AGG_RUNS = 10
#: A smaller chunk for this test, so that 80 failures cross several chunk boundaries (the real
#: CHUNK_CELLS would need thousands of oracle runs): 320 runs of every search round.
AGG_CHUNK_RUNS = 320
AGG_FAILURES = AGG_CHUNK_RUNS // AGG_RUNS * 2 + 16
assert AGG_CHUNK_RUNS * 201 < CHUNK_CELLS


def aggregated_failures(name: str) -> int:
    """Failures of scenario ``name`` in the wrapper's tests: 80, or as many as the oracle's runs
    make (60 for a scenario of 600 runs, still across a chunk boundary)."""
    return min(AGG_FAILURES, SCENARIOS[name].runs // AGG_RUNS)


def aggregated_batch(name: str, n_failures: int) -> FailureBatch:
    """``n_failures`` copies of scenario ``name``'s failure, with the product's masks."""
    s = SCENARIOS[name]
    return FailureBatch(
        LIBRARY,
        np.tile(s.params, (n_failures, 1)),
        s.half_sizes,
        THRESHOLDS,
        *s.product_masks(n_failures),
    )


def _small_chunks(search: SearchParams, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(
        "execmodel.core.diagnosis.CHUNK_CELLS", AGG_CHUNK_RUNS * (search.max_expansions + 1)
    )


@pytest.mark.parametrize("name", AGGREGATED)
def test_diagnose_failures_matches_oracle(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The stability wrapper: accepted relations, support, x_f, expansions, exhausted runs.

    Each is the quantity ``Diagnoses`` reports (the expansions: a failure's median) against the
    same quantity of the oracle's runs, failure by failure.
    """
    s = SCENARIOS[name]
    search = s.search(runs=AGG_RUNS)
    _small_chunks(search, monkeypatch)
    n_failures = aggregated_failures(name)
    n_runs = AGG_RUNS * n_failures
    assert n_failures > AGG_CHUNK_RUNS // AGG_RUNS  # more than one chunk
    oracle_runs_ = oracle_of(name)
    oracle = oracle_aggregate(
        RunResults(*(getattr(oracle_runs_, f)[:n_runs] for f in RunResults.__dataclass_fields__)),
        s.params,
        AGG_RUNS,
        search.alpha,
    )
    fast = diagnose_failures(
        aggregated_batch(name, n_failures),
        search,
        FailureStreams.numbered(_seed(name, 3), n_failures),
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
            # x_f is x itself where no run kept an update: ties, as for the expansions.
            pvalue = ks_2samp(a, b, method="asymp").pvalue
            if pvalue < P_MIN:
                problems.append(
                    f"x_f[{pname}] (KS p = {pvalue:.2g}; means {a.mean():.5f} vs {b.mean():.5f})"
                )
    for key in ("expansions", "exhausted_runs"):
        a, b = getattr(fast, key), oracle[key]
        differ, z = _means_differ(a, b)
        if differ:
            problems.append(f"{key}: means {a.mean():.2f} vs {b.mean():.2f} (z = {z:.1f})")
        if np.ptp(np.concatenate([a, b])) > 0:
            pvalue = ks_2samp(a, b, method="asymp").pvalue
            if pvalue < P_MIN:
                problems.append(f"{key} distribution (KS p = {pvalue:.2g})")
    assert not problems, f"{name}: " + "; ".join(problems)


def wrapper_differences(diagnoses: Diagnoses, expected: dict) -> list[str]:
    """Where ``diagnose_failures``'s result is not ``oracle_aggregate`` of its runs."""
    problems = []
    for key in ("relations", "support", "expansions", "exhausted_runs"):
        got = getattr(diagnoses, key)
        wrong = np.flatnonzero((got != expected[key]).reshape(len(got), -1).any(axis=1))
        if len(wrong):
            i = int(wrong[0])
            problems.append(
                f"{key} of {len(wrong)} failures (failure {i}: {got[i]} vs {expected[key][i]})"
            )
    off = np.abs(diagnoses.falsifying - expected["falsifying"]).max(axis=1)
    if (off > 1e-12).any():
        problems.append(f"x_f of {(off > 1e-12).sum()} failures (by up to {off.max():.2g} m)")
    return problems


@pytest.mark.parametrize("name", AGGREGATED)
def test_diagnose_failures_aggregates_its_own_runs(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Failure by failure, exactly: the wrapper's result is the plain aggregate of the very runs
    it made (the failures' streams are theirs alone, so run_algorithm_1 on the whole batch
    makes the runs the wrapper made chunk by chunk): relations found in more than α of the
    runs, their support, x_f from each run's own X, the median expansions, exhausted runs."""
    s = SCENARIOS[name]
    search = s.search(runs=AGG_RUNS)
    _small_chunks(search, monkeypatch)
    n_failures = aggregated_failures(name)
    batch = aggregated_batch(name, n_failures)
    streams = FailureStreams.numbered(_seed(name, 5), n_failures)
    runs = run_algorithm_1(batch, search, streams.pool())
    expected = oracle_aggregate(runs, s.params, AGG_RUNS, search.alpha)
    problems = wrapper_differences(diagnose_failures(batch, search, streams), expected)
    assert not problems, f"{name}: " + "; ".join(problems)
    # What makes the test strict here: runs of a failure disagree, and so would their mean.
    by_failure = runs.expansions.reshape(n_failures, AGG_RUNS)
    if name in ("near_edges_k1", "comfortable_bounded"):
        means = np.floor(by_failure.mean(axis=1))
        assert (means != expected["expansions"]).mean() > 0.2


def permuted_updates(runs: RunResults, n: int, seed: int) -> RunResults:
    """``runs`` with X shuffled among the runs of each failure (groups of ``n`` runs): each run
    keeps its D and expansions but gets another run's X."""
    rng = np.random.default_rng(seed)
    order = np.concatenate([start + rng.permutation(n) for start in range(0, len(runs.found), n)])
    return RunResults(runs.found, runs.updates[order], runs.expansions, runs.exhausted)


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


#: Scenarios whose runs differ in D, so that another run's X tells.
PERMUTED = ["small_box_near_edges", "mixed_k5", "conflict_y", "conflict_z"]


@pytest.mark.parametrize("name", PERMUTED)
def test_comparison_detects_x_from_another_run(name: str) -> None:
    """Each run handed another run's X (of the same failure): the marginals cannot tell, the
    per-run rules and the joint statistics each can."""
    s = SCENARIOS[name]
    shuffled = permuted_updates(fast_of(name), s.runs, seed=6)
    assert not compare_runs(shuffled, oracle_of(name), joint=False)
    assert run_inconsistencies(shuffled, s.params, s.half_sizes, s.required_mask, s.max_expansions)
    assert compare_runs(shuffled, oracle_of(name))


def test_comparison_detects_expansions_from_another_run() -> None:
    """Each run handed another run's search length (expansions, exhausted): the marginals
    cannot tell, the (D, expansions) pairs can (a run found nothing exactly when it ran out)."""
    name = "comfortable_bounded"
    runs = fast_of(name)
    order = np.random.default_rng(8).permutation(len(runs.found))
    shuffled = RunResults(runs.found, runs.updates, runs.expansions[order], runs.exhausted[order])
    assert not compare_runs(shuffled, oracle_of(name), joint=False)
    assert any("(D, expansions)" in p for p in compare_runs(shuffled, oracle_of(name)))


@pytest.mark.parametrize("name", ["mixed_k5", "near_edges_k10"])
def test_wrapper_check_detects_x_from_another_run(name: str) -> None:
    """x_f made of other runs' X (of the same failure) is not the aggregate of the runs."""
    s = SCENARIOS[name]
    search = s.search(runs=AGG_RUNS)
    batch = aggregated_batch(name, 40)
    streams = FailureStreams.numbered(_seed(name, 5), 40)
    runs = run_algorithm_1(batch, search, streams.pool())
    shuffled = oracle_aggregate(
        permuted_updates(runs, AGG_RUNS, seed=7), s.params, AGG_RUNS, search.alpha
    )
    problems = wrapper_differences(diagnose_failures(batch, search, streams), shuffled)
    assert problems and all(p.startswith("x_f") for p in problems)


# --------------------------------------------------------------------------------------------
# The oracle samples: committed, or made ahead in a process of their own.
# --------------------------------------------------------------------------------------------

#: Every ``oracle_of`` call of the tests above: (scenario, options, salt).
ORACLE_CALLS = (
    [(name, OracleOptions(), 1) for name in SCENARIOS]
    + [(name, options, 4) for options, name in WRONG_ALGORITHMS]
    + [(name, OracleOptions(), 4) for name in SECOND_SAMPLES]
)
FIELDS = ("found", "updates", "expansions", "exhausted")
#: The oracle's samples of ORACLE_CALLS, made by ``python tests/test_diagnosis_oracle.py
#: tests/fixtures/oracle_samples.npz`` (about 20 s of pure Python), with the key of what made
#: them (:func:`oracle_key`). While the key is current the suite reads them instead of running
#: the oracle again; when it is not, the oracle runs in the background as before and
#: ``test_the_committed_oracle_samples_are_current`` says to make them again.
COMMITTED_SAMPLES = Path(__file__).parent / "fixtures" / "oracle_samples.npz"
#: The call the committed file is checked against by running the oracle here: a cheap one
#: (0.1 s; the comfortable scenario takes 2 s) whose search conflicts and expands.
SPOT_CHECK = ("conflict_y_k2", OracleOptions(), 1)


def oracle_key() -> str:
    """SHA-256 of everything the oracle's samples depend on: this module and the plain
    relations (their code, scenarios, seeds and options), the product's relation order (the
    columns of D) and every scenario's search parameters (with the product's defaults)."""
    digest = hashlib.sha256()
    for path in (Path(__file__), Path(plain.__file__)):
        digest.update(path.read_bytes())
    digest.update(repr(NAMES).encode())
    for name, options, salt in ORACLE_CALLS:
        digest.update(repr((name, options, salt, SCENARIOS[name].search())).encode())
    return digest.hexdigest()


def committed_samples() -> Path | None:
    """The committed samples when they are those of the oracle as it is, else None."""
    if not COMMITTED_SAMPLES.exists():
        return None
    with np.load(COMMITTED_SAMPLES) as saved:
        return COMMITTED_SAMPLES if str(saved["key"]) == oracle_key() else None


def save_oracle_samples(path: str) -> None:
    """``python tests/test_diagnosis_oracle.py OUT.npz``: every oracle sample of the tests."""
    arrays = {"key": np.array(oracle_key())}
    for i, call in enumerate(ORACLE_CALLS):
        runs = oracle_of(*call)
        arrays |= {f"{i}.{field}": getattr(runs, field) for field in FIELDS}
    np.savez_compressed(path, **arrays)


@pytest.fixture(scope="module", autouse=True)
def _oracle_samples_made_ahead(oracle_samples) -> None:
    path = committed_samples() or oracle_samples()
    if path is not None:
        with np.load(path) as saved:
            for i, call in enumerate(ORACLE_CALLS):
                _PRECOMPUTED[call] = RunResults(*(saved[f"{i}.{field}"] for field in FIELDS))
    oracle_of.cache_clear()
    yield
    _PRECOMPUTED.clear()


def test_the_committed_oracle_samples_are_current() -> None:
    """The committed samples are the oracle's: made by this module as it is (its key), and
    one call run here again gives them bit for bit (the oracle is deterministic, and numpy's
    streams are those that made the file)."""
    assert committed_samples() is not None, (
        "tests/fixtures/oracle_samples.npz is not the oracle's as it is now: make it again with "
        "python tests/test_diagnosis_oracle.py tests/fixtures/oracle_samples.npz"
    )
    again = run_oracle(*SPOT_CHECK)
    with np.load(COMMITTED_SAMPLES) as saved:
        i = ORACLE_CALLS.index(SPOT_CHECK)
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(again, field), saved[f"{i}.{field}"])


if __name__ == "__main__":
    import sys

    save_oracle_samples(sys.argv[1])
