"""The live progress lines of a training run (generation, steps / budget, best so far, steps/s, and
the phases before evolution) and of an experiment (runs and steps over the grid, time left).

On a terminal it is one line rewritten in place (rich); in a log (CI, nohup) it is a plain line
every few seconds, so long runs stay readable in both.
"""

from __future__ import annotations

import math
import time
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn

from evofeat.console.status import compact_steps, duration
from evofeat.rundir.runs import ERROR_FILE, RunState

if TYPE_CHECKING:
    from evofeat.config import Config


class Throttle:
    """Lets a plain progress line through at most every `every_s` seconds, or when forced: the
    log form of every progress display here."""

    def __init__(self, every_s: float) -> None:
        self.every_s = every_s
        self._last = -math.inf

    def ready(self, force: bool = False) -> bool:
        now = time.perf_counter()
        if force or now - self._last >= self.every_s:
            self._last = now
            return True
        return False


def run_header(config: Config, path: Path, width: int) -> str:
    """The first line of a run, said before torch loads: its folder, env, condition, seed, budget
    and workers, in lines of `width` columns (the terminal's) that break between fields."""
    c = config
    fields = [
        f"run {path}", f"env {c.run.env}", f"condition {c.run.condition}", f"seed {c.run.seed}",
        f"budget {c.run.steps:,} steps", f"backend {c.parallel.backend} × {c.parallel.workers}",
    ]
    lines = [fields[0]]
    for field in fields[1:]:
        if len(lines[-1]) + 2 + len(field) <= width:
            lines[-1] += "  " + field
        else:
            lines.append("    " + field)
    return "\n".join(lines)


BAR_WIDTH = 10  # the terminal's bar beside the training line
RATE_WINDOW = 10  # the training line's steps/s: over this process's last generations, up to this many
MIN_RATE_S = 1.0  # ... but over at least this much wall time: a Pendulum generation of 0.05 s read 53,037 steps/s


class TrainingProgress:
    """Context manager; call it with each generation's metrics row.

    The line always has the generation, steps / budget, the best post-evaluated fitness, steps/s
    and the time left; the generation's post-evaluation, the extractor's MSE and its training time
    follow where the terminal is wide enough (always in a log). Steps/s and the time left are the
    cost of whole generations (episodes and the extractor's training in * conditions) over this
    process's last RATE_WINDOW of them; before the second, that of the first alone, from the end of
    the phases before it. So neither the random dataset and pre-training (fast steps, then none) nor
    the slow start of a long run's early generations skew them for long. Generations that take
    less than MIN_RATE_S together are measured with the ones before them, and until there is that
    much wall time to measure the line shows no rate ('–') and no time left.
    """

    def __init__(self, console: Console, budget: int, steps_done: int, log_every_s: float = 5.0) -> None:
        self.console = console
        self.budget = budget
        self._log = Throttle(log_every_s)
        self._start = (time.perf_counter(), steps_done)  # moved to the end of each phase before evolution
        # (time, steps) at generations: beyond RATE_WINDOW, as many as fast ones need to span MIN_RATE_S
        self._marks: deque[tuple[float, int]] = deque(maxlen=10_000)
        self._progress: Progress | None = None
        self._phases: dict[str, Any] = {}  # phase name -> its bar (None once the phase is done)
        self._phase_start: dict[str, float] = {}
        if console.is_terminal:
            self._progress = Progress(
                TextColumn("{task.description}"),
                BarColumn(bar_width=BAR_WIDTH),
                console=console,
                transient=False,
            )
            self._task = self._progress.add_task(self._describe(None), total=budget, completed=steps_done)

    def _rate(self, row: dict[str, Any]) -> float:
        """Steps per second of this process's recent generations (see the class docstring); nan
        over less than MIN_RATE_S."""
        if len(self._marks) >= 2:
            now, steps = self._marks[-1]
            first = max(len(self._marks) - 1 - RATE_WINDOW, 0)
            while first > 0 and now - self._marks[first][0] < MIN_RATE_S:
                first -= 1
            since, done = self._marks[first]
        else:
            since, done = self._start
            now, steps = time.perf_counter(), int(row["steps"])
            if int(row["generation"]) == 1:  # the steps of generation 1 alone, not the random dataset's
                done, steps = 0, int(row["steps_es"] + row["steps_post"])
        return (steps - done) / (now - since) if now - since >= MIN_RATE_S and steps > done else math.nan

    def _describe(self, row: dict[str, Any] | None) -> str:
        if row is None:
            return "gen 0  starting workers…"
        steps = int(row["steps"])
        rate = self._rate(row)
        left = max(self.budget - steps, 0) / rate if rate > 0 else math.inf
        speed = "–" if math.isnan(rate) else f"{rate:,.0f}"
        line = (
            f"gen {int(row['generation'])}  {compact_steps(steps)}/{compact_steps(self.budget)}  "
            f"best {row['best_post_fitness']:.1f}  {speed} steps/s  ETA {duration(left)}"
        )
        mse = row.get("feature_mse_policy", math.nan)
        extras = [f"gen-post {row['gen_post_fitness']:.1f}"]
        extras += [] if math.isnan(mse) else [f"mse {mse:.4f}"]
        extras += [f"train {row['feature_train_time']:.1f}s"] if row.get("feature_train_time", 0) > 0 else []
        width = self.console.width - BAR_WIDTH - 1 if self._progress is not None else math.inf
        for extra in extras:
            if len(line) + 2 + len(extra) <= width:
                line += "  " + extra
        return line

    def phase(self, name: str, text: str, done: int, total: int) -> None:
        """A phase before the first generation (Trainer.run's on_phase): a bar of its own on a
        terminal, which becomes one plain line above the live ones when the phase is done; a plain
        line with the time left every few seconds in a log."""
        self._start = (time.perf_counter(), self._start[1])  # the first generation begins after it
        if self._progress is not None:
            if name in self._phases and self._phases[name] is None:  # done, and said so
                return
            if name not in self._phases:
                self._phases[name] = self._progress.add_task(text, total=total)
            if done >= total:
                self._progress.remove_task(self._phases[name])
                self._phases[name] = None
                self._progress.console.print(text, highlight=False)
                return
            self._progress.update(self._phases[name], description=text, completed=done, total=total)
            return
        started = self._phase_start.setdefault(name, time.perf_counter())
        if self._log.ready(force=done >= total):
            now = time.perf_counter()
            rate = done / (now - started) if now > started else 0.0
            left = f"  left {(total - done) / rate:,.0f} s" if 0 < done < total and rate > 0 else ""
            self.console.print(text + left, highlight=False)

    def __enter__(self) -> TrainingProgress:
        if self._progress is not None:
            self._progress.start()
        return self

    def __call__(self, row: dict[str, Any]) -> None:
        self._marks.append((time.perf_counter(), int(row["steps"])))
        if self._progress is not None:
            self._progress.update(self._task, completed=min(row["steps"], self.budget), description=self._describe(row))
            return
        if self._log.ready(force=row["steps"] >= self.budget):
            self.console.print(self._describe(row), highlight=False)

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()


