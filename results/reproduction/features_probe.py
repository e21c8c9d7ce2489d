"""What a run's features carry about the observation (docs/reproduction.md#halfcheetah): the run's
best agent plays episodes, its extractor's features are taken along them as the workers compute
them, and a linear map from the features (plus a constant) to each observation value is fitted on
the even episodes and scored on the odd ones (R², 1: recovered exactly; nan: a value the episodes
never change). A policy that fails on features that carry the observation fails for another
reason than lost information.

    python results/reproduction/features_probe.py RUN [STEPS]   # STEPS: at least this many (4,000)
"""

from __future__ import annotations

import sys

import numpy as np

import evofeat
from evofeat.envs.make import make_env
from evofeat.nets.feature_kernels import make_kernel


def held_out_r2(observations: np.ndarray, features: np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """R² of each observation column, predicted by least squares from the features and a constant
    fitted on the even episodes, over the odd ones; nan where a column is constant there."""
    x = np.hstack([features, np.ones((len(features), 1))])
    fit = episodes % 2 == 0
    coef, *_ = np.linalg.lstsq(x[fit], observations[fit], rcond=None)
    scored = observations[~fit]
    residual = scored - x[~fit] @ coef
    variance = scored.var(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(variance > 1e-12, 1.0 - residual.var(0) / variance, np.nan)


def played(run: str, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Observations, features and episode numbers of the best agent's episodes (seeds 1000, 1001,
    ..., as long as the run's), until they hold `steps` steps and two episodes; and what was played."""
    agent = evofeat.load_run(run).best_agent()
    if agent.extractor is None:
        raise SystemExit(f"{run} is an EtE run: its policy sees the observation itself")
    env = make_env(agent.env_id, **dict(agent.spec.env_kwargs))  # the run's env options (the racecar's track)
    observations, features, episodes = [], [], []
    episode = 0
    try:
        while len(observations) < steps or episode < 2:  # an even episode to fit and an odd one to score
            obs, _ = env.reset(seed=1000 + episode)
            agent.reset()
            kernel = make_kernel(agent.extractor, obs.size)
            kernel.reserve(1)
            kernel.start_rows(np.array([0]), obs[None].astype(np.float64))
            for _ in range(agent.spec.max_steps):  # the run's episode length (eval.max_steps)
                features.append(kernel.features(slice(0, 1), obs[None].astype(np.float64))[0].copy())
                observations.append(np.asarray(obs, np.float64))
                episodes.append(episode)
                obs, _, terminated, truncated, _ = env.step(agent.act(obs[None])[0])
                if terminated or truncated:
                    break
            episode += 1
    finally:
        env.close()
    what = f"{agent.env_id}, {agent.condition}, best {agent.fitness:.1f}: {episode} episodes"
    return np.array(observations), np.array(features), np.array(episodes), what


def main() -> None:
    if not 2 <= len(sys.argv) <= 3:
        raise SystemExit(__doc__.strip().splitlines()[-1].strip())
    observations, features, episodes, what = played(sys.argv[1], int(sys.argv[2]) if len(sys.argv) == 3 else 4000)
    r2 = held_out_r2(observations, features, episodes)
    spread = features.std(0)
    print(f"{what}, {len(observations):,} steps; {observations.shape[1]} observation values, {features.shape[1]} features")
    print(f"features: std median {np.median(spread):.3f} (least {spread.min():.3f}); |value| above 0.9: {np.mean(np.abs(features) > 0.9):.3f}")
    print("held-out R² per observation value: " + " ".join("-" if np.isnan(v) else f"{v:.2f}" for v in r2))
    print(f"median {np.nanmedian(r2):.3f}, least {np.nanmin(r2):.2f} over the {int(np.sum(~np.isnan(r2)))} values that vary")


if __name__ == "__main__":
    main()
