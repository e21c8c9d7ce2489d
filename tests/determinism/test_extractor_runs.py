"""The determinism suite for runs with an extractor: the same numbers with one and two workers,
and after a stop and resume (the * conditions train between generations, so the checkpoint holds
the extractor, its optimizer and the buffer)."""

import numpy as np
import pytest

from evofeat.rundir.store import RunStore, load_npz
from evofeat.training.trainer import Trainer
from helpers import FEATURES, metrics_text_without_time, stop_after
from helpers import metrics_without_time as compared
from helpers import train_with_versions as run


@pytest.mark.parametrize("condition", [pytest.param("AE-FM*", marks=pytest.mark.slow), "FStS"])
def test_same_metrics_with_one_and_two_workers(tmp_path, tiny_config, condition):
    serial, _, _ = run(tmp_path, "serial", tiny_config(run__condition=condition, **FEATURES))
    pooled, _, _ = run(
        tmp_path,
        "pooled",
        tiny_config(run__condition=condition, parallel__backend="processes", parallel__workers=2, **FEATURES),
    )
    np.testing.assert_equal(compared(serial), compared(pooled))


# the frozen StS too: its drift and training time are 0.0, which a rewrite once wrote as 0
@pytest.mark.parametrize(
    "condition, strategy",
    [("StS*", "openai-es"), ("StS", "openai-es"), pytest.param("StS*", "sep-cma-es", marks=pytest.mark.slow)],
)
def test_resume_of_an_extractor_run_equals_the_uninterrupted_run(tmp_path, tiny_config, condition, strategy):
    config = tiny_config(run__condition=condition, es__strategy=strategy, **FEATURES)
    straight, _, _ = run(tmp_path, "straight", config)
    generations = len(straight.read_metrics())

    stopped = RunStore.create(tmp_path / "stopped", config.resolved())
    first = Trainer(config, stopped)
    with pytest.raises(KeyboardInterrupt):
        first.run(stop_after(2))
    resumed = Trainer(config, RunStore.open(stopped.path))
    assert resumed.es.generation == 2
    resumed.run()
    assert len(stopped.read_metrics()) == generations
    np.testing.assert_equal(compared(stopped), compared(straight))
    assert metrics_text_without_time(stopped) == metrics_text_without_time(straight)
    a, b = load_npz(straight.checkpoint_path), load_npz(stopped.checkpoint_path)
    assert a.keys() == b.keys()
    for key in a.keys() - {"trainer/wall_time"}:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
