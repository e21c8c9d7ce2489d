"""What a reset costs on evofeat's pybullet environments (not a test: prints numbers).

A reset after a step removes the robot (the car) and loads it again; the static floor, ground and
walls stay. This times it against rebuilding the whole world, which gives the same episodes (the
way evofeat reset before), in one process, alternating the two, each the median of --repeats
passes of --resets resets that each follow one step. Also printed: the step's own cost, so a
reset can be read in steps.

    python benchmarks/resets.py --resets 300 --repeats 3
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import evofeat  # noqa: F401  (registers the environments)
from evofeat.envs import lean_walkers
from evofeat.envs.make import make_env
from evofeat.envs.registry import ENVIRONMENTS


def rebuild_world(env) -> None:
    """The whole world again, as evofeat's reset did before it kept the static bodies."""
    if isinstance(env, lean_walkers.LeanWalkerBase):
        lean_walkers.empty_world(env._client)
        env._load_world()
    else:
        env._build_world()


def ms_per_reset(env, resets: int, rebuild: bool) -> float:
    """Milliseconds per (step, reset) pair; the world rebuilt before each reset if `rebuild`."""
    action = np.zeros(env.action_space.shape)
    start = time.perf_counter()
    for k in range(resets):
        env.step(action)
        if rebuild:
            rebuild_world(env)
        env.reset(seed=k)
    return 1e3 * (time.perf_counter() - start) / resets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", default="walker2d,halfcheetah,racecar")
    parser.add_argument("--resets", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{'env':12} {'step ms':>8} {'reset ms':>9} {'in steps':>9} {'world rebuilt ms':>17} {'in steps':>9}")
    for name in args.envs.split(","):
        env = make_env(ENVIRONMENTS[name].env_id)
        env.reset(seed=0)
        action = np.zeros(env.action_space.shape)
        start = time.perf_counter()
        for _ in range(args.resets):
            env.step(action)
        step = 1e3 * (time.perf_counter() - start) / args.resets
        timings: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(args.repeats):
            for rebuild in (True, False):
                timings[rebuild].append(ms_per_reset(env, args.resets, rebuild) - step)
        env.close()
        reset, rebuilt = float(np.median(timings[False])), float(np.median(timings[True]))
        print(f"{name:12} {step:8.3f} {reset:9.2f} {reset / step:9.1f} {rebuilt:17.2f} {rebuilt / step:9.1f}")


if __name__ == "__main__":
    main()
