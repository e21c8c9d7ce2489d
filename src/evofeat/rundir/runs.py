"""Run directories as `status` and `report` read them: what each says about its run (config,
metrics, last error, who trains it now). Reading runs needs neither the trainer nor torch."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

from evofeat.config import CONDITIONS, Config
from evofeat.errors import EvofeatError
from evofeat.rundir.runlock import holder
from evofeat.rundir.store import RunStore

ERROR_FILE = "error.txt"
RATE_GENERATIONS = 10  # a running run's steps/s is measured over this many of its last generations


@dataclass(frozen=True)
class RunState:
    """What a run directory says about its run; read from config.toml, metrics.csv, error.txt."""

    path: Path
    config: Config
    metrics: list[dict[str, float]]
    error: str | None  # last line of the traceback of the last failed attempt
    holder: str | None = None  # 'pid 123 on host' while a process trains the run
    early_stop: dict | None = None  # RUN/early_stop.toml: an early-stop rule ended the run

    @property
    def steps(self) -> int:
        return int(self.metrics[-1]["steps"]) if self.metrics else 0

    @property
    def best(self) -> float:
        return self.metrics[-1]["best_post_fitness"] if self.metrics else math.nan

    @property
    def finished(self) -> bool:
        stopped = self.early_stop is not None and self.early_stop["generation"] == len(self.metrics)
        return self.steps >= self.config.run.steps or (stopped and self.config.run.steps <= self.early_stop["budget"])

    @property
    def steps_per_s(self) -> float:
        """Its speed over its last generations (up to RATE_GENERATIONS), from metrics.csv's steps
        and training wall time; nan before two generations."""
        recent = self.metrics[-RATE_GENERATIONS - 1 :]
        if len(recent) < 2 or recent[-1]["wall_time"] <= recent[0]["wall_time"]:
            return math.nan
        return (recent[-1]["steps"] - recent[0]["steps"]) / (recent[-1]["wall_time"] - recent[0]["wall_time"])

    @property
    def overshoot(self) -> float:
        """Steps past the budget, as a share of it (a run ends only after a whole generation)."""
        return max(0.0, self.steps / self.config.run.steps - 1.0)

    @property
    def status(self) -> str:
        if self.holder is not None:  # also a finished run that `resume --steps` is taking further
            return "running"
        if self.finished:
            return "finished"
        if self.error is not None:
            return "failed"
        return "unfinished" if self.metrics else "not started"


def as_of(run: RunState, steps: int) -> RunState | None:
    """The run as a run of budget `steps` reads: its rows up to the first generation at or past
    `steps`, under its config with run.steps = `steps`. A run ends after the generation that
    reaches its budget, and what a generation computes does not depend on the budget, so a longer
    run read so is the shorter run row for row, wall_time aside (tests/analysis holds a resumed
    run to it): one grid taken further gives the claims at each budget it passed. None where the
    run's budget is smaller than `steps`: it cannot speak for that budget."""
    if run.config.run.steps < steps:
        return None
    end = next((i + 1 for i, row in enumerate(run.metrics) if row["steps"] >= steps), len(run.metrics))
    config = run.config.model_copy(update={"run": run.config.run.model_copy(update={"steps": steps})})
    reached = end > 0 and run.metrics[end - 1]["steps"] >= steps
    return replace(run, config=config, metrics=run.metrics[:end], holder=None if reached else run.holder)


def read_run(path: Path) -> RunState:
    store = RunStore.open(path)
    error_file = path / ERROR_FILE
    error = None
    if error_file.is_file():
        lines = [line for line in error_file.read_text().splitlines() if line.strip()]
        error = lines[-1] if lines else "unknown error"
    return RunState(path, store.load_config(), store.read_metrics(), error, holder(path), store.load_early_stop())


def read_runs(folder: str | os.PathLike[str]) -> list[RunState]:
    """Every run directory directly under `folder`, by env, condition (paper order) and seed; a
    run directory itself is read as the only one."""
    root = Path(folder)
    if not root.exists():
        raise EvofeatError(f"{root} does not exist: give an experiment folder or a run directory")
    if not root.is_dir():
        raise EvofeatError(f"{root} is not a folder")
    if (root / "config.toml").is_file():
        return [read_run(root)]
    runs = [read_run(p) for p in sorted(root.iterdir()) if (p / "config.toml").is_file()]
    if not runs:
        raise EvofeatError(f"{root} holds no run directories (folders with a config.toml)")
    return sorted(runs, key=lambda r: (r.config.run.env, CONDITIONS.index(r.config.run.condition), r.config.run.seed))
