"""The live progress line of a training run: generation, steps / budget, best so far, steps/s.

On a terminal it is one line rewritten in place (rich); in a log (CI, nohup) it is a plain line
every few seconds, so long runs stay readable in both.
"""

from __future__ import annotations

import math
import time
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn


class TrainingProgress:
    """Context manager; call it with each generation's metrics row."""

    def __init__(self, console: Console, budget: int, steps_done: int, log_every_s: float = 5.0) -> None:
        self.console = console
        self.budget = budget
        self.log_every_s = log_every_s
        self._start_steps = steps_done
        self._start = time.perf_counter()
        self._last_log = -float("inf")
        self._progress: Progress | None = None
        self._phases: dict[str, Any] = {}  # phase name -> its bar
        self._phase_start: dict[str, float] = {}
        if console.is_terminal:
            self._progress = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TimeRemainingColumn(),
                console=console,
                transient=False,
            )
            self._task = self._progress.add_task(self._describe(None), total=budget, completed=steps_done)

    def _describe(self, row: dict[str, Any] | None) -> str:
        if row is None:
            return "gen     0  starting workers…"
        elapsed = time.perf_counter() - self._start
        rate = (row["steps"] - self._start_steps) / elapsed if elapsed > 0 else 0.0
        mse = row.get("feature_mse_policy", math.nan)
        return (
            f"gen {int(row['generation']):5d}  steps {int(row['steps']):,}/{self.budget:,}  "
            f"best {row['best_post_fitness']:9.2f}  gen-post {row['gen_post_fitness']:9.2f}  "
            + ("" if math.isnan(mse) else f"mse {mse:.4f}  ")
            + (f"train {row['feature_train_time']:.1f}s  " if row.get("feature_train_time", 0) > 0 else "")
            + f"{rate:,.0f} steps/s"
        )

    def phase(self, name: str, text: str, done: int, total: int) -> None:
        """A phase before the first generation (Trainer.run's on_phase): a bar of its own on a
        terminal, a plain line with the time left every few seconds in a log."""
        if self._progress is not None:
            if name not in self._phases:
                self._phases[name] = self._progress.add_task(text, total=total)
            self._progress.update(self._phases[name], description=text, completed=done, total=total)
            return
        started = self._phase_start.setdefault(name, time.perf_counter())
        now = time.perf_counter()
        if now - self._last_log >= self.log_every_s or done >= total:
            self._last_log = now
            rate = done / (now - started) if now > started else 0.0
            left = f"  left {(total - done) / rate:,.0f} s" if 0 < done < total and rate > 0 else ""
            self.console.print(text + left, highlight=False)

    def __enter__(self) -> TrainingProgress:
        if self._progress is not None:
            self._progress.start()
        return self

    def __call__(self, row: dict[str, Any]) -> None:
        if self._progress is not None:
            self._progress.update(self._task, completed=min(row["steps"], self.budget), description=self._describe(row))
            return
        now = time.perf_counter()
        if now - self._last_log >= self.log_every_s or row["steps"] >= self.budget:
            self._last_log = now
            self.console.print(self._describe(row), highlight=False)

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.stop()
