"""The quick start (`make run`, presets/quick/start.toml) is a committed run of the HalfCheetah grid,
so the README can say what its result is before a user has it: its settings are that run's, and
its first generations are that run's metrics bit for bit."""

from pathlib import Path

import pytest

from evofeat.config import load_config
from evofeat.rundir.kernels import cpu_kernels, kernels_env
from evofeat.rundir.store import RunStore
from evofeat.training.checkpoints import run_settings
from helpers import evofeat
from test_results import GENERATIONS, RESULTS, recorded_kernels, without_clock

COMMITTED = RESULTS / "reproduction" / "halfcheetah" / "halfcheetah-EtE-s1"
PRESET = "presets/quick/start.toml"


def test_the_quick_start_has_the_committed_runs_settings():
    """All but the extractor's, which EtE has none of, and where the run is written."""
    ours = run_settings(load_config(PRESET).resolved())
    theirs = run_settings(RunStore(COMMITTED).load_config())
    for settings in (ours, theirs):
        del settings["features"]
        settings["run"].pop("out", None)
    assert ours == theirs


def test_the_quick_start_computes_the_committed_runs_first_generations(tmp_path: Path):
    env = kernels_env(recorded_kernels(COMMITTED), cpu_kernels())
    if env is None:
        pytest.skip(f"{COMMITTED.name}'s kernels cannot run on this machine")
    committed = RunStore(COMMITTED).read_metrics()[:GENERATIONS]
    budget = int(committed[-1]["steps"])
    result = evofeat("train", PRESET, "--steps", budget, "--workers", 2, "--out", tmp_path, env=env)
    assert result.returncode == 0, result.stderr
    columns = (COMMITTED / "metrics.csv").read_text().partition("\n")[0].split(",")
    again = RunStore(tmp_path / COMMITTED.name).read_metrics()
    assert without_clock(again, columns) == without_clock(committed, columns)
