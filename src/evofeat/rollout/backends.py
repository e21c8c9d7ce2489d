"""Where episode batches run: in this process (serial) or on a pool of long-lived workers.

A pool backend splits a batch into contiguous chunks and hands them to workers as they become free;
each worker steps a chunk in lockstep. Every episode depends only on (params, seed, normalisation),
so results do not depend on the number of workers, on which worker ran which chunk, or on whether a
chunk had to run twice because its first worker died.
"""

from __future__ import annotations

import importlib.util
import multiprocessing as mp
import os
import signal
import time
import traceback
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Hashable, Iterator
from contextlib import contextmanager
from multiprocessing.connection import Connection, wait
from typing import Any, Protocol

from evofeat.errors import EvofeatError
from evofeat.rollout.lockstep import EpisodeBatch, EpisodeResults, EvaluatorSpec, LockstepEvaluator

# Episodes end at different times: several chunks per worker, handed out as workers become free,
# keep the cores busy to the end of a generation. An extractor's per-step numpy work is mostly
# call overhead shared by the chunk's episodes, so with one, chunks stay larger (~10 episodes).
CHUNKS_PER_WORKER = 8
CHUNKS_PER_WORKER_WITH_EXTRACTOR = 2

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


class SerialBackend:
    """Everything in the calling process: for debugging and for tiny runs."""

    workers = 1

    def __init__(self, spec: EvaluatorSpec) -> None:
        self._evaluator = LockstepEvaluator(spec)

    def evaluate(self, batch: EpisodeBatch) -> EpisodeResults:
        return self._evaluator.run(batch)

    def evaluate_many(self, batches: list[EpisodeBatch]) -> list[EpisodeResults]:
        return [self._evaluator.run(b) for b in batches]

    def close(self) -> None:
        self._evaluator.close()


def chunks_per_worker(batch: EpisodeBatch) -> int:
    return CHUNKS_PER_WORKER if batch.extractor is None else CHUNKS_PER_WORKER_WITH_EXTRACTOR


class WorkerLost(Exception):
    """A worker vanished (process killed, node lost) and took the chunk it was running with it."""


class WorkersUnavailable(RuntimeError):
    """Lost workers cannot be replaced (no node left that can run one): the run must stop."""


POLL_S = 1.0  # the longest a pool blocks in one wait, so Ctrl-C and SIGTERM are handled at once


class WorkerPool(ABC):
    """Slots of long-lived workers, one chunk at a time each, fed from a queue as they become free.

    A worker lost mid-chunk is replaced in its slot and its chunk goes back to the front of the queue;
    until the replacement is up, the other slots take the work (a lost node may not come back).
    Subclasses say how to start a worker, hand it a chunk and wait; each returns a token (hashable)
    that `_wait` reports when the worker is ready or its chunk is done.
    """

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"workers must be >= 1, got {size}")
        self.size = size
        self.lost = 0  # workers lost over the pool's life
        self._idle: deque[int] = deque()
        self._starting = {self._start(slot): slot for slot in range(size)}

    @abstractmethod
    def _start(self, slot: int) -> Hashable:
        """Start a (new) worker in `slot`; the token is ready when the worker is."""

    @abstractmethod
    def _submit(self, slot: int, chunk: EpisodeBatch) -> Hashable:
        """Hand `chunk` to the idle worker in `slot`."""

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

    def run(self, chunks: list[EpisodeBatch]) -> list[EpisodeResults]:
        """Every chunk's results, in the order of `chunks`."""
        results: list[Any] = [None] * len(chunks)
        queue = deque(range(len(chunks)))
        running: dict[Hashable, tuple[int, int]] = {}  # token -> (slot, chunk index)
        losses = 0
        progress = time.monotonic()
        while queue or running:
            while queue and self._idle:
                slot, index = self._idle.popleft(), queue.popleft()
                running[self._submit(slot, chunks[index])] = (slot, index)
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
                if index is not None:
                    queue.appendleft(index)
                self._starting[self._start(slot)] = slot
                continue
            if index is not None:
                results[index] = outcome
            self._idle.append(slot)
        return results


@contextmanager
def single_threaded_env() -> Iterator[None]:
    """SINGLE_THREAD_ENV in os.environ while worker processes are spawned (they inherit it)."""
    saved = {name: os.environ.get(name) for name in SINGLE_THREAD_ENV}
    os.environ.update(SINGLE_THREAD_ENV)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _serve(conn: Connection, spec: EvaluatorSpec) -> None:
    """A worker process: say it is ready, then run chunks until the driver hangs up. Errors go back
    as tracebacks (an exception may not pickle) and end the worker."""
    # The driver stops its workers: Ctrl-C or a closed terminal (sent to the whole process group)
    # must not kill one mid-chunk first, and terminate() must work even if the driver, stopping,
    # already ignores SIGTERM (ignored signals are inherited).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        evaluator = LockstepEvaluator(spec)
        conn.send(("ok", None))
        while True:
            conn.send(("ok", evaluator.run(conn.recv())))
    except EOFError:
        return
    except Exception:
        conn.send(("error", traceback.format_exc()))


