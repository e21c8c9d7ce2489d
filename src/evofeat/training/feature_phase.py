"""The feature phase of a run (DESIGN §5): the initial random dataset, pre-training, and each
generation the extractor's MSE on fresh data of the centroid and, in `*` conditions, renewal of
`replace_fraction` of the buffer with that data followed by `continual_epochs` of training.

The Trainer asks this object for episode batches and hands back their trajectories; it never
branches on the condition itself. What pre-training leaves can be kept in a PretrainedCache and
shared by a condition and its `*` twin, which differ only after pre-training.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from evofeat.config import Condition, FeaturesSection, differences, fingerprint
from evofeat.errors import EvofeatError
from evofeat.features.buffer import EpisodeBuffer
from evofeat.features.extractors import EXTRACTORS, EpochCallback, ExtractorSettings
from evofeat.nets.feature_kernels import ExtractorWeights, make_kernel
from evofeat.rollout.lockstep import EpisodeBatch, EpisodeResults
from evofeat.rundir.arrays import flatten, nest
from evofeat.rundir.store import FEATURE_COLUMNS, load_npz, save_npz_atomic
from evofeat.seeding import Purpose, episode_seeds, stream

Trajectory = tuple[np.ndarray, np.ndarray]
Request = tuple[int, int, int]  # centroid episodes start..stop of a round: (round, start, stop)
MSE_BUFFER_SAMPLES = 2048  # feature_mse_buffer is estimated on this many samples of the buffer
IN_USE, IN_USE_VERSION = "extractor_in_use", "_version"  # checkpoint keys of features.overlap's lagging weights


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


class NoFeatures:
    """EtE's feature phase: the policy sees the observation; nothing to pre-train, collect or learn."""

    continual = False
    needs_pretraining = False

    def __init__(self, obs_dim: int) -> None:
        self.feature_dim = obs_dim

    def weights(self) -> None:
        return None

    def centroid_batches(self, center: np.ndarray, norm, generation: int) -> list[EpisodeBatch]:
        return []

    def after_generation(self, first: list[EpisodeResults], more, generation: int) -> tuple[dict[str, float], int]:
        return {name: float("nan") for name in FEATURE_COLUMNS}, 0

    def state_dict(self) -> dict[str, dict[str, np.ndarray]]:
        return {}

    def load_state_dict(self, state: dict[str, dict[str, np.ndarray]]) -> None:
        pass


def feature_phase(condition: Condition, settings: FeaturesSection, obs_dim: int, act_dim: int, seed: int):
    """The condition's feature phase: FeatureLearning for an extractor, NoFeatures for EtE."""
    if not condition.uses_extractor:
        return NoFeatures(obs_dim)
    return FeatureLearning(condition, settings, obs_dim, act_dim, seed)


