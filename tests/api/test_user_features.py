"""What users of SB3, EvoTorch and CleanRL expect, and the friction a new user met (issue 31): a
CLI that answers without torch, conditions in any case and 'did you mean', commands in messages as
they can be typed, callbacks and early stops that resume to the uninterrupted numbers, discrete
actions, ETAs from the cost of whole generations, progress lines that fit the terminal."""

import io
import subprocess
import sys
import time

import gymnasium
import numpy as np
import pytest
from rich.console import Console

import evofeat
from evofeat import messages
from evofeat.config import load_config, setting_key
from evofeat.console import progress as progress_module
from evofeat.console.progress import BAR_WIDTH, ExperimentProgress, TrainingProgress
from evofeat.envs import ENVIRONMENTS
from evofeat.envs.make import MAKE_WRAPPERS, env_dimensions, make_env
from evofeat.errors import EvofeatError
from evofeat.experiments.grid import parse_conditions
from evofeat.rollout.batch import EpisodeBatch
from evofeat.rollout.lockstep import LockstepEvaluator
from evofeat.rundir.runs import RunState, read_runs
from evofeat.rundir.store import RunStore, run_name
from evofeat.seeding import Purpose, episode_seeds
from evofeat.training.checkpoints import run_settings
from evofeat.training.preflight import check_runnable, evaluator_spec
from evofeat.training.pretraining import pretraining_key
from evofeat.training.trainer import Trainer
from helpers import TINY_ARGS, assert_one_line_error, metrics_without_time
from helpers import evofeat as evofeat_cli

TINY = {"es.sample_size": 3, "eval.max_steps": 40, "eval.post_episodes": 2, "parallel.backend": "serial"}
HEAVY = ("torch", "pandas", "matplotlib", "ray", "pybullet", "scipy", "evofeat.training.trainer", "evofeat.training.feature_phase")


def test_importing_the_cli_loads_none_of_the_heavy_modules():
    code = f"import sys, evofeat.cli; print([m for m in {HEAVY!r} if m in sys.modules])"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "[]"


def test_conditions_in_any_case_are_stored_canonically_with_the_same_settings(tmp_path):
    lower = load_config(None, {("run", "condition"): "sts*"}).resolved()
    canonical = load_config(None, {("run", "condition"): "StS*"}).resolved()
    assert lower.run.condition == "StS*" and run_name(lower) == "walker2d-StS-star-s1"
    assert 'condition = "StS*"' in RunStore.create(tmp_path / run_name(lower), lower).config_path.read_text()
    assert run_settings(lower) == run_settings(canonical) and pretraining_key(lower) == pretraining_key(canonical)
    assert load_config(None, {("run", "condition"): "ae-fm"}).run.condition == "AE-FM"
    assert parse_conditions("ete, fsts*") == ("EtE", "FStS*")


def test_a_typo_gets_the_closest_name():
    for changes, fragment in (
        ({("run", "condition"): "StX"}, "did you mean 'StS'?"),
        ({("run", "env"): "walker2"}, "did you mean 'walker2d'?"),
        ({("run", "env"): "CartPol-v1"}, "did you mean 'CartPole-v1'?"),
        ({("run", "condition"): "StS-star"}, "did you mean 'StS\\*'?"),  # as the run folders spell it
        ({("run", "condition"): "ae-fm-star"}, "did you mean 'AE-FM\\*'?"),
    ):
        with pytest.raises(EvofeatError, match=fragment):
            load_config(None, changes)
    with pytest.raises(EvofeatError, match="did you mean 'sample_size'"):
        setting_key("es.sampel_size")
    with pytest.raises(EvofeatError, match="did you mean 'es'"):
        setting_key("ess.sigma")
    with pytest.raises(EvofeatError, match="did you mean 'stop_patience'"):
        load_config({"run": {"stop_patiense": 3}})


@pytest.mark.parametrize(
    "name, near, group",
    [
        ("presets/quick/walkr2d.toml", "presets/quick/walker2d.toml", "presets/quick/ has halfcheetah, racecar,"),
        ("paper/halfchetah", "presets/paper/halfcheetah.toml", "presets/paper/ has bipedal-hardcore,"),
        ("presets/quik/walker2d.toml", "presets/quick/walker2d.toml", "presets/quick/ has"),
    ],
)
def test_a_mistyped_preset_gets_the_closest_preset_and_its_groups_names(name, near, group):
    with pytest.raises(EvofeatError) as refused:
        load_config(name)
    said = str(refused.value)
    assert f"{name!r} (did you mean {near!r}?)" in said and group in said
    assert "presets/mujoco" not in said, "the other groups' presets are not listed"


