"""Experiments: the grid, skipping finished runs, resuming interrupted ones, recording failures,
status, the shared pre-training cache, and the commands as a user meets them."""

import io
import time

import numpy as np
import pytest
from rich.console import Console

import evofeat.experiments.grid as experiment
import evofeat.experiments.local as experiment_local
from evofeat.console.progress import ExperimentProgress
from evofeat.console.status import status_table
from evofeat.errors import EvofeatError
from evofeat.experiments.grid import parse_conditions, parse_seeds, plan_experiment
from evofeat.experiments.local import run_experiment
from evofeat.features.cache import PretrainedCache
from evofeat.rundir.runs import read_runs
from evofeat.rundir.store import RunStore
from evofeat.training.feature_phase import FeatureLearning
from evofeat.training.pretraining import pretraining_key
from evofeat.training.trainer import Trainer
from helpers import CLOCK_COLUMNS, FEATURES, assert_one_line_error, evofeat, metrics_without_time

FAST_FEATURES = {**FEATURES, "run__steps": 1200, "features__pretrain_max_updates": 4, "features__continual_max_updates": 4}

TINY_EXPERIMENT = """
[run]
steps = 1200
[es]
sample_size = 3
[eval]
max_steps = 40
post_episodes = 2
[policy]
normalize_fraction = 0.5
[parallel]
backend = "serial"
[features]
random_episodes = 30
pretrain_epochs = 3
continual_epochs = 3
replace_fraction = 0.05
hidden = 16
pretrain_max_updates = 4
continual_max_updates = 4
[experiment]
conditions = ["EtE", "StS"]
seeds = [1, 2]
"""


@pytest.fixture
def experiment_file(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_EXPERIMENT)
    return path


def quiet_progress(plan):
    return ExperimentProgress(Console(file=io.StringIO()), plan.states())


def metrics_texts(out):
    return {p.parent.name: p.read_text() for p in sorted(out.glob("*/metrics.csv"))}


def test_seeds_conditions_and_grid_from_file_and_flags(experiment_file):
    assert parse_seeds("1-3,7") == (1, 2, 3, 7) and parse_seeds([2, 1]) == (1, 2) and parse_seeds(4) == (4,)
    for bad in ("3-1", "a-b", "1-", "-2", ""):
        with pytest.raises(EvofeatError, match="bad seeds"):
            parse_seeds(bad)
    assert parse_conditions("EtE,StS*") == ("EtE", "StS*")
    with pytest.raises(EvofeatError, match="'Foo'.*StS\\*"):
        parse_conditions("EtE,Foo")
    base, grid = experiment.load_experiment(experiment_file, seeds="3-4", sets=["es.sigma=0.05"])
    assert grid == experiment.Grid(("walker2d",), ("EtE", "StS"), (3, 4)) and base.es.sigma == 0.05
    with pytest.raises(EvofeatError, match="run.seed cannot be set"):
        experiment.load_experiment(experiment_file, sets=["run.seed=3"])
    experiment_file.write_text(TINY_EXPERIMENT + "replicas = 3\n")
    with pytest.raises(EvofeatError, match="'replicas'"):
        experiment.load_experiment(experiment_file)


def test_a_setting_of_the_grids_envs_alone_is_checked_against_them(tmp_path):
    """env.reward on a grid of MuJoCo tasks whose file names no run.env: it was checked against the
    default env (walker2d, pybullet) and refused; every cell is a MuJoCo task, so it applies."""
    grid = tmp_path / "mujoco.toml"
    grid.write_text('[experiment]\nenvs = ["walker2d-mujoco", "hopper-mujoco"]\nconditions = ["EtE"]\n')
    base, cells = experiment.load_experiment(grid, sets=["env.reward=es"])
    configs = experiment.run_configs(base, cells, tmp_path / "out")
    assert [(c.run.env, c.env.reward) for c in configs] == [("walker2d-mujoco", "es"), ("hopper-mujoco", "es")]
    grid.write_text('[experiment]\nenvs = ["walker2d-mujoco", "walker2d"]\n')
    base, cells = experiment.load_experiment(grid, sets=["env.reward=es"])
    with pytest.raises(EvofeatError, match="env.reward applies to .* not to 'walker2d'"):
        experiment.run_configs(base, cells, tmp_path / "out")


