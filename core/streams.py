"""A random stream of its own for every failure.

A failure's diagnosis and correction draw only from a stream derived from the seed, the purpose
of the draws (``"diagnosis"``, ``"correction"``) and a key naming the failure (the command line
uses its time stamp and episode id). So its result does not depend on which other
failures share the run, the vectorized chunk or the worker, nor on the order of the files:
diagnosing Monday's logs alone and Monday to Friday together give Monday the same rows, and
``--jobs`` or a cluster give the same bytes as one process.

Vectorized code draws through a :class:`UniformPool`: one call hands out one uniform per element
of an ``owner`` array (the failure each element belongs to), taking each failure's uniforms from
the front of its own stream, in the order its elements appear. As long as the elements a failure
asks for depend on that failure alone, its draws are those of its stream and nothing else.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

#: Uniforms drawn ahead for each failure at a time; a failure that needs more gets more. Only
#: speed depends on it: a stream hands out the same numbers however it is drawn ahead.
BLOCK = 256


def stream_seed(seed: int, key: str, purpose: str) -> np.random.SeedSequence:
    """The seed sequence of the stream of ``key`` (one failure's) for ``purpose``."""
    digest = hashlib.sha256(f"{purpose}\x00{key}".encode()).digest()
    return np.random.SeedSequence([seed, *np.frombuffer(digest, dtype="<u4").tolist()])


@dataclass(frozen=True)
class FailureStreams:
    """The streams of N failures: the seed, their keys and the draws' purpose.

    Attributes
    ----------
    seed : int
        The run's seed (``--seed``).
    keys : tuple[str, ...]
        ``(N,)`` one key per failure, naming it whatever else is in the run (two failures with
        the same key draw the same numbers).
    purpose : str
        What the draws are for; streams of different purposes are independent.
    """

    seed: int
    keys: tuple[str, ...]
    purpose: str = "diagnosis"

    @classmethod
    def numbered(cls, seed: int, n: int, purpose: str = "diagnosis") -> FailureStreams:
        """Streams for failures known only by their position (``"0"``, ``"1"``, ...)."""
        return cls(seed, tuple(str(i) for i in range(n)), purpose)

    def __len__(self) -> int:
        return len(self.keys)

    def take(self, rows) -> FailureStreams:
        """The streams of the failures ``rows`` (a slice, indices or a boolean mask)."""
        keys = np.asarray(self.keys, dtype=object)[rows] if self.keys else np.array([])
        return FailureStreams(self.seed, tuple(keys.tolist()), self.purpose)

    def generator(self, i: int) -> np.random.Generator:
        """Failure ``i``'s stream as a fresh generator (the same numbers every time)."""
        return np.random.Generator(
            np.random.PCG64(stream_seed(self.seed, self.keys[i], self.purpose))
        )

    def pool(self) -> UniformPool:
        """A pool drawing from the start of every failure's stream."""
        return UniformPool([self.generator(i) for i in range(len(self.keys))])


class UniformPool:
    """Uniforms in [0, 1) from per-failure streams, handed out to vectorized code.

    ``uniform(owner)`` returns one uniform per element of ``owner`` (row indices into the pool's
    failures); failure i's elements receive the next numbers of stream i, in their order in
    ``owner``. The pool is the only mutable object of the core: like a numpy Generator, each
    call moves the streams on. It holds at most :data:`BLOCK` numbers per failure; a failure that
    needs more in one call gets the rest straight from its stream, so one heavy failure does not
    widen the buffer of all the others.
    """

    def __init__(self, generators: list[np.random.Generator]) -> None:
        self._generators = generators
        self._buffer = np.empty((len(generators), BLOCK))
        self._cursor = np.full(len(generators), BLOCK, dtype=np.int64)  # all used up

    def uniform(self, owner: np.ndarray) -> np.ndarray:
        """``(M,)`` uniforms for ``(M,)`` owners."""
        owner = np.asarray(owner, dtype=np.intp).ravel()
        if owner.size == 0:
            return np.empty(0)
        counts = np.bincount(owner, minlength=len(self._generators))
        for i in np.flatnonzero((self._cursor >= BLOCK) & (counts > 0)):
            self._buffer[i] = self._generators[i].random(BLOCK)
            self._cursor[i] = 0
        start = np.cumsum(counts) - counts
        if np.all(owner[1:] >= owner[:-1]):
            rank = np.arange(owner.size) - start[owner]
        else:  # rank of each element among its failure's, in order of appearance
            order = np.argsort(owner, kind="stable")
            rank = np.empty(owner.size, dtype=np.int64)
            rank[order] = np.arange(owner.size) - start[owner[order]]
        available = BLOCK - self._cursor
        buffered = rank < available[owner]
        values = np.empty(owner.size)
        values[buffered] = self._buffer[
            owner[buffered], self._cursor[owner[buffered]] + rank[buffered]
        ]
        beyond = np.flatnonzero(~buffered)
        if beyond.size:  # the rest of a failure's numbers: its stream goes on after the buffer
            for i in np.unique(owner[beyond]):
                mine = beyond[owner[beyond] == i]
                more = self._generators[i].random(int(counts[i] - available[i]))
                values[mine] = more[rank[mine] - available[i]]
        self._cursor += np.minimum(counts, available)
        return values
