"""A pool of long-lived workers that the process and Ray backends share.

A pool backend splits a batch into contiguous chunks and hands them to workers, two at a time each
(PIPELINE_DEPTH); each worker runs its chunks' episodes continuously batched (rollout.lockstep).
Every episode depends only on (params, seed, normalisation), so results do not depend on the number
of workers, on which worker ran which chunk, or on whether a chunk had to run twice because its
first worker died.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Hashable
from typing import Any, Protocol

from evofeat.rollout.batch import EpisodeBatch, EpisodeResults

# Episodes end at different times: several chunks per worker, handed out as workers become free,
# keep the cores busy to the end of a generation. (Rows stepped together are not bound by chunks: a
# process worker refills rows from the next chunk it holds.)
CHUNKS_PER_WORKER = 8

# Chunks in flight per worker: the next one already waits in its pipe (or its actor's queue) when a
# chunk ends, so a worker never blocks between chunks. A worker that blocked for each chunk's round
# trip stepped slower overall, not only for the wait itself (docs/benchmarks.md#what-the-workers-do).
PIPELINE_DEPTH = 2

# Lost workers tolerated per pool call, per slot: a lost node takes its workers with it, but losing
# every worker this many times in one generation means something is wrong beyond bad luck.
LOSSES_PER_SLOT = 3

# One BLAS/OpenMP thread per worker: workers are already one per core.
SINGLE_THREAD_ENV = {
    name: "1"
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")
}


class Backend(Protocol):
    workers: int

    def evaluate(self, batch: EpisodeBatch) -> EpisodeResults: ...

    def evaluate_many(self, batches: list[EpisodeBatch]) -> list[EpisodeResults]:
        """Several batches in one call, so workers move from one to the next without waiting."""
        ...

    def close(self) -> None: ...


class WorkerLost(Exception):
    """A worker vanished (process killed, node lost) and took the chunk it was running with it."""


class WorkersUnavailable(RuntimeError):
    """Lost workers cannot be replaced (no node left that can run one): the run must stop."""


POLL_S = 1.0  # the longest a pool blocks in one wait, so Ctrl-C and SIGTERM are handled at once


class WorkerPool(ABC):
    """Slots of long-lived workers, up to PIPELINE_DEPTH chunks in flight each, fed from a queue.

    A chunk goes to the slot with the fewest chunks in flight, so near a generation's end the last
    chunks go to idle workers before any queues behind a busy one. A worker lost mid-chunk is
    replaced in its slot and every chunk it held goes back to the front of the queue; until the
    replacement is up, the other slots take the work (a lost node may not come back). Subclasses say
    how to start a worker, hand it a chunk and wait; each returns a token (hashable) that `_wait`
    reports when the worker is ready or its chunk is done. A worker runs its chunks in the order
    it got them.
    """

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"workers must be >= 1, got {size}")
        self.size = size
        self.lost = 0  # workers lost over the pool's life
        self._in_flight: dict[int, int] = {}  # slot -> chunks it holds, for the slots that are up
        self._starting = {self._start(slot): slot for slot in range(size)}

    @abstractmethod
    def _start(self, slot: int) -> Hashable:
        """Start a (new) worker in `slot`; the token is ready when the worker is."""

    @abstractmethod
    def _submit(self, slot: int, chunk: EpisodeBatch) -> Hashable:
        """Hand `chunk` to the worker in `slot`, behind the chunks it already holds."""

    @abstractmethod
    def _wait(self, tokens: list[Hashable], timeout: float) -> Hashable | None:
        """Block until one of `tokens` is ready and return it, or None after `timeout` seconds."""

    def _check_stalled(self, seconds: float) -> None:
        """Called while nothing has become ready for `seconds`: raise WorkersUnavailable if the
        workers cannot come back. Processes always give a result or end-of-file, so by default
        there is nothing to check."""

    @abstractmethod
    def _outcome(self, token: Hashable) -> Any:
        """What a ready token holds; raises WorkerLost when its worker died."""

    @abstractmethod
    def close(self) -> None: ...

    def _free_slot(self) -> int | None:
        """The slot up with the fewest chunks in flight, if it can take one more."""
        if not self._in_flight:
            return None
        slot = min(self._in_flight, key=self._in_flight.__getitem__)
        return slot if self._in_flight[slot] < PIPELINE_DEPTH else None

    def run(self, chunks: list[EpisodeBatch]) -> list[EpisodeResults]:
        """Every chunk's results, in the order of `chunks`."""
        results: list[Any] = [None] * len(chunks)
        queue = deque(range(len(chunks)))
        running: dict[Hashable, tuple[int, int]] = {}  # token -> (slot, chunk index)
        losses = 0
        progress = time.monotonic()
        while queue or running:
            while queue and (slot := self._free_slot()) is not None:
                index = queue.popleft()
                running[self._submit(slot, chunks[index])] = (slot, index)
                self._in_flight[slot] += 1
            token = self._wait([*running, *self._starting], POLL_S)
            if token is None:
                self._check_stalled(time.monotonic() - progress)
                continue
            progress = time.monotonic()
            slot, index = running.pop(token) if token in running else (self._starting.pop(token), None)
            try:
                outcome = self._outcome(token)
            except WorkerLost as err:
                losses += 1
                self.lost += 1
                if losses > LOSSES_PER_SLOT * self.size:
                    raise RuntimeError(f"{losses} workers lost while evaluating one batch of chunks") from err
                held = [index] if index is not None else []
                for other in [t for t, (s, _) in running.items() if s == slot]:
                    held.append(running.pop(other)[1])
                queue.extendleft(sorted(held, reverse=True))
                self._in_flight.pop(slot, None)
                self._starting[self._start(slot)] = slot
                continue
            if index is None:
                self._in_flight[slot] = 0
            else:
                results[index] = outcome
                self._in_flight[slot] -= 1
        return results


class PoolBackend:
    """A backend over a WorkerPool: batches split into chunks, results put back in episode order."""

    def __init__(self, pool: WorkerPool) -> None:
        self.pool = pool
        self.workers = pool.size

    def evaluate(self, batch: EpisodeBatch) -> EpisodeResults:
        return self.evaluate_many([batch])[0]

    def evaluate_many(self, batches: list[EpisodeBatch]) -> list[EpisodeResults]:
        split = [b.split(self.workers * CHUNKS_PER_WORKER) for b in batches]
        results = iter(self.pool.run([c for chunks in split for c in chunks]))
        return [EpisodeResults.concatenate([next(results) for _ in chunks]) for chunks in split]

    def close(self) -> None:
        self.pool.close()
