"""Training throughput against the raw environment (not a test: prints numbers, asserts nothing).

(a) random actions in the raw environment, W processes in parallel, resets included;
(b) an EtE training run with W workers for the same number of steps.
Both run in this invocation on the same cores, so their ratio is meaningful on a noisy machine.

    python benchmarks/throughput.py --env walker2d --steps 200000 --workers 2
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time

import numpy as np


def random_steps(env_id: str, steps: int, seed: int) -> tuple[float, int]:
    """Seconds for `steps` random-action steps (resets on episode end) and the number of episodes."""
    os.environ.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")})
    import evofeat  # noqa: F401
    from evofeat.rollout.lockstep import make_env

    env = make_env(env_id)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    limit = env.spec.max_episode_steps or 1000
    actions = rng.uniform(env.action_space.low, env.action_space.high, (steps,) + env.action_space.shape)
    episodes, length = 1, 0
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        length += 1
        if terminated or truncated or length >= limit:
            env.reset(seed=seed + episodes)
            episodes, length = episodes + 1, 0
    return time.perf_counter() - start, episodes


def raw_throughput(env_id: str, steps: int, workers: int) -> tuple[float, float]:
    per_worker = steps // workers
    with mp.get_context("spawn").Pool(workers) as pool:
        pool.starmap(random_steps, [(env_id, 2000, 100 + i) for i in range(workers)])  # warm-up
        start = time.perf_counter()
        results = pool.starmap(random_steps, [(env_id, per_worker, i * 7919) for i in range(workers)])
        wall = time.perf_counter() - start
    episodes = sum(r[1] for r in results)
    return per_worker * workers / wall, per_worker * workers / episodes


def training_throughput(env: str, steps: int, workers: int, backend: str) -> tuple[float, float, int]:
    from evofeat.config import load_config
    from evofeat.store import RunStore
    from evofeat.train import Trainer

    overrides = {("run", "env"): env, ("run", "steps"): steps, ("parallel", "workers"): workers,
                 ("parallel", "backend"): backend}
    config = load_config(None, overrides)
    with tempfile.TemporaryDirectory() as tmp:
        store = RunStore.create(os.path.join(tmp, "run"), config.resolved())
        trainer = Trainer(config, store)
        trainer.run()
        rows = store.read_metrics()
    episodes = sum(2 * config.es.sample_size * config.eval.episodes + config.eval.post_episodes for _ in rows)
    return trainer.steps / trainer.counters["wall_time"], trainer.steps / episodes, len(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="walker2d")
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--backend", default="processes", choices=["serial", "processes"])
    args = parser.parse_args()

    from evofeat.envs import resolve_env_id

    env_id = resolve_env_id(args.env)
    raw, raw_len = raw_throughput(env_id, args.steps, args.workers)
    train, train_len, gens = training_throughput(args.env, args.steps, args.workers, args.backend)
    print(f"env {env_id}, {args.steps:,} steps, {args.workers} workers, backend {args.backend}")
    print(f"(a) raw random actions : {raw:10,.0f} steps/s   (mean episode {raw_len:6.1f} steps)")
    print(f"(b) EtE training       : {train:10,.0f} steps/s   (mean episode {train_len:6.1f} steps, {gens} generations)")
    print(f"ratio (b)/(a)          : {train / raw:10.3f}")


if __name__ == "__main__":
    main()
