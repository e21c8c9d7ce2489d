"""gymnasium's MuJoCo locomotion tasks (v5), with the reward of the paper's ES walkers as an option.

`reward="standard"` is the task exactly as gymnasium defines it. `reward="es"` is forward progress
alone, in the spirit of the ES rewards of the pybullet walkers (DESIGN §6): the task's own keyword
arguments set the alive bonus and the control and contact costs to zero and the forward weight to 1,
so the reward of a step is the x displacement of the task's reference point divided by the step's
duration (docs/mujoco.md lists the point per task). Dynamics, observations, reset noise and
termination stay the task's own in both modes.

A reset leaves the simulator as a new one: `mj_resetData` returns every field of the MuJoCo state
(positions, velocities, actuator activations, the solver's warm start, time) to the model's
defaults, and the task then adds its reset noise drawn from `np_random`, which `reset(seed=...)`
seeds anew. Hence `evofeat_fresh_reset` (tests/determinism/test_episode_history.py checks it bit for bit).

Importing this module needs the `mujoco` package (`pip install 'evofeat[mujoco]'`); the registry
names the classes by entry point, so evofeat imports without it.
"""

from __future__ import annotations

import os
from typing import Any, ClassVar

# Frames without a display (evofeat replay on a server): gymnasium's default, GLFW, needs a window
# system; EGL renders off-screen. Read when gymnasium's renderer module is imported, just below.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

import mujoco
from gymnasium.envs.mujoco.ant_v5 import AntEnv
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.envs.mujoco.hopper_v5 import HopperEnv
from gymnasium.envs.mujoco.humanoid_v5 import HumanoidEnv
from gymnasium.envs.mujoco.walker2d_v5 import Walker2dEnv
from gymnasium.utils import EzPickle

from evofeat.envs.registry import MUJOCO_REWARDS as REWARDS  # the default first


class _RewardMode:
    """The `reward` keyword in front of a gymnasium MuJoCo task class (listed first among the bases)."""

    evofeat_fresh_reset: ClassVar[bool] = True
    # the task's keyword arguments that make its reward forward progress alone
    ES_WEIGHTS: ClassVar[dict[str, float]]

    def __init__(self, reward: str = REWARDS[0], **kwargs: Any) -> None:
        if reward not in REWARDS:
            raise ValueError(f"unknown reward {reward!r}: use {' or '.join(REWARDS)}")
        task_kwargs = dict(kwargs)
        if reward == "es":
            clash = sorted(kwargs.keys() & self.ES_WEIGHTS.keys())
            if clash:
                raise ValueError(f"reward='es' sets {', '.join(clash)} itself: leave them out or use reward='standard'")
            task_kwargs.update(self.ES_WEIGHTS)
        # MuJoCo's compiler warns about gymnasium's own models (Humanoid's deprecated settotalmass):
        # its default handler prints the warning and appends it to MUJOCO_LOG.TXT in the current
        # folder, which would break the progress line and litter the user's folder
        previous = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(lambda message: None)
        try:
            super().__init__(**task_kwargs)  # type: ignore[call-arg]
        finally:
            mujoco.set_mju_user_warning(previous)
        self.reward_mode = reward
        EzPickle.__init__(self, reward=reward, **kwargs)  # a copy is made with this class's keywords


_PROGRESS_ONLY = {"forward_reward_weight": 1.0, "ctrl_cost_weight": 0.0}


class Walker2d(_RewardMode, Walker2dEnv):
    ES_WEIGHTS = {**_PROGRESS_ONLY, "healthy_reward": 0.0}


class HalfCheetah(_RewardMode, HalfCheetahEnv):
    ES_WEIGHTS = dict(_PROGRESS_ONLY)


class Hopper(_RewardMode, HopperEnv):
    ES_WEIGHTS = {**_PROGRESS_ONLY, "healthy_reward": 0.0}


class Ant(_RewardMode, AntEnv):
    ES_WEIGHTS = {**_PROGRESS_ONLY, "healthy_reward": 0.0, "contact_cost_weight": 0.0}


class Humanoid(_RewardMode, HumanoidEnv):
    ES_WEIGHTS = {**_PROGRESS_ONLY, "healthy_reward": 0.0, "contact_cost_weight": 0.0}
