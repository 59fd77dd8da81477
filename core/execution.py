"""Where the heavy steps run, and the chunks of work they are cut into.

:class:`Workers` run chunks in this process, in N local processes (``--jobs``), or on a Dask
distributed cluster (``--scheduler``). Every chunk is a pure function of its inputs (a
failure's random draws come from its own stream), so the results, and the bytes written from
them, are the same wherever the chunks run and however the work is cut; results come back in
the order of the chunks, and only the caller writes files.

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
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from .errors import SchedulerError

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


# --------------------------------------------------------------------------------------------
# Workers: in this process, in local processes, on a Dask cluster
# --------------------------------------------------------------------------------------------

Item = TypeVar("Item")
Result = TypeVar("Result")

#: How long to wait for a scheduler to answer, seconds (``EXECMODEL_CONNECT_TIMEOUT``).
CONNECT_TIMEOUT = 10


@dataclass(frozen=True)
class Workers:
    """Where to run chunks: ``jobs`` local processes (1: this one), or a Dask ``scheduler``.

    Attributes
    ----------
    jobs : int
        local processes; 0 means one per core.
    scheduler : str or None
        address of a Dask distributed scheduler (``tcp://host:8786``); overrides ``jobs``.
    """

    jobs: int = 1
    scheduler: str | None = None

    @property
    def processes(self) -> int:
        """The number of local processes ``jobs`` asks for."""
        return self.jobs if self.jobs > 0 else (os.cpu_count() or 1)

    @property
    def parallel(self) -> bool:
        return self.scheduler is not None or self.processes > 1

    def chunks(self, n: int, size: int, multiple: int = 1) -> list[slice]:
        """``n`` items cut into slices of at most ``size``, and into at least four per worker
        when running in parallel (so that an uneven chunk does not leave a core idle); every
        slice but the last is a whole number of ``multiple`` items."""
        if self.parallel:
            size = min(size, -(-n // (4 * self.processes)))
        size = max(multiple, -(-size // multiple) * multiple)
        return [slice(start, min(start + size, n)) for start in range(0, n, size)]

    def map(
        self,
        function: Callable[[Item], Result],
        items: Sequence[Item],
        done: Callable[[int], None] | None = None,
    ) -> list[Result]:
        """``[function(item) for item in items]``, run where these workers run.

        ``function`` must be a module-level function (it is sent to other processes by
        reference). ``done(i)`` is called with the index of each item as it completes.
        """
        if self.scheduler is not None:
            return _on_cluster(self.scheduler, function, items, done)
        if self.processes <= 1 or len(items) <= 1:
            results = []
            for i, item in enumerate(items):
                results.append(function(item))
                if done is not None:
                    done(i)
            return results
        return _in_processes(self.processes, function, items, done)


def _in_processes(jobs, function, items, done) -> list:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed, wait

    # fork: the workers start with this process's imports, not a second start-up each.
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=min(jobs, len(items)), mp_context=context) as pool:
        futures = [pool.submit(function, item) for item in items]
        index = {future: i for i, future in enumerate(futures)}
        results: list = [None] * len(items)
        try:
            for future in as_completed(futures):
                i = index[future]
                if future.exception() is not None:
                    # The error one process meets: that of the first failing chunk in order.
                    wait(futures[:i])
                    first = next(f for f in futures[: i + 1] if f.exception() is not None)
                    raise first.exception()
                results[i] = future.result()
                if done is not None:
                    done(i)
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    return results


def _on_cluster(address, function, items, done) -> list:
    try:
        from distributed import Client
    except ImportError:
        raise SchedulerError("needs Dask distributed: pip install 'execmodel[dask]'") from None
    from distributed.comm.addressing import parse_address, parse_host_port

    try:  # checked first: a Client made from a malformed address hangs as it is collected
        scheme, location = parse_address(address)
        if scheme in ("tcp", "tls", "ws", "wss"):
            parse_host_port(location)
    except ValueError as error:
        raise SchedulerError(f"{address}: not an address ({error})") from None
    try:
        timeout = float(os.environ.get("EXECMODEL_CONNECT_TIMEOUT", CONNECT_TIMEOUT))
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        raise SchedulerError(f"{address}: cannot connect ({error})") from None
    with client:
        futures = client.map(function, list(items), pure=False)
        results = []
        for i, future in enumerate(futures):  # in order; the cluster runs them all meanwhile
            results.append(future.result())  # a worker's exception is raised here
            if done is not None:
                done(i)
        return results


#: The default: every chunk in this process, one after the other.
IN_THIS_PROCESS = Workers()


# --------------------------------------------------------------------------------------------
# How the heavy steps run, and their chunks
# --------------------------------------------------------------------------------------------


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
        batch, diagnosed, falsifying, model.predict, correction, streams, successes, model.frame
    )


def predict_chunk(work: tuple) -> tuple[np.ndarray, np.ndarray]:
    """F and its standard deviation, ``PREDICT_BLOCK`` rows at a time (see there): ``work`` is
    ``(model, params, half_sizes)``, the half sizes of the params' boxes."""
    model, params, half_sizes = work
    starts = range(0, len(params), PREDICT_BLOCK)
    blocks = [(params[s : s + PREDICT_BLOCK], half_sizes[s : s + PREDICT_BLOCK]) for s in starts]
    if not blocks:
        return np.zeros(0), np.zeros(0)
    mean = np.concatenate([model.predict(p, h) for p, h in blocks])
    return mean, np.concatenate([model.predict_std(p, h) for p, h in blocks])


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
    execution: Execution, model: AnySuccessModel, params: np.ndarray, half_sizes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """F and its predictive standard deviation at ``(N, P)`` parameters whose boxes have
    ``(N, P)`` half sizes: two ``(N,)``."""
    half_sizes = np.broadcast_to(np.asarray(half_sizes, dtype=float), np.shape(params))
    if not execution.parallel or len(params) == 0:
        return predict_chunk((model, params, half_sizes))
    workers = execution.workers
    chunks = workers.chunks(len(params), EXPERIENCES_PER_CHUNK, multiple=PREDICT_BLOCK)
    parts = workers.map(predict_chunk, [(model, params[c], half_sizes[c]) for c in chunks])
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def _length(rows: slice) -> int:
    return rows.stop - rows.start
