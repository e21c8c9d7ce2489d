"""Where episode batches run: in this process (serial) or in a pool of worker processes.

A backend splits a batch into contiguous chunks; each worker steps a chunk in lockstep. Every episode
depends only on (params, seed, normalisation), so results do not depend on the number of workers or
on which worker ran which chunk.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from typing import Protocol

from evofeat.rollout.lockstep import EpisodeBatch, EpisodeResults, EvaluatorSpec, LockstepEvaluator

# Episodes end at different times: several chunks per worker, handed out as workers become free,
# keep the cores busy to the end of a generation. An extractor's per-step numpy work is mostly
# call overhead shared by the chunk's episodes, so with one, chunks stay larger (~10 episodes).
CHUNKS_PER_WORKER = 8
CHUNKS_PER_WORKER_WITH_EXTRACTOR = 2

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


_worker_evaluator: LockstepEvaluator | None = None


def _init_worker(spec: EvaluatorSpec) -> None:
    global _worker_evaluator
    _worker_evaluator = LockstepEvaluator(spec)


def _run_chunk(batch: EpisodeBatch) -> EpisodeResults:
    assert _worker_evaluator is not None, "worker used before initialisation"
    return _worker_evaluator.run(batch)


def chunks_per_worker(batch: EpisodeBatch) -> int:
    return CHUNKS_PER_WORKER if batch.extractor is None else CHUNKS_PER_WORKER_WITH_EXTRACTOR


class ProcessBackend:
    """Long-lived worker processes (spawned: pybullet clients must not be forked), one per core."""

    def __init__(self, spec: EvaluatorSpec, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        saved = {name: os.environ.get(name) for name in SINGLE_THREAD_ENV}
        os.environ.update(SINGLE_THREAD_ENV)
        try:
            self._pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=(spec,))
        finally:
            for name, value in saved.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value

    def evaluate(self, batch: EpisodeBatch) -> EpisodeResults:
        return self.evaluate_many([batch])[0]

    def evaluate_many(self, batches: list[EpisodeBatch]) -> list[EpisodeResults]:
        split = [b.split(self.workers * chunks_per_worker(b)) for b in batches]
        results = iter(self._pool.imap(_run_chunk, [c for chunks in split for c in chunks], chunksize=1))
        return [EpisodeResults.concatenate([next(results) for _ in chunks]) for chunks in split]

    def close(self) -> None:
        self._pool.terminate()
        self._pool.join()


BACKENDS = ("serial", "processes")


def make_backend(name: str, spec: EvaluatorSpec, workers: int) -> Backend:
    if name == "serial":
        return SerialBackend(spec)
    if name == "processes":
        return ProcessBackend(spec, workers)
    raise ValueError(f"unknown backend {name!r}: use one of {', '.join(BACKENDS)}")
