"""An experiment's runs on this machine: one after the other, or several at once in processes of
their own that split the grid through the run locks (DESIGN §7)."""


from __future__ import annotations

import multiprocessing as mp
import sys
import time
import traceback

from rich.console import Console

from evofeat.config import Config
from evofeat.console.progress import ExperimentProgress
from evofeat.errors import EvofeatError
from evofeat.experiments.grid import PRETRAINED_DIR, Plan
from evofeat.features.cache import PretrainedCache
from evofeat.processes import start_without_main, stop_on_signals
from evofeat.rollout.pool import WorkersUnavailable
from evofeat.rundir.records import record
from evofeat.rundir.runs import ERROR_FILE, RunState, read_run
from evofeat.rundir.store import RunStore, WriteFailed
from evofeat.training.trainer import Trainer


def run_experiment(plan: Plan, progress: ExperimentProgress) -> list[RunState]:
    """Run every unfinished run to its budget, one after the other, each with all workers.

    Runs another process holds are left to it, so several experiment processes on one folder (on
    one machine or on several sharing a disk) split the grid between them. Returns the runs' final
    states. KeyboardInterrupt stops everything (checkpoints stay); any other exception ends only
    its run, recorded in RUN/error.txt.
    """
    cache = PretrainedCache(plan.out / PRETRAINED_DIR)
    for config, store in zip(plan.configs, plan.stores):
        if read_run(store.path).status in ("finished", "running"):
            continue
        try:
            lock = store.lock()
        except EvofeatError:
            continue  # taken by another process since we looked
        try:
            run = read_run(store.path)
            if run.finished:  # finished by another process before we held it
                continue
            _train_one(config, store, cache, run, progress)
        finally:
            lock.release()
    return plan.states()


def run_at_once(plan: Plan, processes: int, progress: ExperimentProgress, poll_s: float = 2.0) -> list[RunState]:
    """`processes` runs at once: as many processes each go through the plan with run_experiment,
    and the run locks give every run to exactly one of them. A run's numbers do not depend on which
    process trains it or on its worker count. SIGINT or SIGTERM here stops them all cleanly."""
    context = mp.get_context("spawn")  # pybullet and torch must not be forked
    left = sum(state.status not in ("finished", "running") for state in plan.states())
    # no more processes than runs to take: a finished grid started again returns at once
    started = [context.Process(target=_take_runs, args=(plan,), daemon=False) for _ in range(min(processes, left))]
    for process in started:
        start_without_main(process)
    try:
        while any(p.is_alive() for p in started):
            progress.refresh(plan.states())
            time.sleep(poll_s)
    finally:
        for process in started:
            if process.is_alive():
                process.terminate()  # SIGTERM: each stops its run as Ctrl-C would
        for process in started:
            process.join()
    return plan.states()


def _take_runs(plan: Plan) -> None:
    """One of run_at_once's processes: quiet, and stopped by SIGTERM like the CLI."""
    stop_on_signals()
    try:
        run_experiment(plan, ExperimentProgress(Console(quiet=True), plan.states()))
    except KeyboardInterrupt:
        pass  # checkpoints stay; the parent reports
    except (WorkersUnavailable, WriteFailed) as err:
        print(f"error: {err}", file=sys.stderr)


def _train_one(config: Config, store: RunStore, cache: PretrainedCache, run: RunState, progress: ExperimentProgress) -> None:
    error_file = store.path / ERROR_FILE
    error_file.unlink(missing_ok=True)
    record(store.path, "experiment")
    progress.start(run)
    error = None
    try:
        Trainer(config, store, cache=cache).run(progress.generation)
    except (WorkersUnavailable, WriteFailed):
        raise  # the next run would find no workers, or no space, either
    except Exception as err:  # noqa: BLE001 - a failed run must not stop the grid
        error_file.write_text(traceback.format_exc())
        error = f"{type(err).__name__}: {err}"
    progress.end(error)
