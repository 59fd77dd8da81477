"""The chunks of work the commands hand to :class:`~.parallel.Workers`.

Each is a module-level function of one picklable argument, so that it runs the same in this
process, in a forked worker and on a Dask worker (which imports ``execmodel`` itself).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from .parallel import Workers

if TYPE_CHECKING:
    import numpy as np
    from execmodel.core.batch import FailureBatch
    from execmodel.core.correction import CorrectionParams, Corrections
    from execmodel.core.diagnosis import Diagnoses
    from execmodel.core.settings import SearchParams
    from execmodel.core.streams import FailureStreams
    from execmodel.core.success_model import SuccessModel

#: Failures (or experiences) per chunk sent to a worker: large enough that sending a chunk
#: costs little against computing it, small enough to keep both cores busy to the end.
FAILURES_PER_CHUNK = 512
EXPERIENCES_PER_CHUNK = 20_000
#: Rows F is evaluated on in one call. F's mean is computed pointwise, but its predictive
#: standard deviation changes in its last bits with the other rows of the call (the triangular
#: solves' blocking), so the rows are always cut into these blocks from the first row on, and
#: chunks hold whole blocks: the same calls, the same bytes, however the chunks run.
PREDICT_BLOCK = 4096


def diagnose_chunk(work: tuple[FailureBatch, SearchParams, FailureStreams]) -> Diagnoses:
    from execmodel.core.diagnosis import diagnose_failures

    batch, search, streams = work
    return diagnose_failures(batch, search, streams)


def correct_chunk(work: tuple) -> Corrections:
    from execmodel.core.correction import correct_failures

    batch, diagnosed, falsifying, model, correction, streams, successes = work
    return correct_failures(
        batch, diagnosed, falsifying, model.predict, correction, streams, successes
    )


def predict_chunk(work: tuple[SuccessModel, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """F and its standard deviation, ``PREDICT_BLOCK`` rows at a time (see there)."""
    import numpy as np

    model, params = work
    blocks = [
        params[start : start + PREDICT_BLOCK] for start in range(0, len(params), PREDICT_BLOCK)
    ]
    if not blocks:
        return np.zeros(0), np.zeros(0)
    mean = np.concatenate([model.predict(block) for block in blocks])
    return mean, np.concatenate([model.predict_std(block) for block in blocks])


def diagnose_in_chunks(
    workers: Workers,
    batch: FailureBatch,
    search: SearchParams,
    streams: FailureStreams,
    advance: Callable[[int], None],
) -> Diagnoses:
    """Algorithm 1 on every failure, chunk by chunk where ``workers`` run; the same result."""
    from execmodel.core.batch import concatenate_rows
    from execmodel.core.diagnosis import diagnose_failures

    if not workers.parallel or len(batch) == 0:
        return diagnose_failures(batch, search, streams, progress=advance)
    chunks = workers.chunks(len(batch), FAILURES_PER_CHUNK)
    work = [(batch.take(c), search, streams.take(c)) for c in chunks]
    parts = workers.map(diagnose_chunk, work, lambda i: advance(_length(chunks[i])))
    return concatenate_rows(parts)


def correct_in_chunks(
    workers: Workers,
    batch: FailureBatch,
    diagnosed: np.ndarray,
    falsifying: np.ndarray,
    model: SuccessModel,
    correction: CorrectionParams,
    streams: FailureStreams,
    successes: np.ndarray,
) -> Corrections:
    """The corrections of every failure, chunk by chunk where ``workers`` run."""
    from execmodel.core.batch import concatenate_rows

    everything = (batch, diagnosed, falsifying, model, correction, streams, successes)
    if not workers.parallel or len(batch) == 0:
        return correct_chunk(everything)
    chunks = workers.chunks(len(batch), FAILURES_PER_CHUNK)
    work = [
        (batch.take(c), diagnosed[c], falsifying[c], model, correction, streams.take(c), successes)
        for c in chunks
    ]
    return concatenate_rows(workers.map(correct_chunk, work))


def predict_in_chunks(
    workers: Workers, model: SuccessModel, params: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """F and its predictive standard deviation at ``(N, P)`` parameters: two ``(N,)``."""
    import numpy as np

    if not workers.parallel or len(params) == 0:
        return predict_chunk((model, params))
    chunks = workers.chunks(len(params), EXPERIENCES_PER_CHUNK, multiple=PREDICT_BLOCK)
    parts = workers.map(predict_chunk, [(model, params[c]) for c in chunks])
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def mapper_of(workers: Workers) -> Callable[[Callable, Sequence], list] | None:
    """How ``read_logs`` reads its files: here, or where ``workers`` run (None: here)."""
    return workers.map if workers.parallel else None


def _length(rows: slice) -> int:
    return rows.stop - rows.start
