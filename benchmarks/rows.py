"""How many rows to step together (not a test: prints numbers, asserts nothing).

A short training run's policy-driven batches are recorded, then run again in this process through
the continuously batched evaluator with 1, 2, 4, ... rows, cut into the chunks a pool of W workers
would get; the same episodes are replayed with their recorded actions in one raw environment. Every
number comes from this invocation, alternating widths and the replay, so the ratios hold on a noisy
machine. The default of parallel.rows is chosen from this.

    python benchmarks/rows.py --conditions EtE,StS --rows 1,2,4,8,16
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace

import numpy as np

os.environ.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")})
sys.path.insert(0, os.path.dirname(__file__))
from throughput import Recording, replay_episodes  # noqa: E402


def recorded_batches(env: str, condition: str, steps: int):
    from evofeat.config import load_config
    from evofeat.rollout import make_backend
    from evofeat.rundir.store import RunStore
    from evofeat.training.preflight import evaluator_spec
    from evofeat.training.trainer import Trainer

    overrides = {
        ("run", "env"): env, ("run", "condition"): condition, ("run", "steps"): steps,
        ("parallel", "backend"): "serial", ("features", "random_episodes"): 200, ("features", "pretrain_epochs"): 2,
    }
    config = load_config(None, overrides)
    with tempfile.TemporaryDirectory() as tmp:
        store = RunStore.create(os.path.join(tmp, "run"), config.resolved())
        spec = evaluator_spec(config.resolved())
        recording = Recording(make_backend("serial", spec, 1))
        trainer = Trainer(config, store, backend=recording)
        if not trainer.features_ready:
            trainer.pretrain(recording, lambda *args: None)
        trainer.run()
        episodes, _ = recording.episodes()
        recording.close()
    return spec, recording.batches, episodes


def serve_seconds(spec, batches, workers: int, rows: int) -> float:
    """Seconds to serve every batch's chunks (as a pool of `workers` cuts them) through one
    evaluator with `rows` rows."""
    from evofeat.rollout import lockstep
    from evofeat.rollout.pool import CHUNKS_PER_WORKER

    evaluator = lockstep.LockstepEvaluator(replace(spec, rows=rows))
    chunks = [c for b in batches for c in b.split(workers * CHUNKS_PER_WORKER)]
    evaluator.run(replace(chunks[0], record=False))  # warm-up: the first episodes of a process are slower
    start = time.perf_counter()
    queue = iter(chunks)
    evaluator.serve(lambda block: next(queue, None), lambda results: None)
    seconds = time.perf_counter() - start
    evaluator.close()
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="walker2d")
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--conditions", default="EtE,StS")
    parser.add_argument("--rows", default="1,2,4,8,16")
    parser.add_argument("--workers", type=int, default=2, help="the pool whose chunks are served")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    widths = [int(r) for r in args.rows.split(",")]
    for condition in args.conditions.split(","):
        spec, batches, episodes = recorded_batches(args.env, condition, args.steps)
        steps = sum(len(a) for _, a in episodes)
        print(f"{condition}: {len(episodes)} episodes, {steps:,} steps, chunks of a {args.workers}-worker pool")
        timings: dict[int | str, list[float]] = {w: [] for w in [*widths, "replay"]}
        for _ in range(args.repeats):
            for w in widths:
                timings[w].append(serve_seconds(spec, batches, args.workers, w))
                start = time.perf_counter()
                replay_episodes(spec.env_id, episodes)
                timings["replay"].append(time.perf_counter() - start)
        replay = float(np.median(timings["replay"]))
        print(f"  {'rows':>6} {'us/step':>8} {'replay/this':>11}")
        print(f"  {'replay':>6} {1e6 * replay / steps:8.1f} {1.0:11.3f}")
        for w in widths:
            seconds = float(np.median(timings[w]))
            print(f"  {w:>6} {1e6 * seconds / steps:8.1f} {replay / seconds:11.3f}")


if __name__ == "__main__":
    main()
