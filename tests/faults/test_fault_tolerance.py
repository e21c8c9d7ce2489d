"""Lost workers: a killed pool process, a killed Ray actor and a lost Ray node (on a two-node
cluster simulated on this machine) leave every number of the run unchanged."""

import itertools
import os
import signal
import time

import numpy as np
import pytest

from evofeat.config import load_config
from evofeat.rollout import ProcessBackend
from evofeat.rundir.store import RunStore
from evofeat.training.preflight import evaluator_spec
from evofeat.training.trainer import Trainer
from helpers import TINY, metrics_without_time, train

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


def test_pool_workers_get_an_extractors_weights_once_per_version_and_again_after_a_restart():
    """The process pool strips a chunk's extractor arrays when its worker's previous chunk had the
    same version; the numbers are those of the serial evaluator, also when a worker is killed and
    its chunks run on a new one, which must then be sent the arrays again."""
    from evofeat.config import FeaturesSection
    from evofeat.features import EXTRACTORS, ExtractorSettings
    from evofeat.nets.mlp_policy import MLPPolicy
    from evofeat.rollout.batch import EpisodeBatch, EvaluatorSpec
    from evofeat.rollout.lockstep import LockstepEvaluator

    spec = EvaluatorSpec("evofeat/Walker2DBullet-v0", hidden=8, max_steps=40, action_noise=0.01)
    serial = LockstepEvaluator(spec)
    extractor = EXTRACTORS["StS"](serial.obs_dim, serial.act_dim, ExtractorSettings.of(FeaturesSection(hidden=8)), seed=3)
    extractor.set_standardization(np.random.default_rng(0).normal(0.0, 1.0, (50, serial.obs_dim)))
    exported = extractor.export()

    def batch(version, first_seed, episodes):
        policy = MLPPolicy(extractor.feature_dim, serial.act_dim, spec.hidden)
        rng = np.random.default_rng(first_seed)
        params = np.stack([policy.initial_params(rng) for _ in range(episodes)])
        weights = type(exported)(exported.kind, exported.arrays, version)
        return EpisodeBatch(params, np.arange(first_seed, first_seed + episodes), extractor=weights)

    backend = ProcessBackend(spec, 2)
    pool, sent = backend.pool, []  # (worker pid, version, arrays sent) of every chunk handed out
    strip = pool._without_held_weights

    def spy(slot, chunk):
        out = strip(slot, chunk)
        sent.append((pool.pid(slot), chunk.extractor.version, bool(out.extractor.arrays)))
        return out

    pool._without_held_weights = spy
    try:
        # the killed call lasts long enough for the replacement to come up and take chunks
        for version, first_seed, kill in [(1, 100, False), (1, 200, True), (2, 300, False)]:
            if kill:
                kill_on_submission(pool, lambda slot: os.kill(pool.pid(slot), signal.SIGKILL), n=3)
            b = batch(version, first_seed, 400 if kill else 24)
            got, expected = backend.evaluate(b), serial.run(b)
            np.testing.assert_array_equal(got.returns, expected.returns)
            np.testing.assert_array_equal(got.steps, expected.steps)
    finally:
        backend.close()
    seen = set()
    for pid, version, with_arrays in sent:  # arrays with a process's first chunk of a version only
        assert with_arrays == ((pid, version) not in seen), sent
        seen.add((pid, version))
    assert len({pid for pid, _, _ in sent}) == 3 and sum(a for _, _, a in sent) < len(sent) / 4
    assert pool.lost == 1
