"""The Ray backend on a local Ray: the process backend's numbers with any number of actors, each
extractor version put into the object store once, actors without torch and with one BLAS thread,
and the command line."""

import importlib.util
import os
import sys

import numpy as np
import pytest

from evofeat.rundir.store import RunStore
from evofeat.training.preflight import evaluator_spec
from evofeat.training.trainer import Trainer
from helpers import FEATURES, evofeat, metrics_without_time, train

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs the ray extra")


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One local Ray (2 CPUs) for the module, started as evofeat starts it; backends find it running
    and leave it running."""
    from evofeat.rollout.ray_backend import connect

    assert connect(None, 2)
    import ray

    yield ray
    ray.shutdown()


@pytest.mark.parametrize("strategy", ["openai-es", "snes"])
def test_ete_run_equals_the_process_backend_with_one_and_two_actors(tmp_path, tiny_config, strategy):
    pooled = train(tmp_path, "pool", tiny_config(es__strategy=strategy, parallel__backend="processes", parallel__workers=2))
    for workers in (1, 2):
        on_ray = train(
            tmp_path, f"ray{workers}", tiny_config(es__strategy=strategy, parallel__backend="ray", parallel__workers=workers)
        )
        np.testing.assert_equal(metrics_without_time(on_ray), metrics_without_time(pooled))


def test_star_run_equals_the_process_backend_and_puts_each_extractor_once(tmp_path, tiny_config, local_ray, monkeypatch):
    from evofeat.rollout.ray_backend import RayBackend

    # 3 generations, as little feature training as will still change the weights each generation
    lean = {"run__steps": 1200, "features__pretrain_epochs": 1, "features__continual_epochs": 1}
    settings = {**FEATURES, **lean, "run__condition": "StS*", "parallel__workers": 2}
    pooled = train(tmp_path, "pool", tiny_config(parallel__backend="processes", **settings))
    put, versions = local_ray.put, []

    def recording_put(value, **kwargs):
        versions.append((value.kind, value.version))
        return put(value, **kwargs)

    monkeypatch.setattr(local_ray, "put", recording_put)
    config = tiny_config(parallel__backend="ray", **settings)
    backend = RayBackend(evaluator_spec(config.resolved()), 2)
    try:
        store = RunStore.create(tmp_path / "ray", config.resolved())
        Trainer(config, store, backend).run()
        # a lambda travels by value (a function of this module would be looked up in the actor)
        look = lambda actor: ("torch" in sys.modules, os.environ.get("OPENBLAS_NUM_THREADS"))  # noqa: E731
        inside_actors = local_ray.get([backend.pool.actor(slot).__ray_call__.remote(look) for slot in range(2)])
    finally:
        backend.close()
    np.testing.assert_equal(metrics_without_time(store), metrics_without_time(pooled))
    assert len(versions) >= 3 and len(set(versions)) == len(versions), versions
    assert inside_actors == [(False, "1"), (False, "1")], "actors: no torch, one BLAS thread"


def test_command_line_trains_on_a_running_ray_at_its_address(tmp_path, local_ray):
    address = local_ray.get_runtime_context().gcs_address
    tiny = ["--set", "es.sample_size=3", "--set", "eval.max_steps=40", "--set", "eval.post_episodes=2"]
    result = evofeat(
        "train", "--steps", 300, "--out", tmp_path, *tiny, "--backend", "ray", "--workers", 2, "--ray-address", address
    )
    assert result.returncode == 0, result.stderr
    assert "backend ray × 2" in result.stdout
    config = RunStore.open(tmp_path / "walker2d-EtE-s1").load_config()
    assert (config.parallel.backend, config.parallel.ray_address) == ("ray", address)