def test_a_name_near_no_preset_gets_the_preset_groups():
    with pytest.raises(EvofeatError) as refused:
        load_config("no/such/preset.toml")
    assert "did you mean" not in str(refused.value)
    assert "shipped presets are presets/GROUP/NAME.toml, GROUP one of authors, experiments, mujoco, paper, quick" in str(refused.value)


def test_commands_in_messages_are_those_the_shell_finds(tmp_path, monkeypatch):
    script = tmp_path / "venv" / "bin" / "evofeat"
    script.parent.mkdir(parents=True)
    script.write_text("#!/bin/sh\n")
    script.chmod(0o755)
    monkeypatch.setattr(sys, "argv", [str(script), "train"])
    monkeypatch.setenv("PATH", "/nonexistent")
    assert messages.command("resume", "runs/a b") == f"{script} resume 'runs/a b'"  # not on PATH: its path
    monkeypatch.setenv("PATH", str(script.parent))
    assert messages.command("resume", "runs/x") == "evofeat resume runs/x"


def _train(out, **keys):
    keys = {"overrides": TINY, "env": "walker2d", "steps": 800, **keys}
    return evofeat.train(None, out=out, progress=False, **keys)


@pytest.mark.slow
def test_a_callback_sees_every_generation_and_stops_the_run_resumably(tmp_path):
    whole = _train(tmp_path / "whole")
    seen = []

    def stop_at_three(run, row):
        seen.append((run.path, row["generation"]))
        return row["generation"] < 3

    stopped = _train(tmp_path / "stopped", callback=stop_at_three)
    assert seen == [(stopped.path, g) for g in (1, 2, 3)] and len(stopped.metrics) == 3
    assert stopped.status == "unfinished"
    best = list(stopped.metrics["best_post_fitness"])
    improved = [g for g in range(1, len(best) + 1) if g == 1 or best[g - 1] > best[g - 2]]
    assert Trainer(stopped.config, RunStore(stopped.path)).tally.best_generation == improved[-1]  # for stop_patience
    more = []
    said = io.StringIO()
    evofeat.resume(stopped.path, progress=Console(file=said), callback=lambda run, row: more.append(row["generation"]))
    assert "going on from generation 3: " in said.getvalue() and "next: `" in said.getvalue()
    assert more == list(range(4, len(whole.metrics) + 1))
    np.testing.assert_equal(metrics_without_time(stopped.path), metrics_without_time(whole.path))


@pytest.mark.slow
def test_early_stop_on_patience_is_finished_until_the_budget_is_raised(tmp_path):
    whole = metrics_without_time(_train(tmp_path / "whole", steps=3000).path)
    run = _train(tmp_path / "early", steps=1500, overrides={**TINY, "run.stop_patience": 2})
    rows = metrics_without_time(run.path)
    best = [r["best_post_fitness"] for r in rows]
    improved = max(i for i in range(len(best)) if i == 0 or best[i] > best[i - 1]) + 1
    assert len(rows) == improved + 2 and rows[-1]["steps"] < 1500
    np.testing.assert_equal(rows, whole[: len(rows)])
    assert run.status == "finished" and read_runs(run.path)[0].finished
    evofeat.resume(run.path, progress=False)  # finished: nothing more
    assert len(metrics_without_time(run.path)) == len(rows)
    evofeat.resume(run.path, 3000, progress=False)  # a larger budget goes on, with the same numbers
    longer = metrics_without_time(run.path)
    assert len(rows) < len(longer) <= len(whole)
    np.testing.assert_equal(longer, whole[: len(longer)])


@pytest.mark.slow
def test_early_stop_on_fitness_from_the_command_line(tmp_path):
    ran = evofeat_cli(
        "train", "--env", "walker2d", "--steps", 3000, "--out", tmp_path, *TINY_ARGS, "--set", "run.stop_fitness=-1e9"
    )
    assert ran.returncode == 0, ran.stderr
    assert "stopped early after generation 1: best post-evaluated fitness" in ran.stdout
    assert "next: `" in ran.stdout and " eval " in ran.stdout and " report " in ran.stdout
    again = evofeat_cli("resume", tmp_path / "walker2d-EtE-s1")
    assert "already finished, stopped early after generation 1" in again.stdout


