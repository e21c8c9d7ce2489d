"""Step K environments in lockstep with one batched policy forward pass per step (DESIGN §1, §8).

The physics step is the floor; what we add per step is one matrix product over the K individuals
still running, so per-individual overhead shrinks as K grows.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import gymnasium
import numpy as np

from evofeat.nets.feature_kernels import ExtractorWeights, make_kernel
from evofeat.nets.mlp_policy import MLPPolicy
from evofeat.nets.normalizer import normalize
from evofeat.seeding import Purpose


MAX_ENVS = 32
StepHook = Callable[[int, gymnasium.Env], None]


@dataclass(frozen=True)
class EpisodeBatch:
    """K episodes to run: row k plays params[k] on an environment reset with seeds[k].

    `norm_mean`/`norm_inv_std` are None when input normalisation is off; `collect[k]` asks for the
    policy-input sums of episode k (for the running normaliser). `extractor` is None for EtE.
    `record` asks for every episode's observations and actions (data for feature learning);
    `random_actions` plays uniformly random actions instead of the policy (the initial dataset).
    Every episode runs to its end or to the evaluator's max_steps: none is ever cut shorter.
    """

    params: np.ndarray
    seeds: np.ndarray
    norm_mean: np.ndarray | None = None
    norm_inv_std: np.ndarray | None = None
    collect: np.ndarray | None = None
    extractor: ExtractorWeights | None = None
    record: bool = False
    random_actions: bool = False

    def __len__(self) -> int:
        return int(self.seeds.shape[0])

    def split(self, parts: int) -> list[EpisodeBatch]:
        """Contiguous, nearly equal chunks (empty ones dropped) for `parts` workers."""
        bounds = np.linspace(0, len(self), min(parts, len(self)) + 1).round().astype(int)
        return [
            replace(
                self,
                params=self.params[a:b],
                seeds=self.seeds[a:b],
                collect=None if self.collect is None else self.collect[a:b],
            )
            for a, b in zip(bounds[:-1], bounds[1:])
            if b > a
        ]


@dataclass
class EpisodeResults:
    """Per-episode results. Input sums are kept per episode (K, d) and summed by the caller in
    episode order, so the normaliser does not depend on how episodes were split among workers."""

    returns: np.ndarray
    steps: np.ndarray
    input_sum: np.ndarray
    input_sumsq: np.ndarray
    input_count: np.ndarray
    trajectories: list[tuple[np.ndarray, np.ndarray]] | None = None

    @staticmethod
    def concatenate(parts: list[EpisodeResults]) -> EpisodeResults:
        recorded = [p.trajectories for p in parts if p.trajectories is not None]
        return EpisodeResults(
            returns=np.concatenate([p.returns for p in parts]),
            steps=np.concatenate([p.steps for p in parts]),
            input_sum=np.concatenate([p.input_sum for p in parts]),
            input_sumsq=np.concatenate([p.input_sumsq for p in parts]),
            input_count=np.concatenate([p.input_count for p in parts]),
            trajectories=[t for r in recorded for t in r] if recorded else None,
        )


@dataclass(frozen=True)
class EvaluatorSpec:
    """Everything a worker needs to build its evaluator (small and picklable).

    `env_kwargs` are passed to gymnasium.make (e.g. the racecar's track_seed)."""

    env_id: str
    hidden: int
    max_steps: int
    action_noise: float
    env_kwargs: tuple[tuple[str, Any], ...] = ()
    render_mode: str | None = None


def env_dimensions(env: gymnasium.Env) -> tuple[int, int]:
    obs_space, act_space = env.observation_space, env.action_space
    if not isinstance(act_space, gymnasium.spaces.Box) or not isinstance(obs_space, gymnasium.spaces.Box):
        raise ValueError(
            f"{env.spec.id if env.spec else env}: evofeat needs Box observation and action spaces, "
            f"got {type(obs_space).__name__} and {type(act_space).__name__}"
        )
    return int(np.prod(obs_space.shape)), int(np.prod(act_space.shape))


def make_env(env_id: str, **kwargs: Any) -> gymnasium.Env:
    """The bare environment: episode length is enforced by the evaluator, not by wrappers."""
    return gymnasium.make(env_id, disable_env_checker=True, **kwargs).unwrapped


def resets_fresh(env: gymnasium.Env) -> bool:
    """Whether `reset` leaves `env` as a newly made one would be, so it may run episode after episode.

    Simulators keep state that reset does not touch (pybullet's contact caches, Box2D's world and
    broadphase), and an episode would then depend on the episodes its environment ran before, which
    depend on how a generation was split among workers. An environment class says it resets fresh
    with the class attribute `evofeat_fresh_reset = True` (evofeat's own do); any other one is made
    anew for every episode."""
    return bool(getattr(env, "evofeat_fresh_reset", False))


class LockstepEvaluator:
    """Owns a growing pool of environments of one id and runs episode batches on them.

    Every episode starts on an environment in the state of a new one (see `resets_fresh`), so its
    result depends on its parameters, seed and normalisation alone, never on the row it ran in, the
    chunk it came with or the worker that ran it."""

    def __init__(self, spec: EvaluatorSpec) -> None:
        self.spec = spec
        self._envs: list[gymnasium.Env] = [self._make_env()]
        self._used = [False]
        self.obs_dim, self.act_dim = env_dimensions(self._envs[0])
        space = self._envs[0].action_space
        self._act_low = np.broadcast_to(space.low.ravel().astype(np.float64), (self.act_dim,))
        self._act_high = np.broadcast_to(space.high.ravel().astype(np.float64), (self.act_dim,))
        self._kernel_key: tuple[str, int] | None = None
        self._kernel = make_kernel(None, self.obs_dim)

    def _make_env(self) -> gymnasium.Env:
        kwargs = dict(self.spec.env_kwargs)
        if self.spec.render_mode is not None:
            kwargs["render_mode"] = self.spec.render_mode
        return make_env(self.spec.env_id, **kwargs)

    def _environments(self, count: int) -> list[gymnasium.Env]:
        """`count` environments ready for a new episode each."""
        while len(self._envs) < count:
            self._envs.append(self._make_env())
            self._used.append(False)
        for i in range(count):
            if self._used[i] and not resets_fresh(self._envs[i]):
                self._envs[i].close()
                self._envs[i] = self._make_env()
            self._used[i] = True
        return self._envs[:count]

    def kernel(self, weights: ExtractorWeights | None):
        """The feature kernel for `weights`, rebuilt only when the extractor's version changes."""
        key = None if weights is None else (weights.kind, weights.version)
        if key != self._kernel_key:
            self._kernel = make_kernel(weights, self.obs_dim)
            self._kernel_key = key
        return self._kernel

    def run(self, batch: EpisodeBatch, on_step: StepHook | None = None) -> EpisodeResults:
        """All episodes of `batch`, at most MAX_ENVS at a time (each environment costs a physics
        client, ~50 ms to create and megabytes to keep). `on_step(k, env)` is called after every
        step of episode k (and once after its reset), e.g. to render frames."""
        if len(batch) > MAX_ENVS:
            parts = batch.split(-(-len(batch) // MAX_ENVS))
            return EpisodeResults.concatenate([self._run(part, on_step) for part in parts])
        return self._run(batch, on_step)

    def _run(self, batch: EpisodeBatch, on_step: StepHook | None) -> EpisodeResults:
        k = len(batch)
        envs = self._environments(k)
        max_steps = self.spec.max_steps
        kernel = self.kernel(batch.extractor)
        policy = MLPPolicy(kernel.feature_dim, self.act_dim, self.spec.hidden)
        obs = np.empty((k, self.obs_dim))
        for i, env in enumerate(envs):
            obs[i] = np.asarray(env.reset(seed=int(batch.seeds[i]))[0]).ravel()
            if on_step is not None:
                on_step(i, env)
        kernel.start(obs)
        rngs = None
        if batch.random_actions or self.spec.action_noise > 0:
            rngs = [np.random.default_rng([int(s), int(Purpose.ACTION_NOISE)]) for s in batch.seeds]
        trajectories = [([o.copy()], []) for o in obs] if batch.record else None
        returns = [0.0] * k  # Python floats and ints: the per-row loop below is the hot path
        steps = [0] * k
        input_sum = np.zeros((k, kernel.feature_dim))
        input_sumsq = np.zeros((k, kernel.feature_dim))
        input_count = np.zeros(k)
        all_layers = None if batch.random_actions else policy.layers(batch.params)
        layers = all_layers
        collect_all = np.zeros(k, dtype=bool) if batch.collect is None else batch.collect
        collect = collect_all
        active = np.arange(k)
        while active.size:
            x = kernel.features(active, obs[active])
            if batch.random_actions:
                actions = np.array([rngs[i].uniform(self._act_low, self._act_high) for i in active])
            else:
                if collect.any():
                    seen, rows = x[collect], active[collect]
                    input_sum[rows] += seen
                    input_sumsq[rows] += seen * seen
                    input_count[rows] += 1
                if batch.norm_mean is not None:
                    x = normalize(x, batch.norm_mean, batch.norm_inv_std)
                actions = policy.forward_layers(layers, x)
                if rngs is not None:
                    for row, i in enumerate(active):
                        actions[row] += rngs[i].normal(0.0, self.spec.action_noise, self.act_dim)
                np.maximum(actions, self._act_low, out=actions)  # np.clip's values, less overhead
                np.minimum(actions, self._act_high, out=actions)
            kernel.acted(active, actions)
            finished = []
            for row, i in enumerate(active.tolist()):
                o, r, terminated, truncated, _ = envs[i].step(actions[row])
                returns[i] += float(r)
                steps[i] += 1
                obs[i] = np.asarray(o).ravel()
                if on_step is not None:
                    on_step(i, envs[i])
                if trajectories is not None:
                    trajectories[i][0].append(obs[i].copy())
                    trajectories[i][1].append(actions[row].copy())
                if terminated or truncated or steps[i] >= max_steps:
                    finished.append(row)
            if finished:
                active = np.delete(active, finished)
                if all_layers is not None:
                    layers = tuple(a[active] for a in all_layers)
                collect = collect_all[active]
        recorded = None
        if trajectories is not None:
            recorded = [(np.array(o), np.array(a).reshape(len(a), self.act_dim)) for o, a in trajectories]
        return EpisodeResults(
            np.array(returns), np.array(steps, dtype=np.int64), input_sum, input_sumsq, input_count, recorded
        )

    def close(self) -> None:
        for env in self._envs:
            env.close()
        self._envs.clear()
