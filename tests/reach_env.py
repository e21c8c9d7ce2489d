"""A tiny environment of a user's own, named on the command line as reach_env:Reach-v0 (and
reach_env:SlowReach-v0, the same but slow to make; reach_env:ScaledReach-v0, Reach seen through an
observation wrapper of the user's)."""

import time

import gymnasium
import numpy as np
from gymnasium import spaces


class Reach(gymnasium.Env):
    """A point on a line that should move to 1: reward -|x - 1| per step."""

    def __init__(self):
        self.observation_space = spaces.Box(-10, 10, (2,), dtype=np.float64)
        self.action_space = spaces.Box(-1, 1, (1,), dtype=np.float64)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = float(self.np_random.uniform(-1, 1)), 0
        return np.array([self.x, 0.0]), {}

    def step(self, action):
        self.x += 0.1 * float(action[0])
        self.t += 1
        return np.array([self.x, self.t / 50]), -abs(self.x - 1), False, self.t >= 50, {}


gymnasium.register("Reach-v0", entry_point=Reach, max_episode_steps=50)


class SlowToMake(Reach):
    """Reach that takes seconds to make, as an engine loading its scene does: a stop can land
    while a run is being set up, after its folder is written and before its first checkpoint."""

    def __init__(self):
        time.sleep(2)
        super().__init__()


gymnasium.register("SlowReach-v0", entry_point=SlowToMake, max_episode_steps=50)


class Scaled(gymnasium.ObservationWrapper):
    """Reach's observation times 10 and a third value, its sum: what a user's entry point may put
    around an environment, and part of it."""

    def __init__(self, env):
        super().__init__(env)
        self.observation_space = spaces.Box(-200, 200, (3,), dtype=np.float64)

    def observation(self, observation):
        return np.append(10 * observation, observation.sum())


gymnasium.register("ScaledReach-v0", entry_point=lambda: Scaled(Reach()), max_episode_steps=50)
