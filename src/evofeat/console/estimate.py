"""What a run will cost, before it starts (`evofeat plan`, `experiment --dry-run`).

A few seconds of measurement on this machine: random-action episodes (the dataset's lengths),
episodes of the initial centroid (its lengths and the time per step, policy and extractor
included), and minibatch updates of the extractor on the measured data. From them and the
config: the steps by purpose, the generations, the updates and the wall time with the chosen
workers. Episode lengths change as a policy learns (a walker that walks plays longer episodes,
hence fewer generations), so the estimate fits short runs best.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from evofeat.config import Config
from evofeat.messages import count
from evofeat.rollout.batch import EpisodeBatch
from evofeat.rollout.lockstep import LockstepEvaluator
from evofeat.rundir.store import RunStore
from evofeat.seeding import Purpose, episode_seeds

MEASURED_EPISODES = 10
CALIBRATION_S = 2.0


@dataclass(frozen=True)
class Estimate:
    budget: int
    workers: int
    dataset_steps: int  # the random-action dataset (0 for EtE)
    episode_steps: float  # mean length of the initial centroid's episodes
    generation_steps: float  # ES samples + post-evaluation + centroid data, per generation
    generations: int  # from the initial episode lengths; they change as the policy learns
    pretrain_updates: int
    continual_updates: int  # per generation (* conditions)
    ms_per_update: float
    ms_per_step: float  # one core: environment, policy and extractor
    ms_per_random_step: float
    es_steps_counted: bool = False  # run.budget_counts = "es": the budget counts the samples' steps alone

    @property
    def evolution_steps(self) -> int:
        """The generations' steps of every purpose, what the workers play."""
        if self.es_steps_counted:
            return round(self.generations * self.generation_steps)
        return max(0, self.budget - self.dataset_steps)

    @property
    def wall_s(self) -> float:
        stepping = (self.dataset_steps * self.ms_per_random_step + self.evolution_steps * self.ms_per_step) / self.workers
        training = (self.pretrain_updates + self.generations * self.continual_updates) * self.ms_per_update
        return (stepping + training) / 1000.0

    @property
    def core_hours(self) -> float:
        """Cores held for the wall time: what a grid of such runs costs on a cluster."""
        return self.wall_s * self.workers / 3600.0


def estimate(config: Config, calibration_s: float = CALIBRATION_S) -> Estimate:
    """Measure and extrapolate (see the module docstring); nothing is written."""
    from evofeat.training.centroid import CentroidSampler
    from evofeat.training.preflight import evaluator_spec
    from evofeat.training.trainer import Trainer

    c = config.resolved()
    with tempfile.TemporaryDirectory() as tmp:
        trainer = Trainer(c, RunStore(tmp))
    evaluator = LockstepEvaluator(evaluator_spec(c))
    try:
        features = trainer.features
        dataset_steps, ms_random, pretrain, continual, ms_update, needed = 0, 0.0, 0, 0, 0.0, 0
        if features.needs_pretraining:
            batch = features.random_batch()
            k = min(MEASURED_EPISODES, len(batch))
            evaluator.run(replace(batch, params=batch.params[:1], seeds=batch.seeds[:1]))  # warm-up
            started = time.perf_counter()
            random = evaluator.run(replace(batch, params=batch.params[:k], seeds=batch.seeds[:k]))
            ms_random = 1000 * (time.perf_counter() - started) / random.steps.sum()
            dataset_steps = round(random.steps.mean() * c.features.random_episodes)
            features.fill(random.trajectories)
            per_epoch = features.extractor.updates_per_epoch(features.buffer, scale=c.features.random_episodes / k)
            f = c.features
            pretrain = _capped(f.pretrain_epochs * per_epoch, f.pretrain_max_updates)
            continual = _capped(f.continual_epochs * per_epoch, f.continual_max_updates) if features.continual else 0
            ms_update = _ms_per_update(features, calibration_s)
            needed = round(f.replace_fraction * dataset_steps)
            sampler = CentroidSampler(features, f.segment_steps, c.run.seed, backend=None)
            centroid = sampler.batch(trainer.es.center, (None, None), 1, 0, 0, MEASURED_EPISODES)
        else:
            seeds = episode_seeds(c.run.seed, Purpose.ES_EPISODES, 1, MEASURED_EPISODES)
            centroid = EpisodeBatch(np.broadcast_to(trainer.es.center, (len(seeds), trainer.es.center.size)), seeds)
        evaluator.run(centroid)  # warm-up: a process's first episodes are slower
        started = time.perf_counter()
        played = evaluator.run(centroid)
        ms_step = 1000 * (time.perf_counter() - started) / played.steps.sum()
    finally:
        evaluator.close()
    length = float(played.steps.mean())
    samples = 2 * c.es.sample_size * c.eval.episodes * length
    per_generation = samples + c.eval.post_episodes * length
    if needed:
        per_generation += max(needed, math.ceil(needed / c.features.segment_steps) * length)
    if c.run.budget_counts == "es":  # the budget counts the samples' steps alone
        generations = max(1, math.ceil(c.run.steps / samples))
    else:
        generations = max(1, math.ceil(max(0, c.run.steps - dataset_steps) / per_generation))
    return Estimate(
        c.run.steps, int(c.parallel.workers), dataset_steps, length, per_generation, generations,
        pretrain, continual, ms_update, ms_step, ms_random, c.run.budget_counts == "es",
    )