def test_es_solves_cartpole_through_the_argmax_of_its_outputs(tmp_path):
    run = evofeat.train(
        None, out=tmp_path, env="CartPole-v1", steps=60_000, progress=False,
        overrides={"parallel.backend": "serial", "es.sample_size": 10, "es.sigma": 0.1, "es.stepsize": 0.05,
                   "run.stop_fitness": 500},
    )
    assert run.metrics["best_post_fitness"].iloc[-1] == 500.0 and run.finished
    agent = run.best_agent()
    seed = int(episode_seeds(0, Purpose.EVAL_EPISODES, 0, 1)[0])
    env = gymnasium.make("CartPole-v1")
    obs, _ = env.reset(seed=seed)
    agent.reset()
    total, done = 0.0, False
    while not done:
        action = agent.act(obs)
        assert isinstance(action, int) and action in (0, 1)
        obs, reward, terminated, truncated, _ = env.step(action)
        total, done = total + reward, terminated or truncated
    assert total == agent.play(1, seed=0).returns[0]  # act plays the evaluator's episode


def test_discrete_random_actions_are_uniform_one_hot_choices():
    spec = evaluator_spec(load_config(None, {("run", "env"): "CartPole-v1"}).resolved())
    evaluator = LockstepEvaluator(spec)
    seeds = np.arange(20)
    played = evaluator.run(EpisodeBatch(np.zeros((20, 1)), seeds, record=True, random_actions=True))
    actions = np.concatenate([a for _, a in played.trajectories])
    assert actions.shape[1] == 2 and set(actions.sum(axis=1)) == {1.0} and set(actions.ravel()) == {0.0, 1.0}
    assert 0.4 < actions[:, 1].mean() < 0.6


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["AE-FM*", "StS*"])
def test_extractors_learn_on_discrete_actions(tmp_path, condition):
    features = {"features.random_episodes": 20, "features.pretrain_epochs": 2, "features.continual_epochs": 2,
                "features.replace_fraction": 0.05, "features.hidden": 16}
    run = evofeat.train(None, out=tmp_path, env="CartPole-v1", condition=condition, steps=5000, progress=False,
                        overrides={**TINY, **features, "eval.max_steps": 100})
    assert run.finished and np.isfinite(run.metrics["feature_mse_policy"]).all()


class MultiChoice(gymnasium.Env):
    observation_space = gymnasium.spaces.Box(-1, 1, (3,))
    action_space = gymnasium.spaces.MultiDiscrete([2, 3])


def test_multidiscrete_actions_are_refused_in_one_line():
    gymnasium.register("evofeat-test/MultiChoice-v0", entry_point=MultiChoice, max_episode_steps=10)
    config = load_config(None, {("run", "env"): "evofeat-test/MultiChoice-v0"})
    with pytest.raises(EvofeatError, match="Box or Discrete actions, got Box observations and MultiDiscrete actions"):
        check_runnable(config)


class Sized(gymnasium.Env):
    """Observations of a size given when the id is registered."""

    def __init__(self, size):
        self.observation_space = gymnasium.spaces.Box(-1, 1, (size,))
        self.action_space = gymnasium.spaces.Box(-1, 1, (1,))

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(self.observation_space.shape), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape), float(action[0]), False, False, {}


@pytest.mark.filterwarnings("ignore:.*Overriding environment")
def test_an_id_registered_again_with_other_sizes_trains_with_the_new_ones(tmp_path):
    """A notebook that registers its env again after changing it: no sizes kept from before."""
    for size in (3, 5):
        gymnasium.register("evofeat-test/Sized-v0", entry_point=Sized, max_episode_steps=10, kwargs={"size": size})
        run = evofeat.train(None, out=tmp_path / str(size), env="evofeat-test/Sized-v0", steps=200, progress=False,
                            overrides={**TINY, "parallel.backend": "serial"})
        assert run.finished and run.best_agent().norm_mean.shape == (size,)


def test_a_wrapper_that_the_users_entry_point_returns_is_part_of_the_environment(tmp_path):
    """gymnasium.make's own wrappers (its time limit, call-order check) go, since the evaluator does
    their work; an observation wrapper that the user's entry point puts around its env stays, in
    the training and in the agent it gives (it was dropped with them, silently)."""
    import reach_env

    bare = make_env("Reach-v0")
    assert type(bare) is reach_env.Reach and not isinstance(bare, MAKE_WRAPPERS)
    env = make_env("ScaledReach-v0")
    assert isinstance(env, reach_env.Scaled) and env_dimensions(env) == (3, 1)
    obs, _ = env.reset(seed=0)
    x = env.unwrapped.x
    np.testing.assert_array_equal(obs, [10 * x, 0.0, x])
    run = evofeat.train(None, out=tmp_path, env="ScaledReach-v0", steps=200, progress=False,
                        overrides={**TINY, "parallel.backend": "serial"})
    assert run.finished and run.best_agent().norm_mean.shape == (3,)


