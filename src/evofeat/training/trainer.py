"""The generation loop (DESIGN §1): ask, evaluate, tell, post-evaluate, (collect, train features),
record.

The Trainer is the only place where the strategy, the evaluator, the feature phase and the run
store meet; each is usable alone. All randomness comes from streams named by (run seed, purpose,
generation), so a resumed run recomputes exactly what an uninterrupted run would have.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from evofeat import messages
from evofeat.agent import Agent
from evofeat.config import Config, FeaturesSection, build_config, differences
from evofeat.errors import EvofeatError
from evofeat.es import make_strategy
from evofeat.messages import count
from evofeat.nets import MLPPolicy, RunningNormalizer
from evofeat.rollout import Backend, EpisodeBatch, EpisodeResults, make_backend
from evofeat.rollout.lockstep import EvaluatorSpec, env_dimensions, make_env
from evofeat.rundir.store import RunStore, run_name
from evofeat.schema import SCHEMA
from evofeat.seeding import Purpose, episode_seeds, stream
from evofeat.training.feature_phase import (
    AFTER_PRETRAINING,
    Pretrained,
    PretrainedCache,
    feature_phase,
)
from evofeat.training.tb_log import TensorBoardLog, check_tensorboard

GenerationCallback = Callable[[dict[str, Any]], Any]  # returns False to stop after this generation
PhaseCallback = Callable[[str, str, int, int], None]
DATASET_PIECES = 20  # the random dataset runs in this many backend calls, for its progress
Norm = tuple[np.ndarray, np.ndarray] | tuple[None, None]


@dataclass
class Sampled:
    """A generation's population, the normalisation it was evaluated with, and its results."""

    population: np.ndarray
    norm: Norm
    results: EpisodeResults


def evaluator_spec(config: Config) -> EvaluatorSpec:
    return EvaluatorSpec(
        env_id=config.env_id,
        hidden=config.policy.hidden,
        max_steps=int(config.eval.max_steps),
        action_noise=config.policy.action_noise,
        env_kwargs=tuple(sorted(config.env_kwargs.items())),
        rows=config.parallel.rows,
    )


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


def env_dims(env_id: str) -> tuple[int, int]:
    env = make_env(env_id)
    try:
        return env_dimensions(env)
    except ValueError as err:
        raise EvofeatError(str(err)) from None
    finally:
        env.close()


def check_runnable(config: Config) -> tuple[int, int]:
    """What can fail before the first episode, checked before a run directory is written: the
    environment's spaces, the extractor's device and the TensorBoard package when it is asked for.
    Returns the observation and action sizes."""
    dims = env_dims(config.env_id)
    if config.log.tensorboard:
        check_tensorboard()
    device = config.features.device
    if config.condition.uses_extractor and device.startswith("cuda") and not torch.cuda.is_available():
        raise EvofeatError(f"features.device = {device!r} but this machine has no CUDA device: use cpu")
    return dims


def update_cap(features: FeaturesSection) -> str:
    """' (at most N updates)' when pre-training is capped, for the lines that announce it."""
    return f" (at most {features.pretrain_max_updates:,} updates)" if features.pretrain_max_updates else ""


def budget_notes(config: Config) -> list[str]:
    """Lines for a budget that the run will exceed, said before it starts: smaller than the most
    steps one generation can take (ES samples and post-evaluation, every episode running to
    eval.max_steps), or than the random-action dataset can take before evolution begins. A run
    ends only after a whole generation, and plays at least one, so it may use more."""
    c = config.resolved()
    notes = []
    bound = (2 * c.es.sample_size * c.eval.episodes + c.eval.post_episodes) * int(c.eval.max_steps)
    if c.run.steps < bound:
        notes.append(
            f"note: one generation can take up to {bound:,} steps "
            f"({2 * c.es.sample_size} samples × {count(c.eval.episodes, 'episode')} + "
            f"{count(c.eval.post_episodes, 'post-evaluation episode')}, up to {c.eval.max_steps:,} steps each), "
            f"more than the budget of {c.run.steps:,}; the run ends only after a whole generation, so it may use more"
        )
    dataset = c.features.random_episodes * int(c.eval.max_steps)
    if c.condition.uses_extractor and c.run.steps < dataset:
        notes.append(
            f"note: the random-action dataset can take up to {dataset:,} steps "
            f"({count(c.features.random_episodes, 'episode')} of up to {c.eval.max_steps:,} steps), more than the budget "
            f"of {c.run.steps:,}; the run then pre-trains, plays one generation and ends "
            "(lower features.random_episodes or raise the budget)"
        )
    return notes