class FeatureLearning:
    """Extractor + buffer + the schedule by which they learn."""

    needs_pretraining = True

    def __init__(self, condition: Condition, settings: FeaturesSection, obs_dim: int, act_dim: int, seed: int) -> None:
        # torch's float reductions give other last bits with other thread counts, so the count is a
        # setting rather than the machine's cores; one thread is also the fastest at these sizes
        # (two threads on busy cores made an update many times slower). numpy's BLAS, which the
        # StS/FStS updates use, gets the same count: with several runs at once its default of one
        # thread per core made a grid of StS* runs slower than one run at a time
        # (docs/benchmarks.md#extractor-threads, #runs-at-once).
        torch.set_num_threads(settings.threads)
        threadpool_limits(limits=settings.threads, user_api="blas")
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
        # transitions a centroid episode gave lately, to plan rounds ahead (a whole segment until
        # some have run: rounds are then planned one at a time); it changes work, never numbers
        self._per_episode = float(settings.segment_steps)
        self._ahead: list[Request] = []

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

    def pretrain(self, start_epoch: int = 0, updates_done: int = 0, on_epoch: EpochCallback | None = None) -> None:
        """Pre-train on the filled buffer, from `start_epoch` when resumed (on_epoch reports)."""
        s = self.settings
        rng = stream(self.seed, Purpose.FEATURE_TRAINING, 0)
        self.extractor.fit(self.buffer, s.pretrain_epochs, s.pretrain_max_updates, rng, start_epoch, updates_done, on_epoch)

    # -- every generation ------------------------------------------------------------------------

    def round_count(self, remaining: int) -> int:
        """Episodes in a round of centroid episodes that must still yield `remaining` transitions:
        enough if each gives a whole segment."""
        return max(1, math.ceil(remaining / self.settings.segment_steps))

    def centroid_batch(self, center: np.ndarray, norm, generation: int, round_: int, start: int, stop: int) -> EpisodeBatch:
        """Episodes start..stop of a round of whole centroid episodes (up to eval.max_steps); an
        episode's seed depends on its round and place in it, not on how many are asked for."""
        seeds = episode_seeds(self.seed, Purpose.FEATURE_EPISODES, generation * 1000 + round_, stop)[start:]
        return EpisodeBatch(
            params=np.broadcast_to(center, (len(seeds), center.size)),
            seeds=seeds,
            norm_mean=norm[0],
            norm_inv_std=norm[1],
            extractor=self.weights(),
            record=True,
        )

    def plan_rounds(self, round_: int, left: int, have: dict[int, int]) -> list[Request]:
        """(round, start, stop) of the centroid episodes still to run if, from `round_` on, each
        gives as many transitions as the last ones did and `left` are wanted; `have` says how many
        of a round's first episodes have run.

        Short episodes would otherwise need round after round, each a backend call with a few
        episodes and every worker but one idle (5 rounds a generation early in a walker's run).
        Planned ahead, the rounds run together, mostly in the generation's own call. An episode
        planned but not needed is left out of the data and the step counts, so the numbers are
        those of rounds run one after another; one planned too few costs a further call."""
        requests = []
        while left > 0:
            count = self.round_count(left)
            if have.get(round_, 0) < count:
                requests.append((round_, have.get(round_, 0), count))
            left -= count * self._per_episode
            round_ += 1
        return requests

    def centroid_data(
        self, first: list[EpisodeResults], more: Callable[[list[Request]], list[EpisodeResults]], generation: int
    ) -> tuple[list[Trajectory], int]:
        """This generation's segments of the centroid's behaviour and the environment steps they cost.

        One segment of `segment_steps` transitions per whole episode, at an offset drawn uniformly
        over the episode from the run's stream (the authors' `rollout_experience`); an episode
        shorter than a segment goes in whole, and the last segment is cut to what is still needed.
        Round r has `round_count` episodes for what rounds 0..r-1 left to fill. `first` holds the
        results of the requests `centroid_batches` planned; `more(requests)` runs further ones."""
        planned, self._ahead = self._ahead, []
        if len(first) != len(planned):
            raise ValueError(f"{len(first)} results for the {len(planned)} centroid rounds centroid_batches planned")
        got = {round_: results for (round_, _, _), results in zip(planned, first)}
        segments: list[Trajectory] = []
        steps, round_, left, gave = 0, 0, self.needed, []
        while True:
            count = self.round_count(left)
            have = got.get(round_)
            if have is None or len(have.steps) < count:
                if gave:
                    self._per_episode = float(np.mean(gave))
                known = {r: len(results.steps) for r, results in got.items()}
                requests = self.plan_rounds(round_, left, known)
                for (r, start, _), results in zip(requests, more(requests)):
                    got[r] = results if start == 0 else EpisodeResults.concatenate([got[r], results])
                have = got[round_]
            rng = stream(self.seed, Purpose.FEATURE_SEGMENTS, generation * 1000 + round_)
            steps += int(have.steps[:count].sum())
            for obs, actions in have.trajectories[:count]:
                gave.append(min(self.settings.segment_steps, len(actions)))
                if left <= 0:
                    continue
                n = min(self.settings.segment_steps, len(actions), left)
                begin = int(rng.integers(0, len(actions) - n + 1))
                segments.append((obs[begin : begin + n + 1], actions[begin : begin + n]))
                left -= n
            if left <= 0:
                self._per_episode = float(np.mean(gave))
                return segments, steps
            round_ += 1

    def centroid_batches(self, center: np.ndarray, norm, generation: int) -> list[EpisodeBatch]:
        """This generation's centroid episodes to run with its post-evaluation: round 0 and the
        rounds that episodes as long as the last generation's would need (`plan_rounds`)."""
        self._ahead = self.plan_rounds(0, self.needed, {})
        return [self.centroid_batch(center, norm, generation, *request) for request in self._ahead]

    def after_generation(
        self, first: list[EpisodeResults], more: Callable[[list[Request]], list[EpisodeResults]], generation: int
    ) -> tuple[dict[str, float], int]:
        """The generation's feature metrics (learning first, in * conditions) and the environment
        steps its centroid episodes cost; `first` and `more` as in centroid_data."""
        segments, steps = self.centroid_data(first, more, generation)
        return self.learn(segments, generation), steps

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
        train_time = 0.0
        if self.continual:
            for obs, actions in fresh.episodes:
                self.buffer.add(obs, actions)
            train_time = self._train(self.settings.continual_epochs, self.settings.continual_max_updates, generation)
        return {
            "feature_mse_policy": mse_policy,
            "feature_mse_buffer": self._buffer_mse(generation),
            "feature_train_time": train_time,
        }

    def _buffer_mse(self, generation: int) -> float:
        """Without *, buffer and extractor never change: one estimate (on the subset of generation 0,
        so a resumed run recomputes the same number) serves every generation."""
        if self.continual:
            return self.extractor.mse(self.buffer, MSE_BUFFER_SAMPLES, stream(self.seed, Purpose.FEATURE_MSE, generation))
        if self._frozen_buffer_mse is None:
            self._frozen_buffer_mse = self.extractor.mse(self.buffer, MSE_BUFFER_SAMPLES, stream(self.seed, Purpose.FEATURE_MSE, 0))
        return self._frozen_buffer_mse

    def _train(self, epochs: int, max_updates: int | None, generation: int) -> float:
        started = time.perf_counter()
        self.extractor.fit(self.buffer, epochs, max_updates, stream(self.seed, Purpose.FEATURE_TRAINING, generation))
        return time.perf_counter() - started

    def feature_sums(self) -> tuple[np.ndarray, np.ndarray, int]:
        """Sum and sum of squares of the features the extractor now in use gives at every step of
        the buffer, and their count: input statistics that belong to one extractor version.

        The buffer's episodes run in lockstep through the workers' kernel (so the features are the
        ones a policy would see, LSTM state and window included); rows past their end are fed their
        last observation and left out of the sums."""
        kernel = make_kernel(self.weights(), self.buffer.episodes[0][0].shape[1])
        lengths = np.array([len(a) for _, a in self.buffer.episodes])
        longest = int(lengths.max())
        obs = np.stack([np.pad(o[:-1], ((0, longest - len(a)), (0, 0)), mode="edge") for o, a in self.buffer.episodes])
        actions = np.stack([np.pad(a, ((0, longest - len(a)), (0, 0)), mode="edge") for _, a in self.buffer.episodes])
        rows = np.arange(len(lengths))
        total = np.zeros(kernel.feature_dim)
        total_sq = np.zeros(kernel.feature_dim)
        kernel.start(obs[:, 0].astype(np.float64))
        for t in range(longest):
            x = kernel.features(rows, obs[:, t].astype(np.float64))
            alive = x[t < lengths]
            total += alive.sum(axis=0)
            total_sq += (alive**2).sum(axis=0)
            kernel.acted(rows, actions[:, t].astype(np.float64))
        return total, total_sq, int(lengths.sum())

    # -- checkpoint ------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, dict[str, np.ndarray]]:
        state = {"extractor": self.extractor.state_dict(), "buffer": self.buffer.state_dict()}
        if self._in_use is not None:
            state[IN_USE] = {**self._in_use.arrays, IN_USE_VERSION: np.array(self._in_use.version)}
        return state

    def load_state_dict(self, state: dict[str, dict[str, np.ndarray]]) -> None:
        self.extractor.load_state_dict(state["extractor"])
        self.buffer.load_state_dict(state["buffer"])
        self._in_use = None
        if IN_USE in state:
            arrays = {k: np.array(v) for k, v in state[IN_USE].items() if k != IN_USE_VERSION}
            self._in_use = ExtractorWeights(self.extractor.kind, arrays, int(state[IN_USE][IN_USE_VERSION]))


