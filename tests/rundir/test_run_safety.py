"""Run safety through the console command (issue 12): one writer per run folder, nothing written
for input that cannot run, resume that checks what it resumes, signals, the budget said aloud."""

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import tomllib

from evofeat.rundir.runlock import RunLock
from evofeat.rundir.store import RunStore
from helpers import COMMAND, assert_one_line_error, evofeat, start, user_env, wait_for
from helpers import TINY_ARGS as TINY
from helpers import metrics_without_time as comparable

FEATURE_TINY = [
    *TINY, "--condition", "StS", "--set", "features.hidden=8", "--set", "features.pretrain_epochs=2",
    "--set", "features.replace_fraction=0.05",
]
GRID = """
[run]
steps = 400
[es]
sample_size = 3
[eval]
max_steps = 40
post_episodes = 2
[parallel]
backend = "serial"
[experiment]
conditions = ["EtE"]
seeds = "1-4"
"""


def test_two_experiment_processes_share_the_grid_instead_of_duplicating_it(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    first, second = start("experiment", grid, "--out", tmp_path / "exp"), start("experiment", grid, "--out", tmp_path / "exp")
    outputs = [p.communicate(timeout=300) for p in (first, second)]
    for (out, err), process in zip(outputs, (first, second)):
        assert process.returncode == 0, err
    started = [line for out, _ in outputs for line in out.splitlines() if "starting at" in line]
    names = sorted(re.search(r"(\S+) starting at", line).group(1) for line in started)
    assert names == [f"walker2d-EtE-s{s}" for s in range(1, 5)], "each run trained by exactly one process"
    for seed in range(1, 5):
        rows = RunStore(tmp_path / "exp" / f"walker2d-EtE-s{seed}").read_metrics()  # refuses duplicates
        assert rows and rows[-1]["steps"] >= 400
    status = evofeat("status", tmp_path / "exp")
    assert "4 of 4 runs finished" in status.stdout


def test_a_held_run_is_refused_shown_as_running_and_left_to_its_holder(tmp_path):
    ok = evofeat("train", "--steps", 100, "--out", tmp_path, *TINY)
    assert ok.returncode == 0, ok.stderr
    run = tmp_path / "walker2d-EtE-s1"
    with RunLock(run):
        refused = evofeat("resume", run, "--steps", 400)
        assert_one_line_error(refused, str(run), f"pid {os.getpid()}")
        status = evofeat("status", tmp_path)
        assert "running" in status.stdout and "1 running" in status.stdout
    assert evofeat("resume", run, "--steps", 400, "--backend", "serial").returncode == 0


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["--env", "FrozenLake-v1"], ["FrozenLake-v1", "Box observation space", "got Discrete observations"]),
        (["--condition", "AE", "--set", "features.device=cuda"], ["features.device", "cuda", "cpu"]),
    ],
)
def test_input_that_cannot_run_is_refused_before_anything_is_written(tmp_path, args, fragments):
    assert_one_line_error(evofeat("train", *args, "--out", tmp_path, *TINY), *fragments)
    assert not any(tmp_path.iterdir())
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    env = args[1] if args[0] == "--env" else "walker2d"
    extra = ["--set", args[3]] if args[0] == "--condition" else []
    conditions = "AE" if extra else "EtE"
    grid.write_text(GRID.replace("[experiment]", f'[experiment]\nenvs = ["{env}"]').replace('["EtE"]', f'["{conditions}"]'))
    assert_one_line_error(evofeat("experiment", grid, "--out", tmp_path / "exp", *extra), *fragments)
    assert not (tmp_path / "exp").exists()


def test_sigint_during_pretraining_then_resume_gives_the_uninterrupted_run(tmp_path):
    args = ["--steps", 300, *FEATURE_TINY, "--set", "features.random_episodes=600"]
    straight = evofeat("train", "--out", tmp_path / "a", *args)
    assert straight.returncode == 0, straight.stderr
    process = start("train", "--out", tmp_path / "b", *args)
    wait_for(lambda: "random-action episodes" in process.stdout.readline())
    time.sleep(0.3)  # inside the random dataset (600 episodes take seconds)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    run = tmp_path / "b" / "walker2d-StS-s1"
    assert process.returncode == 130, err
    assert "before the first checkpoint" in err and f"evofeat resume {run}" in err
    assert not RunStore(run).has_checkpoint()
    resumed = evofeat("resume", run)
    assert resumed.returncode == 0, resumed.stderr
    np.testing.assert_equal(comparable(run), comparable(tmp_path / "a" / "walker2d-StS-s1"))


