"""Where the heavy steps run, and the chunks of work they are cut into.

Diagnosis, correction and F's predictions run on every failure (or experience) independently,
so they can be cut into chunks and run anywhere: here, in local processes, on a cluster. An
:class:`Execution` says where (``workers``: any object with ``parallel``, ``chunks(n, size,
multiple)`` and ``map(function, items, done)``, as the command line's ``Workers``; None: here)
and how progress is shown. Each chunk function is a module-level function of one picklable
argument, so that it runs the same in this process, in a forked worker and on a Dask worker;
the results come back in order and are the same however the chunks ran.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .batch import FailureBatch
    from .correction import CorrectionParams, Corrections
    from .diagnosis import Diagnoses
    from .settings import SearchParams
    from .streams import FailureStreams
    from .success_model import AnySuccessModel

#: ``progress(label, total)``: a context manager that yields ``advance(done)``.
Progress = Callable[[str, int], contextlib.AbstractContextManager[Callable[[int], None]]]

#: Failures (or experiences) per chunk sent to a worker: large enough that sending a chunk
#: costs little against computing it, small enough to keep both cores busy to the end.
FAILURES_PER_CHUNK = 512
EXPERIENCES_PER_CHUNK = 20_000
#: Rows F is evaluated on in one call. F's mean is computed pointwise, but its predictive
#: standard deviation changes in its last bits with the other rows of the call (the triangular
#: solves' blocking), so the rows are always cut into these blocks from the first row on, and
#: chunks hold whole blocks: the same calls, the same bytes, however the chunks run.
PREDICT_BLOCK = 4096


@contextlib.contextmanager
def no_progress(label: str, total: int) -> Iterator[Callable[[int], None]]:
    """Progress shown nowhere."""
    yield lambda done: None


@dataclass(frozen=True)
class Execution:
    """Where the chunks run (``workers``; None: in this process) and how progress shows."""

    workers: Any = None
    progress: Progress = no_progress

    @property
    def parallel(self) -> bool:
        return self.workers is not None and self.workers.parallel

    def mapper(self) -> Callable | None:
        """``map(function, items)`` where the workers run, or None to run here."""
        return self.workers.map if self.parallel else None


HERE = Execution()


def diagnose_chunk(work: tuple[FailureBatch, SearchParams, FailureStreams]) -> Diagnoses:
    from .diagnosis import diagnose_failures

    batch, search, streams = work
    return diagnose_failures(batch, search, streams)


def correct_chunk(work: tuple) -> Corrections:
    from .correction import correct_failures

    batch, diagnosed, falsifying, model, correction, streams, successes = work
    return correct_failures(
        batch, diagnosed, falsifying, model.predict, correction, streams, successes
    )


def predict_chunk(work: tuple[AnySuccessModel, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """F and its standard deviation, ``PREDICT_BLOCK`` rows at a time (see there)."""
    model, params = work
    blocks = [
        params[start : start + PREDICT_BLOCK] for start in range(0, len(params), PREDICT_BLOCK)
    ]
    if not blocks:
        return np.zeros(0), np.zeros(0)
    mean = np.concatenate([model.predict(block) for block in blocks])
    return mean, np.concatenate([model.predict_std(block) for block in blocks])


def diagnose_in_chunks(
    execution: Execution,
    batch: FailureBatch,
    search: SearchParams,
    streams: FailureStreams,
    advance: Callable[[int], None],
) -> Diagnoses:
    """Algorithm 1 on every failure, chunk by chunk where ``execution`` runs; the same result."""
    from .batch import concatenate_rows
    from .diagnosis import diagnose_failures

    if not execution.parallel or len(batch) == 0:
        return diagnose_failures(batch, search, streams, progress=advance)
    workers = execution.workers
    chunks = workers.chunks(len(batch), FAILURES_PER_CHUNK)
    work = [(batch.take(c), search, streams.take(c)) for c in chunks]
    parts = workers.map(diagnose_chunk, work, lambda i: advance(_length(chunks[i])))
    return concatenate_rows(parts)


def correct_in_chunks(
    execution: Execution,
    batch: FailureBatch,
    diagnosed: np.ndarray,
    falsifying: np.ndarray,
    model: AnySuccessModel,
    correction: CorrectionParams,
    streams: FailureStreams,
    successes: np.ndarray,
) -> Corrections:
    """The corrections of every failure, chunk by chunk where ``execution`` runs."""
    from .batch import concatenate_rows

    everything = (batch, diagnosed, falsifying, model, correction, streams, successes)
    if not execution.parallel or len(batch) == 0:
        return correct_chunk(everything)
    workers = execution.workers
    chunks = workers.chunks(len(batch), FAILURES_PER_CHUNK)
    work = [
        (batch.take(c), diagnosed[c], falsifying[c], model, correction, streams.take(c), successes)
        for c in chunks
    ]
    return concatenate_rows(workers.map(correct_chunk, work))


def predict_in_chunks(
    execution: Execution, model: AnySuccessModel, params: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """F and its predictive standard deviation at ``(N, P)`` parameters: two ``(N,)``."""
    if not execution.parallel or len(params) == 0:
        return predict_chunk((model, params))
    workers = execution.workers
    chunks = workers.chunks(len(params), EXPERIENCES_PER_CHUNK, multiple=PREDICT_BLOCK)
    parts = workers.map(predict_chunk, [(model, params[c]) for c in chunks])
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def _length(rows: slice) -> int:
    return rows.stop - rows.start
