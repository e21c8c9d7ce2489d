"""Where the wall time of a training goes, by condition (not a test: prints numbers).

Each training is the authors' walker2d preset (presets/authors/walker2d.toml) under one condition,
in a child process of its own, as the grid runs it: 2 runs at once (seeds 1 and 2), 1 worker each;
`--serial` runs one at a time. The conditions take turns, round after round, so that a ratio to
EtE compares trainings that shared the machine's load. `--kernels numpy,numba` and `--training
numpy-aefm,numba` run each condition on each step path and each extractor training in turn.

Timers are wrapped around functions in the child's processes only (benchmarks/timers.py), so
evofeat carries no timer code. In the worker, physics_share.py's timers: `kernels` are the
feature kernel's calls, `idle` its wait for the next chunk, and `step` the rest of its time (the
physics, the env, its resets, the policy and the pipes). In the driver, nested timers (a timed call's own
time, less the timed calls inside it):

- backend: handing out the chunks and waiting for the results (the worker steps meanwhile);
- dataset: the random-action episodes, their backend calls included;
- pretrain: filling the buffer with them and the pre-training epochs;
- ask/tell: the strategy's ask and tell, and the input statistics' update;
- centroid: planning and cutting the centroid's episodes (CentroidSampler, its calls less the backend);
- export: the extractor's numpy weights for the workers, made anew after each training;
- buffer: episodes into a buffer (the generation's fresh data and the * conditions' renewal);
- mse policy, mse buffer, drift: feature_mse_policy, feature_mse_buffer and feature_drift's probe;
- training: the continual training of the * conditions;
- learn: the rest of a generation's feature phase (FeatureLearning.learn's own time);
- checkpoint: the run's state snapshot (Trainer.state_dict) and its writes;
- row: the generation's metrics row, trace and TensorBoard, and best.npz;
- setup: the Trainer's construction and the workers' start (make_backend);
- other: the rest of the wall time (imports, the run directory, the loop itself).

steps/s counts every environment step (steps_es + steps_post + steps_features of metrics.csv's
last row) over the metrics' wall_time; generations' steps/s leaves out the random dataset and the
pre-training (their steps and time), as a paper-length run, whose generations outweigh them,
would. The shares are of the whole `evofeat.train` call. A second table gives the parts per
environment step the workers took (physics_share's physics, env and reset apart), with the
steps per episode, since conditions whose walkers fall at other rates pay other resets. The timers assume one thread in the
driver (features.overlap off, as in the preset).

    python benchmarks/condition_cost.py --steps 20000 --rounds 2
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from timers import Timers, child_result, python, start_child, worker_hook
from timers import records as timer_records

DRIVER_DIR = "EVOFEAT_CONDITION_COST"  # set in a training child: where its driver writes its timers
WORKER_DIR = "EVOFEAT_PHYSICS_SHARE"  # physics_share's: where its workers write theirs
DRIVER_PARTS = (
    "setup", "backend", "dataset", "pretrain", "ask/tell", "centroid", "export", "buffer",
    "mse policy", "mse buffer", "drift", "training", "learn", "checkpoint", "row",
)
CONDITIONS = "EtE,AE*,AE-FM*,StS*,FStS*"
PRESET = "authors/walker2d"


def install_driver_timers() -> Timers:
    """Wrap the generation loop's parts in this process (the driver, before the Trainer runs)."""
    from evofeat.es import STRATEGIES
    from evofeat.features.buffer import EpisodeBuffer
    from evofeat.features.extractors import Extractor
    from evofeat.rollout.pool import PoolBackend
    from evofeat.rundir.store import RunStore
    from evofeat.training.centroid import CentroidSampler
    from evofeat.training.checkpoints import Checkpoints
    from evofeat.training.feature_phase import FeatureLearning
    from evofeat.training.policy_input import PolicyInput
    from evofeat.training.pretraining import Pretraining
    from evofeat.training import trainer
    from evofeat.training.trainer import Trainer

    timers = Timers(DRIVER_PARTS, nested=True)
    timers.patch(Trainer, "__init__", "setup")
    timers.patch(trainer, "make_backend", "setup", whole=True)
    for name in ("evaluate", "evaluate_many"):
        timers.patch(PoolBackend, name, "backend")
    timers.patch(Pretraining, "random_dataset", "dataset", whole=True)
    for name in ("fill", "pretrain"):
        timers.patch(FeatureLearning, name, "pretrain", whole=True)
    for cls in {cls for cls in STRATEGIES.values()}:
        for name in ("ask", "tell"):
            timers.patch(cls, name, "ask/tell")
    timers.patch(PolicyInput, "update", "ask/tell")
    for name in ("first_batches", "collect"):
        timers.patch(CentroidSampler, name, "centroid")
    timers.patch(Extractor, "export", "export")
    timers.patch(EpisodeBuffer, "add", "buffer")
    timers.patch(Extractor, "mse", "mse policy")  # the one call outside _buffer_mse
    timers.patch(FeatureLearning, "_buffer_mse", "mse buffer", whole=True)
    timers.patch(FeatureLearning, "_probed", "drift", whole=True)
    timers.patch(FeatureLearning, "_train", "training", whole=True)
    timers.patch(FeatureLearning, "learn", "learn")
    timers.patch(Trainer, "state_dict", "checkpoint", whole=True)
    timers.patch(Checkpoints, "save", "checkpoint", whole=True)
    timers.patch(Trainer, "_record", "row")
    timers.patch(RunStore, "save_best", "row", whole=True)
    return timers


