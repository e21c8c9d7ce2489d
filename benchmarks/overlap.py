"""Generation time of a * run with and without features.overlap (not a test: prints numbers).

The same StS* run (walker2d, the paper's 10 epochs per generation on a small buffer) with each
worker count, overlap off and on, in one invocation; seconds per generation are measured from the
first generation's end to the last's, so pre-training is left out.

    python benchmarks/overlap.py [--steps 60000] [--workers 1,2] [--condition StS*]
"""

from __future__ import annotations

import argparse
import os
import tempfile


def seconds_per_generation(condition: str, steps: int, workers: int, overlap: bool) -> tuple[float, float, int]:
    from evofeat.config import load_config
    from evofeat.rundir.store import RunStore
    from evofeat.training.trainer import Trainer

    config = load_config(None, {
        ("run", "condition"): condition, ("run", "steps"): steps, ("parallel", "workers"): workers,
        ("features", "random_episodes"): 200, ("features", "pretrain_epochs"): 5, ("features", "overlap"): overlap,
    })
    with tempfile.TemporaryDirectory() as tmp:
        store = RunStore.create(os.path.join(tmp, "run"), config.resolved())
        Trainer(config, store).run()
        rows = store.read_metrics()
    per_generation = (rows[-1]["wall_time"] - rows[0]["wall_time"]) / (len(rows) - 1)
    training = sum(r["feature_train_time"] for r in rows[1:]) / (len(rows) - 1)
    return per_generation, training, len(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=60_000)
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--condition", default="StS*")
    args = parser.parse_args()
    print(f"walker2d {args.condition}, {args.steps:,} steps, 200-episode buffer, 10 epochs per generation")
    print(f"  {'workers':>7} {'overlap':>7} {'s/gen':>7} {'train s/gen':>11} {'gens':>5} {'speed-up':>8}")
    for workers in map(int, args.workers.split(",")):
        off = seconds_per_generation(args.condition, args.steps, workers, False)
        on = seconds_per_generation(args.condition, args.steps, workers, True)
        for flag, (s, train, gens) in (("off", off), ("on", on)):
            extra = f"{off[0] / on[0]:8.2f}" if flag == "on" else ""
            print(f"  {workers:7d} {flag:>7} {s:7.3f} {train:11.3f} {gens:5d} {extra}")


if __name__ == "__main__":
    main()
