"""HalfCheetahBullet's 26 observation values mixed into 50 by a fixed matrix with orthonormal columns
(docs/reproduction.md#halfcheetah): the information of the observation, lossless, as a 50-value
linear mixture, the size of an extractor's features. EtE on it asks whether evolution fails on
HalfCheetah for the features' number and mixing alone:

    PYTHONPATH=results/reproduction evofeat train presets/authors/halfcheetah.toml \\
      --env mixed_halfcheetah:MixedHalfCheetah-v0 --condition EtE --seed 1 --steps 1000000 -w 1 \\
      --set policy.input=running --set policy.input_scale=1 --out OUT
"""

import gymnasium
import numpy as np

from evofeat.envs.make import make_env

MIXED = 50


class Mixed(gymnasium.ObservationWrapper):
    """obs -> M obs, M (MIXED, n) with orthonormal columns (M^T M = I), from a fixed seed."""

    evofeat_fresh_reset = True  # the mixing keeps no state, and the lean env resets fresh

    def __init__(self, env: gymnasium.Env, seed: int = 0) -> None:
        super().__init__(env)
        q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(MIXED, env.observation_space.shape[0])))
        self.mix = q.astype(np.float32)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (MIXED,), np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return (self.mix @ observation).astype(np.float32)


def make(**kwargs) -> Mixed:
    return Mixed(make_env("evofeat/HalfCheetahBullet-v0", **kwargs))


gymnasium.register("MixedHalfCheetah-v0", entry_point="mixed_halfcheetah:make", max_episode_steps=1000)