class ProcessPool(WorkerPool):
    """Worker processes (spawned: pybullet clients must not be forked), each with a pipe.

    Unlike multiprocessing.Pool, which hangs when a worker is killed mid-task, a dead worker shows
    as end-of-file on its pipe: the pool restarts it and runs its chunk again. The token is the slot.
    """

    def __init__(self, spec: EvaluatorSpec, size: int) -> None:
        self._spec = spec
        self._context = mp.get_context("spawn")
        self._processes: dict[int, mp.process.BaseProcess] = {}
        self._conns: dict[int, Connection] = {}
        super().__init__(size)

    def pid(self, slot: int) -> int | None:
        return self._processes[slot].pid

    def _start(self, slot: int) -> int:
        if slot in self._processes:
            self._stop(slot)
        parent, child = self._context.Pipe()
        process = self._context.Process(target=_serve, args=(child, self._spec), daemon=True)
        with single_threaded_env():
            process.start()
        child.close()
        self._processes[slot], self._conns[slot] = process, parent
        return slot

    def _submit(self, slot: int, chunk: EpisodeBatch) -> int:
        try:
            self._conns[slot].send(chunk)
        except OSError:
            pass  # the worker is gone: its pipe is at end-of-file and _outcome says so
        return slot

    def _wait(self, tokens: list[Hashable], timeout: float) -> int | None:
        by_conn = {self._conns[slot]: slot for slot in tokens}
        ready = wait(list(by_conn), timeout)
        return by_conn[ready[0]] if ready else None

    def _outcome(self, token: Hashable) -> Any:
        try:
            status, payload = self._conns[token].recv()
        except (EOFError, OSError) as err:
            process = self._processes[token]
            process.join(timeout=1)
            raise WorkerLost(f"worker process {process.pid} died (exit code {process.exitcode})") from err
        if status == "error":
            raise RuntimeError(f"episode worker failed:\n{payload}")
        return payload

    def _stop(self, slot: int) -> None:
        self._conns[slot].close()
        process = self._processes[slot]
        process.terminate()
        process.join()

    def close(self) -> None:
        for slot in list(self._processes):
            self._stop(slot)
        self._processes.clear()
        self._conns.clear()


class PoolBackend:
    """A backend over a WorkerPool: batches split into chunks, results put back in episode order."""

    def __init__(self, pool: WorkerPool) -> None:
        self.pool = pool
        self.workers = pool.size

    def evaluate(self, batch: EpisodeBatch) -> EpisodeResults:
        return self.evaluate_many([batch])[0]

    def evaluate_many(self, batches: list[EpisodeBatch]) -> list[EpisodeResults]:
        split = [b.split(self.workers * chunks_per_worker(b)) for b in batches]
        results = iter(self.pool.run([c for chunks in split for c in chunks]))
        return [EpisodeResults.concatenate([next(results) for _ in chunks]) for chunks in split]

    def close(self) -> None:
        self.pool.close()


class ProcessBackend(PoolBackend):
    """Long-lived worker processes on this machine, one per core."""

    def __init__(self, spec: EvaluatorSpec, workers: int) -> None:
        super().__init__(ProcessPool(spec, workers))


BACKENDS = ("serial", "processes", "ray")


def make_backend(
    name: str, spec: EvaluatorSpec, workers: int, ray_address: str | None = None, lost_workers_timeout_s: float = 60.0
) -> Backend:
    """The backend `name`; `ray_address` (ray only): a cluster to join, None for a local Ray;
    `lost_workers_timeout_s` (ray only): how long lost actors may stay unplaceable before the run stops."""
    if name == "serial":
        return SerialBackend(spec)
    if name == "processes":
        return ProcessBackend(spec, workers)
    if name == "ray":
        if importlib.util.find_spec("ray") is None:
            raise EvofeatError("the ray backend needs Ray: pip install 'evofeat[ray]'")
        from evofeat.rollout.ray_backend import RayBackend

        return RayBackend(spec, workers, ray_address, lost_workers_timeout_s)
    raise ValueError(f"unknown backend {name!r}: use one of {', '.join(BACKENDS)}")
