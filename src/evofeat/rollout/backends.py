"""Where episode batches run: in this process (serial), on worker processes of this machine, or
(rollout.ray_backend) on Ray actors; the pool both share is in rollout.pool."""

from __future__ import annotations

import importlib.util
import itertools
import multiprocessing as mp
import os
import selectors
import signal
import socket
import struct
import time
import traceback
import typing
from collections.abc import Hashable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from multiprocessing.connection import Connection
from multiprocessing.reduction import ForkingPickler
from typing import Any

from evofeat.config import ParallelSection
from evofeat.errors import EvofeatError
from evofeat.nets.feature_kernels import ExtractorWeights
from evofeat.processes import start_without_main
from evofeat.rollout.batch import EpisodeBatch, EpisodeResults, EvaluatorSpec
from evofeat.rollout.lockstep import LockstepEvaluator
from evofeat.rollout.pool import SINGLE_THREAD_ENV, Backend, PoolBackend, WorkerLost, WorkerPool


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


def _serve(conn: Connection, spec: EvaluatorSpec) -> None:
    """A worker process: say it is ready, then run chunks, in order, until the driver hangs up.
    Errors go back as tracebacks (an exception may not pickle) and end the worker."""
    # The driver stops its workers: Ctrl-C or a closed terminal (sent to the whole process group)
    # must not kill one mid-chunk first, and terminate() must work even if the driver, stopping,
    # already ignores SIGTERM (ignored signals are inherited).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        evaluator = LockstepEvaluator(spec)
        conn.send(("ok", None))
        # a chunk already in the pipe fills rows freed by the one running (continuous batching);
        # the driver hanging up is end-of-file on recv
        evaluator.serve(lambda block: conn.recv() if block or conn.poll() else None, lambda r: conn.send(("ok", r)))
    except EOFError:
        return
    except Exception:
        conn.send(("error", traceback.format_exc()))


class ProcessPool(WorkerPool):
    """Worker processes (spawned: pybullet clients must not be forked), each with a pipe.

    Unlike multiprocessing.Pool, which hangs when a worker is killed mid-task, a dead worker shows
    as end-of-file on its pipe: the pool restarts it and runs its chunks again. A token is (slot,
    number): a worker answers in the order it was asked, so its oldest token is the one answered.

    The driver never blocks writing a chunk: what the pipe cannot take yet is kept and written
    while the driver waits for results. With two chunks in flight, a driver blocked sending the
    next chunk and a worker blocked sending a result, both larger than the pipe's buffers, would
    each wait for the other. (A reader thread in the worker avoids that too, but slowed StS
    workers: docs/benchmarks.md#what-the-workers-do.)
    """

    def __init__(self, spec: EvaluatorSpec, size: int) -> None:
        self._spec = spec
        self._context = mp.get_context("spawn")
        self._processes: dict[int, mp.process.BaseProcess] = {}
        self._conns: dict[int, Connection] = {}
        self._sockets: dict[int, socket.socket] = {}  # the pipes' driver ends, for writes that never block
        self._unsent: dict[int, bytes] = {}
        self._extractor_held: dict[int, tuple[str, int] | None] = {}  # what each worker's last chunk ran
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
        self._sockets[slot] = socket.socket(fileno=os.dup(parent.fileno()))
        self._unsent[slot] = b""
        self._extractor_held[slot] = None
        return slot, next(self._numbers)

    def _submit(self, slot: int, chunk: EpisodeBatch) -> tuple[int, int]:
        # framed as Connection.send frames it, for the worker's recv
        data = ForkingPickler.dumps(self._without_held_weights(slot, chunk))
        self._unsent[slot] += struct.pack("!i", len(data)) + bytes(data)
        self._write(slot)
        return slot, next(self._numbers)

    def _without_held_weights(self, slot: int, chunk: EpisodeBatch) -> EpisodeBatch:
        """`chunk` without its extractor's arrays when the worker's previous chunk had the same
        extractor version: a worker runs its chunks in order and keeps the kernel of the last one
        (LockstepEvaluator.kernel), so the arrays (~120 KB for StS) need not be pickled and sent
        with each of a generation's 20-30 chunks."""
        weights = chunk.extractor
        key = None if weights is None else weights.key
        held, self._extractor_held[slot] = self._extractor_held[slot], key
        if weights is None or key != held:
            return chunk
        return replace(chunk, extractor=ExtractorWeights(weights.kind, {}, weights.version))

    def _write(self, slot: int) -> None:
        """As much of the slot's unsent bytes as its pipe takes now."""
        unsent, sent = self._unsent[slot], 0
        try:
            with memoryview(unsent) as view:  # partial sends without copying what is left each time
                while sent < len(unsent):
                    sent += self._sockets[slot].send(view[sent:], socket.MSG_DONTWAIT)
        except BlockingIOError:
            pass
        except OSError:
            sent = len(unsent)  # the worker is gone: its pipe is at end-of-file and _outcome says so
        self._unsent[slot] = unsent[sent:]

    def _wait(self, tokens: list[Hashable], timeout: float) -> Hashable | None:
        oldest: dict[int, tuple[int, int]] = {}
        for slot, number in typing.cast(list[tuple[int, int]], tokens):
            if slot not in oldest or number < oldest[slot][1]:
                oldest[slot] = (slot, number)
        deadline = time.monotonic() + timeout
        while True:
            writing = [slot for slot, unsent in self._unsent.items() if unsent]
            with selectors.DefaultSelector() as selector:
                for slot, token in oldest.items():
                    selector.register(self._conns[slot], selectors.EVENT_READ, token)
                for slot in writing:  # the socket is a second descriptor of the pipe: registered apart
                    selector.register(self._sockets[slot], selectors.EVENT_WRITE, None)
                events = selector.select(max(0.0, deadline - time.monotonic()))
            for slot in writing:
                self._write(slot)
            ready = [key.data for key, mask in events if mask & selectors.EVENT_READ]
            if ready:
                return ready[0]
            if time.monotonic() >= deadline:
                return None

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
        self._sockets.pop(slot).close()
        self._unsent.pop(slot, None)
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
