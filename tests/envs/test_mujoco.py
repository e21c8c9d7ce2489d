"""gymnasium's MuJoCo tasks under evofeat: the same task as gymnasium's, the ES reward against its
definition, and runs of every kind on them (determinism across workers and a resume)."""

import importlib.util

import gymnasium
import numpy as np
import pytest

import evofeat  # noqa: F401  (registers the environments)
from evofeat.config import load_config
from evofeat.envs import ENVIRONMENTS
from evofeat.errors import EvofeatError
from evofeat.rundir.store import RunStore, load_npz
from evofeat.training.trainer import Trainer
from helpers import FEATURES, metrics_without_time, stop_after, train

pytestmark = pytest.mark.skipif(importlib.util.find_spec("mujoco") is None, reason="needs the mujoco extra")

# evofeat's id -> gymnasium's own task
TASKS = {
    "evofeat/Walker2d-v5": "Walker2d-v5",
    "evofeat/HalfCheetah-v5": "HalfCheetah-v5",
    "evofeat/Hopper-v5": "Hopper-v5",
    "evofeat/Ant-v5": "Ant-v5",
    "evofeat/Humanoid-v5": "Humanoid-v5",
}


def forward_x(env):
    """The x coordinate whose progress the task rewards, read from the simulator: the root slider of
    the planar robots, the torso of the ant, the centre of mass of the humanoid."""
    model, data = env.model, env.data
    if env.spec.id.endswith("Ant-v5"):
        return float(data.body("torso").xpos[0])
    if env.spec.id.endswith("Humanoid-v5"):
        return float(np.dot(model.body_mass, data.xipos[:, 0]) / model.body_mass.sum())
    return float(data.qpos[0])


def actions(env, n=400, seed=7):
    space = env.action_space
    return np.random.default_rng(seed).uniform(space.low, space.high, (n,) + space.shape)


def test_the_mujoco_tasks_are_listed_with_their_reward_modes():
    listed = {info.env_id: info for info in ENVIRONMENTS.values() if info.needs == "mujoco"}
    assert listed.keys() == TASKS.keys()
    for info in listed.values():
        assert info.rewards == ("standard", "es") and info.short_name.endswith("-mujoco")


def test_without_mujoco_a_task_is_refused_with_what_to_install(monkeypatch):
    from evofeat.envs import resolve_env_id

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "mujoco" else find_spec(name, *a))
    with pytest.raises(ValueError, match=r"'ant-mujoco' needs the mujoco package: pip install 'evofeat\[mujoco\]'"):
        resolve_env_id("ant-mujoco")
    assert resolve_env_id("walker2d") == "evofeat/Walker2DBullet-v0"


@pytest.mark.parametrize("env_id", TASKS)
def test_the_standard_reward_task_is_gymnasiums_own_step_by_step(env_id):
    ours = gymnasium.make(env_id).unwrapped
    theirs = gymnasium.make(TASKS[env_id]).unwrapped
    seed = 11
    np.testing.assert_array_equal(ours.reset(seed=seed)[0], theirs.reset(seed=seed)[0])
    for action in actions(ours):
        o1, r1, t1, _, _ = ours.step(action)
        o2, r2, t2, _, _ = theirs.step(action)
        np.testing.assert_array_equal(o1, o2)
        assert (r1, t1) == (r2, t2)
        if t1:  # the next episode on the same environments
            seed += 1
            np.testing.assert_array_equal(ours.reset(seed=seed)[0], theirs.reset(seed=seed)[0])
    assert ours.reward_mode == "standard"


@pytest.mark.parametrize("env_id", TASKS)
def test_the_es_reward_is_forward_progress_on_the_same_dynamics(env_id):
    es = gymnasium.make(env_id, reward="es").unwrapped
    theirs = gymnasium.make(TASKS[env_id]).unwrapped
    np.testing.assert_array_equal(es.reset(seed=3)[0], theirs.reset(seed=3)[0])
    standard_differs = False
    for action in actions(es):
        x_before = forward_x(es)
        obs, reward, terminated, _, _ = es.step(action)
        o2, r2, t2, _, _ = theirs.step(action)
        np.testing.assert_array_equal(obs, o2)  # observations and termination are the task's own
        assert terminated == t2
        assert reward == pytest.approx((forward_x(es) - x_before) / es.dt, rel=1e-12, abs=1e-12)
        standard_differs |= reward != r2
        if terminated:
            break
    assert standard_differs


def test_the_reward_keyword_refuses_bad_values_and_clashing_weights():
    with pytest.raises(ValueError, match="unknown reward 'forward'"):
        gymnasium.make("evofeat/Walker2d-v5", reward="forward")
    with pytest.raises(ValueError, match="ctrl_cost_weight"):
        gymnasium.make("evofeat/Walker2d-v5", reward="es", ctrl_cost_weight=0.1)
    env = gymnasium.make("evofeat/Hopper-v5", reward="standard", ctrl_cost_weight=0.5).unwrapped
    assert env._ctrl_cost_weight == 0.5


