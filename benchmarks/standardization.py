"""What a bound on the extractors' standardised inputs costs on the random dataset, by environment
(config schema 3, features.standardize_clip; docs/benchmarks.md#standardization).

The extractors standardise each sensor with the random-action dataset's mean and deviation, the
deviation floored at STD_FLOOR. A clip at ±c changes nothing where the random data stay inside it;
this counts, per environment, the sensors at the floor (those that can later standardise to
hundreds) and the share of the random data's standardised values beyond 3, 5 and 10, the values a
clip at that bound would change in the data the extractor is pre-trained on.

    python benchmarks/standardization.py [--episodes 200] [--envs walker2d,halfcheetah,racecar]
"""

from __future__ import annotations

import argparse

import numpy as np

from evofeat.config import resolve_env_id
from evofeat.envs.make import make_env
from evofeat.features.extractors import STD_FLOOR

BOUNDS = (3.0, 5.0, 10.0)


def random_observations(env_name: str, episodes: int, seed: int) -> np.ndarray:
    """Every observation of `episodes` episodes of uniform random actions."""
    env = make_env(resolve_env_id(env_name))
    env.action_space.seed(seed)
    rows = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        rows.append(obs)
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            rows.append(obs)
            done = terminated or truncated
    env.close()
    return np.asarray(rows, dtype=np.float64)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--envs", default="walker2d,halfcheetah,racecar")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    header = "| env | observations | sensors | at the floor | max \\|z\\| | " + " | ".join(f"beyond ±{b:g}" for b in BOUNDS) + " |"
    print(header)
    print("|" + "---|" * (5 + len(BOUNDS)))
    for name in args.envs.split(","):
        obs = random_observations(name, args.episodes, args.seed)
        std = np.maximum(obs.std(axis=0), STD_FLOOR)
        z = np.abs((obs - obs.mean(axis=0)) / std)
        floored = np.flatnonzero(obs.std(axis=0) < STD_FLOOR)
        shares = " | ".join(f"{(z > b).mean():.2%}" for b in BOUNDS)
        print(f"| {name} | {len(obs):,} | {obs.shape[1]} | {len(floored)} ({', '.join(map(str, floored)) or '-'}) | {z.max():.1f} | {shares} |")


if __name__ == "__main__":
    main()
