"""Episode batches on Ray actors: the process pool's chunks and scheduling, on this machine or on a
cluster (DESIGN §1).

Ray is imported only when a RayBackend is made, so it stays an optional extra (`evofeat[ray]`).
Actors import evofeat's numpy side only (rollout, nets), never torch.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Hashable
from dataclasses import replace
from typing import Any

from evofeat.nets.feature_kernels import ExtractorWeights
from evofeat.rollout.batch import EpisodeBatch, EpisodeResults, EvaluatorSpec
from evofeat.rollout.lockstep import LockstepEvaluator
from evofeat.rollout.pool import SINGLE_THREAD_ENV, PoolBackend, WorkerLost, WorkerPool, WorkersUnavailable

# Ray's servers listen on all interfaces unless the node address is loopback, which Ray picks only
# with multi-machine clusters switched off; it reads the switch once, when it is imported.
LOCAL_ONLY_ENV = ("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")


def connect(address: str | None, cpus: int) -> bool:
    """Join the Ray cluster at `address` ("auto": the one this machine belongs to), or, with None
    or "local", start a private Ray with `cpus` CPUs, without dashboard and reachable from this machine only
    (when Ray was not imported before). True when this call connected, so the caller disconnects;
    False when Ray was already initialised (by a test, a notebook, an experiment)."""
    if address == "local":
        address = None
    if address is None and "ray" not in sys.modules:
        os.environ.setdefault(*LOCAL_ONLY_ENV)
    import ray

    if ray.is_initialized():
        return False
    quiet: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": False}
    if address is None:
        ray.init(address="local", num_cpus=cpus, include_dashboard=False, **quiet)
    else:
        ray.init(address=address, **quiet)
    return True


class EpisodeActor:
    """What each Ray actor holds: one LockstepEvaluator for the whole run.

    The extractor travels apart from the chunk, as an object-store reference shared by every chunk
    of a version (Ray resolves it from the node's store); the evaluator rebuilds its kernel only
    when the version changes."""

    def __init__(self, spec: EvaluatorSpec) -> None:
        self._evaluator = LockstepEvaluator(spec)

    def ready(self) -> None:
        """Answers once __init__ has finished: the pool's sign that the actor can take chunks."""

    def run(self, chunk: EpisodeBatch, extractor: ExtractorWeights | None) -> EpisodeResults:
        return self._evaluator.run(replace(chunk, extractor=extractor))


class ActorPool(WorkerPool):
    """One actor per slot, 1 CPU and one BLAS thread each; tokens are Ray object references.

    A dead actor (killed, or its node lost) is replaced by a new one, which Ray places wherever a
    CPU is free; an actor whose __init__ failed is a bug and ends the run with its error."""

    def __init__(self, spec: EvaluatorSpec, size: int, lost_workers_timeout_s: float = 60.0) -> None:
        import ray

        self._spec = spec
        self._timeout = lost_workers_timeout_s
        self._actor_class = ray.remote(num_cpus=1, runtime_env={"env_vars": SINGLE_THREAD_ENV})(EpisodeActor)
        self._actors: dict[int, Any] = {}
        self._weights: dict[tuple[str, int], Any] = {}
        super().__init__(size)

    def actor(self, slot: int) -> Any:
        return self._actors[slot]

    def run(self, chunks: list[EpisodeBatch]) -> list[EpisodeResults]:
        """As WorkerPool.run; each extractor version is put into the object store once, and kept
        only while chunks use it."""
        import ray

        shared = {}
        for chunk in chunks:
            if chunk.extractor is not None and chunk.extractor.key not in shared:
                key = chunk.extractor.key
                shared[key] = self._weights[key] if key in self._weights else ray.put(chunk.extractor)
        self._weights = shared
        return super().run(chunks)

    def _start(self, slot: int) -> Hashable:
        import ray

        if slot in self._actors:
            ray.kill(self._actors[slot])
        self._actors[slot] = self._actor_class.remote(self._spec)
        return self._actors[slot].ready.remote()

    def _submit(self, slot: int, chunk: EpisodeBatch) -> Hashable:
        weights = None if chunk.extractor is None else self._weights[chunk.extractor.key]
        return self._actors[slot].run.remote(replace(chunk, extractor=None), weights)

    def _wait(self, tokens: list[Hashable], timeout: float) -> Hashable | None:
        import ray

        ready, _ = ray.wait(tokens, num_returns=1, timeout=timeout)
        return ready[0] if ready else None

    def _check_stalled(self, seconds: float) -> None:
        """After the timeout without a result, stop if no live node can run an actor: the actors
        that replace lost ones would wait for a CPU forever. While one can, actors may still be
        on their way (a node joining, an autoscaler) and the wait goes on."""
        if seconds < self._timeout:
            return
        if not cpu_nodes():
            raise WorkersUnavailable(
                f"Ray lost all nodes able to run workers: no live node with a CPU for {seconds:.0f} s "
                "(parallel.lost_workers_timeout_s)"
            )

    def _outcome(self, token: Hashable) -> Any:
        import ray
        from ray.exceptions import ObjectLostError, RayActorError

        try:
            return ray.get(token)
        except RayActorError as err:
            if err.actor_init_failed:
                raise
            raise WorkerLost(str(err)) from err
        except ObjectLostError as err:  # the result was on a node that is gone
            raise WorkerLost(str(err)) from err

    def close(self) -> None:
        import ray

        for actor in self._actors.values():
            try:
                ray.kill(actor)
            except Exception:  # noqa: BLE001 - its node may be gone with it; nothing left to stop
                pass
        self._actors.clear()
        self._weights.clear()


def cpu_nodes() -> list[str]:
    """IDs of the live nodes that offer at least one CPU; none when Ray's control store is gone."""
    import ray

    try:
        nodes = ray.nodes()
    except Exception:  # noqa: BLE001 - the GCS itself is unreachable: no node can be used
        return []
    return [n["NodeID"] for n in nodes if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) >= 1]


class RayBackend(PoolBackend):
    """Long-lived Ray actors, created once per run: a local Ray (address None) or a cluster."""

    def __init__(
        self, spec: EvaluatorSpec, workers: int, address: str | None = None, lost_workers_timeout_s: float = 60.0
    ) -> None:
        self._connected = connect(address, workers)
        try:
            super().__init__(ActorPool(spec, workers, lost_workers_timeout_s))
        except BaseException:
            self._disconnect()
            raise

    def close(self) -> None:
        super().close()
        self._disconnect()

    def _disconnect(self) -> None:
        if self._connected:
            import ray

            ray.shutdown()