@pytest.mark.slow
def test_experiment_resumes_skips_finished_runs_and_records_failures(tmp_path, experiment_file, monkeypatch):
    out = tmp_path / "exp"

    class StopAfterTwo(ExperimentProgress):
        def generation(self, row):
            super().generation(row)
            if row["generation"] == 2:
                raise KeyboardInterrupt

    plan = plan_experiment(experiment_file, out)
    assert [s.path.name for s in plan.stores] == [
        "walker2d-EtE-s1", "walker2d-EtE-s2", "walker2d-StS-s1", "walker2d-StS-s2"
    ]
    with pytest.raises(KeyboardInterrupt):
        run_experiment(plan, StopAfterTwo(Console(file=io.StringIO()), plan.states()))
    assert [r.status for r in read_runs(out)] == ["unfinished", "not started", "not started", "not started"]

    class Failing(Trainer):
        def run(self, on_generation=None):
            if self.config.run.condition == "StS" and self.config.run.seed == 2:
                raise RuntimeError("simulated crash")
            super().run(on_generation)

    monkeypatch.setattr(experiment_local, "Trainer", Failing)
    plan = plan_experiment(experiment_file, out)
    progress = quiet_progress(plan)
    runs = run_experiment(plan, progress)
    assert [r.status for r in runs] == ["finished", "finished", "finished", "failed"]
    assert (progress.done_runs, progress.failed_runs) == (3, 1)
    assert "RuntimeError: simulated crash" in (out / "walker2d-StS-s2" / "error.txt").read_text()
    assert runs[3].error == "RuntimeError: simulated crash"
    assert progress.steps_done == sum(min(r.steps, r.config.run.steps) for r in runs)

    # the interrupted run continued where it stopped: the numbers of a run that never stopped
    straight = RunStore.create(tmp_path / "straight", runs[0].config)
    Trainer(runs[0].config, straight).run()
    resumed = runs[0].metrics
    assert [r["generation"] for r in resumed] == list(range(1, len(resumed) + 1))
    np.testing.assert_equal(
        [{k: v for k, v in r.items() if k not in CLOCK_COLUMNS} for r in resumed], metrics_without_time(straight)
    )

    table = io.StringIO()
    Console(file=table, width=200).print(status_table(runs))
    assert table.getvalue().count("✓") == 3 and "failed" in table.getvalue()

    monkeypatch.undo()
    before = metrics_texts(out)
    plan = plan_experiment(experiment_file, out)
    runs = run_experiment(plan, quiet_progress(plan))
    assert all(r.finished for r in runs)
    after = metrics_texts(out)
    assert {k: after[k] for k in before if k != "walker2d-StS-s2"} == {
        k: v for k, v in before.items() if k != "walker2d-StS-s2"
    }, "finished runs are skipped: no rows added"
    assert not (out / "walker2d-StS-s2" / "error.txt").exists()
    assert sorted(p.name for p in (out / "pretrained").iterdir()) == ["walker2d-StS-s1", "walker2d-StS-s2"]

    with pytest.raises(EvofeatError, match="es.sample_size: 3 there, 4 now"):
        plan_experiment(experiment_file, out, sets=["es.sample_size=4"])


def test_a_larger_budget_extends_finished_runs_to_the_numbers_of_a_run_given_it_from_the_start(tmp_path, experiment_file):
    import evofeat

    def metrics(folder):
        rows = RunStore(folder / "walker2d-StS-star-s1").read_metrics()
        return [{k: v for k, v in row.items() if k not in CLOCK_COLUMNS} for row in rows]

    out, straight = tmp_path / "exp", tmp_path / "straight"
    evofeat.experiment(experiment_file, out=out, conditions="StS*", seeds="1", progress=False)
    shorter = metrics(out)
    said = io.StringIO()
    evofeat.experiment(experiment_file, out=out, conditions="StS*", seeds="1", overrides={"run.steps": 2400},
                       progress=Console(file=said, width=300))
    assert "raised the budget to 2,400 steps, going on from where they ended: walker2d-StS-star-s1" in said.getvalue()
    evofeat.experiment(experiment_file, out=straight, conditions="StS*", seeds="1", overrides={"run.steps": 2400}, progress=False)
    extended = metrics(out)
    assert len(extended) > len(shorter) and extended[: len(shorter)] == shorter
    np.testing.assert_equal(extended, metrics(straight))
    assert RunStore.open(out / "walker2d-StS-star-s1").load_config().run.steps == 2400

    with pytest.raises(EvofeatError, match="has a budget of 2,400 steps, above the 1,200 asked now"):
        plan_experiment(experiment_file, out, "StS*", "1")
    assert RunStore.open(out / "walker2d-StS-star-s1").load_config().run.steps == 2400


def test_runs_at_once_start_no_process_for_a_finished_grid(tmp_path, experiment_file, monkeypatch):
    plan = plan_experiment(experiment_file, tmp_path / "exp", "EtE", "1")
    run_experiment(plan, quiet_progress(plan))
    started = []
    monkeypatch.setattr(experiment_local, "start_without_main", started.append)
    states = experiment_local.run_at_once(plan, 2, quiet_progress(plan), poll_s=0.01)
    assert started == [] and [s.status for s in states] == ["finished"]