def test_a_stop_while_the_run_is_set_up_says_what_it_left_and_the_resume_it_names_goes_on(tmp_path):
    """Ctrl-C after the run folder is written but before training (torch loading, the trainer and
    its environments being made) once exited 130 in silence, leaving a folder that `train` then
    refused as existing."""
    here = Path(__file__).parents[1]  # tests/, where reach_env.py is
    process = start("train", "--env", "reach_env:SlowReach-v0", "--steps", 300, "--out", tmp_path, *TINY, cwd=here)
    run = tmp_path / "reach_env_SlowReach-v0-EtE-s1"
    wait_for(lambda: (run / "config.toml").is_file(), timeout=60)
    process.send_signal(signal.SIGINT)  # making the environment takes seconds from here
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert not RunStore(run).has_checkpoint()
    said = re.search(r"interrupted before the first checkpoint; .* `(evofeat resume \S+)`", err)
    assert said and said.group(1) == f"evofeat resume {run}", err
    resumed = evofeat(*said.group(1).split()[1:], cwd=here)
    assert resumed.returncode == 0, resumed.stderr
    assert RunStore(run).read_metrics()[-1]["steps"] >= 300


@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_sigterm_and_sighup_keep_the_checkpoint_and_say_how_to_resume(tmp_path, sig, status):
    process = start("train", "--steps", 100_000, "--out", tmp_path, *TINY)
    run = tmp_path / "walker2d-EtE-s1"
    wait_for(lambda: RunStore(run).has_checkpoint() and RunStore(run).checkpoint_generation() >= 1)
    process.send_signal(sig)
    _, err = process.communicate(timeout=120)
    assert process.returncode == status, err
    assert f"stopped by {signal.Signals(sig).name} after generation" in err
    assert "Traceback" not in err
    said = int(re.search(r"after generation (\d+)", err).group(1))
    assert said == RunStore(run).checkpoint_generation() >= 1  # the one resume goes on from
    generations = len(RunStore(run).read_metrics())
    resumed = evofeat("resume", run, "--steps", 900, "--backend", "serial")
    assert resumed.returncode == 0, resumed.stderr
    assert len(RunStore(run).read_metrics()) > generations


def test_resume_refuses_an_edited_config_and_records_a_new_budget(tmp_path):
    ok = evofeat("train", "--steps", 100, "--seed", 2, "--out", tmp_path, *TINY)
    assert ok.returncode == 0, ok.stderr
    run = tmp_path / "walker2d-EtE-s2"
    config = run / "config.toml"
    original = config.read_text()
    for old, new, key in (("seed = 2", "seed = 7", "run.seed"), ('condition = "EtE"', 'condition = "StS"', "run.condition"),
                          ("hidden = 64", "hidden = 32", "policy.hidden")):
        assert old in original
        config.write_text(original.replace(old, new, 1))
        assert_one_line_error(evofeat("resume", run), key, "checkpoint")
    config.write_text(original)

    longer = evofeat("resume", run, "--steps", 600, "--backend", "serial")
    assert longer.returncode == 0, longer.stderr
    assert tomllib.loads(config.read_text())["run"]["steps"] == 600
    assert tomllib.loads(config.read_text())["parallel"] == tomllib.loads(original)["parallel"]
    again = evofeat("resume", run)
    assert "already finished" in again.stdout and "of 600 steps" in again.stdout
    done = RunStore(run).read_metrics()[-1]["steps"]
    assert_one_line_error(evofeat("resume", run, "--steps", 50), "50 steps is below", f"{int(done):,}")
    assert tomllib.loads(config.read_text())["run"]["steps"] == 600  # the budget stays


def test_status_and_report_refuse_metrics_that_are_not_one_row_per_generation(tmp_path):
    ok = evofeat("train", "--steps", 400, "--out", tmp_path, *TINY)
    assert ok.returncode == 0, ok.stderr
    metrics = tmp_path / "walker2d-EtE-s1" / "metrics.csv"
    header, *rows = metrics.read_text().splitlines()
    assert len(rows) >= 2
    metrics.write_text("\n".join([header, rows[0], *rows]) + "\n")  # generation 1 twice
    for command in ("status", "report"):
        assert_one_line_error(evofeat(command, tmp_path), str(metrics), "one row per generation")