# -- the pre-training cache ----------------------------------------------------------------------

AFTER_PRETRAINING = ("continual_epochs", "continual_max_updates", "replace_fraction", "segment_steps", "overlap")  # [features] keys pre-training never reads


@dataclass(frozen=True)
class Pretrained:
    """What pre-training leaves: FeatureLearning.state_dict() and the steps of the random dataset,
    which every run using it still counts against its own budget."""

    state: dict[str, dict[str, np.ndarray]]
    steps: int


class PretrainedCache:
    """A folder of pre-trained extractors, NAME/pretrained.npz, one per (environment, extractor,
    seed): the paper's 500 pre-training epochs are paid once for a condition and its * twin.

    Each entry stores the settings it was computed from and their fingerprint; loading it under
    other settings is refused, so a cache never silently stands in for a different pre-training.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, name: str) -> Path:
        return self.root / name / "pretrained.npz"

    def load(self, name: str, settings: dict[str, Any]) -> Pretrained | None:
        path = self.path(name)
        if not path.is_file():
            return None
        arrays = load_npz(path)
        stored = json.loads(str(arrays.pop("cache/settings")))
        if str(arrays.pop("cache/fingerprint")) != fingerprint(settings):
            raise EvofeatError(
                f"{path.parent} was pre-trained with other settings ({'; '.join(differences(stored, settings))}): "
                "remove it or use another pre-training folder"
            )
        steps = int(arrays.pop("cache/steps_features"))
        return Pretrained(nest(arrays), steps)

    def save(self, name: str, settings: dict[str, Any], pretrained: Pretrained) -> None:
        path = self.path(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_npz_atomic(
            path,
            {
                **flatten(pretrained.state),
                "cache/settings": np.array(json.dumps(settings, sort_keys=True)),
                "cache/fingerprint": np.array(fingerprint(settings)),
                "cache/steps_features": np.array(pretrained.steps),
            },
        )
