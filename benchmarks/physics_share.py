"""The share of a training's time spent in the physics engine's step (not a test: prints numbers).

The physics is the floor of a training's cost; everything else is what evofeat and its
environments add. Each training runs in a child process with timers wrapped around functions
(nothing in evofeat changes, so the timers cost nothing outside this script): in each worker
process `pybullet.stepSimulation` (physics), the environment's step and reset (less the physics
inside them: the env's own Python), the feature kernel's calls (kernels), the wait for the next
chunk (`Connection.recv`); the rest of the worker's time is the evaluator's (policy, rows, pipes).
The driver's CPU time is given over the run's wall time. With `--serial-steps` it also trains
walker2d serially, in one process, and gives the physics' share of the whole wall time.

`--trees` runs the same measurements with other checkouts' src (PYTHONPATH), alternating between
them for every row, so that a before/after pair is measured in one invocation:

    python benchmarks/physics_share.py --steps 20000 --trees /tmp/base/src,src --serial-steps 60000
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from timers import Timers, python, run_child, worker_hook
from timers import records as timer_records

SHARE_DIR = "EVOFEAT_PHYSICS_SHARE"  # set in a training child: where its processes write their timers
PARTS = ("physics", "env", "reset", "kernels", "wait")


def install_timers(out_dir: str) -> None:
    """Wrap the timed functions in this process and write the sums to out_dir/<pid>.json after each
    result a worker sends (and at `dump`)."""
    from multiprocessing import connection

    import pybullet

    from evofeat.envs import lean_walkers, racecar
    from evofeat.rollout import lockstep

    timers = Timers(PARTS)
    timers.patch(pybullet, "stepSimulation", "physics")
    for cls in (lean_walkers.LeanWalkerBase, racecar.RacecarEnv):
        timers.patch(cls, "step", "env", less=["physics"])
        timers.patch(cls, "reset", "reset")

    def timed(make_kernel):
        def timed_kernel(*args, **kwargs):
            kernel = make_kernel(*args, **kwargs)
            kernel.features = timers.wrap(kernel.features, "kernels")
            kernel.acted = timers.wrap(kernel.acted, "kernels")
            return kernel

        return timed_kernel

    if hasattr(lockstep, "step_functions"):  # eval.kernels' makers (since 79f073b)
        step_functions = lockstep.step_functions

        def timed_step_functions(kernels):
            make_kernel, policy_class = step_functions(kernels)
            return timed(make_kernel), policy_class

        lockstep.step_functions = timed_step_functions
    else:  # an older tree's, for --trees
        lockstep.make_kernel = timed(lockstep.make_kernel)

    def dump() -> None:
        timers.dump(out_dir)

    send = connection.Connection.send
    timers.patch(connection.Connection, "recv", "wait")

    def send_and_dump(self, obj):
        send(self, obj)
        dump()

    connection.Connection.send = send_and_dump
    install_timers.dump = dump  # for the serial run, whose process sends nothing


def child(args: argparse.Namespace) -> None:
    """One training, timed; prints a JSON line."""
    os.environ.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")})
    import evofeat

    serial = args.workers == 0
    if serial:
        install_timers(os.environ[SHARE_DIR])
    overrides = {"features.random_episodes": args.random_episodes, "features.pretrain_epochs": 1}
    if args.eval_kernels != "numpy":  # an older tree has no such setting
        overrides["eval.kernels"] = args.eval_kernels
    with tempfile.TemporaryDirectory() as out:
        start, cpu = time.perf_counter(), time.process_time()
        evofeat.train(
            out=out, overrides=overrides, progress=False, env=args.env, condition=args.condition,
            steps=args.steps, workers=max(args.workers, 1), backend="serial" if serial else "processes",
        )
        wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    if serial:
        install_timers.dump()
    print(json.dumps({"wall": wall, "driver_cpu": cpu}))


def measure(
    tree: str, env: str, condition: str, steps: int, workers: int, random_episodes: int, kernels: str = "numpy"
) -> dict:
    """A child training with the timers in every process; the workers' sums added up."""
    with tempfile.TemporaryDirectory() as share:
        hook = worker_hook(Path(share, "hook"), SHARE_DIR, "physics_share", "install_timers")
        timers = Path(share, "timers")
        timers.mkdir()
        command = python(
            "physics_share.py", "--child", "--env", env, "--condition", condition, "--steps", str(steps),
            "--workers", str(workers), "--random-episodes", str(random_episodes), "--eval-kernels", kernels,
        )
        result = run_child(command, [hook, tree], {SHARE_DIR: str(timers)})
        records = timer_records(timers)
    result["processes"] = len(records)
    for key in (*PARTS, "total"):
        result[key] = sum(r[key] for r in records)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--envs", default="walker2d,halfcheetah,racecar")
    parser.add_argument("--env", help=argparse.SUPPRESS)
    parser.add_argument("--conditions", default="EtE,StS,AE-FM")
    parser.add_argument("--condition", help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, default=20_000, help="training steps of each 2-worker run")
    parser.add_argument("--workers", type=int, default=2, help="0: the serial backend, in one process")
    parser.add_argument("--random-episodes", type=int, default=100, help="of the initial dataset (pre-training: 1 epoch)")
    parser.add_argument("--serial-steps", type=int, default=0, help="also serial walker2d runs of this many steps")
    parser.add_argument("--trees", default="src", help="comma-separated src folders to measure, alternating")
    parser.add_argument("--kernels", default="numpy", help="comma-separated eval.kernels to measure, alternating (numpy,numba)")
    parser.add_argument("--eval-kernels", default="numpy", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return
    trees = [(tree, kernels) for tree in args.trees.split(",") for kernels in args.kernels.split(",")]
    print(
        f"{'tree, kernels':30} {'env':12} {'cond':6} {'physics':>8} {'env':>6} {'reset':>6} {'kernels':>8}"
        f" {'evaluator':>9} {'wait':>6} {'driver':>7} {'worker s':>9}"
    )
    for env in args.envs.split(","):
        for condition in args.conditions.split(","):
            for tree, kernels in trees:
                r = measure(tree, env, condition, args.steps, args.workers, args.random_episodes, kernels)
                total = r["total"]
                evaluator = total - sum(r[p] for p in PARTS)
                shares = [r[p] / total for p in PARTS[:4]] + [evaluator / total, r["wait"] / total]
                print(
                    f"{tree[-22:] + ', ' + kernels:30} {env:12} {condition:6} {shares[0]:8.3f} {shares[1]:6.3f} {shares[2]:6.3f}"
                    f" {shares[3]:8.3f} {shares[4]:9.3f} {shares[5]:6.3f} {r['driver_cpu'] / r['wall']:7.3f}"
                    f" {total:9.1f}",
                    flush=True,
                )
    if args.serial_steps:
        print(f"\nserial walker2d, {args.serial_steps} steps: physics / whole wall time")
        for condition in ("EtE", "StS"):
            for tree, kernels in trees:
                r = measure(tree, "walker2d", condition, args.serial_steps, 0, args.random_episodes, kernels)
                print(
                    f"{tree[-22:] + ', ' + kernels:30} {condition:6} physics {r['physics'] / r['wall']:.3f}  env {r['env'] / r['wall']:.3f}"
                    f"  reset {r['reset'] / r['wall']:.3f}  wall {r['wall']:.1f} s",
                    flush=True,
                )


if __name__ == "__main__":
    main()
