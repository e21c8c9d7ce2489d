"""results/reproduction/features_probe.py: the held-out R² of the observation from a run's features."""

from pathlib import Path

import numpy as np

from helpers import FEATURES, load_script, train

probe = load_script(Path(__file__).resolve().parents[2] / "results" / "reproduction" / "features_probe.py")


def test_r2_is_one_for_features_that_mix_the_observation_linearly_and_near_zero_for_noise():
    rng = np.random.default_rng(3)
    observations = rng.normal(size=(400, 4))
    observations[:, 2] = 0.5  # a value the episodes never change
    episodes = np.repeat(np.arange(20), 20)
    mixed = observations @ rng.normal(size=(4, 6)) + 0.3
    r2 = probe.held_out_r2(observations, mixed, episodes)
    np.testing.assert_allclose(r2[[0, 1, 3]], 1.0, atol=1e-9)
    assert np.isnan(r2[2])
    noise = probe.held_out_r2(observations, rng.normal(size=(400, 6)), episodes)
    assert np.all(np.abs(noise[[0, 1, 3]]) < 0.1)
    # scored on the odd episodes only: a value that the even ones fit by heart does not count
    memorised = np.zeros((400, 1))
    memorised[episodes % 2 == 0, 0] = observations[episodes % 2 == 0, 0]
    assert probe.held_out_r2(observations[:, :1], memorised, episodes)[0] < 0.1


def test_the_best_agent_plays_episodes_of_the_runs_length_with_a_feature_per_step(tmp_path, tiny_config):
    store = train(tmp_path, "run", tiny_config(run__condition="StS", **FEATURES))
    observations, features, episodes, what = probe.played(str(store.path), 60)
    assert len(observations) >= 60 and len(observations) == len(features) == len(episodes)
    assert set(probe.played(str(store.path), 1)[2]) == {0, 1}  # one step asked: still two episodes
    assert features.shape[1] == FEATURES["features__hidden"] and observations.shape[1] == 22  # walker2d
    assert np.all(np.diff(episodes) >= 0) and np.all(np.bincount(episodes) <= 40)  # the run's eval.max_steps
    assert "StS" in what and np.all(np.abs(features) < 1)  # an LSTM's hidden state


def test_the_mixed_halfcheetah_observes_a_lossless_50_value_mixture():
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "results" / "reproduction"))
    try:
        import mixed_halfcheetah
    finally:
        sys.path.pop(0)
    from evofeat.envs.make import env_dimensions, make_env

    env = make_env("MixedHalfCheetah-v0")
    try:
        assert env_dimensions(env) == (50, 6)
        np.testing.assert_allclose(env.mix.T @ env.mix, np.eye(26), atol=1e-6)  # orthonormal columns
        mixed, _ = env.reset(seed=4)
        bare = env.unwrapped._observe()  # the same state, observed again without the mixing
        np.testing.assert_allclose(env.mix.T @ mixed, bare, atol=1e-5)
        assert isinstance(env, mixed_halfcheetah.Mixed)
    finally:
        env.close()