def _refuse_lost_checkpoint(store: RunStore) -> None:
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


def run_settings(config: Config) -> dict[str, Any]:
    """The settings a run's numbers depend on: all but [parallel] and [log], where the run is, its
    budget and its early-stop rules (which decide only where it ends), whether it writes traces and
    how often it checkpoints. A checkpoint records them; a resume under others is refused."""
    return config.model_dump(
        exclude={
            "parallel": True,
            "log": True,
            "run": {"out", "steps", "trace", "pretrain_checkpoint_s", "checkpoint_s", "stop_fitness", "stop_patience"},
        }
    )


class Trainer:
    """One run: one environment × one condition × one seed, resumable from its run directory."""

    def __init__(
        self, config: Config, store: RunStore, backend: Backend | None = None, cache: PretrainedCache | None = None
    ) -> None:
        self.config = config.resolved()
        self.store = store
        c = self.config
        obs_dim, act_dim = check_runnable(c)
        self.features = feature_phase(c.condition, c.features, obs_dim, act_dim, c.run.seed)
        self.policy = MLPPolicy(self.features.feature_dim, act_dim, c.policy.hidden)
        initial = self.policy.initial_params(stream(c.run.seed, Purpose.INIT), c.policy.init)
        self.es = make_strategy(c.es.strategy, initial, seed=c.run.seed, **c.es.settings())
        self.normalizer = RunningNormalizer(self.policy.n_inputs)
        # One treatment of the policy's input for every condition (docs/design.md#policy-input):
        # with `buffer` the statistics are those of the buffer under the extractor in use, taken
        # after pre-training and, in * runs, after each training phase.
        self.normalizes = c.policy.input != "raw"
        self.buffer_statistics = c.policy.input == "buffer"
        self.counters = {"steps_es": 0, "steps_post": 0, "steps_features": 0, "wall_time": 0.0}
        self.best_post_fitness = -np.inf
        self.best_generation = 0  # the generation that reached best_post_fitness, for run.stop_patience
        # {"reason", "generation", "budget"} once an early-stop rule has ended the run (RUN/early_stop.toml)
        self.early_stop: dict[str, Any] | None = None
        self.features_ready = not self.features.needs_pretraining
        self._pretraining: tuple[int, int] | None = None  # (epochs, updates) of an unfinished pre-training
        self._backend = backend
        self._cache = cache
        self._log: TensorBoardLog | None = None  # open while run() runs, with log.tensorboard
        # while run() or pretrain() runs, a checkpoint that is not due yet waits in memory
        self._deferring = False
        self._unsaved: dict[str, dict[str, np.ndarray]] | None = None
        self._saved_at = -math.inf
        if store.has_checkpoint():
            self._load(store.load_checkpoint())
            recorded = store.load_early_stop()
            if recorded is not None and recorded["generation"] == self.es.generation:  # not a stale one
                self.early_stop = recorded
        else:
            _refuse_lost_checkpoint(store)

    # -- state -------------------------------------------------------------------------------

    @property
    def steps(self) -> int:
        """The steps the budget counts (run.budget_counts)."""
        if self.config.run.budget_counts == "es":
            return int(self.counters["steps_es"])
        return int(self.counters["steps_es"] + self.counters["steps_post"] + self.counters["steps_features"])

    @property
    def pretrained_epochs(self) -> int | None:
        """Epochs done of a pre-training checkpointed before its end (its random dataset is in
        the checkpoint too); None when there is none to go on with."""
        return None if self._pretraining is None else self._pretraining[0]

    @property
    def stopped_early(self) -> bool:
        """An early-stop rule ended the run, under a budget no smaller than today's (a larger one
        lets it go on)."""
        return self.early_stop is not None and self.config.run.steps <= self.early_stop["budget"]

    @property
    def finished(self) -> bool:
        """The budget is spent or an early-stop rule ended the run, and at least one generation ran
        (a random dataset larger than the budget would otherwise leave a run without an agent)."""
        spent = self.steps >= self.config.run.steps or self.stopped_early
        return self.features_ready and self.es.generation >= 1 and spent

    def _stop_rule(self) -> str | None:
        """Why the run is finished before its budget ([run] stop_fitness, stop_patience), or None."""
        r = self.config.run
        if r.stop_fitness is not None and self.best_post_fitness >= r.stop_fitness:
            return f"best post-evaluated fitness {self.best_post_fitness:.2f} reached run.stop_fitness = {r.stop_fitness:g}"
        if r.stop_patience is not None and self.es.generation - self.best_generation >= r.stop_patience:
            return (
                f"no better post-evaluated fitness in the {r.stop_patience} generations since generation "
                f"{self.best_generation} ({self.best_post_fitness:.2f}; run.stop_patience = {r.stop_patience})"
            )
        return None

    def state_dict(self) -> dict[str, dict[str, np.ndarray]]:
        """A snapshot: every part's arrays are its own, so it can wait in memory to be written."""
        trainer = {k: np.array(v) for k, v in self.counters.items()}
        trainer["best_post_fitness"] = np.array(self.best_post_fitness)
        state = {
            "es": self.es.state_dict(),
            "normalizer": self.normalizer.state_dict(),
            "trainer": trainer,
            "run": {"settings": np.array(json.dumps({"schema": SCHEMA, **run_settings(self.config)}, sort_keys=True))},
        }
        state.update(self.features.state_dict())
        if self._pretraining is not None:
            state["pretraining"] = {"epoch": np.array(self._pretraining[0]), "updates": np.array(self._pretraining[1])}
        return state

    def _load(self, state: dict[str, dict[str, np.ndarray]]) -> None:
        if "run" in state:  # checkpoints from before settings were recorded have none to compare
            recorded = build_config(json.loads(str(state["run"]["settings"])), unversioned=1)
            changed = differences(run_settings(recorded.resolved()), run_settings(self.config))
            if changed:
                raise EvofeatError(
                    f"{self.store.config_path} differs from the settings its checkpoint was trained with "
                    f"({'; '.join(changed)}): put them back, or train a new run"
                )
        self.es.load_state_dict(state["es"])
        self.normalizer.load_state_dict(state["normalizer"])
        trainer = state["trainer"]
        for key in self.counters:
            self.counters[key] = type(self.counters[key])(trainer[key])
        self.best_post_fitness = float(trainer["best_post_fitness"])
        self.features.load_state_dict(state)
        # the generation of the best (for run.stop_patience) is metrics.csv's first row with its
        # fitness: older checkpoints do not hold it
        rows = [r for r in self.store.read_metrics() if r["generation"] <= self.es.generation]
        self.best_generation = next((int(r["generation"]) for r in rows if r["best_post_fitness"] == self.best_post_fitness), 0)
        if "pretraining" in state:
            self._pretraining = (int(state["pretraining"]["epoch"]), int(state["pretraining"]["updates"]))
        else:
            self.features_ready = True
        self.store.truncate_metrics(self.es.generation)

    # -- the loop ----------------------------------------------------------------------------

    def run(self, on_generation: GenerationCallback | None = None, on_phase: PhaseCallback | None = None) -> None:
        """Train to the budget or an early stop. `on_generation(row)` follows each generation and
        returning False stops after it, checkpointed (a resume gives the numbers of a run that never
        stopped); `on_phase(phase, text, done, total)` reports the random dataset ('dataset',
        episodes) and pre-training ('pretraining', epochs) while they run."""
        parallel = self.config.parallel
        backend = self._backend or make_backend(
            parallel.backend,
            evaluator_spec(self.config),
            int(parallel.workers),
            parallel.ray_address,
            parallel.lost_workers_timeout_s,
        )
        if self.config.log.tensorboard:
            self._log = TensorBoardLog(self.store.path, self.steps)
        try:
            with self._deferred_checkpoints():
                if not self.features_ready:
                    self.pretrain(backend, on_phase or (lambda *args: None))
                elif not self.store.has_checkpoint():  # metrics.csv never has rows without one
                    self._save_generation_zero()
                sampled = None
                while not self.finished:
                    row, sampled = self.run_generation(backend, sampled)
                    rule = self._stop_rule()
                    if rule is not None:
                        self.early_stop = {"reason": rule, "generation": self.es.generation, "budget": self.config.run.steps}
                    if on_generation is not None and on_generation(row) is False:
                        break
            if self.early_stop is not None and self.early_stop["generation"] == self.es.generation:
                self.store.save_early_stop(self.early_stop)  # after the checkpoint it describes
        finally:
            if self._log is not None:
                self._log.close()
                self._log = None
            if self._backend is None:
                backend.close()

    @contextmanager
    def _deferred_checkpoints(self) -> Iterator[None]:
        """While open, a checkpoint that is not due yet (`_checkpoint`) waits in memory, and the
        last one is written when it closes, for whatever reason: the budget, a stop, an error. The
        first is written at once. Writing every generation (savez and fsync of the buffer, on the
        cores the workers use) slowed an StS run's short early generations (docs/benchmarks.md); only a killed
        process loses what waited, and a resume computes it again, the same."""
        if self._deferring:  # pretrain() inside run(): run() writes
            yield
            return
        self._deferring, self._saved_at = True, -math.inf
        try:
            yield
        finally:
            self._deferring = False
            if self._unsaved is not None:
                self._save(self._unsaved)

    def pretrain(self, backend: Backend, on_phase: PhaseCallback) -> None:
        """Random-action dataset and pre-training of the extractor, or their result from the cache;
        checkpointed as generation 0. On the way the dataset is checkpointed once collected and an
        epoch's end at most every run.pretrain_checkpoint_s (the last whole epoch when it stops),
        and a resume goes on from there with the same numbers."""
        with self._deferred_checkpoints():
            self._pretrain(backend, on_phase)

    def _pretrain(self, backend: Backend, on_phase: PhaseCallback) -> None:
        mark = time.perf_counter()
        key = pretraining_key(self.config)

        def checkpoint() -> None:
            """The time so far into the counters, then a checkpoint if one is due."""
            nonlocal mark
            now = time.perf_counter()
            self.counters["wall_time"] += now - mark
            mark = now
            self._checkpoint(self.config.run.pretrain_checkpoint_s)

        if self._pretraining is None:
            cached = self._cache.load(*key) if self._cache is not None else None
            if cached is not None:
                self.features.load_state_dict(cached.state)
                self.counters["steps_features"] += cached.steps
                self._end_pretraining(mark)
                return
            data = self._random_dataset(backend, on_phase)
            self.counters["steps_features"] += int(data.steps.sum())
            self.features.fill(data.trajectories)
            self._pretraining = (0, 0)
            checkpoint()  # the first: the dataset is never collected twice
        f = self.config.features
        caps = update_cap(f)
        begun, first_updates = time.perf_counter(), self._pretraining[1]

        def epoch_done(epoch: int, updates: int, loss: float) -> None:
            self._pretraining = (epoch, updates)
            rate = (updates - first_updates) / max(time.perf_counter() - begun, 1e-9)
            on_phase(
                "pretraining",
                f"pre-training epoch {epoch}/{f.pretrain_epochs}{caps}  updates {updates:,}  loss {loss:.4f}  {rate:,.0f} updates/s",
                epoch,
                f.pretrain_epochs,
            )
            checkpoint()

        self.features.pretrain(*self._pretraining, on_epoch=epoch_done)
        if self._cache is not None:  # only whole pre-trainings; the steps so far are the dataset's
            self._cache.save(*key, Pretrained(self.features.state_dict(), int(self.counters["steps_features"])))
        self._end_pretraining(mark)

    def _random_dataset(self, backend: Backend, on_phase: PhaseCallback) -> EpisodeResults:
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

    def _end_pretraining(self, mark: float) -> None:
        self._restart_statistics()
        self.features_ready = True
        self._pretraining = None
        self.counters["wall_time"] += time.perf_counter() - mark
        self._save_generation_zero()  # over any epoch waiting in memory

    def run_generation(self, backend: Backend, sampled: Sampled | None = None) -> tuple[dict[str, Any], Sampled | None]:
        """One generation. `sampled` is this generation's evaluated population when the previous
        call already computed it; the return value is the next generation's, when computed here.

        When the extractor does not change between generations, the post-evaluation (and feature
        data) of generation t run in the same backend call as the samples of generation t+1, which
        depend only on the centre after tell and on the updated normaliser: workers never idle
        while a few post-evaluation episodes finish. Every episode depends on its own seed alone,
        so the numbers are those of running them one after the other.
        """
        started = time.perf_counter()
        t = self.es.generation + 1
        if sampled is None:
            sampled = self._sample(backend, [])[1]
        fitness = sampled.results.returns.reshape(len(sampled.population), self.config.eval.episodes).mean(axis=1)
        self.es.tell(fitness)
        r = sampled.results
        self.normalizer.update(r.input_sum.sum(axis=0), r.input_sumsq.sum(axis=0), r.input_count.sum())
        self.counters["steps_es"] += int(sampled.results.steps.sum())

        best = int(np.argmax(fitness))
        champion = self._agent(sampled.population[best], sampled.norm, 0.0, t)
        batches = [champion.episodes(self.post_seeds()), *self.features.centroid_batches(self.es.center, self._norm_arrays(), t)]
        prefetch = self.steps < self.config.run.steps and not self.features.continual
        if prefetch:
            results, upcoming = self._sample(backend, batches)
        else:
            results, upcoming = backend.evaluate_many(batches), None
        post = results[0]
        self.counters["steps_post"] += int(post.steps.sum())
        champion.fitness = float(post.returns.mean())
        if champion.fitness > self.best_post_fitness:
            self.best_post_fitness, self.best_generation = champion.fitness, t
            self.store.save_best(champion.to_arrays())

        def more(requests: list[tuple[int, int, int]]) -> list[EpisodeResults]:
            norm = self._norm_arrays()
            return backend.evaluate_many([self.features.centroid_batch(self.es.center, norm, t, *r) for r in requests])

        if self.features.continual and self.config.features.overlap:
            segments, steps = self.features.centroid_data(results[1:], more, t)
            learning = self.features.learn_in_background(segments, t)
            if self.steps + steps < self.config.run.steps:  # the next generation, with the extractor in use
                upcoming = self._sample(backend, [])[1]
            feature_metrics = learning.result()
        else:
            feature_metrics, steps = self.features.after_generation(results[1:], more, t)
        self.counters["steps_features"] += steps
        if self.features.continual:
            self._restart_statistics()

        self.counters["wall_time"] += time.perf_counter() - started
        row = {
            "generation": t,
            "steps": self.steps,
            **{k: self.counters[k] for k in ("steps_es", "steps_post", "steps_features")},
            "best_post_fitness": self.best_post_fitness,
            "gen_post_fitness": champion.fitness,
            "gen_best_fitness": float(fitness[best]),
            "gen_mean_fitness": float(fitness.mean()),
            "center_norm": float(np.linalg.norm(self.es.center)),
            **feature_metrics,
            "wall_time": self.counters["wall_time"],
        }
        if self.config.run.trace:
            self.store.save_trace(
                t, _trace(self._es_seeds(t), sampled.results, "es") | _trace(self.post_seeds(), post, "post")
            )
        self.store.append_metrics(row)
        if self._log is not None:  # before the checkpoint: a stop between them repeats the generation
            self._log.write(row)
        self._checkpoint(self.config.run.checkpoint_s)
        return row, upcoming

    def _checkpoint(self, every_s: float) -> None:
        """The state now, written if `every_s` seconds have passed since the last write and kept
        in memory otherwise (see `_deferred_checkpoints`); written at once outside of it (a
        generation run on its own). A resume drops the metrics rows past the checkpoint and
        computes them again."""
        state = self.state_dict()
        if not self._deferring or time.perf_counter() - self._saved_at >= every_s:
            self._save(state)
        else:
            self._unsaved = state

    def _save_generation_zero(self) -> None:
        """The checkpoint before the first generation, written now; the first generation's is
        written at once too."""
        self._save(self.state_dict())
        self._saved_at = -math.inf

    def _save(self, state: dict[str, dict[str, np.ndarray]]) -> None:
        self.store.save_checkpoint(state)
        self._unsaved, self._saved_at = None, time.perf_counter()

    def post_seeds(self) -> np.ndarray:
        """The post-evaluation seeds: the same every generation, so the best-so-far curve compares
        agents on equal terms."""
        return episode_seeds(self.config.run.seed, Purpose.POST_EPISODES, 0, self.config.eval.post_episodes)

    # -- helpers -----------------------------------------------------------------------------

    def _sample(self, backend: Backend, others: list[EpisodeBatch]) -> tuple[list[EpisodeResults], Sampled]:
        """Ask for the next population and evaluate it, in one backend call with `others`."""
        population = self.es.ask()
        norm = self._norm_arrays()
        *done, results = backend.evaluate_many([*others, self._sample_episodes(population, self.es.generation + 1, norm)])
        return done, Sampled(population, norm, results)

    def _restart_statistics(self) -> None:
        if self.buffer_statistics:
            self.normalizer.restart(*self.features.feature_sums())

    def _norm_arrays(self) -> Norm:
        """The (mean, 1/std) the workers apply, times policy.input_scale; raw × a scale is the
        same transform with mean 0 and 1/std the scale."""
        scale = self.config.policy.input_scale
        if self.normalizes:
            mean, inv_std = self.normalizer.transform_arrays()
            return (mean, inv_std * scale) if scale != 1.0 else (mean, inv_std)
        if scale != 1.0:
            return np.zeros(self.policy.n_inputs), np.full(self.policy.n_inputs, scale)
        return None, None

    def _sample_episodes(self, population: np.ndarray, t: int, norm: Norm) -> EpisodeBatch:
        """Each individual plays eval.episodes episodes, with the seeds of `_es_seeds`. A share
        `normalize_fraction` of the episodes collects input statistics."""
        c = self.config
        episodes = c.eval.episodes
        seeds = self._es_seeds(t)
        collect = np.zeros(seeds.size, dtype=bool)
        if self.normalizes and not self.buffer_statistics:
            collect = stream(c.run.seed, Purpose.NORMALIZATION, t).random(seeds.size) < c.policy.normalize_fraction
        return EpisodeBatch(
            np.repeat(population, episodes, axis=0),
            seeds,
            norm[0],
            norm[1],
            collect,
            extractor=self.features.weights(),
        )

    def _es_seeds(self, t: int) -> np.ndarray:
        """The seeds of generation t's samples, individual by individual: the two members of a
        mirrored pair play the same ones, so their difference in fitness is the perturbation's
        and not the episodes'; other strategies' members are independent draws, and play
        episodes of their own."""
        c = self.config
        episodes, pairs = c.eval.episodes, self.es.sample_size
        if not self.es.mirrored:
            return episode_seeds(c.run.seed, Purpose.ES_EPISODES, t, 2 * pairs * episodes)
        pair_seeds = episode_seeds(c.run.seed, Purpose.ES_EPISODES, t, pairs * episodes)
        return np.repeat(pair_seeds.reshape(pairs, 1, episodes), 2, axis=1).ravel()

    def _agent(self, params: np.ndarray, norm: Norm, fitness: float, generation: int) -> Agent:
        return Agent(
            env_id=self.config.env_id,
            condition=self.config.run.condition,
            hidden=self.config.policy.hidden,
            params=np.asarray(params),
            norm_mean=norm[0],
            norm_inv_std=norm[1],
            fitness=fitness,
            generation=generation,
            extractor=self.features.weights(),
        )


def _trace(seeds: np.ndarray, results: EpisodeResults, purpose: str) -> dict[str, np.ndarray]:
    return {f"{purpose}_seeds": seeds, f"{purpose}_returns": results.returns, f"{purpose}_steps": results.steps}