@pytest.mark.slow
def test_the_registry_lists_each_environments_sizes():
    for info in ENVIRONMENTS.values():
        env = make_env(info.env_id)
        try:
            assert env_dimensions(env) == (info.obs_dim, info.act_dim), info.short_name
        finally:
            env.close()


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _row(generation, steps, es_post):
    return {"generation": generation, "steps": steps, "steps_es": es_post, "steps_post": 0,
            "best_post_fitness": 1.0, "gen_post_fitness": 1.0}


def test_the_eta_is_the_cost_of_whole_generations(monkeypatch):
    """A StS* run: 20,000 fast random-action steps and a pre-training end at 200 s; the first
    generation takes 10 s for 1,000 ES steps; later ones 10 s for 2,500 steps, after 5 slow ones."""
    clock = Clock()
    monkeypatch.setattr(progress_module.time, "perf_counter", clock)
    log = io.StringIO()
    shown = TrainingProgress(Console(file=log, width=200), 100_000, 0, log_every_s=0.0)
    clock.now = 200.0
    shown.phase("pretraining", "pre-training epoch 3/3", 3, 3)
    clock.now = 210.0
    shown(_row(1, 21_000, 1000))
    assert "100 steps/s  ETA 00:13:10" in log.getvalue().splitlines()[-1]  # 79,000 steps at 1,000 per 10 s
    steps = 21_000
    for generation in range(2, 21):
        clock.now += 20.0 if generation <= 6 else 10.0
        steps += 2500
        shown(_row(generation, steps, 1000 * generation))
    assert f"250 steps/s  ETA {time.strftime('%H:%M:%S', time.gmtime((100_000 - steps) / 250))}" in log.getvalue().splitlines()[-1]


def test_one_pre_training_epoch_is_said_in_the_singular(tmp_path):
    log = io.StringIO()
    settings = {"features.random_episodes": 10, "features.pretrain_epochs": 1, "features.hidden": 8, "eval.max_steps": 40,
                "es.sample_size": 3, "eval.post_episodes": 2}
    evofeat.train(None, out=tmp_path, condition="StS", steps=200, backend="serial", overrides=settings,
                  progress=Console(file=log, width=200))
    assert "collecting 10 random-action episodes, then pre-training for 1 epoch\n" in log.getvalue(), log.getvalue()


def test_no_rate_is_shown_over_less_than_a_second(monkeypatch):
    """Pendulum: generations of 0.05 s once read 53,037 steps/s; under a second of wall time the
    line shows '–' and no time left, and fast generations are measured together until they span one."""
    clock = Clock()
    monkeypatch.setattr(progress_module.time, "perf_counter", clock)
    log = io.StringIO()
    shown = TrainingProgress(Console(file=log, width=200), 100_000, 0, log_every_s=0.0)
    for generation in range(1, 31):
        clock.now += 0.05
        shown(_row(generation, 200 * generation, 200 * generation))
        last = log.getvalue().splitlines()[-1]
        if generation <= 20:
            assert "  – steps/s  ETA ?" in last, last
        else:  # 20 generations of 200 steps in 1 s: 4,000 steps/s, though the window is 10 generations
            assert " 4,000 steps/s  ETA " in last, last


def test_the_experiment_line_fits_the_terminal(tmp_path):
    runs = [RunState(tmp_path / f"s{seed}", load_config(None, {("run", "seed"): seed}), [], None) for seed in (1, 2)]
    terminal = Console(file=io.StringIO(), width=100, force_terminal=True)
    shown = ExperimentProgress(terminal, runs)
    long_detail = "2 running: " + ", ".join(["bipedal-hardcore-FStS-star-s10"] * 4)
    line = shown._describe(long_detail, terminal.width - BAR_WIDTH - 1)
    assert len(line) == terminal.width - BAR_WIDTH - 1 and line.endswith("…") and "2 running: bipedal" in line
    assert shown._describe("short") .endswith("  short")


@pytest.mark.slow
def test_help_and_commands_a_new_user_tries(tmp_path):
    for command in ("replay", "track", "status"):
        shown = evofeat_cli(command, "--help")
        assert shown.returncode == 0 and "Example" in shown.stdout, command
    assert "<bool>" not in evofeat_cli("experiment", "--help").stdout
    dry = evofeat_cli("experiment", "quick/walker2d", "--conditions", "EtE", "--seeds", "1-2", "--dry-run",
                      "--set", "eval.max_steps=40")
    assert dry.returncode == 0 and "grid of 2 runs" in dry.stdout and "core-hours" in dry.stdout, dry.stderr
    assert_one_line_error(evofeat_cli("experiment", "quick/walker2d"), "--out")
    assert_one_line_error(evofeat_cli("train", "--condition", "sts**"), "did you mean 'StS*'?")
    run = _train(tmp_path)
    status = evofeat_cli("status", run.path)
    assert status.returncode == 0 and "1 of 1 runs finished" in status.stdout

