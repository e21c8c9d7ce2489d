"""The determinism suite (docs/design.md#determinism): given a seed, a run gives the same numbers
with any worker count and scheduling, after a stop and resume, and when repeated. The backends
(Ray against processes) are compared in test_ray_backend.py, episodes against their environment's
history in test_episode_history.py.

The repeated command: with 2 workers, which worker runs which chunk changes from run to run; before episodes were made
independent of their environment's history, this changed returns in the 4th-5th significant digit
in 2 runs out of 4 of this very command (at 60,000 steps). The per-episode trace must agree too.
"""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evofeat.rundir.store import RunStore, load_npz
from evofeat.training.trainer import Trainer
from helpers import metrics_text_without_time, metrics_without_time, train

EVOFEAT = Path(sys.executable).with_name("evofeat")  # the console script, as a user runs it
COMMAND = ["train", "--env", "walker2d", "--condition", "EtE", "--steps", "30000", "--seed", "5", "--set", "run.trace=true"]


def train_command(out: Path, workers: int) -> Path:
    done = subprocess.run(
        [str(EVOFEAT), *COMMAND, "--workers", str(workers), "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stderr
    return out / "walker2d-EtE-s5"


def numbers(run: Path) -> tuple[list[dict[str, str]], dict[str, np.ndarray]]:
    with open(run / "metrics.csv", newline="") as fh:
        rows = [{k: v for k, v in row.items() if k != "wall_time"} for row in csv.DictReader(fh)]
    traces = {}
    for path in sorted((run / "trace").glob("gen-*.npz")):
        with np.load(path, allow_pickle=False) as data:
            traces.update({f"{path.stem}/{key}": data[key] for key in data.files})
    return rows, traces


@pytest.mark.slow
def test_repeated_runs_with_two_workers_equal_the_one_worker_run(tmp_path):
    rows, traces = numbers(train_command(tmp_path / "w1", workers=1))
    assert len(rows) >= 8 and len(traces) == 6 * len(rows)
    for repeat in range(5):
        again_rows, again_traces = numbers(train_command(tmp_path / f"w2-{repeat}", workers=2))
        assert again_rows == rows, f"repeat {repeat}"
        assert again_traces.keys() == traces.keys()
        for key, value in traces.items():
            np.testing.assert_array_equal(again_traces[key], value, err_msg=f"repeat {repeat}: {key}")


STRATEGIES = ["openai-es", "pgpe", "snes", "cma-es", "sep-cma-es"]


# pycma's two are slow to start: their worker-count runs go with the slow tests, their resumes stay
@pytest.mark.parametrize("strategy", [s if "cma" not in s else pytest.param(s, marks=pytest.mark.slow) for s in STRATEGIES])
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
    assert metrics_text_without_time(stopped) == metrics_text_without_time(straight)
    np.testing.assert_array_equal(
        load_npz(straight.checkpoint_path)["es/center"], load_npz(stopped.checkpoint_path)["es/center"]
    )
    np.testing.assert_array_equal(load_npz(straight.best_path)["params"], load_npz(stopped.best_path)["params"])
