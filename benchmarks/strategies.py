"""The evolution strategies side by side on Walker2D EtE (not a test: prints numbers, asserts
nothing), and the cost of pycma's CMA-ES (docs/strategies.md has the results).

(a) For each strategy and seed a training run of --steps steps with its default settings
    (population 40 for all): the best post-evaluated fitness (median over the seeds), steps/s of
    the whole run, and the ms its ask()+tell() take per generation (median over the seeds).
(b) --sizes: ms of ask()+tell() per generation of cma-es and sep-cma-es at these numbers of
    parameters (population 40, a quadratic fitness), and the seconds a load_state_dict() takes to
    replay --replay generations (pycma's state is rebuilt by replaying the fitness history).

    python benchmarks/strategies.py --steps 1000000 --seeds 1-3 --workers 2
    python benchmarks/strategies.py --steps 0 --sizes 500,1862,3654 --replay 2000
    python benchmarks/strategies.py --steps 0 --sizes 3654 --generations 0 --replay 50 --replay-strategies cma-es
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")})

import numpy as np  # noqa: E402

from evofeat.config import load_config  # noqa: E402
from evofeat.es import STRATEGIES, Strategy, make_strategy  # noqa: E402
from evofeat.rundir.store import RunStore  # noqa: E402
from evofeat.training.trainer import Trainer  # noqa: E402


class Timed:
    """A strategy whose ask() and tell() add their seconds up; everything else is the strategy's."""

    def __init__(self, strategy: Strategy) -> None:
        self.__dict__.update(strategy=strategy, seconds=0.0)

    def __getattr__(self, name: str):
        return getattr(self.strategy, name)

    def ask(self) -> np.ndarray:
        started = time.perf_counter()
        try:
            return self.strategy.ask()
        finally:
            self.__dict__["seconds"] += time.perf_counter() - started

    def tell(self, fitness: np.ndarray) -> None:
        started = time.perf_counter()
        try:
            self.strategy.tell(fitness)
        finally:
            self.__dict__["seconds"] += time.perf_counter() - started


def training(strategy: str, seed: int, steps: int, workers: int, out: Path) -> dict[str, float]:
    config = load_config(
        None,
        {
            ("run", "env"): "walker2d", ("run", "condition"): "EtE", ("run", "seed"): seed, ("run", "steps"): steps,
            ("es", "strategy"): strategy, ("parallel", "backend"): "processes", ("parallel", "workers"): workers,
        },
    ).resolved()
    store = RunStore.create(out / f"{strategy}-s{seed}", config)
    trainer = Trainer(config, store)
    trainer.es = timed = Timed(trainer.es)
    started = time.perf_counter()
    trainer.run()
    wall = time.perf_counter() - started
    return {
        "fitness": trainer.tally.best_post_fitness,
        "steps_per_s": trainer.steps / wall,
        "ms_ask_tell": 1000 * timed.seconds / trainer.es.generation,
        "generations": trainer.es.generation,
        "n": trainer.es.center.size,
    }


def ask_tell_cost(name: str, n: int, generations: int) -> tuple[float, float]:
    """Median and mean ms of one generation's ask()+tell() (pycma's eigendecompositions come
    every few generations and dominate the mean)."""
    es = make_strategy(name, np.zeros(n), seed=1)
    times = []
    for _ in range(generations):
        started = time.perf_counter()
        pop = es.ask()
        es.tell(-np.sum((pop - 1.0) ** 2, axis=1))
        times.append(time.perf_counter() - started)
    return 1000 * statistics.median(times), 1000 * statistics.fmean(times)


def replay_cost(name: str, n: int, generations: int) -> tuple[float, float]:
    """Seconds of the `generations` generations themselves and of replaying them in load_state_dict()."""
    es = make_strategy(name, np.zeros(n), seed=1)
    started = time.perf_counter()
    for _ in range(generations):
        pop = es.ask()
        es.tell(-np.sum((pop - 1.0) ** 2, axis=1))
    ran = time.perf_counter() - started
    state = es.state_dict()
    started = time.perf_counter()
    make_strategy(name, np.zeros(n), seed=1).load_state_dict(state)
    return ran, time.perf_counter() - started


def seed_list(text: str) -> list[int]:
    first, _, last = text.partition("-")
    return list(range(int(first), int(last or first) + 1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_000_000, help="budget of each run; 0: no runs")
    parser.add_argument("--seeds", default="1-3")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--strategies", default=",".join(STRATEGIES))
    parser.add_argument("--sizes", default="", help="numbers of parameters for (b), e.g. 500,1862,3654")
    parser.add_argument("--generations", type=int, default=30, help="(b): generations timed per size; 0: none")
    parser.add_argument("--replay", type=int, default=0, help="(b): generations of history to replay")
    parser.add_argument("--replay-strategies", default="sep-cma-es", help="(b): whose replay to time")
    args = parser.parse_args()

    if args.steps:
        print(f"Walker2D EtE, {args.steps:,} steps, seeds {args.seeds}, processes × {args.workers}")
        print("| strategy | best post-evaluated fitness (median) | per seed | steps/s | ms ask+tell / generation | generations |")
        print("|---|---|---|---|---|---|")
        with tempfile.TemporaryDirectory() as tmp:
            for name in args.strategies.split(","):
                runs = [training(name, seed, args.steps, args.workers, Path(tmp)) for seed in seed_list(args.seeds)]
                per_seed = ", ".join(f"{r['fitness']:.0f}" for r in runs)
                print(
                    f"| {name} | {statistics.median(r['fitness'] for r in runs):.1f} | {per_seed} "
                    f"| {statistics.median(r['steps_per_s'] for r in runs):,.0f} "
                    f"| {statistics.median(r['ms_ask_tell'] for r in runs):.1f} "
                    f"| {', '.join(str(r['generations']) for r in runs)} |",
                    flush=True,
                )
    for n in [int(s) for s in args.sizes.split(",") if s]:
        for name in ("cma-es", "sep-cma-es") if args.generations else ():
            median, mean = ask_tell_cost(name, n, args.generations)
            print(f"{name} n={n:,}: ask+tell {median:.1f} ms median, {mean:.1f} ms mean over {args.generations} generations", flush=True)
        if args.replay:
            for name in args.replay_strategies.split(","):
                ran, replayed = replay_cost(name, n, args.replay)
                print(f"{name} n={n:,}: {args.replay:,} generations ran in {ran:.1f} s, replayed in {replayed:.1f} s", flush=True)


if __name__ == "__main__":
    main()
