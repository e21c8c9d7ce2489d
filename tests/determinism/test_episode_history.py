"""An episode depends on its seed and actions alone, never on what its environment ran before.

Simulators keep state that a reset does not touch: pybullet's restoreState leaves the contact
manifolds (with their warm-start impulses) and broadphase pairs of the episode before; Box2D keeps
its world. Episodes then change with the order a worker ran them in, and so with the worker count
and the scheduling (issue 16). These tests run episodes after others and compare them, bit for bit,
with the same episodes on new environments.
"""

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import evofeat  # noqa: F401  (registers the environments)
from evofeat.envs.make import make_env, resets_fresh
from evofeat.rollout.batch import EpisodeBatch, EvaluatorSpec
from evofeat.rollout.lockstep import LockstepEvaluator

STALE_CONTACTS = Path(__file__).parent / "data" / "walker2d-stale-contacts.npz"


def open_loop(env, seed, actions):
    obs, _ = env.reset(seed=int(seed))
    observations, rewards = [obs], []
    for action in actions:
        obs, reward, *_ = env.step(action)
        observations.append(obs)
        rewards.append(reward)
    return np.array(observations), np.array(rewards)


def test_a_walker_episode_after_a_fall_is_the_episode_of_a_new_walker():
    """Recorded in a 2-worker training: after this 32-step episode the walker's foot contacts
    survived pybullet's restoreState, and the next episode's observations differed from step 2."""
    case = np.load(STALE_CONTACTS)
    used = make_env("evofeat/Walker2DBullet-v0")
    open_loop(used, case["before_seed"], case["before_actions"])
    again = open_loop(used, case["seed"], case["actions"])
    new = open_loop(make_env("evofeat/Walker2DBullet-v0"), case["seed"], case["actions"])
    np.testing.assert_array_equal(again[0], new[0])
    np.testing.assert_array_equal(again[1], new[1])


@pytest.mark.parametrize(
    "env_id, episodes, max_steps, history",
    [
        ("evofeat/Walker2DBullet-v0", 12, 200, 2),
        ("evofeat/HalfCheetahBullet-v0", 12, 200, 2),
        ("evofeat/Racecar-v0", 4, 150, 1),
        # Box2D's world drifts after about ten episodes on one environment
        ("BipedalWalkerHardcore-v3", 6, 300, 10),
        # MuJoCo: mj_resetData and the seeded reset noise (evofeat.envs.mujoco_tasks); standard reward
        *((f"evofeat/{task}-v5", 12, 200, 2) for task in ("Walker2d", "HalfCheetah", "Hopper", "Ant", "Humanoid")),
    ],
)
def test_episodes_do_not_depend_on_the_evaluator_history(env_id, episodes, max_steps, history):
    assert_history_free(env_id, episodes, max_steps, history)


@pytest.mark.parametrize("env_id", ["evofeat/Walker2DBullet-v0", "evofeat/HalfCheetahBullet-v0", "evofeat/Racecar-v0"])
def test_episodes_across_the_worlds_rebuilt_every_few_reloads_are_the_same(env_id, monkeypatch):
    """The pybullet environments empty their world every RELOADS_PER_WORLD resets (to give back
    what pybullet keeps of removed bodies); at 2, nearly every episode follows a rebuild or a
    reload, in turn."""
    from evofeat.envs import lean_walkers, racecar

    for module in (lean_walkers, racecar):
        monkeypatch.setattr(module, "RELOADS_PER_WORLD", 2)
    assert_history_free(env_id, 6, 120, 2)


def test_a_long_lived_walker_gives_back_what_pybullet_keeps_of_removed_robots(monkeypatch):
    """pybullet keeps ~14 KB of each removed robot until the world is emptied: 2,000 resets would
    keep ~28 MB without the rebuilds (every 100 resets here)."""
    from evofeat.envs import lean_walkers

    monkeypatch.setattr(lean_walkers, "RELOADS_PER_WORLD", 100)
    env = make_env("evofeat/Walker2DBullet-v0")
    action = np.zeros(env.action_space.shape)

    def resets(n):
        for k in range(n):
            env.step(action)
            env.reset(seed=k)
        return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    before = resets(300)
    assert resets(2000) - before < 8.0
    env.close()


def assert_history_free(env_id, episodes, max_steps, history):
    """Episodes run after others, on the same environments and in other rows and chunks, equal
    the same episodes on new environments, bit for bit."""
    spec = EvaluatorSpec(env_id, hidden=8, max_steps=max_steps, action_noise=0.0)
    batch = EpisodeBatch(np.zeros((episodes, 0)), np.arange(100, 100 + episodes), random_actions=True, record=True)
    alone = LockstepEvaluator(spec).run(batch)

    evaluator = LockstepEvaluator(spec)
    for round_ in range(history):  # other episodes first, on the same environments
        evaluator.run(replace(batch, seeds=batch.seeds + 1000 * (round_ + 1)))
    order = np.arange(episodes)[::-1]
    for rows in np.array_split(order, 3):  # then ours, reversed, in other rows and chunks
        part = evaluator.run(replace(batch, params=batch.params[rows], seeds=batch.seeds[rows]))
        for row, k in enumerate(rows):
            assert part.returns[row] == alone.returns[k], (env_id, k)
            np.testing.assert_array_equal(part.trajectories[row][0], alone.trajectories[k][0])


def test_evofeat_environments_reset_fresh_and_others_are_made_anew():
    assert resets_fresh(make_env("evofeat/Walker2DBullet-v0"))
    assert resets_fresh(make_env("evofeat/Racecar-v0"))
    assert resets_fresh(make_env("evofeat/Walker2d-v5", reward="es"))
    assert not resets_fresh(make_env("Walker2d-v5"))  # gymnasium's own class does not say so
    assert not resets_fresh(make_env("BipedalWalkerHardcore-v3"))
    assert not resets_fresh(make_env("evofeat/Walker2DBulletRef-v0"))