def test_cached_pretraining_gives_the_same_run_and_serves_the_star_twin(tmp_path, tiny_config, monkeypatch):
    cache = PretrainedCache(tmp_path / "pretrained")

    def run(name, condition, with_cache):
        config = tiny_config(run__condition=condition, **FAST_FEATURES)
        store = RunStore.create(tmp_path / name, config.resolved())
        Trainer(config, store, cache=cache if with_cache else None).run()
        return metrics_without_time(store)

    run("plain", "StS", with_cache=True)  # pre-trains and fills the cache
    assert cache.path("walker2d-StS-s1").is_file()
    uncached = run("star-alone", "StS*", with_cache=False)

    def no_pretraining(*args):
        raise AssertionError("the cache should have served this run")

    monkeypatch.setattr(FeatureLearning, "pretrain", no_pretraining)
    cached = run("star-cached", "StS*", with_cache=True)
    np.testing.assert_equal(cached, uncached)  # steps_features still counts the random dataset
    assert cached[0]["steps_features"] > 0

    name, settings = pretraining_key(tiny_config(run__condition="StS*", **FAST_FEATURES).resolved())
    changed = dict(settings, features=dict(settings["features"], pretrain_epochs=4))
    with pytest.raises(EvofeatError, match="features.pretrain_epochs: 3 there, 4 now"):
        cache.load(name, changed)
    # settings read only during evolution do not split the cache
    other = tiny_config(run__condition="StS", **{**FAST_FEATURES, "features__continual_epochs": 7, "features__segment_steps": 9})
    assert pretraining_key(other.resolved()) == (name, settings)


@pytest.mark.slow
def test_experiment_status_report_and_train_with_pretrained_from_the_command_line(tmp_path, experiment_file):
    out = tmp_path / "exp"
    ran = evofeat("experiment", experiment_file, "--out", out, "--conditions", "StS", "--seeds", "1")
    assert ran.returncode == 0, ran.stderr
    assert "runs 1 done, 0 running, 0 left" in ran.stdout and "1 of 1 runs finished" in ran.stdout

    status = evofeat("status", out)
    assert status.returncode == 0, status.stderr
    assert "StS" in status.stdout and status.stdout.count("✓") == 1 and "1 of 1 runs finished" in status.stdout

    report = evofeat("report", out)
    assert report.returncode == 0, report.stderr
    assert {p.name for p in (out / "report").iterdir()} == {
        "curves-walker2d.png", "mse-walker2d.png", "report.md", "report.html"
    }

    alone = evofeat(
        "train", experiment_file, "--condition", "StS*", "--pretrained", out / "pretrained", "--out", tmp_path / "alone",
    )
    assert alone.returncode == 0, alone.stderr
    assert f"reusing the random-action dataset and pre-training in {out / 'pretrained' / 'walker2d-StS-s1'}" in alone.stdout


@pytest.mark.slow
@pytest.mark.parametrize(
    "args, fragments",
    [
        (["--conditions", "EtE,Foo"], ["'Foo'", "StS*"]),
        (["--seeds", "5-1"], ["'5-1'", "reversed, write 1-5"]),
        (["--seeds", "x"], ["'x'", "1-10"]),
    ],
)
def test_bad_experiment_input_is_one_line_and_exit_2(tmp_path, experiment_file, args, fragments):
    result = evofeat("experiment", experiment_file, "--out", tmp_path / "exp", *args)
    assert_one_line_error(result, *fragments)
    assert not (tmp_path / "exp").exists()


@pytest.mark.slow
def test_status_and_report_of_a_folder_without_runs(tmp_path):
    assert_one_line_error(evofeat("status", tmp_path), "no run directories")
    assert_one_line_error(evofeat("report", tmp_path), "no run directories")


def test_status_sums_the_running_runs_speed_into_a_time_left(tmp_path):
    """Two runs held by a trainer, at 100 and 300 steps/s over their last generations; one not
    started. status says 400 steps/s together and the time the steps left take at that pace."""
    from evofeat.config import load_config
    from evofeat.console.status import status_summary
    from evofeat.rundir.runs import read_runs
    from evofeat.rundir.store import METRICS_COLUMNS

    locks = []
    for seed, rate in ((1, 100.0), (2, 300.0), (3, None)):
        config = load_config(None, {("run", "seed"): seed, ("run", "steps"): 100_000}).resolved()
        store = RunStore.create(tmp_path / f"walker2d-EtE-s{seed}", config)
        if rate is None:
            continue
        for g in range(1, 21):
            row = {k: 0.0 for k in METRICS_COLUMNS}
            row.update(generation=g, steps=1000 * g, wall_time=1000 * g / rate)
            store.append_metrics(row)
        locks.append(store.lock())
    try:
        line = status_summary(read_runs(tmp_path))
    finally:
        for lock in locks:
            lock.release()
    left = 300_000 - 40_000
    assert "2 running" in line and "running at 400 steps/s together" in line
    assert f"about {time.strftime('%H:%M:%S', time.gmtime(left / 400))} left" in line
