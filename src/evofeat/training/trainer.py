"""The generation loop (DESIGN §1; the paper's section 3): ask, evaluate, tell, post-evaluate,
(collect the centroid's data, train the features), record.

The Trainer is the only place where the strategy, the evaluator, the feature phase and the run
store meet; each is usable alone. All randomness comes from streams named by (run seed, purpose,
generation), so a resumed run recomputes exactly what an uninterrupted run would have.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from evofeat.agent import Agent
from evofeat.config import Config
from evofeat.es import make_strategy
from evofeat.features.cache import PretrainedCache
from evofeat.nets import MLPPolicy
from evofeat.rollout import Backend, EpisodeBatch, EpisodeResults, make_backend
from evofeat.rundir.store import RunStore
from evofeat.seeding import Purpose, episode_seeds, stream
from evofeat.training import budget
from evofeat.training.centroid import CentroidSampler
from evofeat.training.checkpoints import Checkpoints, State, check_resumable, recorded_settings, refuse_lost_checkpoint
from evofeat.training.feature_phase import feature_phase
from evofeat.training.policy_input import PolicyInput
from evofeat.training.population import EvaluatedPopulation, population_batch, sample_seeds
from evofeat.training.preflight import check_runnable, evaluator_spec, set_threads
from evofeat.training.pretraining import PhaseCallback, Pretraining
from evofeat.training.tb_log import TensorBoardLog

GenerationCallback = Callable[[dict[str, Any]], Any]  # returns False to stop after this generation


class Trainer:
    """One run: one environment × one condition × one seed, resumable from its run directory."""

    def __init__(
        self, config: Config, store: RunStore, backend: Backend | None = None, cache: PretrainedCache | None = None
    ) -> None:
        self.config = c = config.resolved()
        self.store = store
        obs_dim, act_dim = check_runnable(c)
        if c.condition.uses_extractor:
            set_threads(c.features)
        self.features = feature_phase(c.condition, c.features, obs_dim, act_dim, c.run.seed)
        self.policy = MLPPolicy(self.features.feature_dim, act_dim, c.policy.hidden)
        initial = self.policy.initial_params(stream(c.run.seed, Purpose.INIT), c.policy.init)
        self.es = make_strategy(c.es.strategy, initial, seed=c.run.seed, **c.es.settings())
        self.input = PolicyInput(c.policy, self.policy.n_inputs, c.run.seed)
        self.tally = budget.Tally(c.run)
        self.counters = self.tally.counters
        self.features_ready = not self.features.needs_pretraining
        self.pretraining = Pretraining(c, self.features, self.counters, cache)
        self.checkpoints = Checkpoints(store)
        self._backend = backend
        self._centroid: CentroidSampler | None = None
        self._log: TensorBoardLog | None = None  # open while run() runs, with log.tensorboard
        if store.has_checkpoint():
            self._load(store.load_checkpoint())
        else:
            refuse_lost_checkpoint(store)

    # -- where the run stands ----------------------------------------------------------------

    @property
    def steps(self) -> int:
        return self.tally.steps

    @property
    def pretrained_epochs(self) -> int | None:
        """Epochs done of a pre-training checkpointed before its end, or None."""
        progress = self.pretraining.progress
        return None if progress is None else progress[0]

    @property
    def finished(self) -> bool:
        """The budget is spent or an early-stop rule ended the run, and at least one generation ran
        (a random dataset larger than the budget would otherwise leave a run without an agent)."""
        return self.features_ready and self.es.generation >= 1 and self.tally.spent

    def state_dict(self) -> State:
        """A snapshot: every part's arrays are its own, so it can wait in memory to be written."""
        state = {
            "es": self.es.state_dict(),
            "normalizer": self.input.normalizer.state_dict(),
            "trainer": self.tally.state_dict(),
            "run": recorded_settings(self.config),
        }
        state.update(self.features.state_dict())
        if self.pretraining.progress is not None:
            epoch, updates = self.pretraining.progress
            state["pretraining"] = {"epoch": np.array(epoch), "updates": np.array(updates)}
        return state

    def _load(self, state: State) -> None:
        check_resumable(self.store, state, self.config)
        self.es.load_state_dict(state["es"])
        self.input.normalizer.load_state_dict(state["normalizer"])
        rows = [r for r in self.store.read_metrics() if r["generation"] <= self.es.generation]
        self.tally.load_state_dict(state["trainer"], rows, self.store.load_early_stop(), self.es.generation)
        self.features.load_state_dict(state)
        if "pretraining" in state:
            self.pretraining.progress = (int(state["pretraining"]["epoch"]), int(state["pretraining"]["updates"]))
        else:
            self.features_ready = True
        self.store.truncate_metrics(self.es.generation)

    # -- the loop ----------------------------------------------------------------------------

    def run(self, on_generation: GenerationCallback | None = None, on_phase: PhaseCallback | None = None) -> None:
        """Train to the budget or an early stop. `on_generation(row)` follows each generation and
        returning False stops after it, checkpointed (a resume gives the numbers of a run that never
        stopped); `on_phase(phase, text, done, total)` reports the random dataset ('dataset',
        episodes) and pre-training ('pretraining', epochs) while they run."""
        p = self.config.parallel
        backend = self._backend or make_backend(
            p.backend, evaluator_spec(self.config), int(p.workers), p.ray_address, p.lost_workers_timeout_s
        )
        if self.config.log.tensorboard:
            self._log = TensorBoardLog(self.store.path, self.steps)
        try:
            with self.checkpoints.deferred():
                if not self.features_ready:
                    self.pretrain(backend, on_phase or (lambda *args: None))
                elif not self.store.has_checkpoint():  # metrics.csv never has rows without one
                    self.checkpoints.save_first(self.state_dict())
                evaluated = None
                while not self.finished:
                    row, evaluated = self.run_generation(backend, evaluated)
                    self.tally.check_stop_rules(self.es.generation)
                    if on_generation is not None and on_generation(row) is False:
                        break
            stop = self.tally.early_stop
            if stop is not None and stop["generation"] == self.es.generation:
                self.store.save_early_stop(stop)  # after the checkpoint it describes
        finally:
            if self._log is not None:
                self._log.close()
                self._log = None
            if self._backend is None:
                backend.close()

    def pretrain(self, backend: Backend, on_phase: PhaseCallback) -> None:
        """The random dataset and pre-training (training.pretraining), checkpointed as generation 0."""
        with self.checkpoints.deferred():
            mark = self.pretraining.run(backend, on_phase, lambda: self._checkpoint(self.config.run.pretrain_checkpoint_s))
            self.input.restart(self.features)
            self.features_ready = True
            self.pretraining.progress = None
            self.counters["wall_time"] += time.perf_counter() - mark
            self.checkpoints.save_first(self.state_dict())  # over any epoch waiting in memory

    def run_generation(
        self, backend: Backend, evaluated: EvaluatedPopulation | None = None
    ) -> tuple[dict[str, Any], EvaluatedPopulation | None]:
        """One generation. `evaluated` is this generation's population when the previous call
        already evaluated it; the return value is the next generation's, when evaluated here.

        When the extractor does not change between generations, the post-evaluation (and feature
        data) of generation t run in the same backend call as the samples of generation t+1, which
        depend only on the centre after tell and on the updated normaliser: workers never idle
        while a few post-evaluation episodes finish. Every episode depends on its own seed alone,
        so the numbers are those of running them one after the other.
        """
        started = time.perf_counter()
        t = self.es.generation + 1
        evaluated = evaluated or self._evaluate_population(backend, [])[1]
        fitness = self._tell(evaluated)
        champion, post, centroid, upcoming = self._post_evaluate(backend, evaluated, fitness, t)
        feature_metrics, upcoming = self._learn_features(backend, centroid, upcoming, t)
        self.counters["wall_time"] += time.perf_counter() - started
        row = self._record(t, evaluated, fitness, champion, post, feature_metrics)
        return row, upcoming

    def _tell(self, evaluated: EvaluatedPopulation) -> np.ndarray:
        """Each individual's fitness (its mean return) to the strategy; its inputs to the statistics."""
        results = evaluated.results
        fitness = results.returns.reshape(len(evaluated.population), self.config.eval.episodes).mean(axis=1)
        self.es.tell(fitness)
        self.input.update(results)
        self.counters["steps_es"] += int(results.steps.sum())
        return fitness

    def _post_evaluate(self, backend: Backend, evaluated: EvaluatedPopulation, fitness: np.ndarray, t: int):
        """The generation's best individual on the post-evaluation seeds, with the centroid's
        first episodes and, when the extractor stays as it is, the next generation's samples."""
        best = int(np.argmax(fitness))
        champion = self._agent(evaluated.population[best], evaluated.norm, t)
        centroid = self._centroid_sampler(backend)
        batches = [champion.episodes(self.post_seeds()), *centroid.first_batches(self.es.center, self.input.arrays(), t)]
        if self.steps < self.config.run.steps and not self.features.continual:
            results, upcoming = self._evaluate_population(backend, batches)
        else:
            results, upcoming = backend.evaluate_many(batches), None
        post = results[0]
        self.counters["steps_post"] += int(post.steps.sum())
        champion.fitness = float(post.returns.mean())
        if self.tally.improved(champion.fitness, t):
            self.store.save_best(champion.to_arrays())
        return champion, post, results[1:], upcoming

    def _learn_features(self, backend: Backend, centroid_results: list[EpisodeResults], upcoming, t: int):
        """The centroid's data and the feature metrics (learning first, in * conditions); with
        features.overlap the learning runs while the next generation is evaluated."""
        segments, steps = self._centroid_sampler(backend).collect(centroid_results, t)
        if self.features.continual and self.config.features.overlap:
            learning = self.features.learn_in_background(segments, t)
            if self.steps + steps < self.config.run.steps:  # the next generation, with the extractor in use
                upcoming = self._evaluate_population(backend, [])[1]
            metrics = learning.result()
        else:
            metrics = self.features.learn(segments, t)
        self.counters["steps_features"] += steps
        if self.features.continual:
            self.input.restart(self.features)
        return metrics, upcoming

    def _record(
        self, t: int, evaluated: EvaluatedPopulation, fitness: np.ndarray, champion: Agent, post: EpisodeResults,
        feature_metrics: dict[str, float],
    ) -> dict[str, Any]:
        """The generation's row of metrics.csv (and TensorBoard), its trace, then its checkpoint."""
        row = {
            "generation": t,
            "steps": self.steps,
            **{k: self.counters[k] for k in budget.COUNTERS},
            "best_post_fitness": self.tally.best_post_fitness,
            "gen_post_fitness": champion.fitness,
            "gen_best_fitness": float(fitness.max()),
            "gen_mean_fitness": float(fitness.mean()),
            "center_norm": float(np.linalg.norm(self.es.center)),
            **feature_metrics,
            "wall_time": self.counters["wall_time"],
        }
        if self.config.run.trace:
            seeds = sample_seeds(self.es, self.config.run.seed, t, self.config.eval.episodes)
            self.store.save_trace(t, _trace(seeds, evaluated.results, "es") | _trace(self.post_seeds(), post, "post"))
        self.store.append_metrics(row)
        if self._log is not None:  # before the checkpoint: a stop between them repeats the generation
            self._log.write(row)
        self._checkpoint(self.config.run.checkpoint_s)
        return row

    def _checkpoint(self, every_s: float) -> None:
        self.checkpoints.offer(self.state_dict(), every_s)

    def post_seeds(self) -> np.ndarray:
        """The post-evaluation seeds: the same every generation, so the best-so-far curve compares
        agents on equal terms."""
        return episode_seeds(self.config.run.seed, Purpose.POST_EPISODES, 0, self.config.eval.post_episodes)

    def _evaluate_population(
        self, backend: Backend, others: list[EpisodeBatch]
    ) -> tuple[list[EpisodeResults], EvaluatedPopulation]:
        """Ask for the next population and evaluate it, in one backend call with `others`."""
        population, norm, t = self.es.ask(), self.input.arrays(), self.es.generation + 1
        seeds = sample_seeds(self.es, self.config.run.seed, t, self.config.eval.episodes)
        batch = population_batch(population, seeds, norm, self.input.collecting(t, seeds.size), self.features.weights())
        *done, results = backend.evaluate_many([*others, batch])
        return done, EvaluatedPopulation(population, norm, results)

    def _centroid_sampler(self, backend: Backend) -> CentroidSampler:
        if self._centroid is None or self._centroid.backend is not backend:
            self._centroid = CentroidSampler(self.features, self.config.features.segment_steps, self.config.run.seed, backend)
        return self._centroid

    def _agent(self, params: np.ndarray, norm, generation: int) -> Agent:
        c = self.config
        return Agent(
            env_id=c.env_id, condition=c.run.condition, hidden=c.policy.hidden, params=np.asarray(params),
            norm_mean=norm[0], norm_inv_std=norm[1], fitness=0.0, generation=generation, extractor=self.features.weights(),
        )


def _trace(seeds: np.ndarray, results: EpisodeResults, purpose: str) -> dict[str, np.ndarray]:
    return {f"{purpose}_seeds": seeds, f"{purpose}_returns": results.returns, f"{purpose}_steps": results.steps}
