"""What a backend is asked to run and what it gives back (DESIGN §8): a batch of episodes, their
results, and the spec from which every worker builds its evaluator. Plain arrays, small and
picklable, so the same types travel to processes and Ray actors."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from evofeat.nets.feature_kernels import ExtractorWeights

MAX_ENVS = 32
Trajectory = tuple[np.ndarray, np.ndarray]  # an episode's observations (T+1, d) and actions (T, a)
Norm = tuple[np.ndarray, np.ndarray] | tuple[None, None]  # the input's (mean, 1/std), or none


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
    trajectories: list[Trajectory] | None = None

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

    `env_kwargs` are passed to gymnasium.make (e.g. the racecar's track_seed). `rows`: episodes
    stepped together (at most MAX_ENVS). More rows share the policy's and the extractor's numpy
    calls, but every pybullet world stepped in turn costs cache: on the 2-vCPU machines we measure on
    one row was fastest for EtE and for StS alike (benchmarks/rows.py). Results never depend on it."""

    env_id: str
    hidden: int
    max_steps: int
    action_noise: float
    env_kwargs: tuple[tuple[str, Any], ...] = ()
    render_mode: str | None = None
    rows: int = 1
    kernels: str = "numpy"  # eval.kernels: the step's kernel and policy, numpy's or numba's
