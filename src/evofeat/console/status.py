"""The `status` table of an experiment folder (condition × seed) and the short forms of steps
and durations that the table and the progress lines share."""

from __future__ import annotations

import math
import time

from rich import box
from rich.table import Table

from evofeat.rundir.runs import RunState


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
