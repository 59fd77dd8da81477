"""Per-failure random streams: a failure's draws depend on the seed and its episode id alone."""

from __future__ import annotations

import numpy as np
import pytest
from execmodel.core.batch import FailureBatch
from execmodel.core.correction import CorrectionParams, correct_failures
from execmodel.core.diagnosis import diagnose_failures
from execmodel.core.handle_grasp import HANDLE_GRASP, PAPER_PRECONDITIONS
from execmodel.core.preconditions import PreconditionSet
from execmodel.core.settings import SearchParams
from execmodel.core.streams import FailureStreams, UniformPool
from hypothesis import given, settings
from hypothesis import strategies as st

HALF = np.array([0.015, 0.06, 0.01])
EPS = {"eps": 0.05}
REQUIRED, EXPECTED = PreconditionSet(PAPER_PRECONDITIONS).masks(HANDLE_GRASP)


@settings(max_examples=60, deadline=None)
@given(
    calls=st.lists(st.lists(st.integers(0, 4), max_size=700), min_size=1, max_size=6),
    seed=st.integers(0, 2**32 - 1),
)
def test_pool_hands_each_failure_the_front_of_its_own_stream(calls, seed) -> None:
    streams = FailureStreams(seed, ("a", "b", "c", "d", "e"))
    pool = streams.pool()
    got = {i: [] for i in range(5)}
    for owner in calls:
        values = pool.uniform(np.array(owner, dtype=np.intp))
        for i, v in zip(owner, values, strict=True):
            got[i].append(v)
    for i in range(5):
        expected = streams.generator(i).random(len(got[i]))
        np.testing.assert_array_equal(np.array(got[i]), expected)


def test_streams_depend_on_seed_key_and_purpose() -> None:
    base = FailureStreams(7, ("ep-1",)).generator(0).random(4)
    np.testing.assert_array_equal(base, FailureStreams(7, ("ep-1",)).generator(0).random(4))
    for other in (
        FailureStreams(8, ("ep-1",)),
        FailureStreams(7, ("ep-2",)),
        FailureStreams(7, ("ep-1",), "correction"),
    ):
        assert not np.array_equal(base, other.generator(0).random(4))


def test_pool_of_no_failures_and_no_draws() -> None:
    assert UniformPool([]).uniform(np.array([], dtype=np.intp)).shape == (0,)


def _failures(n: int, seed: int) -> tuple[FailureBatch, tuple[str, ...]]:
    rng = np.random.default_rng(seed)
    params = rng.uniform([-0.06, -0.08, -0.02], [0.01, 0.08, 0.02], size=(n, 3))
    batch = FailureBatch(HANDLE_GRASP, params, HALF, EPS, REQUIRED, EXPECTED)
    return batch, tuple(f"episode-{seed}-{i:03d}" for i in range(n))


def _same(a, b, rows) -> None:
    for name in ("relations", "support", "falsifying", "expansions", "exhausted_runs"):
        np.testing.assert_array_equal(getattr(a, name)[rows], getattr(b, name), err_msg=name)


@pytest.mark.parametrize("chunk_failures", [1, 7, 64])
def test_a_subset_gets_the_same_diagnoses_alone_as_among_all(chunk_failures, monkeypatch) -> None:
    batch, keys = _failures(40, 3)
    search = SearchParams(sigma=(0.003, 0.012, 0.002), runs=20)
    everything = diagnose_failures(batch, search, FailureStreams(5, keys))
    monkeypatch.setattr(
        "execmodel.core.diagnosis.CHUNK_CELLS", chunk_failures * 20 * (search.max_expansions + 1)
    )
    subset = np.array([31, 2, 17, 5])  # another order, other neighbours, other chunks
    streams = FailureStreams(5, keys).take(subset)
    alone = diagnose_failures(batch.take(subset), search, streams)
    _same(everything, alone, subset)


def test_a_subset_gets_the_same_corrections_alone_as_among_all() -> None:
    batch, keys = _failures(30, 4)
    found = diagnose_failures(
        batch, SearchParams(sigma=(0.003, 0.012, 0.002), runs=10), FailureStreams(1, keys)
    )
    diagnosed, falsifying = found.relations, found.falsifying
    correction = CorrectionParams(method="paper", candidates=20)

    def score(points: np.ndarray) -> np.ndarray:
        return 1.0 / (1.0 + np.abs(points).sum(axis=1))  # F in [0, 1], best near the centre

    streams = FailureStreams(9, keys, "correction")
    everything = correct_failures(batch, diagnosed, falsifying, score, correction, streams)
    subset = np.array([20, 3, 11])
    alone = correct_failures(
        batch.take(subset),
        diagnosed[subset],
        falsifying[subset],
        score,
        correction,
        streams.take(subset),
    )
    np.testing.assert_array_equal(everything.corrected[subset], alone.corrected)
    assert everything.ok[subset].any()


def test_streams_must_match_the_failures() -> None:
    batch, keys = _failures(3, 1)
    with pytest.raises(ValueError, match="2 random streams for 3 failures"):
        diagnose_failures(
            batch, SearchParams(sigma=(0.003, 0.012, 0.002)), FailureStreams(0, keys[:2])
        )


def test_binomial_quantile_is_scipys() -> None:
    from execmodel.core.diagnosis import _binomial_quantile
    from scipy.stats import binom

    rng = np.random.default_rng(0)
    n = rng.integers(0, 300, 50_000)
    q = rng.random(50_000) ** 3
    u = rng.random(50_000)
    q[:500], q[500:1000], u[:10] = 0.0, 1.0, 0.0
    expected = np.maximum(binom.ppf(u, n, q), 0)  # scipy's ppf(0) is -1
    np.testing.assert_array_equal(_binomial_quantile(u, n, q), expected)
