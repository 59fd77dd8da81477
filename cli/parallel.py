"""Where chunks of work run: in this process, in N local processes (``--jobs``), or on a Dask
distributed cluster (``--scheduler``).

Every chunk is a pure function of its inputs (a failure's random draws come from its own
stream), so the results, and the bytes written from them, are the same wherever the chunks run
and however the work is cut. Results come back in the order of the chunks; only the client
writes files.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

from execmodel.formats.errors import InputError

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
        raise InputError(
            None, "--scheduler needs Dask distributed: pip install 'execmodel[dask]'"
        ) from None
    from distributed.comm.addressing import parse_address, parse_host_port

    try:  # checked first: a Client made from a malformed address hangs as it is collected
        scheme, location = parse_address(address)
        if scheme in ("tcp", "tls", "ws", "wss"):
            parse_host_port(location)
    except ValueError as error:
        raise InputError(None, f"--scheduler {address}: not an address ({error})") from None
    try:
        timeout = float(os.environ.get("EXECMODEL_CONNECT_TIMEOUT", CONNECT_TIMEOUT))
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as error:
        raise InputError(None, f"--scheduler {address}: cannot connect ({error})") from None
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
