"""Determinism of whole runs: across worker counts and across a stop and resume."""

import numpy as np
import pytest
from conftest import metrics_without_time, train

from evofeat.rundir.store import RunStore, load_npz
from evofeat.training.trainer import Trainer


def test_metrics_rows_and_budget(tmp_path, tiny_config):
    store = train(tmp_path, "a", tiny_config())
    rows = store.read_metrics()
    assert len(rows) >= 3
    assert [r["generation"] for r in rows] == list(range(1, len(rows) + 1))
    for r in rows:
        assert r["steps"] == r["steps_es"] + r["steps_post"] + r["steps_features"]
    assert rows[-1]["steps"] >= 700 > rows[-2]["steps"]
    best = [r["best_post_fitness"] for r in rows]
    assert best == list(np.maximum.accumulate([r["gen_post_fitness"] for r in rows]))
    agent = load_npz(store.best_path)
    assert float(agent["fitness"]) == best[-1]


STRATEGIES = ["openai-es", "pgpe", "snes", "cma-es", "sep-cma-es"]


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_same_metrics_with_one_and_two_workers(tmp_path, tiny_config, strategy):
    serial = train(tmp_path, "serial", tiny_config(es__strategy=strategy))
    pooled = train(tmp_path, "pool", tiny_config(es__strategy=strategy, parallel__backend="processes", parallel__workers=2))
    np.testing.assert_equal(metrics_without_time(serial), metrics_without_time(pooled))
    a, b = load_npz(serial.best_path), load_npz(pooled.best_path)
    np.testing.assert_array_equal(a["params"], b["params"])


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_resume_gives_the_same_run_as_never_stopping(tmp_path, tiny_config, strategy):
    config = tiny_config(es__strategy=strategy)
    straight = train(tmp_path, "straight", config)

    stopped = RunStore.create(tmp_path / "stopped", config.resolved())
    trainer = Trainer(config, stopped)
    from evofeat.rollout import SerialBackend
    from evofeat.training.preflight import evaluator_spec

    backend = SerialBackend(evaluator_spec(trainer.config))
    trainer.run_generation(backend)
    trainer.run_generation(backend)
    # a crash after the metrics row of generation 3 was written but before its checkpoint
    trainer.store.save_checkpoint(trainer.state_dict())
    saved = trainer.state_dict()
    trainer.run_generation(backend)
    stopped.save_checkpoint(saved)
    backend.close()

    resumed = Trainer(config, RunStore.open(stopped.path))
    assert resumed.es.generation == 2
    resumed.run()
    np.testing.assert_equal(metrics_without_time(stopped), metrics_without_time(straight))
    np.testing.assert_array_equal(
        load_npz(straight.checkpoint_path)["es/center"], load_npz(stopped.checkpoint_path)["es/center"]
    )
    np.testing.assert_array_equal(load_npz(straight.best_path)["params"], load_npz(stopped.best_path)["params"])


@pytest.mark.parametrize("strategy, mirrored", [("pgpe", True), ("snes", False), ("cma-es", False)])
def test_mirrored_pairs_share_episode_seeds_and_other_samples_have_their_own(tmp_path, tiny_config, strategy, mirrored):
    store = train(tmp_path, "a", tiny_config(es__strategy=strategy, run__steps=300, run__trace=True))
    seeds = load_npz(store.trace_path(1))["es_seeds"]
    assert seeds.size == 6
    if mirrored:
        np.testing.assert_array_equal(seeds[0::2], seeds[1::2])
        assert len(set(seeds[0::2])) == 3
    else:
        assert len(set(seeds)) == 6
