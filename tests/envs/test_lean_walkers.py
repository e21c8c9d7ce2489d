"""The lean Bullet walkers against the reference ones they replace (pybullet_envs_gymnasium based).

Same seed and actions must give the same episode: observations, rewards, infos and termination
step, for random actions (short episodes that end in a fall) and for feedback controllers that keep
the robots up for hundreds of steps like trained policies do. Whole-run equality is checked on a
tiny EtE training.
"""

import csv

import gymnasium
import numpy as np
import pytest

import evofeat  # noqa: F401  (registers the environments)
from evofeat.rundir.store import RunStore
from evofeat.training.trainer import Trainer

WALKER = ("evofeat/Walker2DBullet-v0", "evofeat/Walker2DBulletRef-v0")
CHEETAH = ("evofeat/HalfCheetahBullet-v0", "evofeat/HalfCheetahBulletRef-v0")
PHASES = np.arange(6) * np.pi / 3
WALKER_STANCE = np.array([0.95, 0.95, 0.0, 0.95, 0.95, 0.0])  # scaled joint positions, legs nearly straight
CHEETAH_STANCE = np.array([-0.338, 0.0, -0.325, 0.304, 0.043, 1.214])  # every joint at 0 rad


def random_policy(seed):
    rng = np.random.default_rng(seed)
    return lambda obs, t: rng.uniform(-1, 1, 6)


def walker_balance(obs, t):
    """PD to a stance, ankles and hips against pitch and forward speed, plus a sway: stays up for
    hundreds of steps (1000 for some seeds) through many contact changes."""
    position, speed = obs[8:20:2], obs[9:20:2] * 10
    a = 3 * (WALKER_STANCE - position) - 0.1 * speed
    a[[0, 3]] -= 2 * obs[7]
    a[[2, 5]] -= 2 * obs[7] + 3 * obs[3]
    return np.clip(a + 0.3 * np.sin(0.4 * t + PHASES), -1, 1)


def cheetah_gait(obs, t):
    """PD to a stance that sways more and more: runs for hundreds of steps, some ending on a knee."""
    target = CHEETAH_STANCE + 0.4 * min(1.0, t / 300) * np.sin(0.3 * t + PHASES)
    position, speed = obs[8:20:2], obs[9:20:2] * 10
    return np.clip(3 * (target - position) - 0.2 * speed, -1, 1)


def episode(env, seed, policy):
    """Observations (reset's first), rewards, infos and the step that ended the episode."""
    obs, _ = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], []
    for t in range(10_000):
        obs, reward, terminated, truncated, info = env.step(policy(obs, t))
        observations.append(obs)
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            return np.array(observations), np.array(rewards), infos, (t + 1, terminated)
    raise AssertionError("the TimeLimit wrapper should end every episode")


def assert_same_episode(lean, ref):
    obs, rewards, infos, end = lean
    ref_obs, ref_rewards, ref_infos, ref_end = ref
    assert end == ref_end
    assert obs.dtype == ref_obs.dtype == np.float32
    np.testing.assert_allclose(obs, ref_obs, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(rewards, ref_rewards, rtol=1e-6, atol=1e-6)
    assert [sorted(i) for i in infos] == [sorted(i) for i in ref_infos]
    for key in infos[0]:
        np.testing.assert_allclose([i[key] for i in infos], [i[key] for i in ref_infos], rtol=1e-6, atol=1e-6)


def compare(env_ids, runs):
    """The lean env reused over all (seed, policy) runs, as the evaluator does, against a new
    reference env for each: the reference's reset keeps contact caches of the episode before
    (tests/determinism/test_episode_history.py), so only its first episode is the episode of a seed."""
    lean = gymnasium.make(env_ids[0])
    ends = []
    for seed, make_policy in runs:
        ref = gymnasium.make(env_ids[1])
        a, b = episode(lean, seed, make_policy()), episode(ref, seed, make_policy())
        ref.close()
        assert_same_episode(a, b)
        ends.append(a[3])
    lean.close()
    return ends


@pytest.mark.parametrize("env_ids", [WALKER, CHEETAH], ids=["walker2d", "halfcheetah"])
def test_random_actions_give_the_reference_episodes(env_ids):
    ends = compare(env_ids, [(seed, lambda seed=seed: random_policy(seed)) for seed in range(6)])
    assert all(terminated for _, terminated in ends), "random actions should make the robots fall"


@pytest.mark.slow
def test_a_balancing_walker_gives_the_reference_episodes():
    ends = compare(WALKER, [(seed, lambda: walker_balance) for seed in (0, 1, 2)])
    lengths = [length for length, _ in ends]
    assert min(lengths) >= 200 and max(lengths) == 1000, lengths
    assert any(terminated for _, terminated in ends)


def test_a_running_cheetah_gives_the_reference_episodes():
    ends = compare(CHEETAH, [(seed, lambda: cheetah_gait) for seed in (0, 5)])
    lengths = [length for length, _ in ends]
    assert min(lengths) >= 300 and max(lengths) == 1000, lengths
    assert any(terminated for _, terminated in ends)


@pytest.mark.parametrize("env_id", [WALKER[0], CHEETAH[0]])
def test_a_reused_environment_gives_the_episodes_of_a_fresh_one(env_id):
    policy = walker_balance if env_id == WALKER[0] else cheetah_gait
    used = gymnasium.make(env_id)
    episode(used, 7, random_policy(7))
    episode(used, 8, policy)
    again = episode(used, 1, policy)
    fresh = gymnasium.make(env_id)
    first = episode(fresh, 1, policy)
    assert again[3] == first[3]
    np.testing.assert_array_equal(again[0], first[0])
    np.testing.assert_array_equal(again[1], first[1])
    used.close()
    fresh.close()


def test_training_on_the_lean_walker_gives_the_reference_run(tmp_path, tiny_config):
    def metrics_rows(env):
        config = tiny_config(run__env=env)
        store = RunStore.create(tmp_path / env, config.resolved())
        Trainer(config, store).run()
        with open(store.metrics_path, newline="") as fh:
            return [{k: v for k, v in row.items() if k != "wall_time"} for row in csv.DictReader(fh)]

    lean, ref = metrics_rows("walker2d"), metrics_rows("walker2d-ref")
    assert len(lean) >= 3
    assert lean == ref


def test_numpy_sum_is_numpys_pairwise_sum_bit_for_bit():
    from evofeat.envs.lean_walkers import numpy_sum

    rng = np.random.default_rng(0)
    for n in (8, 9, 15, 16, 17, 31, 64, 127, 128):
        for _ in range(200):
            values = rng.normal(size=n) * 10.0 ** rng.uniform(-6, 6, size=n)
            assert numpy_sum(values.tolist()) == float(np.add.reduce(values)), n
    assert str(numpy_sum([-0.0] * 17)) == str(float(np.add.reduce(np.full(17, -0.0))))
    with pytest.raises(ValueError):
        numpy_sum([1.0] * 7)
