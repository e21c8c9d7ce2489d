"""An experiment's runs at once on a Ray cluster (`experiment --parallel-runs K --backend ray
--ray-address ADDR`): each of the K run takers, which go through the plan as run_at_once's local
processes do, is a Ray actor. The runs' trainers, and with them the extractor training of `*`
runs, then go to the cluster's nodes rather than all to the machine that starts the experiment,
and each trainer's episode actors go wherever Ray places them.

The experiment folder must be on a disk every node sees at the same path: run folders, their locks
and EXPERIMENT/pretrained are how the takers share the grid. A taker whose node is lost is started
again elsewhere and resumes its run from the last checkpoint, so the numbers do not change.
"""

from __future__ import annotations

import os

from rich.console import Console

from evofeat.console.progress import ExperimentProgress
from evofeat.experiments.grid import Plan
from evofeat.experiments.local import run_experiment
from evofeat.rundir.runs import RunState


class RunTaker:
    """A Ray actor's job: train the plan's runs that no one else holds, one after the other."""

    def take(self, plan: Plan) -> None:
        run_experiment(plan, ExperimentProgress(Console(quiet=True), plan.states()))


def run_on_ray(plan: Plan, takers: int, progress: ExperimentProgress, poll_s: float = 2.0) -> list[RunState]:
    """`takers` RunTaker actors on the cluster of the plan's parallel.ray_address, until every run
    is done; stopping here (Ctrl-C, SIGTERM) kills them, and each run keeps its last checkpoint."""
    import ray

    from evofeat.rollout.ray_backend import connect

    parallel = plan.configs[0].parallel
    connected = connect(parallel.ray_address, os.cpu_count() or 1)
    actor = ray.remote(num_cpus=parallel.trainer_cpus, max_restarts=-1, max_task_retries=-1)(RunTaker)
    started = [actor.remote() for _ in range(takers)]
    pending = [taker.take.remote(plan) for taker in started]
    try:
        while pending:
            done, pending = ray.wait(pending, timeout=poll_s)
            ray.get(done)  # what a taker raised (WorkersUnavailable, say) is raised here
            progress.refresh(plan.states())
    finally:
        for taker in started:
            ray.kill(taker, no_restart=True)
        if connected:
            ray.shutdown()
    return plan.states()
