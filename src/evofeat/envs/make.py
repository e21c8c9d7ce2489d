"""Making an environment as evofeat steps it: the bare gymnasium env, its sizes as the policy sees
them, and whether it may be reset instead of made anew (DESIGN §6)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from evofeat.errors import EvofeatError


# What gymnasium.make puts around an environment (its time limit, call-order and API checks): the
# evaluator enforces the episode length and the call order itself
MAKE_WRAPPERS = (
    gymnasium.wrappers.TimeLimit, gymnasium.wrappers.OrderEnforcing, gymnasium.wrappers.PassiveEnvChecker,
)


def make_env(env_id: str, **kwargs: Any) -> gymnasium.Env:
    """The environment without the wrappers gymnasium.make adds; the ones its own entry point puts
    around it (an observation or reward wrapper of the user's) are part of the environment and stay."""
    env = gymnasium.make(env_id, disable_env_checker=True, **kwargs)
    while isinstance(env, MAKE_WRAPPERS):
        env = env.env
    return env


def resets_fresh(env: gymnasium.Env) -> bool:
    """Whether `reset` leaves `env` as a newly made one would be, so it may run episode after episode.

    Simulators keep state that reset does not touch (pybullet's contact caches, Box2D's world and
    broadphase), and an episode would then depend on the episodes its environment ran before, which
    depend on how a generation was split among workers. An environment class says it resets fresh
    with the class attribute `evofeat_fresh_reset = True` (evofeat's own do); any other one is made
    anew for every episode."""
    return bool(getattr(env, "evofeat_fresh_reset", False))


def env_dimensions(env: gymnasium.Env | str) -> tuple[int, int]:
    """Observation size and the policy's outputs: one per action value (Box) or per choice
    (Discrete). Given an id, the environment is made for the question and closed again; spaces
    evofeat cannot drive are refused with a message that names them."""
    if isinstance(env, str):
        made = make_env(env)
        try:
            return env_dimensions(made)
        finally:
            made.close()
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(act_space, (gymnasium.spaces.Box, gymnasium.spaces.Discrete)) or not isinstance(
        obs_space, gymnasium.spaces.Box
    ):
        raise EvofeatError(
            f"{env.spec.id if env.spec else env}: evofeat needs a Box observation space and Box or Discrete "
            f"actions, got {type(obs_space).__name__} observations and {type(act_space).__name__} actions"
        )
    act_dim = int(act_space.n) if isinstance(act_space, gymnasium.spaces.Discrete) else int(np.prod(act_space.shape))
    return int(np.prod(obs_space.shape)), act_dim