def test_env_reward_leaves_other_environments_as_they_were_and_is_refused_there():
    assert load_config(None).env_kwargs == {}  # walker2d: nothing more goes to gymnasium.make
    assert load_config(None).resolved().env_kwargs == {}
    mujoco = load_config(None, {("run", "env"): "walker2d-mujoco"})
    assert mujoco.env_kwargs == {} and mujoco.resolved().env_kwargs == {"reward": "standard"}
    with pytest.raises(EvofeatError, match="env.reward applies to the environments walker2d-mujoco.*not to 'racecar'"):
        load_config(None, {("run", "env"): "racecar", ("env", "reward"): "es"})
    with pytest.raises(EvofeatError, match="env.reward"):
        load_config(None, {("run", "env"): "ant-mujoco", ("env", "reward"): "alive"})


MUJOCO = {"run__env": "walker2d-mujoco", "env__reward": "es"}


@pytest.mark.slow
@pytest.mark.parametrize(
    "condition, reward", [("EtE", "standard"), ("AE", "es"), ("AE-FM*", "es"), ("StS*", "standard"), ("FStS", "es")]
)
def test_conditions_train_on_a_mujoco_task(tmp_path, tiny_config, condition, reward):
    config = tiny_config(**{**FEATURES, **MUJOCO, "run__condition": condition, "env__reward": reward})
    store = train(tmp_path, "run", config)
    rows = store.read_metrics()
    assert len(rows) >= 2 and rows[-1]["steps"] >= config.run.steps
    assert (rows[0]["steps_features"] > 0) == (condition != "EtE")
    assert store.load_config().env.reward == reward


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["EtE", "StS*"])
def test_one_and_two_workers_and_a_resume_give_the_same_numbers(tmp_path, tiny_config, condition):
    config = tiny_config(**{**FEATURES, **MUJOCO, "run__condition": condition})
    serial = train(tmp_path, "serial", config)
    assert len(serial.read_metrics()) > 2  # the resume below goes on after generation 2
    pooled = train(tmp_path, "pooled", tiny_config(
        **{**FEATURES, **MUJOCO, "run__condition": condition, "parallel__backend": "processes", "parallel__workers": 2}
    ))
    np.testing.assert_equal(metrics_without_time(pooled), metrics_without_time(serial))

    stopped = RunStore.create(tmp_path / "stopped", config.resolved())
    with pytest.raises(KeyboardInterrupt):
        Trainer(config, stopped).run(stop_after(2))
    Trainer(config, RunStore.open(stopped.path)).run()
    np.testing.assert_equal(metrics_without_time(stopped), metrics_without_time(serial))
    np.testing.assert_array_equal(load_npz(stopped.best_path)["params"], load_npz(serial.best_path)["params"])


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="needs the ray extra")
def test_a_ray_run_equals_the_process_pool(tmp_path, tiny_config):
    settings = {**FEATURES, **MUJOCO, "run__condition": "StS*", "parallel__workers": 2}
    pooled = train(tmp_path, "pool", tiny_config(**settings, parallel__backend="processes"))
    from evofeat.rollout.ray_backend import connect

    assert connect(None, 2)  # a local Ray of 2 CPUs, as evofeat starts it
    import ray

    try:
        on_ray = train(tmp_path, "ray", tiny_config(**settings, parallel__backend="ray"))
    finally:
        ray.shutdown()
    np.testing.assert_equal(metrics_without_time(on_ray), metrics_without_time(pooled))


def test_the_python_api_trains_a_mujoco_task_in_either_reward_mode(tmp_path):
    from evofeat import api

    tiny = {"es.sample_size": 3, "eval.max_steps": 40, "eval.post_episodes": 2}
    runs = {
        reward: api.train(
            env="hopper-mujoco", steps=500, backend="serial", out=tmp_path / reward, progress=False,
            overrides={**tiny, "env.reward": reward},
        )
        for reward in ("standard", "es")
    }
    for reward, run in runs.items():
        assert run.config.env.reward == reward
    # generation 1 runs the same episodes in both modes; standard adds an alive bonus of 1 a step
    # and takes a control cost of at most 0.003 a step
    first = {reward: run.metrics.iloc[0] for reward, run in runs.items()}
    assert first["standard"]["steps"] == first["es"]["steps"]
    assert first["standard"]["gen_mean_fitness"] > first["es"]["gen_mean_fitness"]


def test_frames_render_without_a_display():
    """evofeat replay on a server: the tasks pick EGL when no display (and no MUJOCO_GL) is set."""
    env = gymnasium.make("evofeat/Hopper-v5", render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


def test_making_the_tasks_prints_and_logs_nothing(tmp_path, monkeypatch, capfd):
    """MuJoCo's compiler warns about Humanoid's model (once other models have been stepped): its
    default handler prints and appends to MUJOCO_LOG.TXT in the current folder."""
    monkeypatch.chdir(tmp_path)
    for env_id in TASKS:
        env = gymnasium.make(env_id).unwrapped
        env.reset(seed=0)
        for action in actions(env, n=100):
            if env.step(action)[2]:
                env.reset(seed=1)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err
