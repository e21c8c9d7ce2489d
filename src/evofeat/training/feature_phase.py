"""The feature phase of a run (DESIGN §5): the initial random dataset, pre-training, and each
generation the extractor's MSE on fresh data of the centroid and, in `*` conditions, renewal of
`replace_fraction` of the buffer with that data followed by `continual_epochs` of training, and
how far that training moved the features (feature_drift, docs/design.md#feature-drift).

The Trainer asks a FeaturePhase for episode batches and hands back their trajectories; it never
branches on the condition itself. The centroid's data are planned and cut by training.centroid;
what pre-training leaves can be kept in a features.cache.PretrainedCache.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, Protocol

import numpy as np

from evofeat.config import Condition, FeaturesSection
from evofeat.errors import EvofeatError
from evofeat.features.buffer import EpisodeBuffer
from evofeat.features.extractors import EXTRACTORS, EpochCallback, ExtractorSettings
from evofeat.nets.feature_kernels import ExtractorWeights, make_kernel
from evofeat.rollout.batch import EpisodeBatch, Trajectory
from evofeat.rundir.store import FEATURE_COLUMNS
from evofeat.seeding import Purpose, episode_seeds, stream

IN_USE, IN_USE_VERSION = "extractor_in_use", "_version"  # checkpoint keys of features.overlap's lagging weights
PROBE_STEPS = 256  # feature_drift is measured on the first this many steps of the random dataset
PROBE = "drift_probe"  # checkpoint key of those steps
State = dict[str, dict[str, np.ndarray]]


class Background:
    """A call running in a daemon thread (a stop must not wait for it); `result()` waits for it
    and raises what it raised."""

    def __init__(self, call: Callable[[], Any]) -> None:
        self._outcome: tuple[bool, Any] | None = None

        def run() -> None:
            try:
                self._outcome = (True, call())
            except BaseException as err:  # noqa: BLE001 - handed to the caller of result()
                self._outcome = (False, err)

        self._thread = threading.Thread(target=run, name="evofeat-feature-training", daemon=True)
        self._thread.start()

    def result(self) -> Any:
        while self._thread.is_alive():
            self._thread.join(1.0)  # in slices: Ctrl-C reaches the main thread at once
        done, value = self._outcome
        if not done:
            raise value
        return value


class FeaturePhase(Protocol):
    """What the Trainer asks of a condition's features, extractor or none."""

    continual: bool  # trains during evolution (the * conditions)
    needs_pretraining: bool

    @property
    def feature_dim(self) -> int:
        """The policy's input size."""

    @property
    def needed(self) -> int:
        """Transitions of the centroid's behaviour wanted each generation (0: none)."""

    def weights(self) -> ExtractorWeights | None:
        """What the workers run before the policy (None: the observation itself)."""

    def random_batch(self) -> EpisodeBatch:
        """The random-action episodes of the initial dataset."""

    def fill(self, trajectories: list[Trajectory]) -> None:
        """The initial dataset into the buffer."""

    def pretrain(self, start_epoch: int = 0, updates_done: int = 0, on_epoch: EpochCallback | None = None) -> None:
        """Pre-training on the filled buffer."""

    def learn(self, segments: list[Trajectory], generation: int) -> dict[str, float]:
        """The generation's feature metrics (the FEATURE_COLUMNS), after learning from `segments`."""

    def learn_in_background(self, segments: list[Trajectory], generation: int) -> Background:
        """`learn` while the driver goes on (features.overlap)."""

    def feature_sums(self) -> tuple[np.ndarray, np.ndarray, int]:
        """Sums, sums of squares and count of the features over the buffer (policy.input = buffer)."""

    def state_dict(self) -> State: ...

    def load_state_dict(self, state: State) -> None: ...


class NoFeatures:
    """EtE's feature phase: the policy sees the observation; nothing to pre-train, collect or learn."""

    continual = False
    needs_pretraining = False
    needed = 0

    def __init__(self, obs_dim: int) -> None:
        self.feature_dim = obs_dim

    def weights(self) -> None:
        return None

    def random_batch(self) -> EpisodeBatch:
        return EpisodeBatch(params=np.zeros((0, 0)), seeds=np.zeros(0, dtype=np.int64), random_actions=True, record=True)

    def fill(self, trajectories: list[Trajectory]) -> None:
        pass

    def pretrain(self, start_epoch: int = 0, updates_done: int = 0, on_epoch: EpochCallback | None = None) -> None:
        pass

    def learn(self, segments: list[Trajectory], generation: int) -> dict[str, float]:
        return {name: float("nan") for name in FEATURE_COLUMNS}

    def learn_in_background(self, segments: list[Trajectory], generation: int) -> Background:
        return Background(lambda: self.learn(segments, generation))

    def feature_sums(self) -> tuple[np.ndarray, np.ndarray, int]:
        raise EvofeatError("policy.input = buffer needs an extractor's buffer; EtE has none: use raw or running")

    def state_dict(self) -> State:
        return {}

    def load_state_dict(self, state: State) -> None:
        pass


