"""Where episode batches run: in this process (serial), on worker processes of this machine, or
(rollout.ray_backend) on Ray actors; the pool both share is in rollout.pool."""

from __future__ import annotations

import importlib.util
import itertools
import multiprocessing as mp
import os
import queue
import signal
import threading
import traceback
import typing
from collections.abc import Hashable, Iterator
from contextlib import contextmanager
from multiprocessing.connection import Connection, wait
from typing import Any

from evofeat.config import ParallelSection
from evofeat.errors import EvofeatError
from evofeat.rollout.lockstep import EpisodeBatch, EpisodeResults, EvaluatorSpec, LockstepEvaluator
from evofeat.rollout.pool import SINGLE_THREAD_ENV, Backend, PoolBackend, WorkerLost, WorkerPool
from evofeat.spawning import start_without_main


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


class Inbox:
    """The driver's chunks, read by a thread as soon as they come.

    With two chunks in flight a worker must always be reading: a driver sending the next chunk and
    a worker sending a result, each larger than the pipe's buffer, would otherwise each wait for the
    other to read. The driver hanging up is end-of-file, raised as EOFError to the worker."""

    def __init__(self, conn: Connection) -> None:
        self._chunks: queue.SimpleQueue[EpisodeBatch | None] = queue.SimpleQueue()
        threading.Thread(target=self._read, args=(conn,), daemon=True).start()

    def _read(self, conn: Connection) -> None:
        try:
            while True:
                self._chunks.put(conn.recv())
        except (EOFError, OSError):
            self._chunks.put(None)

    def receive(self, block: bool) -> EpisodeBatch | None:
        """The next chunk; None when none has come yet and `block` is False."""
        try:
            chunk = self._chunks.get(block)
        except queue.Empty:
            return None
        if chunk is None:
            raise EOFError
        return chunk


def _serve(conn: Connection, spec: EvaluatorSpec) -> None:
    """A worker process: say it is ready, then run chunks, in order, until the driver hangs up. Errors go back
    as tracebacks (an exception may not pickle) and end the worker."""
    # The driver stops its workers: Ctrl-C or a closed terminal (sent to the whole process group)
    # must not kill one mid-chunk first, and terminate() must work even if the driver, stopping,
    # already ignores SIGTERM (ignored signals are inherited).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        evaluator = LockstepEvaluator(spec)
        inbox = Inbox(conn)
        conn.send(("ok", None))
        # a chunk already received fills rows freed by the one running (continuous batching)
        evaluator.serve(inbox.receive, lambda r: conn.send(("ok", r)))
    except EOFError:
        return
    except Exception:
        conn.send(("error", traceback.format_exc()))


class ProcessPool(WorkerPool):
    """Worker processes (spawned: pybullet clients must not be forked), each with a pipe.

    Unlike multiprocessing.Pool, which hangs when a worker is killed mid-task, a dead worker shows
    as end-of-file on its pipe: the pool restarts it and runs its chunks again. A token is (slot,
    number): a worker answers in the order it was asked, so its oldest token is the one answered.
    """

    def __init__(self, spec: EvaluatorSpec, size: int) -> None:
        self._spec = spec
        self._context = mp.get_context("spawn")
        self._processes: dict[int, mp.process.BaseProcess] = {}
        self._conns: dict[int, Connection] = {}
        self._numbers = itertools.count()
        super().__init__(size)

    def pid(self, slot: int) -> int | None:
        return self._processes[slot].pid

    def _start(self, slot: int) -> tuple[int, int]:
        if slot in self._processes:
            self._stop(slot)
        parent, child = self._context.Pipe()
        process = self._context.Process(target=_serve, args=(child, self._spec), daemon=True)
        with single_threaded_env():
            start_without_main(process)
        child.close()
        self._processes[slot], self._conns[slot] = process, parent
        return slot, next(self._numbers)

    def _submit(self, slot: int, chunk: EpisodeBatch) -> tuple[int, int]:
        try:
            self._conns[slot].send(chunk)
        except OSError:
            pass  # the worker is gone: its pipe is at end-of-file and _outcome says so
        return slot, next(self._numbers)

    def _wait(self, tokens: list[Hashable], timeout: float) -> Hashable | None:
        oldest: dict[int, tuple[int, int]] = {}
        for slot, number in typing.cast(list[tuple[int, int]], tokens):
            if slot not in oldest or number < oldest[slot][1]:
                oldest[slot] = (slot, number)
        by_conn = {self._conns[slot]: token for slot, token in oldest.items()}
        ready = wait(list(by_conn), timeout)
        return by_conn[ready[0]] if ready else None

    def _outcome(self, token: Hashable) -> Any:
        slot = typing.cast(tuple[int, int], token)[0]
        try:
            status, payload = self._conns[slot].recv()
        except (EOFError, OSError) as err:
            process = self._processes[slot]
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


class ProcessBackend(PoolBackend):
    """Long-lived worker processes on this machine, one per core."""

    def __init__(self, spec: EvaluatorSpec, workers: int) -> None:
        super().__init__(ProcessPool(spec, workers))


BACKENDS = typing.get_args(ParallelSection.model_fields["backend"].annotation)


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