def child(args: argparse.Namespace) -> None:
    """One training, timed; prints a JSON line."""
    os.environ.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")})
    import evofeat

    timers = install_driver_timers()
    from evofeat.training.budget import COUNTERS
    from evofeat.training.trainer import Trainer

    pretrained = {"steps": 0, "wall_time": 0.0}  # the counters when pre-training ended (EtE: none)
    pretrain = Trainer.pretrain

    def counted_pretrain(self, *args, **kwargs):
        pretrain(self, *args, **kwargs)
        pretrained.update(steps=sum(self.counters[k] for k in COUNTERS), wall_time=self.counters["wall_time"])

    Trainer.pretrain = counted_pretrain
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        run = evofeat.train(
            PRESET, out=out, progress=False, condition=args.condition, seed=args.seed, steps=args.steps, workers=1,
            backend="processes", overrides={"eval.kernels": args.eval_kernels, **training_override(args.features_training)},
        )
        wall = time.perf_counter() - start
        with open(Path(run.path, "metrics.csv"), newline="") as f:
            last = list(csv.DictReader(f))[-1]
    timers.dump(os.environ[DRIVER_DIR], wall=wall)
    steps = sum(int(last[k]) for k in ("steps_es", "steps_post", "steps_features"))
    wall_time = float(last["wall_time"])
    print(json.dumps({
        "wall": wall, "steps": steps, "wall_time": wall_time, "generations": int(last["generation"]),
        "generation_rate": (steps - pretrained["steps"]) / (wall_time - pretrained["wall_time"]),
    }))


def training_override(training: str) -> dict[str, str]:
    return {"features.training": training} if training != "preset" else {}


