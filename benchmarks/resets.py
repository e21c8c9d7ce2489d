"""What a reset costs on evofeat's pybullet environments (not a test: prints numbers).

A reset after a step restarts the robot (the car) in place (`envs.shared.restart_body`); the static
floor, ground and walls stay. This times it against the two ways evofeat reset before, which give
the same episodes: removing the robot and loading it again, and rebuilding the whole world. All
in one process, alternating, each the median of --repeats passes of --resets resets that each
follow one step. Also printed: the step's own cost, so a reset can be read in steps.

    python benchmarks/resets.py --resets 300 --repeats 3
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import evofeat  # noqa: F401  (registers the environments)
from evofeat.envs import lean_walkers
from evofeat.envs.lean_walkers import pb
from evofeat.envs.make import make_env
from evofeat.envs.registry import ENVIRONMENTS


def rebuild_world(env) -> None:
    """The whole world again, as evofeat's reset did before it kept the static bodies."""
    if isinstance(env, lean_walkers.LeanWalkerBase):
        lean_walkers.empty_world(env._client)
        env._load_world()
    else:
        env._build_world()


def reload_robot(env) -> None:
    """The robot (car) removed and loaded again, as evofeat's reset did before it restarted it."""
    if isinstance(env, lean_walkers.LeanWalkerBase):
        pb.removeBody(env._robot, physicsClientId=env._client)
        env._robot = lean_walkers.load_robot(env._client, env.MODEL)
    else:
        pb.removeBody(env._car, physicsClientId=env._client)
        env._load_car()
    env._stepped = False


ARMS = {"restart": None, "reload": reload_robot, "rebuild": rebuild_world}


def ms_per_reset(env, resets: int, before_reset) -> float:
    """Milliseconds per (step, reset) pair, `before_reset(env)` (if any) called before each reset."""
    action = np.zeros(env.action_space.shape)
    start = time.perf_counter()
    for k in range(resets):
        env.step(action)
        if before_reset is not None:
            before_reset(env)
        env.reset(seed=k)
    return 1e3 * (time.perf_counter() - start) / resets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", default="walker2d,halfcheetah,racecar")
    parser.add_argument("--resets", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{'env':12} {'step ms':>8}" + "".join(f" {arm + ' ms':>11} {'in steps':>9}" for arm in ARMS))
    for name in args.envs.split(","):
        env = make_env(ENVIRONMENTS[name].env_id)
        env.reset(seed=0)
        action = np.zeros(env.action_space.shape)
        start = time.perf_counter()
        for _ in range(args.resets):
            env.step(action)
        step = 1e3 * (time.perf_counter() - start) / args.resets
        timings: dict[str, list[float]] = {arm: [] for arm in ARMS}
        for _ in range(args.repeats):
            for arm, before_reset in ARMS.items():
                timings[arm].append(ms_per_reset(env, args.resets, before_reset) - step)
        env.close()
        medians = [float(np.median(timings[arm])) for arm in ARMS]
        print(f"{name:12} {step:8.3f}" + "".join(f" {ms:11.2f} {ms / step:9.1f}" for ms in medians))


if __name__ == "__main__":
    main()
