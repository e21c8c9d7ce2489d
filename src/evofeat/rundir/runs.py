"""Run directories as `status` and `report` read them: what each says about its run (config,
metrics, last error, who trains it now), and the condition × seed status table. Reading runs needs
neither the trainer nor torch."""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

from rich import box
from rich.table import Table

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
    if not root.is_dir():
        raise EvofeatError(f"{root} is not a folder")
    if (root / "config.toml").is_file():
        return [read_run(root)]
    runs = [read_run(p) for p in sorted(root.iterdir()) if (p / "config.toml").is_file()]
    if not runs:
        raise EvofeatError(f"{root} holds no run directories (folders with a config.toml)")
    return sorted(runs, key=lambda r: (r.config.run.env, CONDITIONS.index(r.config.run.condition), r.config.run.seed))


# -- status ---------------------------------------------------------------------------------------


def compact_steps(steps: int) -> str:
    """1234567 -> '1.23M': steps in few characters, for tables and progress lines."""
    for unit, size in (("M", 1_000_000), ("k", 1_000)):
        if steps >= size:
            return f"{steps / size:.3g}{unit}"
    return str(steps)


MARKS = {"finished": "✓", "running": "running", "failed": "failed", "unfinished": "…", "not started": "not started"}
OVERSHOOT_SHOWN = 0.1  # a finished run's steps past its budget are shown from this share on


def _cell(run: RunState | None) -> str:
    if run is None:
        return ""
    best = "" if math.isnan(run.best) else f"{run.best:.1f}\n"
    over = f" +{run.overshoot:.0%}" if run.overshoot >= OVERSHOOT_SHOWN else ""
    return f"{best}{compact_steps(run.steps)}/{compact_steps(run.config.run.steps)}{over} {MARKS[run.status]}"


def status_table(runs: list[RunState]) -> Table:
    """Condition × seed; each cell: best post-evaluated fitness so far, steps done / budget, and
    ✓ (finished), … (unfinished), failed or not started."""
    seeds = sorted({r.config.run.seed for r in runs})
    grid: dict[tuple[str, str], dict[int, RunState]] = {}
    for run in runs:
        grid.setdefault((run.config.run.env, run.config.run.condition), {})[run.config.run.seed] = run
    table = Table("env", "condition", *(f"seed {s}" for s in seeds), box=box.SIMPLE, show_lines=True)
    for (env, condition), by_seed in grid.items():
        table.add_row(env, condition, *(_cell(by_seed.get(s)) for s in seeds))
    return table


def status_summary(runs: list[RunState]) -> str:
    counts = {status: sum(r.status == status for r in runs) for status in MARKS}
    done = sum(min(r.steps, r.config.run.steps) for r in runs)
    total = sum(r.config.run.steps for r in runs)
    line = (
        f"{counts['finished']} of {len(runs)} runs finished, {counts['running']} running, {counts['unfinished']} unfinished, "
        f"{counts['failed']} failed, {counts['not started']} not started; {done:,} of {total:,} steps"
    )
    rates = [r.steps_per_s for r in runs if r.status == "running" and not math.isnan(r.steps_per_s)]
    if rates:
        left = (total - done) / sum(rates)
        line += f"; running at {sum(rates):,.0f} steps/s together, about {duration(left)} left at that pace"
    return line


def duration(seconds: float) -> str:
    """H:MM:SS, or days beyond one; '?' for an unknown time."""
    if math.isinf(seconds) or math.isnan(seconds):
        return "?"
    return time.strftime("%H:%M:%S", time.gmtime(seconds)) if seconds < 86400 else f"{seconds / 86400:.1f} days"