def feature_phase(condition: Condition, settings: FeaturesSection, obs_dim: int, act_dim: int, seed: int) -> FeaturePhase:
    """The condition's feature phase: FeatureLearning for an extractor, NoFeatures for EtE."""
    if not condition.uses_extractor:
        return NoFeatures(obs_dim)
    return FeatureLearning(condition, settings, obs_dim, act_dim, seed)


class FeatureLearning:
    """Extractor + buffer + the schedule by which they learn."""

    needs_pretraining = True

    def __init__(self, condition: Condition, settings: FeaturesSection, obs_dim: int, act_dim: int, seed: int) -> None:
        self.settings = settings
        self.seed = seed
        self.continual = condition.continual
        self.extractor = EXTRACTORS[condition.kind](
            obs_dim,
            act_dim,
            ExtractorSettings.of(settings),
            seed=int(np.random.SeedSequence([seed, int(Purpose.FEATURE_INIT)]).generate_state(1)[0]),
        )
        self.buffer = EpisodeBuffer()
        self._frozen_buffer_mse: float | None = None
        # features.overlap: the weights the policy sees, one training phase behind the extractor
        self._in_use: ExtractorWeights | None = None
        self._probe: list[Trajectory] = []  # the fixed steps feature_drift compares versions on
        self._probe_features: np.ndarray | None = None  # the current extractor's features of them

    @property
    def feature_dim(self) -> int:
        return self.extractor.feature_dim

    def weights(self) -> ExtractorWeights:
        """The extractor the policy sees: the current one, or with features.overlap the one from
        before the training phase under way or last done."""
        return self._in_use if self._in_use is not None else self.extractor.export()

    @property
    def needed(self) -> int:
        """Transitions of policy data per generation: `replace_fraction` of the buffer."""
        return max(1, round(self.settings.replace_fraction * (self.buffer.capacity or 0)))

    # -- before evolution ------------------------------------------------------------------------

    def random_batch(self) -> EpisodeBatch:
        n = self.settings.random_episodes
        return EpisodeBatch(
            params=np.zeros((n, 0)),
            seeds=episode_seeds(self.seed, Purpose.RANDOM_EPISODES, 0, n),
            random_actions=True,
            record=True,
        )

    def fill(self, trajectories: list[Trajectory]) -> None:
        """Fill the buffer with the random dataset and fix its capacity and standardisation."""
        for obs, actions in trajectories:
            self.buffer.add(obs, actions)
        self.buffer.freeze_capacity()
        self.extractor.set_standardization(self.buffer.all_observations())
        self._probe = _first_steps(trajectories, PROBE_STEPS)

    def pretrain(self, start_epoch: int = 0, updates_done: int = 0, on_epoch: EpochCallback | None = None) -> None:
        """Pre-train on the filled buffer, from `start_epoch` when resumed (on_epoch reports)."""
        s = self.settings
        rng = stream(self.seed, Purpose.FEATURE_TRAINING, 0)
        self.extractor.fit(self.buffer, s.pretrain_epochs, s.pretrain_max_updates, rng, start_epoch, updates_done, on_epoch)

    # -- every generation ------------------------------------------------------------------------

    def learn_in_background(self, segments: list[Trajectory], generation: int) -> Background:
        """features.overlap: `learn` in a thread, while the policy keeps the extractor as it is
        now. torch and numpy's matrix products let go of the interpreter lock, so the thread trains
        while the driver hands out the next generation's episodes. The numbers do not depend on
        the timing: the thread alone touches the model and the buffer until `result()`."""
        self._in_use = self.extractor.export()
        return Background(lambda: self.learn(segments, generation))

    def learn(self, segments: list[Trajectory], generation: int) -> dict[str, float]:
        """MSE on the centroid's fresh data, then (in * conditions) renew the buffer and train."""
        fresh = EpisodeBuffer()
        for obs, actions in segments:
            fresh.add(obs, actions)
        mse_policy = self.extractor.mse(fresh)
        train_time, drift = 0.0, 0.0
        if self.continual:
            before = self._probed()
            for obs, actions in fresh.episodes:
                self.buffer.add(obs, actions)
            train_time = self._train(self.settings.continual_epochs, self.settings.continual_max_updates, generation)
            self._probe_features = None
            drift = float(np.mean((self._probed() - before) ** 2)) if self._probe else float("nan")
        return {
            "feature_mse_policy": mse_policy,
            "feature_mse_buffer": self._buffer_mse(generation),
            "feature_train_time": train_time,
            "feature_drift": drift,
        }

    def _probed(self) -> np.ndarray:
        """The current extractor's features of the probe's steps, computed once per version (a
        resumed run computes them anew from the checkpointed extractor, so the numbers do not
        depend on where it stopped). Empty without a probe: a checkpoint written before the probe
        existed has none, and its feature_drift is NaN."""
        if self._probe_features is None:
            blocks = list(self._lockstep_features(self.extractor.export(), self._probe)) if self._probe else []
            self._probe_features = np.concatenate(blocks) if blocks else np.empty((0, self.feature_dim))
        return self._probe_features

    def _buffer_mse(self, generation: int) -> float:
        """Without *, buffer and extractor never change: one estimate (on the subset of generation 0,
        so a resumed run recomputes the same number) serves every generation."""
        if self.continual:
            return self.extractor.mse(
                self.buffer, self.settings.mse_buffer_samples, stream(self.seed, Purpose.FEATURE_MSE, generation)
            )
        if self._frozen_buffer_mse is None:
            self._frozen_buffer_mse = self.extractor.mse(
                self.buffer, self.settings.mse_buffer_samples, stream(self.seed, Purpose.FEATURE_MSE, 0)
            )
        return self._frozen_buffer_mse

    def _train(self, epochs: int, max_updates: int | None, generation: int) -> float:
        started = time.perf_counter()
        self.extractor.fit(self.buffer, epochs, max_updates, stream(self.seed, Purpose.FEATURE_TRAINING, generation))
        return time.perf_counter() - started

    def feature_sums(self) -> tuple[np.ndarray, np.ndarray, int]:
        """Sum and sum of squares of the features the extractor now in use gives at every step of
        the buffer, and their count: input statistics that belong to one extractor version."""
        total = np.zeros(self.feature_dim)
        total_sq = np.zeros(self.feature_dim)
        for x in self._lockstep_features(self.weights(), self.buffer.episodes):
            total += x.sum(axis=0)
            total_sq += (x**2).sum(axis=0)
        return total, total_sq, sum(len(a) for _, a in self.buffer.episodes)

    @staticmethod
    def _lockstep_features(weights: ExtractorWeights, episodes: list[Trajectory]) -> Iterator[np.ndarray]:
        """The features `weights` give at every step of `episodes`, one block per time step (the
        rows still alive at it). The episodes run in lockstep through the workers' kernel, so the
        features are the ones a policy would see, LSTM state and window included. Only the rows
        still alive are computed: the kernels' products are row by row, so a row's features do not
        depend on which others run beside it, and a buffer of segments and short episodes would
        otherwise pay for its longest at every row."""
        kernel = make_kernel(weights, episodes[0][0].shape[1])
        lengths = np.array([len(a) for _, a in episodes])
        longest = int(lengths.max())
        obs = np.stack([np.pad(o[:-1], ((0, longest - len(a)), (0, 0))) for o, a in episodes]).astype(np.float64)
        actions = np.stack([np.pad(a, ((0, longest - len(a)), (0, 0))) for _, a in episodes]).astype(np.float64)
        kernel.start(obs[:, 0])
        for t in range(longest):
            alive = np.flatnonzero(t < lengths)
            yield kernel.features(alive, obs[alive, t])
            kernel.acted(alive, actions[alive, t])

    # -- checkpoint ------------------------------------------------------------------------------

    def state_dict(self) -> State:
        state = {"extractor": self.extractor.state_dict(), "buffer": self.buffer.state_dict()}
        if self._probe:
            state[PROBE] = {f"{part}{i}": array for i, (obs, actions) in enumerate(self._probe) for part, array in (("obs", obs), ("actions", actions))}
        if self._in_use is not None:
            state[IN_USE] = {**self._in_use.arrays, IN_USE_VERSION: np.array(self._in_use.version)}
        return state

    def load_state_dict(self, state: State) -> None:
        self.extractor.load_state_dict(state["extractor"])
        self.buffer.load_state_dict(state["buffer"])
        probe = state.get(PROBE, {})
        self._probe = [(np.array(probe[f"obs{i}"]), np.array(probe[f"actions{i}"])) for i in range(len(probe) // 2)]
        self._probe_features = None
        self._in_use = None
        if IN_USE in state:
            arrays = {k: np.array(v) for k, v in state[IN_USE].items() if k != IN_USE_VERSION}
            self._in_use = ExtractorWeights(self.extractor.kind, arrays, int(state[IN_USE][IN_USE_VERSION]))


def _first_steps(trajectories: list[Trajectory], steps: int) -> list[Trajectory]:
    """The episodes' first `steps` transitions in order, the last episode cut short, in float32:
    the probe rides in every checkpoint, and a diagnostic needs no more digits."""
    taken: list[Trajectory] = []
    for obs, actions in trajectories:
        n = min(len(actions), steps - sum(len(a) for _, a in taken))
        if n <= 0:
            break
        taken.append((obs[: n + 1].astype(np.float32), actions[:n].astype(np.float32)))
    return taken
