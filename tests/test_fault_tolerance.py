"""Lost workers: a killed pool process, a killed Ray actor and a lost Ray node (on a two-node
cluster simulated on this machine) leave every number of the run unchanged."""

import itertools
import os
import signal
import time

import numpy as np
import pytest
from conftest import TINY, metrics_without_time, train

from evofeat.rollout import ProcessBackend
from evofeat.config import load_config
from evofeat.store import RunStore
from evofeat.trainer import Trainer, evaluator_spec

pytestmark = pytest.mark.slow  # subprocesses or long runs: `make test-fast` leaves them out

# Mid-run and mid-call: a tiny run's second backend call (the first generation's post-evaluation
# with the second generation's population) hands out chunks 7 to 14.
KILL_AT = 10


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The undisturbed run every test here compares with, trained once for the module."""
    return metrics_without_time(train(tmp_path_factory.mktemp("reference"), "reference", load_config(None, dict(TINY))))


def kill_on_submission(pool, kill, n=KILL_AT):
    """Call kill(slot) right after the pool hands its n-th chunk to the worker in slot: the chunk is
    then in flight (in the pipe, queued on the actor or running) when its worker dies."""
    submit, count = pool._submit, itertools.count(1)

    def submit_then_kill(slot, chunk):
        token = submit(slot, chunk)
        if next(count) == n:
            kill(slot)
        return token

    pool._submit = submit_then_kill


def test_a_pool_worker_killed_mid_generation_changes_nothing(tmp_path, tiny_config, reference):
    config = tiny_config(parallel__backend="processes", parallel__workers=2)
    backend = ProcessBackend(evaluator_spec(config.resolved()), 2)
    kill_on_submission(backend.pool, lambda slot: os.kill(backend.pool.pid(slot), signal.SIGKILL))
    try:
        disturbed = train(tmp_path, "killed", config, backend)
    finally:
        backend.close()
    assert backend.pool.lost == 1
    np.testing.assert_equal(metrics_without_time(disturbed), reference)


@pytest.fixture(scope="module")
def cluster():
    """A head node and a worker node of one CPU each; each test's backend connects on its own. The
    head gives up on a silent node after about a second (Ray's default: some fifteen)."""
    from evofeat.rollout.ray_backend import LOCAL_ONLY_ENV

    os.environ.setdefault(*LOCAL_ONLY_ENV)  # the nodes listen on localhost only (read when ray is imported)
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    quick_health_checks = {"health_check_period_ms": 200, "health_check_timeout_ms": 500, "health_check_failure_threshold": 3}
    head = {"num_cpus": 1, "include_dashboard": False, "_system_config": quick_health_checks}
    two_nodes = Cluster(initialize_head=True, head_node_args=head)
    two_nodes.add_node(num_cpus=1)
    two_nodes.wait_for_nodes()
    yield two_nodes
    two_nodes.shutdown()


def ray_config(tiny_config, cluster):
    return tiny_config(parallel__backend="ray", parallel__workers=2, parallel__ray_address=cluster.address)


def test_short_training_on_a_two_node_cluster(tmp_path, tiny_config, cluster, reference):
    import ray

    busy_cpus = []
    config = ray_config(tiny_config, cluster)
    store = RunStore.create(tmp_path / "cluster", config.resolved())
    Trainer(config, store).run(lambda row: busy_cpus.append(ray.cluster_resources()["CPU"] - ray.available_resources().get("CPU", 0)))
    assert not ray.is_initialized(), "the backend disconnects from the cluster it joined"
    assert set(busy_cpus) == {2.0}, "one actor on each node"
    np.testing.assert_equal(metrics_without_time(store), reference)


def ray_run_with_kill(tmp_path, tiny_config, cluster, kill):
    """A run on the cluster where kill(backend, slot) strikes mid-generation, and the backend."""
    from evofeat.rollout.ray_backend import RayBackend

    config = ray_config(tiny_config, cluster)
    backend = RayBackend(evaluator_spec(config.resolved()), 2, cluster.address)
    kill_on_submission(backend.pool, lambda slot: kill(backend, slot))
    try:
        return train(tmp_path, "killed", config, backend), backend
    finally:
        backend.close()


def test_a_ray_actor_killed_mid_generation_changes_nothing(tmp_path, tiny_config, cluster, reference):
    import ray

    disturbed, backend = ray_run_with_kill(tmp_path, tiny_config, cluster, lambda b, slot: ray.kill(b.pool.actor(slot)))
    assert backend.pool.lost == 1
    np.testing.assert_equal(metrics_without_time(disturbed), reference)


def lose_the_worker_node(cluster, backend):
    """Kill the worker node's Ray processes and return once its actor is declared dead (when the
    head's health checks give up on the node)."""
    import ray

    node = next(iter(cluster.worker_nodes))
    actors = [backend.pool.actor(slot) for slot in range(backend.pool.size)]
    where = lambda actor: ray.get_runtime_context().get_node_id()  # noqa: E731 (a lambda travels by value)
    doomed = actors[ray.get([a.__ray_call__.remote(where) for a in actors]).index(node.node_id)]
    cluster.remove_node(node, allow_graceful=False)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            ray.get(doomed.ready.remote(), timeout=1)
        except ray.exceptions.RayActorError:
            return
        except ray.exceptions.GetTimeoutError:
            pass
    raise AssertionError("the lost node's actor still answers")


def test_a_node_lost_mid_generation_changes_nothing(tmp_path, tiny_config, cluster, reference):
    """The worker node goes and does not come back: the head's actor does the rest of the run."""
    disturbed, backend = ray_run_with_kill(tmp_path, tiny_config, cluster, lambda b, slot: lose_the_worker_node(cluster, b))
    assert backend.pool.lost == 1
    np.testing.assert_equal(metrics_without_time(disturbed), reference)
    cluster.add_node(num_cpus=1)
