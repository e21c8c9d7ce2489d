"""Step K environments in lockstep with one batched policy forward pass per step (DESIGN §1, §8).

The physics step is the floor; what we add per step is one matrix product over the K individuals
still running, so per-individual overhead shrinks as K grows.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium
import numpy as np

from evofeat.nets.mlp_policy import MLPPolicy
from evofeat.nets.normalizer import normalize
from evofeat.seeding import Purpose


@dataclass(frozen=True)
class EpisodeBatch:
    """K episodes to run: row k plays params[k] on an environment reset with seeds[k].

    `norm_mean`/`norm_inv_std` are None when input normalisation is off; `collect[k]` asks for the
    input sums of episode k (for the running normaliser).
    """

    params: np.ndarray
    seeds: np.ndarray
    norm_mean: np.ndarray | None
    norm_inv_std: np.ndarray | None
    collect: np.ndarray

    def __len__(self) -> int:
        return int(self.seeds.shape[0])

    def split(self, parts: int) -> list[EpisodeBatch]:
        """Contiguous, nearly equal chunks (empty ones dropped) for `parts` workers."""
        bounds = np.linspace(0, len(self), min(parts, len(self)) + 1).round().astype(int)
        return [
            EpisodeBatch(
                self.params[a:b], self.seeds[a:b], self.norm_mean, self.norm_inv_std, self.collect[a:b]
            )
            for a, b in zip(bounds[:-1], bounds[1:])
            if b > a
        ]


@dataclass
class EpisodeResults:
    returns: np.ndarray
    steps: np.ndarray
    input_sum: np.ndarray
    input_sumsq: np.ndarray
    input_count: float

    @staticmethod
    def concatenate(parts: list[EpisodeResults]) -> EpisodeResults:
        return EpisodeResults(
            returns=np.concatenate([p.returns for p in parts]),
            steps=np.concatenate([p.steps for p in parts]),
            input_sum=np.sum([p.input_sum for p in parts], axis=0),
            input_sumsq=np.sum([p.input_sumsq for p in parts], axis=0),
            input_count=float(sum(p.input_count for p in parts)),
        )


@dataclass(frozen=True)
class EvaluatorSpec:
    """Everything a worker needs to build its evaluator (small and picklable)."""

    env_id: str
    hidden: int
    max_steps: int
    action_noise: float


def env_dimensions(env: gymnasium.Env) -> tuple[int, int]:
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(act_space, gymnasium.spaces.Box) or not isinstance(obs_space, gymnasium.spaces.Box):
        raise ValueError(
            f"{env.spec.id if env.spec else env}: evofeat needs Box observation and action spaces, "
            f"got {type(obs_space).__name__} and {type(act_space).__name__}"
        )
    return int(np.prod(obs_space.shape)), int(np.prod(act_space.shape))


def make_env(env_id: str) -> gymnasium.Env:
    """The bare environment: episode length is enforced by the evaluator, not by wrappers."""
    return gymnasium.make(env_id, disable_env_checker=True).unwrapped


class LockstepEvaluator:
    """Owns a growing pool of environments of one id and runs episode batches on them."""

    def __init__(self, spec: EvaluatorSpec) -> None:
        self.spec = spec
        self._envs: list[gymnasium.Env] = [make_env(spec.env_id)]
        self.obs_dim, self.act_dim = env_dimensions(self._envs[0])
        space = self._envs[0].action_space
        self._act_low = np.broadcast_to(space.low.ravel().astype(np.float64), (self.act_dim,))
        self._act_high = np.broadcast_to(space.high.ravel().astype(np.float64), (self.act_dim,))
        self.policy = MLPPolicy(self.obs_dim, self.act_dim, spec.hidden)

    def _environments(self, count: int) -> list[gymnasium.Env]:
        while len(self._envs) < count:
            self._envs.append(make_env(self.spec.env_id))
        return self._envs[:count]

    def run(self, batch: EpisodeBatch) -> EpisodeResults:
        k = len(batch)
        envs = self._environments(k)
        obs = np.empty((k, self.obs_dim))
        for i, env in enumerate(envs):
            obs[i] = np.asarray(env.reset(seed=int(batch.seeds[i]))[0]).ravel()
        noise_rngs = (
            [np.random.default_rng([int(s), int(Purpose.ACTION_NOISE)]) for s in batch.seeds]
            if self.spec.action_noise > 0
            else None
        )
        returns = np.zeros(k)
        steps = np.zeros(k, dtype=np.int64)
        input_sum = np.zeros(self.obs_dim)
        input_sumsq = np.zeros(self.obs_dim)
        input_count = 0
        all_layers = self.policy.layers(batch.params)
        active = np.arange(k)
        layers = all_layers
        collect = batch.collect
        while active.size:
            x = obs[active]
            if collect.any():
                seen = x[collect]
                input_sum += seen.sum(axis=0)
                input_sumsq += (seen * seen).sum(axis=0)
                input_count += seen.shape[0]
            if batch.norm_mean is not None:
                x = normalize(x, batch.norm_mean, batch.norm_inv_std)
            actions = self.policy.forward_layers(layers, x)
            if noise_rngs is not None:
                for row, i in enumerate(active):
                    actions[row] += noise_rngs[i].normal(0.0, self.spec.action_noise, self.act_dim)
            np.clip(actions, self._act_low, self._act_high, out=actions)
            finished = []
            for row, i in enumerate(active):
                o, r, terminated, truncated, _ = envs[i].step(actions[row])
                returns[i] += r
                steps[i] += 1
                obs[i] = np.asarray(o).ravel()
                if terminated or truncated or steps[i] >= self.spec.max_steps:
                    finished.append(row)
            if finished:
                active = np.delete(active, finished)
                layers = tuple(a[active] for a in all_layers)
                collect = batch.collect[active]
        return EpisodeResults(returns, steps, input_sum, input_sumsq, float(input_count))

    def close(self) -> None:
        for env in self._envs:
            env.close()
        self._envs.clear()
