"""The ES-reward walkers against their definitions (DESIGN §6)."""

import gymnasium
import numpy as np
import pytest

import evofeat  # noqa: F401  (registers the environments)
from evofeat.envs.lean_walkers import DT

NON_FOOT = [1, 2, 4, 5]  # fshin, fthigh, bshin, bthigh in the contact block of the observation


def rollout(env_id, seed, steps=1000):
    env = gymnasium.make(env_id).unwrapped
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    records = []
    for _ in range(steps):
        x_before = env.mean_xy[0]
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        records.append(
            dict(
                obs=obs,
                reward=reward,
                terminated=terminated,
                dx=env.mean_xy[0] - x_before,
                z=env.torso_z,
                pitch=env.torso_rpy[1],
                # contacts of this step (the observation's contact block lags one step, as in the
                # reference environment)
                contacts=env.contacts,
                info=info,
            )
        )
        if terminated:
            break
    env.close()
    return records, DT


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_walker_reward_is_progress_and_falls_terminate(seed):
    records, dt = rollout("evofeat/Walker2DBullet-v0", seed)
    for r in records:
        # the target is 1 km ahead on x and the walker is planar, so progress = forward displacement / dt
        assert r["reward"] == pytest.approx(r["dx"] / dt, rel=1e-4, abs=1e-4)
    alive = [r["z"] > 0.8 and abs(r["pitch"]) < 1.0 for r in records]
    assert records[-1]["terminated"], "random actions should make the walker fall within 1000 steps"
    assert not alive[-1] and all(alive[:-1])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_halfcheetah_reward_penalises_joints_at_limit(seed):
    records, dt = rollout("evofeat/HalfCheetahBullet-v0", seed, steps=300)
    saw_limit = False
    for r in records:
        at_limit = int(np.count_nonzero(np.abs(r["obs"][8:20:2]) > 0.99))
        saw_limit |= at_limit > 0
        assert r["info"]["joints_at_limit"] == at_limit
        assert r["reward"] == pytest.approx(r["dx"] / dt - 0.1 * at_limit, rel=1e-4, abs=1e-4)
    assert saw_limit


def test_halfcheetah_terminates_on_non_foot_ground_contact():
    by_contact = 0
    for seed in range(6):
        records, _ = rollout("evofeat/HalfCheetahBullet-v0", seed)
        for r in records:
            contact = bool(np.any(r["contacts"][NON_FOOT] > 0))
            failed = contact or abs(r["pitch"]) >= 1.0 or r["z"] < 0.3
            assert r["terminated"] == failed
        last = records[-1]
        by_contact += last["terminated"] and abs(last["pitch"]) < 1.0 and last["z"] >= 0.3
    assert by_contact > 0, "some random episodes should end by a knee or thigh touching the ground"


@pytest.mark.parametrize("env_id", ["evofeat/Walker2DBullet-v0", "evofeat/HalfCheetahBullet-v0"])
def test_an_episode_depends_on_its_seed_not_on_the_environment_history(env_id):
    rng = np.random.default_rng(5)
    actions, other = rng.uniform(-1, 1, (2, 60, 6))

    def episode(env, seed, acts):
        trace = [env.reset(seed=seed)[0]]
        for a in acts:
            o, r, terminated, _, _ = env.step(a)
            trace.append(np.append(o, r))
            if terminated:
                break
        return trace

    fresh = gymnasium.make(env_id).unwrapped
    first = episode(fresh, 3, actions)
    episode(fresh, 4, other)
    episode(fresh, 3, other)
    again = episode(fresh, 3, actions)
    assert len(first) == len(again)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    fresh.close()


@pytest.mark.parametrize("env_id", ["evofeat/Walker2DBullet-v0", "evofeat/HalfCheetahBullet-v0"])
def test_walkers_pass_gymnasiums_env_checker(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(env_id, render_mode="rgb_array").unwrapped
    check_env(env, skip_render_check=False)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8 and frame.std() > 0
    env.close()