def grid_estimates(configs: Iterable[Config], calibration_s: float = CALIBRATION_S) -> dict[tuple[str, str], Estimate]:
    """One estimate per env × condition of an experiment's run configs: seeds cost alike."""
    first_seed: dict[tuple[str, str], Config] = {}
    for config in configs:
        first_seed.setdefault((config.run.env, config.run.condition), config)
    return {key: estimate(config, calibration_s) for key, config in first_seed.items()}


def _capped(updates: int, cap: int | None) -> int:
    return updates if cap is None else min(updates, cap)


def _ms_per_update(features, seconds: float) -> float:
    """Time minibatch updates on the measured data for about `seconds` (on a copy of nothing that
    matters: the trainer is thrown away). One update first, untimed: a run pays its one-time costs
    (workspaces, loading compiled code) once, not per update."""
    rng = np.random.default_rng(0)
    features.extractor.fit(features.buffer, 1, 1, rng)
    updates, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        updates += features.extractor.fit(features.buffer, 1, 50, rng)
    return 1000 * (time.perf_counter() - started) / max(updates, 1)


def describe(e: Estimate, label: str) -> list[str]:
    lines = [
        f"{label}: budget {e.budget:,} steps with {count(e.workers, 'worker')}",
        f"  steps: random dataset {e.dataset_steps:,}, evolution {e.evolution_steps:,} "
        f"(about {e.generation_steps:,.0f} per generation; initial episodes {e.episode_steps:,.0f} steps)",
        f"  generations: about {e.generations:,} (from the initial episode lengths, which change as the policy learns)",
    ]
    if e.pretrain_updates or e.continual_updates:
        lines.append(
            f"  extractor: {e.pretrain_updates:,} pre-training updates"
            + (f", {e.continual_updates:,} per generation" if e.continual_updates else "")
            + f", {e.ms_per_update:.2f} ms each here"
        )
    lines.append(
        f"  time per step here: {e.ms_per_step:.3f} ms (policy)"
        + (f", {e.ms_per_random_step:.3f} ms (random actions)" if e.dataset_steps else "")
    )
    lines.append(f"  estimated wall time: {_hms(e.wall_s)}  ({e.core_hours:,.2f} core-hours)")
    return lines


def _hms(seconds: float) -> str:
    hours, rest = divmod(int(round(seconds)), 3600)
    return f"{hours}:{rest // 60:02d}:{rest % 60:02d}"
