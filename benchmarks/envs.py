"""Cost of a step of the lean Bullet walkers against the reference ones, and of gymnasium's MuJoCo
tasks next to them (not a test: prints tables).

One process, random actions, resets on termination or after 1000 steps. For each environment:
microseconds per step with resets included, per step without them, per reset, the time spent in
the physics engine's step (pybullet.stepSimulation or mujoco.mj_step, timed inside the steps by a
wrapper, in a separate pass so that the headline numbers carry no wrapper overhead), and the
speed-up of lean over reference. Every measurement is the best of --repeats interleaved runs,
which filters out a busy machine.

--train-steps N adds evofeat's training steps/s (generations only, the initial dataset and
pre-training timed apart, as benchmarks/throughput.py; episodes of at most 200 steps) for each
condition of --conditions with --train-workers processes, on every environment measured but the
reference walkers.

    python benchmarks/envs.py --steps 20000 --repeats 3
    python benchmarks/envs.py --envs walker2d --mujoco --steps 5000 --train-steps 30000
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass

import numpy as np

PAIRS = {"walker2d": "walker2d-ref", "halfcheetah": "halfcheetah-ref"}
MUJOCO = ("walker2d-mujoco", "halfcheetah-mujoco", "hopper-mujoco", "ant-mujoco", "humanoid-mujoco")
EPISODE_LIMIT = 1000
# Training episodes are cut here so that a generation of the never-ending HalfCheetah and Ant is
# short too: steps/s barely depend on it, the benchmark's wall time does.
TRAIN_EPISODE_LIMIT = 200


@dataclass
class Timing:
    steps: int
    resets: int
    seconds_total: float
    seconds_resets: float
    seconds_physics: float | None = None

    @property
    def us_per_step(self) -> float:
        return 1e6 * self.seconds_total / self.steps

    @property
    def us_per_step_no_reset(self) -> float:
        return 1e6 * (self.seconds_total - self.seconds_resets) / self.steps

    @property
    def us_per_reset(self) -> float:
        return 1e6 * self.seconds_resets / self.resets


def run(env, actions: np.ndarray, seed: int) -> Timing:
    """Random-action episodes on `env` (resets timed separately), the actions drawn in advance."""
    clock = time.perf_counter
    resets, length, in_resets = 0, 0, 0.0
    start = clock()
    env.reset(seed=seed)
    in_resets += clock() - start
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        length += 1
        if terminated or truncated or length >= EPISODE_LIMIT:
            resets += 1
            before = clock()
            env.reset(seed=seed + resets)
            in_resets += clock() - before
            length = 0
    return Timing(len(actions), resets + 1, clock() - start, in_resets)


class PhysicsClock:
    """Wraps the engine's step function (pybullet.stepSimulation, mujoco.mj_step), which the
    environments look up on the module at call time, to add up its time."""

    def __init__(self, module, name: str) -> None:
        self._module, self._name = module, name
        self._original = getattr(module, name)
        self.seconds = 0.0

    def __enter__(self) -> PhysicsClock:
        original, clock = self._original, time.perf_counter

        def timed(*args, **kwargs):
            start = clock()
            result = original(*args, **kwargs)
            self.seconds += clock() - start
            return result

        setattr(self._module, self._name, timed)
        return self

    def __exit__(self, *exc) -> None:
        setattr(self._module, self._name, self._original)


def physics_clock(env_id: str) -> PhysicsClock:
    from evofeat.envs import env_info

    info = env_info(env_id)
    if info is not None and info.needs == "mujoco":
        import mujoco

        return PhysicsClock(mujoco, "mj_step")
    from evofeat.envs.quiet import c_output_silenced

    with c_output_silenced():  # pybullet prints its build time when imported
        import pybullet
    return PhysicsClock(pybullet, "stepSimulation")


def measure(env_id: str, steps: int, seed: int) -> Timing:
    """Headline timing, then the physics time of the same episodes in a second, wrapped pass."""
    from evofeat.envs import resolve_env_id
    from evofeat.envs.make import make_env

    resolved = resolve_env_id(env_id)
    env = make_env(resolved)
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps,) + env.action_space.shape)
    actions = np.clip(actions, env.action_space.low, env.action_space.high)
    run(env, actions[: min(steps, 500)], seed)  # warm-up: first-touch allocations, caches
    timing = run(env, actions, seed)
    with physics_clock(resolved) as physics:
        run(env, actions, seed)
    timing.seconds_physics = physics.seconds
    env.close()
    return timing


def best(timings: list[Timing]) -> Timing:
    """The fastest run; the physics time is the least of the wrapped passes (same episodes)."""
    fastest = min(timings, key=lambda t: t.seconds_total)
    fastest.seconds_physics = min(t.seconds_physics for t in timings)
    return fastest


def table(results: dict[str, Timing]) -> str:
    header = (
        f"{'env':20s} {'us/step':>8s} {'no reset':>9s} {'us/reset':>9s} {'episodes':>8s} "
        f"{'physics':>8s} {'share':>6s} {'x physics':>9s} {'steps/s':>8s}"
    )
    lines = [header, "-" * len(header)]
    for name, t in results.items():
        physics = 1e6 * t.seconds_physics / t.steps
        lines.append(
            f"{name:20s} {t.us_per_step:8.1f} {t.us_per_step_no_reset:9.1f} {t.us_per_reset:9.1f} "
            f"{t.resets:8d} {physics:8.1f} {physics / t.us_per_step_no_reset:6.0%} "
            f"{t.us_per_step_no_reset / physics:9.2f} {1e6 / t.us_per_step:8.0f}"
        )
    return "\n".join(lines)


def print_training(names: list[str], conditions: list[str], steps: int, workers: int) -> None:
    """evofeat's training steps/s per environment and condition (benchmarks/throughput.py's
    measurement, without its replays), with a small initial dataset for the feature conditions and
    episodes of at most TRAIN_EPISODE_LIMIT steps; a row printed as soon as it is measured."""
    from throughput import training_throughput  # benchmarks/ is on the path of a script run from it

    header = f"{'env':20s} " + " ".join(f"{c + ' steps/s':>14s}" for c in conditions) + f" {'gens':>6s}"
    print(header, "-" * len(header), sep="\n", flush=True)
    for name in names:
        results = [
            training_throughput(
                name, c, steps, workers, "processes", replay=False, random_episodes=10, max_steps=TRAIN_EPISODE_LIMIT
            )
            for c in conditions
        ]
        print(
            f"{name:20s} " + " ".join(f"{r['steps_per_s']:14,.0f}" for r in results)
            + f" {'/'.join(str(r['generations']) for r in results):>6s}",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--envs", default=",".join(name for pair in PAIRS.items() for name in pair))
    parser.add_argument("--mujoco", action="store_true", help="add gymnasium's MuJoCo tasks (needs evofeat[mujoco])")
    parser.add_argument("--train-steps", type=int, default=0, help="budget of each training run; 0: no training")
    parser.add_argument("--train-workers", type=int, default=2)
    parser.add_argument("--conditions", default="EtE,StS")
    args = parser.parse_args()
    os.environ.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")})
    import evofeat  # noqa: F401  (registers the environments)

    load = os.getloadavg()[0]  # other work on the machine inflates the Python-heavy reference most
    names = args.envs.split(",") + (list(MUJOCO) if args.mujoco else [])
    runs: dict[str, list[Timing]] = {name: [] for name in names}
    for _ in range(args.repeats):
        for name in names:
            runs[name].append(measure(name, args.steps, args.seed))
    results = {name: best(timings) for name, timings in runs.items()}
    print(
        f"{args.steps} random-action steps per run, best of {args.repeats}; times in microseconds; "
        f"load average {load:.1f} before, {os.getloadavg()[0]:.1f} after (on {os.cpu_count()} cores)"
    )
    print(table(results), flush=True)
    for lean, ref in PAIRS.items():
        if lean in results and ref in results:
            print(
                f"{lean}: lean {results[ref].us_per_step / results[lean].us_per_step:.2f}x the reference's steps/s "
                f"(resets included), {results[ref].us_per_step_no_reset / results[lean].us_per_step_no_reset:.2f}x "
                "without resets"
            )
    if args.train_steps:
        trained = [name for name in names if name not in PAIRS.values()]
        print(
            f"training, {args.train_steps:,} steps per run, {args.train_workers} worker processes, generations only; "
            f"load average {os.getloadavg()[0]:.1f} before"
        )
        print_training(trained, args.conditions.split(","), args.train_steps, args.train_workers)
        print(f"load average {os.getloadavg()[0]:.1f} after")


if __name__ == "__main__":
    main()
