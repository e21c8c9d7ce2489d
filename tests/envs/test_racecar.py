"""`evofeat/Racecar-v0` against DESIGN §6.1, and the gymnasium environments listed by short name."""

import gymnasium
import numpy as np
import pybullet as pb
import pytest
from gymnasium.utils.env_checker import check_env

import evofeat  # noqa: F401  (registers the environments)
from evofeat.envs import ENVIRONMENTS, resolve_env_id
from evofeat.envs.racecar import LIDAR_ANGLES, LIDAR_RANGE, STUCK_STEPS, RacecarEnv

ENV_ID = "evofeat/Racecar-v0"


@pytest.fixture(scope="module")
def env():
    env = RacecarEnv()
    yield env
    env.close()


def follow_the_corridor(obs, throttle=0.6):
    """A wall follower good enough to go round the default track: steer toward the open side."""
    right, left = obs[:15].mean(), obs[15:].mean()
    return np.array([throttle, np.clip(3 * (right - left), -1, 1)], dtype=np.float32)


def test_passes_gymnasium_env_checker():
    env = gymnasium.make(ENV_ID, render_mode="rgb_array")
    check_env(env.unwrapped)
    env.close()
    assert gymnasium.spec(ENV_ID).max_episode_steps == 10_000
    assert ENVIRONMENTS["racecar"].env_id == ENV_ID


def test_driving_round_the_track_pays_one_per_section_and_counts_on_across_laps(env):
    obs, info = env.reset(options={"fixed_start": True})
    assert set(info) >= {"section", "laps", "wall_contact"} and info["section"] == 0
    rewards = []
    while info["laps"] < 1:
        obs, reward, terminated, truncated, info = env.step(follow_the_corridor(obs))
        rewards.append(reward)
        assert not terminated and not truncated and len(rewards) < 4000
    assert set(rewards) == {0.0, 1.0}
    assert sum(rewards) == info["progress"] == 110 and info["section"] == 0
    for _ in range(60):  # and on into the second lap
        obs, reward, _, _, info = env.step(follow_the_corridor(obs))
        rewards.append(reward)
    assert sum(rewards) == info["progress"] == 110 + info["section"] > 110 and info["laps"] == 1


def test_standing_still_or_reversing_earns_nothing_and_ends_after_100_steps(env):
    for throttle in (0.0, -1.0):
        env.reset(options={"fixed_start": True})
        steps = 0
        while True:
            _, reward, terminated, truncated, info = env.step(np.array([throttle, 0.0]))
            steps += 1
            assert reward == 0.0 and not truncated
            if terminated:
                break
        assert steps == STUCK_STEPS
        if throttle < 0:  # it did drive backwards, over the start line into the last section
            assert 100 < info["section"] <= 109 and info["progress"] == 0


def test_a_car_on_its_roof_ends_the_episode(env):
    env.reset(options={"fixed_start": True})
    position, _ = pb.getBasePositionAndOrientation(env._car, physicsClientId=env._client)
    pb.resetBasePositionAndOrientation(
        env._car, [position[0], position[1], 0.3], pb.getQuaternionFromEuler([np.pi, 0, 0]), physicsClientId=env._client
    )
    *_, terminated, _, _ = env.step(np.zeros(2))
    assert terminated


def _walls_2d_proximity(track, origin, yaw):
    """Lidar readings computed from the track's wall outlines alone, in the plane."""
    outlines = [w.vertices.reshape(-1, 4, 3)[:, k, :2] for w in (track.inner_wall, track.outer_wall) for k in (0, 3)]
    a = np.concatenate(outlines)
    b = np.concatenate([np.roll(o, -1, 0) for o in outlines])
    readings = []
    for angle in yaw + LIDAR_ANGLES:
        d = np.array([np.cos(angle), np.sin(angle)])
        e = b - a
        denom = d[0] * e[:, 1] - d[1] * e[:, 0]
        rel = a - origin
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (rel[:, 0] * e[:, 1] - rel[:, 1] * e[:, 0]) / denom  # along the ray
            u = (rel[:, 0] * d[1] - rel[:, 1] * d[0]) / denom  # along the wall segment
        hit = (t >= 0) & (u >= 0) & (u <= 1)
        nearest = t[hit].min() if hit.any() else np.inf
        readings.append(max(0.0, 1 - nearest / LIDAR_RANGE))
    return np.array(readings)


def test_lidar_sees_the_walls_from_the_laser_and_nothing_else(env):
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        state = pb.getLinkState(env._car, env._laser, physicsClientId=env._client)
        yaw = pb.getEulerFromQuaternion(state[5])[2]
        expected = _walls_2d_proximity(env.track, np.array(state[4][:2]), yaw)
        np.testing.assert_allclose(obs, expected, atol=0.01)
        assert obs.dtype == np.float32 and obs.min() < 0.05  # open along the track


def test_lidar_reads_close_to_one_against_a_wall(env):
    obs, info = env.reset(options={"fixed_start": True})
    for _ in range(200):
        obs, _, _, _, info = env.step(np.array([0.5, 1.0]))  # full left lock into the inner wall
        if info["wall_contact"]:
            break
    assert info["wall_contact"]
    assert obs.max() > 0.95


def test_lidar_passes_over_the_ground_when_the_car_pitches(env):
    env.reset(options={"fixed_start": True})
    position, orientation = pb.getBasePositionAndOrientation(env._car, physicsClientId=env._client)
    yaw = pb.getEulerFromQuaternion(orientation)[2]
    nose_down = pb.getQuaternionFromEuler([0, np.radians(20), yaw])
    pb.resetBasePositionAndOrientation(env._car, position, nose_down, physicsClientId=env._client)
    obs = env._lidar(forward_kinematics=True)
    assert obs[14] < 0.05 and obs[15] < 0.05  # the rays straight ahead reach the ground within 0.4 m


def test_seeded_resets_are_reproducible_whatever_came_before():
    env = RacecarEnv()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (80, 2))
    actions[:, 0] = np.abs(actions[:, 0])

    def episode(seed, acts):
        trace = [env.reset(seed=seed)[0]]
        for a in acts:
            obs, reward, terminated, _, info = env.step(a)
            trace.append(np.append(obs, [reward, info["section"]]))
            if terminated:
                break
        return trace

    first = episode(3, actions)
    episode(4, actions[::-1])
    again = episode(3, actions)
    assert len(first) == len(again)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    other = env.reset(seed=5)[0]
    assert not np.array_equal(other, first[0])
    env.close()


def test_rendering_gives_an_rgb_frame():
    env = gymnasium.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 10  # a picture, not a blank
    env.close()


def test_bipedal_hardcore_is_gymnasiums_own_with_24_observations_and_4_actions():
    pytest.importorskip("Box2D")
    env_id = resolve_env_id("bipedal-hardcore")
    assert env_id == "BipedalWalkerHardcore-v3" and ENVIRONMENTS["bipedal-hardcore"].entry_point is None
    env = gymnasium.make(env_id)
    assert env.observation_space.shape == (24,) and env.action_space.shape == (4,)
    env.close()