def test_a_budget_below_one_generation_is_said_before_training_and_shown_by_status(tmp_path):
    ok = evofeat("train", "--steps", 30, "--out", tmp_path, *TINY)
    assert ok.returncode == 0, ok.stderr
    # 3 mirrored pairs and 2 post-evaluation episodes of at most 40 steps
    assert "one generation can take up to 320 steps" in ok.stdout and "budget of 30" in ok.stdout
    steps = RunStore(tmp_path / "walker2d-EtE-s1").read_metrics()[-1]["steps"]
    status = evofeat("status", tmp_path)
    assert f"+{steps / 30 - 1:.0%}" in status.stdout


def test_runs_at_once_give_the_numbers_of_the_sequential_experiment(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(
        GRID.replace('["EtE"]', '["EtE", "StS*"]').replace('"1-4"', '"1-2"')
        + "[features]\nhidden = 8\nrandom_episodes = 20\npretrain_epochs = 2\ncontinual_epochs = 2\nreplace_fraction = 0.05\n"
    )
    sequential = evofeat("experiment", grid, "--out", tmp_path / "one")
    assert sequential.returncode == 0, sequential.stderr
    parallel = evofeat("experiment", grid, "--out", tmp_path / "two", "--parallel-runs", 2, "--workers-per-run", 1)
    assert parallel.returncode == 0, parallel.stderr
    assert "2 at once with 1 worker each" in parallel.stdout and "4 of 4 runs finished" in parallel.stdout
    names = sorted(p.name for p in (tmp_path / "one").iterdir() if (p / "config.toml").is_file())
    assert len(names) == 4
    for name in names:
        np.testing.assert_equal(comparable(tmp_path / "two" / name), comparable(tmp_path / "one" / name), err_msg=name)


def test_plan_and_dry_run_estimate_without_writing_anything(tmp_path):
    from evofeat.config import load_config
    from evofeat.console.estimate import estimate

    config = load_config(None, {("run", "condition"): "StS*", ("run", "steps"): 5000, ("es", "sample_size"): 3,
                                ("eval", "max_steps"): 40, ("eval", "post_episodes"): 2,
                                ("features", "random_episodes"): 50, ("features", "pretrain_epochs"): 4,
                                ("features", "continual_epochs"): 2, ("parallel", "workers"): 2})
    e = estimate(config, calibration_s=0.2)
    assert 0 < e.dataset_steps <= 50 * 40 and 0 < e.episode_steps <= 40
    per_epoch = -(-e.dataset_steps // 50)  # StS: one window per transition, minibatches of 50
    assert (e.pretrain_updates, e.continual_updates) == (4 * per_epoch, 2 * per_epoch)
    assert e.generations == -(-(5000 - e.dataset_steps) // e.generation_steps)
    assert e.wall_s > 0 and e.ms_per_update > 0 and e.ms_per_step > 0

    shown = evofeat("plan", "--condition", "StS*", "--steps", 5000, "--set", "features.random_episodes=50", "--workers", 2)
    assert shown.returncode == 0, shown.stderr
    assert "estimated wall time" in shown.stdout and "pre-training updates" in shown.stdout
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID.replace('"1-4"', '"1-3"'))
    dry = evofeat("experiment", grid, "--out", tmp_path / "exp", "--dry-run")
    assert dry.returncode == 0, dry.stderr
    assert "each of 3 seeds" in dry.stdout and "grid of 3 runs" in dry.stdout and "core-hours" in dry.stdout
    assert not (tmp_path / "exp").exists()


def test_a_run_folder_half_made_by_another_process_is_not_taken_for_a_finished_one(tmp_path):
    """Two experiment processes planning one grid: the other has made checkpoint/ and its temporary
    config but not config.toml yet. Creating must then go on (exactly one process links config.toml)."""
    from evofeat.config import load_config
    from evofeat.rundir.store import RunExists

    config = load_config(None, {}).resolved()
    run = tmp_path / "walker2d-EtE-s1"
    (run / "checkpoint").mkdir(parents=True)
    (run / "config.toml.12345.tmp").write_text("being written")
    store = RunStore.create(run, config)
    assert store.load_config() == config
    with pytest.raises(RunExists):
        RunStore.create(run, config)


def test_a_run_started_under_nohup_keeps_ignoring_sighup(tmp_path):
    """`nohup evofeat train … &`: SIGHUP is ignored from the start and must stay so; SIGTERM still
    stops the run, and its resume command stays on one line whatever the width of the log."""
    process = subprocess.Popen(
        ["nohup", *COMMAND, *map(str, ["train", "--steps", 10_000_000, "--out", tmp_path, *TINY])],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=user_env(COLUMNS="40"),
    )
    run = tmp_path / "walker2d-EtE-s1"
    wait_for(lambda: RunStore(run).has_checkpoint())
    process.send_signal(signal.SIGHUP)
    time.sleep(1.0)
    assert process.poll() is None, "SIGHUP stopped a run started under nohup"
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 143, err
    assert f"continue with `evofeat resume {run}`" in err.splitlines()[-1], err  # not wrapped at 40 columns


@pytest.mark.parametrize(
    "sig, strategy",
    [(signal.SIGINT, "openai-es"), (signal.SIGKILL, "openai-es"), (signal.SIGINT, "pgpe"), (signal.SIGKILL, "cma-es")],
)
def test_generations_checkpointed_at_most_every_checkpoint_s_lose_nothing_to_a_stop(tmp_path, sig, strategy):
    """With run.checkpoint_s = 1 hour only the first generation is written while the run goes
    on. A stop writes the last whole generation kept in memory; a killed process loses the rest,
    and resume drops the rows past the checkpoint and computes them again, the same (for cma-es,
    by replaying pycma through the recorded fitness)."""
    args = ["--steps", 4000, *TINY, "--set", "run.checkpoint_s=3600", "--set", f"es.strategy={strategy}"]
    assert evofeat("train", "--out", tmp_path / "a", *args).returncode == 0
    process = start("train", "--out", tmp_path / "b", *args)
    run = tmp_path / "b" / "walker2d-EtE-s1"
    wait_for(lambda: RunStore(run).metrics_path.exists() and len(RunStore(run).read_metrics()) >= 4)
    process.send_signal(sig)
    process.communicate(timeout=120)
    rows = len(RunStore(run).read_metrics())
    checkpointed = int(RunStore(run).load_checkpoint()["es"]["generation"])
    if sig == signal.SIGINT:  # the generation a stop cuts short, its row perhaps written, is redone
        assert rows - 1 <= checkpointed <= rows and rows >= 4, (checkpointed, rows)
    else:
        assert checkpointed == 1, (checkpointed, rows)
    resumed = evofeat("resume", run)
    assert resumed.returncode == 0, resumed.stderr
    np.testing.assert_equal(comparable(run), comparable(tmp_path / "a" / "walker2d-EtE-s1"))


def test_a_stop_during_pre_training_keeps_its_dataset_and_last_epoch_and_resume_goes_on_from_there(tmp_path):
    """Epochs kept in memory (run.pretrain_checkpoint_s = 1 hour) are not lost to a stop: it writes
    the last whole one, says so, and resume neither collects the dataset again nor repeats an epoch."""
    args = [
        *FEATURE_TINY, "--steps", 300, "--set", "features.random_episodes=20", "--set", "features.pretrain_epochs=400",
        "--set", "run.pretrain_checkpoint_s=3600",
    ]
    process = start("train", "--out", tmp_path, *args)
    run = tmp_path / "walker2d-StS-s1"
    wait_for(lambda: RunStore(run).has_checkpoint())  # the dataset, written once collected
    time.sleep(1.0)
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 143, err
    assert "during pre-training; its random dataset and last whole epoch are checkpointed" in err, err
    epoch = int(RunStore(run).load_checkpoint()["pretraining"]["epoch"])
    assert 1 <= epoch < 400, epoch  # epochs that waited in memory, written by the stop
    resumed = evofeat("resume", run)
    assert resumed.returncode == 0, resumed.stderr
    assert f"pre-training from epoch {epoch} of 400, on the random-action episodes of the checkpoint" in resumed.stdout
    assert "random-action episodes 0/" not in resumed.stdout
    first = re.search(r"pre-training epoch (\d+)/400", resumed.stdout)
    assert first and int(first.group(1)) == epoch + 1, resumed.stdout  # the first line: no epoch again
