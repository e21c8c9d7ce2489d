"""Every strategy trains every condition, from the API and the command line; experiments and the
pre-training cache do not depend on the strategy."""

import pytest

from evofeat.config import CONDITIONS
from evofeat.es import STRATEGIES
from evofeat.training.pretraining import pretraining_key
from helpers import FEATURES, TINY_ARGS, evofeat, metrics_without_time, train

# each condition with another strategy than openai-es, round robin
PAIRS = [(condition, list(STRATEGIES)[1 + i % 4]) for i, condition in enumerate(CONDITIONS)]


@pytest.mark.slow
@pytest.mark.parametrize("condition, strategy", PAIRS, ids=[f"{c}-{s}" for c, s in PAIRS])
def test_every_condition_trains_with_another_strategy(tmp_path, tiny_config, condition, strategy):
    config = tiny_config(run__condition=condition, es__strategy=strategy, **{**FEATURES, "run__steps": 1200})
    store = train(tmp_path, "a", config)
    rows = metrics_without_time(store)
    assert len(rows) >= 2 and rows[-1]["steps"] >= 1200
    assert store.load_checkpoint()["es"]["generation"] == len(rows)


def test_the_pretraining_cache_is_shared_by_all_strategies(tiny_config):
    keys = {str(pretraining_key(tiny_config(run__condition="StS*", es__strategy=s).resolved())) for s in STRATEGIES}
    assert len(keys) == 1


FEATURE_ARGS = [f"--set=features.{k.split('__')[1]}={v}" for k, v in FEATURES.items() if k.startswith("features__")]


@pytest.mark.slow
def test_train_and_an_experiment_with_another_strategy_from_the_command_line(tmp_path):
    ran = evofeat(
        "train", "--condition", "StS*", "--steps", 1500, *TINY_ARGS, *FEATURE_ARGS,
        "--set", "es.strategy=pgpe", "--out", tmp_path / "one",
    )
    assert ran.returncode == 0, ran.stderr
    assert 'strategy = "pgpe"' in (tmp_path / "one" / "walker2d-StS-star-s1" / "config.toml").read_text()

    grid = [*TINY_ARGS, *FEATURE_ARGS, "--set", "run.steps=1200", "--conditions", "EtE,StS", "--seeds", "1"]
    out = tmp_path / "exp"
    ran = evofeat("experiment", "quick/walker2d", "--out", out, *grid, "--set", "es.strategy=sep-cma-es")
    assert ran.returncode == 0, ran.stderr
    report = evofeat("report", out)
    assert report.returncode == 0, report.stderr
    other = evofeat("experiment", "quick/walker2d", "--out", out, *grid, "--set", "es.strategy=snes")
    assert other.returncode == 2 and "es.strategy: 'sep-cma-es' there, 'snes' now" in other.stderr
