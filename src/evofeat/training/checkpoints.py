"""When a run's state is written, and what a resume checks (DESIGN §9, docs/design.md#determinism).

A checkpoint holds every part's state and the settings the run computes with. It is written at
most every run.checkpoint_s seconds: one that is not due yet waits in memory, and the last one is
written when training stops, for whatever reason (the budget, a stop, an error). Writing every
generation (savez and fsync of the buffer, on the cores the workers use) slowed an StS run's short
early generations (docs/benchmarks.md); only a killed process loses what waited, and a resume
computes it again, the same.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from evofeat import messages
from evofeat.config import RESUME_NEUTRAL, Config, build_config, differences
from evofeat.errors import EvofeatError
from evofeat.messages import count
from evofeat.rundir.store import RunStore
from evofeat.schema import SCHEMA

State = dict[str, dict[str, np.ndarray]]


def run_settings(config: Config) -> dict[str, Any]:
    """The settings a run's numbers depend on (all but config.RESUME_NEUTRAL). A checkpoint
    records them; a resume under others is refused."""
    return config.model_dump(exclude=RESUME_NEUTRAL)


def recorded_settings(config: Config) -> dict[str, np.ndarray]:
    return {"settings": np.array(json.dumps({"schema": SCHEMA, **run_settings(config)}, sort_keys=True))}


def check_resumable(store: RunStore, state: State, config: Config) -> None:
    """Refuse to go on from a checkpoint trained under other settings (a checkpoint of the first
    schema is read as it was written; one from before settings were recorded has none to compare)."""
    if "run" not in state:
        return
    recorded = build_config(json.loads(str(state["run"]["settings"])), unversioned=1)
    changed = differences(run_settings(recorded.resolved()), run_settings(config))
    if changed:
        raise EvofeatError(
            f"{store.config_path} differs from the settings its checkpoint was trained with "
            f"({'; '.join(changed)}): put them back, or train a new run"
        )


def refuse_lost_checkpoint(store: RunStore) -> None:
    """A run without a checkpoint starts from zero, which would write over the generations that
    metrics.csv has: refused unless there are none (the checkpoint was removed, or the disk lost
    it; `resume --restart` clears the run first when starting over is what is wanted)."""
    rows = store.read_metrics()
    if rows:
        raise EvofeatError(
            f"{store.path} has {count(len(rows), 'generation')} in metrics.csv but no checkpoint ({store.checkpoint_path} "
            f"is missing): put it back, or start the run again from zero with {messages.resume(store.path, restart=True)}, "
            "which replaces its metrics"
        )
    store.truncate_metrics(0)  # a header or row cut short by a killed process goes


class Checkpoints:
    """A run store's checkpoints, written now or when due."""

    def __init__(self, store: RunStore) -> None:
        self.store = store
        self._deferring = False
        self._unsaved: State | None = None
        self._saved_at = -math.inf

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """While open, `offer` keeps a state that is not due in memory, and the last one is
        written when it closes. The first offered is written at once. Nested, the outer one writes."""
        if self._deferring:
            yield
            return
        self._deferring, self._saved_at = True, -math.inf
        try:
            yield
        finally:
            self._deferring = False
            if self._unsaved is not None:
                self.save(self._unsaved)

    def offer(self, state: State, every_s: float) -> None:
        """`state` written if `every_s` seconds have passed since the last write, kept otherwise;
        written at once outside of `deferred` (a generation run on its own). A resume drops the
        metrics rows past the checkpoint and computes them again."""
        if not self._deferring or time.perf_counter() - self._saved_at >= every_s:
            self.save(state)
        else:
            self._unsaved = state

    def save_first(self, state: State) -> None:
        """The checkpoint before the first generation, written now; the first generation's is
        written at once too."""
        self.save(state)
        self._saved_at = -math.inf

    def save(self, state: State) -> None:
        self.store.save_checkpoint(state)
        self._unsaved, self._saved_at = None, time.perf_counter()
