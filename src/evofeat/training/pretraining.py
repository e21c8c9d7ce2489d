"""A run's random-action dataset and the extractor's pre-training (DESIGN §5), or their result
from a PretrainedCache. On the way the dataset is checkpointed once collected and an epoch's end
at most every run.pretrain_checkpoint_s (the last whole epoch when it stops), and a resume goes on
from there with the same numbers."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from evofeat.config import AFTER_PRETRAINING, Config
from evofeat.features.cache import Pretrained, PretrainedCache
from evofeat.rollout import Backend
from evofeat.rollout.batch import EpisodeResults
from evofeat.rundir.store import run_name
from evofeat.training.budget import update_cap
from evofeat.training.feature_phase import FeaturePhase

PhaseCallback = Callable[[str, str, int, int], None]  # (phase, text, done, total)
DATASET_PIECES = 20  # the random dataset runs in this many backend calls, for its progress


def pretraining_key(config: Config) -> tuple[str, dict[str, Any]]:
    """The cache entry of a run's pre-training: its name (ENV-EXTRACTOR-sSEED, the same for a
    condition and its * twin) and every setting the random dataset and pre-training depend on."""
    kind = config.condition.kind
    name = run_name(config.model_copy(update={"run": config.run.model_copy(update={"condition": kind})}))
    settings = {
        "env_id": config.env_id,
        "env_kwargs": config.env_kwargs,
        "max_steps": config.eval.max_steps,
        "extractor": kind,
        "seed": config.run.seed,
        "features": config.features.model_dump(exclude=set(AFTER_PRETRAINING)),
    }
    return name, settings


class Pretraining:
    """The steps before evolution, sharing the Trainer's counters; `progress` is (epochs,
    updates) of a pre-training under way, None before the dataset and after the end."""

    def __init__(self, config: Config, features: FeaturePhase, counters: dict[str, Any], cache: PretrainedCache | None) -> None:
        self.config = config
        self.features = features
        self.counters = counters
        self.cache = cache
        self.progress: tuple[int, int] | None = None

    def run(self, backend: Backend, on_phase: PhaseCallback, checkpoint: Callable[[], None]) -> float:
        """Pre-train (`checkpoint()` offers the run's state when one may be due); returns the
        clock of the last time counted into the wall time."""
        mark = time.perf_counter()

        def clocked_checkpoint() -> None:
            nonlocal mark
            now = time.perf_counter()
            self.counters["wall_time"] += now - mark
            mark = now
            checkpoint()

        key = pretraining_key(self.config)
        if self.progress is None:
            cached = self.cache.load(*key) if self.cache is not None else None
            if cached is not None:
                self.features.load_state_dict(cached.state)
                self.counters["steps_features"] += cached.steps
                return mark
            data = self.random_dataset(backend, on_phase)
            self.counters["steps_features"] += int(data.steps.sum())
            self.features.fill(data.trajectories)
            self.progress = (0, 0)
            clocked_checkpoint()  # the first: the dataset is never collected twice
        f = self.config.features
        caps = update_cap(f)
        begun, first_updates = time.perf_counter(), self.progress[1]

        def epoch_done(epoch: int, updates: int, loss: float) -> None:
            self.progress = (epoch, updates)
            rate = (updates - first_updates) / max(time.perf_counter() - begun, 1e-9)
            on_phase(
                "pretraining",
                f"pre-training epoch {epoch}/{f.pretrain_epochs}{caps}  updates {updates:,}  loss {loss:.4f}  {rate:,.0f} updates/s",
                epoch,
                f.pretrain_epochs,
            )
            clocked_checkpoint()

        self.features.pretrain(*self.progress, on_epoch=epoch_done)
        if self.cache is not None:  # only whole pre-trainings; the steps so far are the dataset's
            self.cache.save(*key, Pretrained(self.features.state_dict(), int(self.counters["steps_features"])))
        return mark

    def random_dataset(self, backend: Backend, on_phase: PhaseCallback) -> EpisodeResults:
        """The random-action episodes, in pieces so their progress shows (each depends on its seed
        alone, so the pieces give the numbers of one call)."""
        batch = self.features.random_batch()
        parts, done = [], 0
        on_phase("dataset", f"random-action episodes 0/{len(batch):,}", 0, len(batch))
        for piece in batch.split(DATASET_PIECES):
            parts.append(backend.evaluate(piece))
            done += len(piece)
            on_phase("dataset", f"random-action episodes {done:,}/{len(batch):,}", done, len(batch))
        return EpisodeResults.concatenate(parts)