class ExperimentProgress:
    """The experiment's progress: runs done, steps done / total over the grid, time left.

    On a terminal one line rewritten in place, as wide as the terminal (steps in short form, the
    run names cut to what fits); in a log a plain line every few seconds. The time left
    extrapolates the steps per second of this invocation to the steps still to do.
    """

    def __init__(self, console: Console, runs: list[RunState], log_every_s: float = 10.0) -> None:
        self.console = console
        self.total_runs = len(runs)
        self.total_steps = sum(r.config.run.steps for r in runs)
        self.done_runs = sum(r.finished for r in runs)
        self.failed_runs = 0
        self.steps_done = sum(min(r.steps, r.config.run.steps) for r in runs)
        self._first_steps = self.steps_done
        self._run: RunState | None = None
        self.running_runs: int | None = None  # counted by refresh() when other processes train the runs
        self._run_steps = 0  # the current run's steps, as counted in steps_done
        self._start = time.perf_counter()
        self._log = Throttle(log_every_s)
        self._bar: Progress | None = None
        if console.is_terminal:
            self._bar = Progress(TextColumn("{task.description}"), BarColumn(bar_width=BAR_WIDTH), console=console)
            self._task = self._bar.add_task(self._describe(""), total=self.total_steps)

    def _describe(self, detail: str, width: float = math.inf) -> str:
        """The line; on a terminal (`width` its columns) in short form, the detail cut to fit."""
        elapsed = time.perf_counter() - self._start
        rate = (self.steps_done - self._first_steps) / elapsed if elapsed > 0 else 0.0
        left = (self.total_steps - self.steps_done) / rate if rate > 0 else math.inf
        failed = f", {self.failed_runs} failed" if self.failed_runs else ""
        running = self.running_runs if self.running_runs is not None else int(self._run is not None)
        waiting = self.total_runs - self.done_runs - self.failed_runs - running
        short = not math.isinf(width)
        steps = (
            f"{compact_steps(self.steps_done)}/{compact_steps(self.total_steps)}"
            if short
            else f"{self.steps_done:,}/{self.total_steps:,}"
        )
        line = (
            f"runs {self.done_runs} done, {running} running, {waiting} left{failed}  "
            f"steps {steps}  {rate:,.0f} steps/s  left {duration(left)}  "
        )
        room = width - len(line)
        return line + (detail if len(detail) <= room else detail[: max(int(room) - 1, 0)] + "…")

    def __enter__(self) -> ExperimentProgress:
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()

    def start(self, run: RunState) -> None:
        self._run = run
        self._run_steps = min(run.steps, run.config.run.steps)
        self._show(f"{run.path.name} starting at {run.steps:,} steps", force=True)

    def generation(self, row: dict[str, Any]) -> None:
        steps = min(int(row["steps"]), self._run.config.run.steps)
        self.steps_done += steps - self._run_steps
        self._run_steps = steps
        self._show(f"{self._run.path.name} gen {int(row['generation'])} best {row['best_post_fitness']:.2f}")

    def end(self, error: str | None) -> None:
        name = self._run.path.name
        if error is None:
            self.done_runs += 1
        else:
            self.failed_runs += 1
            self.console.print(f"{name} failed: {error} (see {self._run.path / ERROR_FILE})", highlight=False)
        self._run = None
        self._show(f"{name} {'done' if error is None else 'failed'}", force=True)

    def refresh(self, runs: list[RunState]) -> None:
        """Progress read from the run directories, for runs trained by other processes."""
        self.done_runs = sum(r.finished for r in runs)
        self.failed_runs = sum(r.status == "failed" for r in runs)
        self.steps_done = sum(min(r.steps, r.config.run.steps) for r in runs)
        running = [r.path.name for r in runs if r.status == "running"]
        self.running_runs = len(running)
        self._show(f"{len(running)} running: {', '.join(running)}" if running else "")

    def _show(self, detail: str, force: bool = False) -> None:
        if self._bar is not None:
            width = self.console.width - BAR_WIDTH - 1
            self._bar.update(self._task, completed=self.steps_done, description=self._describe(detail, width))
            return
        if self._log.ready(force):
            self.console.print(self._describe(detail), highlight=False)
