"""A run's rows and budget, and who plays which episode seeds (determinism: tests/determinism/)."""

import numpy as np
import pytest

from evofeat.rundir.store import load_npz
from helpers import train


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