def start(condition: str, seed: int, steps: int, share: Path, kernels: str, training: str):
    """A child training, started; `finish` waits for it and gathers its timers."""
    hook = worker_hook(share / "hook", WORKER_DIR, "physics_share", "install_timers")
    folders = {name: share / name for name in ("driver", "workers")}
    for folder in folders.values():
        folder.mkdir()
    command = python(
        "condition_cost.py", "--child", "--condition", condition, "--seed", str(seed), "--steps", str(steps),
        "--eval-kernels", kernels, "--features-training", training,
    )
    tree = Path(__file__).resolve().parents[1] / "src"
    path = [hook, tree, *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    process = start_child(command, path, {
        DRIVER_DIR: str(folders["driver"]), WORKER_DIR: str(folders["workers"]),
    })
    return process, folders


def finish(process, folders: dict[str, Path]) -> dict[str, float]:
    result = child_result(process)
    (driver,) = timer_records(folders["driver"])
    workers = timer_records(folders["workers"])
    result.update({part: driver[part] for part in DRIVER_PARTS})
    result["other"] = result["wall"] - sum(driver[part] for part in DRIVER_PARTS)
    result["idle"] = sum(w["wait"] for w in workers)
    result["kernels"] = sum(w["kernels"] for w in workers)
    result["step"] = sum(w["total"] for w in workers) - result["idle"] - result["kernels"]
    for part in ("physics", "env", "reset"):
        result[f"worker {part}"] = sum(w[part] for w in workers)
    result["env steps"] = sum(w["calls"]["env"] for w in workers)
    result["episodes"] = sum(w["calls"]["reset"] for w in workers)
    return result


def measure(condition: str, steps: int, runs: int, kernels: str, training: str) -> list[dict[str, float]]:
    """`runs` trainings of `condition` at once (seeds 1..runs), their steps on `kernels`, their
    extractor trained with `training` ("preset": the preset's)."""
    with tempfile.TemporaryDirectory() as share:
        started = []
        for seed in range(1, runs + 1):
            Path(share, str(seed)).mkdir()
            started.append(start(condition, seed, steps, Path(share, str(seed)), kernels, training))
        return [finish(*s) for s in started]


COLUMNS = ("step", "kernels", "idle", *DRIVER_PARTS, "other")


def table(results: dict[str, list[dict[str, float]]]) -> str:
    """Markdown: per condition steps/s, its ratio to EtE, and each part's mean share of the wall time."""
    rate = {c: statistics.mean(r["steps"] / r["wall_time"] for r in runs) for c, runs in results.items()}
    generation_rate = {c: statistics.mean(r["generation_rate"] for r in runs) for c, runs in results.items()}
    first = next(iter(results))  # EtE on the first kernels: the ratios' base
    base, generation_base = (rate[first], generation_rate[first]) if first.startswith("EtE") else (None, None)
    lines = [
        "| condition | runs | generations | steps/s | / EtE | generations' steps/s | / EtE | wall s | "
        + " | ".join(COLUMNS) + " |",
        "|---|---|---|---|---|---|---|---|" + "---|" * len(COLUMNS),
    ]
    for condition, runs in results.items():
        shares = [statistics.mean(r[c] / r["wall"] for r in runs) for c in COLUMNS]
        ratio = f"{rate[condition] / base:.3f}" if base else "-"
        generation_ratio = f"{generation_rate[condition] / generation_base:.3f}" if generation_base else "-"
        wall = statistics.mean(r["wall"] for r in runs)
        generations = statistics.mean(r["generations"] for r in runs)
        lines.append(
            f"| {condition} | {len(runs)} | {generations:.0f} | {rate[condition]:,.0f} | {ratio} | "
            f"{generation_rate[condition]:,.0f} | {generation_ratio} | {wall:.1f} | "
            + " | ".join(f"{s:.3f}" for s in shares) + " |"
        )
    return "\n".join(lines)


def per_step_table(results: dict[str, list[dict[str, float]]]) -> str:
    """Markdown: each part's microseconds per environment step the workers took (env.step's calls),
    so that conditions whose runs walk, fall and reset at different rates compare part by part.
    `evaluator` is the workers' time less the physics, the env, its resets, the kernels and the
    wait: the policy, the rows and the pipes; `driver` is the driver's own time (the call's wall
    time less `backend`, where it waits for the workers)."""
    columns = ("physics", "env", "reset", "kernels", "evaluator", "idle", "driver")
    lines = [
        "| condition | env steps | steps/episode | " + " | ".join(f"{c} µs" for c in columns) + " | µs/step |",
        "|---|---|---|" + "---|" * (len(columns) + 1),
    ]
    for condition, runs in results.items():
        steps = sum(r["env steps"] for r in runs)
        parts = {
            "physics": sum(r["worker physics"] for r in runs), "env": sum(r["worker env"] for r in runs),
            "reset": sum(r["worker reset"] for r in runs), "kernels": sum(r["kernels"] for r in runs),
            "idle": sum(r["idle"] for r in runs), "driver": sum(r["wall"] - r["backend"] for r in runs),
        }
        parts["evaluator"] = sum(r["step"] for r in runs) - parts["physics"] - parts["env"] - parts["reset"]
        per_step = {c: 1e6 * parts[c] / steps for c in columns}
        lines.append(
            f"| {condition} | {steps / len(runs):,.0f} | {steps / sum(r['episodes'] for r in runs):.1f} | "
            + " | ".join(f"{per_step[c]:.1f}" for c in columns)
            + f" | {1e6 * sum(r['wall'] for r in runs) / steps:.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--condition", help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--conditions", default=CONDITIONS, help="comma-separated, taking turns (EtE first: the ratios' base)")
    parser.add_argument("--steps", type=int, default=30_000, help="each run's budget (the preset counts the samples' steps)")
    parser.add_argument("--serial", action="store_true", help="one run at a time (default: 2 at once, as the grid)")
    parser.add_argument("--rounds", type=int, default=1, help="times each condition runs, in turns")
    parser.add_argument(
        "--kernels", default="numpy", help="comma-separated eval.kernels, each condition on each in turn (numpy,numba)"
    )
    parser.add_argument(
        "--training", default="preset",
        help="comma-separated features.training, crossed with --kernels (preset: the preset's; numpy-aefm,numba)",
    )
    parser.add_argument("--eval-kernels", default="numpy", help=argparse.SUPPRESS)
    parser.add_argument("--features-training", default="preset", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return
    kernels, trainings = args.kernels.split(","), args.training.split(",")
    cells = [(c, k, t) for c in args.conditions.split(",") for k in kernels for t in trainings]
    name = {
        cell: " ".join([cell[0]] + [part for part, ways in zip(cell[1:], (kernels, trainings)) if len(ways) > 1])
        for cell in cells
    }
    results: dict[str, list[dict[str, float]]] = {name[cell]: [] for cell in cells}
    for round_ in range(args.rounds):
        for cell in cells:
            runs = measure(cell[0], args.steps, 1 if args.serial else 2, *cell[1:])
            results[name[cell]] += runs
            rates = ", ".join(f"{r['steps'] / r['wall_time']:,.0f} ({r['generation_rate']:,.0f})" for r in runs)
            walls = ", ".join(f"{r['wall']:.1f}" for r in runs)
            print(
                f"round {round_ + 1} {name[cell]}: {rates} steps/s (generations'), wall {walls} s", flush=True
            )
    setting = "one run at a time" if args.serial else "2 runs at once"
    print(f"\nwalker2d, {PRESET}, {args.steps:,} steps a run, 1 worker each, {setting}; shares of the wall time\n")
    print(table(results))
    print("\nper environment step of the workers, µs (µs/step: the wall time over them)\n")
    print(per_step_table(results))


if __name__ == "__main__":
    main()
