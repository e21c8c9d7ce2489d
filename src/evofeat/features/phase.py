"""The feature phase of a run (DESIGN §5): the initial random dataset, pre-training, and each
generation the extractor's MSE on fresh data of the centroid and, in `*` conditions, renewal of
`replace_fraction` of the buffer with that data followed by `continual_epochs` of training.

The Trainer asks this object for episode batches and hands back their trajectories; it never
branches on the condition itself.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from evofeat.config import FeaturesSection
from evofeat.features.buffer import EpisodeBuffer
from evofeat.features.extractors import EXTRACTORS, ExtractorSettings
from evofeat.nets.feature_kernels import ExtractorWeights
from evofeat.rollout.lockstep import EpisodeBatch
from evofeat.seeding import Purpose, episode_seeds, stream

Trajectory = tuple[np.ndarray, np.ndarray]
MSE_BUFFER_SAMPLES = 2048  # feature_mse_buffer is estimated on this many samples of the buffer


def uses_extractor(condition: str) -> bool:
    return condition != "EtE"


class FeatureLearning:
    """Extractor + buffer + the schedule by which they learn."""

    def __init__(self, condition: str, settings: FeaturesSection, obs_dim: int, act_dim: int, seed: int) -> None:
        if settings.device.startswith("cuda") and not torch.cuda.is_available():
            raise ValueError(f"features.device = {settings.device!r} but no CUDA device is available")
        self.settings = settings
        self.seed = seed
        self.continual = condition.endswith("*")
        self.extractor = EXTRACTORS[condition.rstrip("*")](
            obs_dim,
            act_dim,
            ExtractorSettings(
                hidden=settings.hidden,
                window=settings.window,
                batch_size=settings.batch_size,
                lr=settings.lr,
                sequence_steps=settings.sequence_steps,
                device=settings.device,
            ),
            seed=int(np.random.SeedSequence([seed, int(Purpose.FEATURE_INIT)]).generate_state(1)[0]),
        )
        self.buffer = EpisodeBuffer()

    @property
    def feature_dim(self) -> int:
        return self.extractor.feature_dim

    def weights(self) -> ExtractorWeights:
        return self.extractor.export()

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

    def pretrain(self, trajectories: list[Trajectory]) -> float:
        """Fill the buffer with the random dataset, fix its capacity and standardisation, train."""
        for obs, actions in trajectories:
            self.buffer.add(obs, actions)
        self.buffer.freeze_capacity()
        self.extractor.set_standardization(self.buffer.all_observations())
        return self._train(self.settings.pretrain_epochs, generation=0)

    # -- every generation ------------------------------------------------------------------------

    def collect_batch(
        self, center: np.ndarray, norm, generation: int, round_: int, remaining: int, mean_length: float
    ) -> EpisodeBatch:
        """Centroid episodes expected to yield `remaining` transitions (each capped at that)."""
        count = max(1, math.ceil(remaining / max(mean_length, 1.0)))
        seeds = episode_seeds(self.seed, Purpose.FEATURE_EPISODES, generation * 1000 + round_, count)
        return EpisodeBatch(
            params=np.broadcast_to(center, (count, center.size)),
            seeds=seeds,
            norm_mean=norm[0],
            norm_inv_std=norm[1],
            extractor=self.weights(),
            record=True,
            max_steps=remaining,
        )

    def segments(self, trajectories: list[Trajectory]) -> list[Trajectory]:
        """The first `needed` transitions of the episodes, cut into segments of `segment_steps`."""
        out, left, size = [], self.needed, self.settings.segment_steps
        for obs, actions in trajectories:
            for begin in range(0, len(actions), size):
                if left <= 0:
                    return out
                n = min(size, len(actions) - begin, left)
                out.append((obs[begin : begin + n + 1], actions[begin : begin + n]))
                left -= n
        return out

    def learn(self, trajectories: list[Trajectory], generation: int) -> dict[str, float]:
        """MSE on the centroid's fresh data, then (in * conditions) renew the buffer and train."""
        fresh = EpisodeBuffer()
        for obs, actions in self.segments(trajectories):
            fresh.add(obs, actions)
        mse_policy = self.extractor.mse(fresh)
        train_time = 0.0
        if self.continual:
            for obs, actions in fresh.episodes:
                self.buffer.add(obs, actions)
            train_time = self._train(self.settings.continual_epochs, generation)
        return {
            "feature_mse_policy": mse_policy,
            "feature_mse_buffer": self.extractor.mse(
                self.buffer, MSE_BUFFER_SAMPLES, stream(self.seed, Purpose.FEATURE_MSE, generation)
            ),
            "feature_train_time": train_time,
        }

    def _train(self, epochs: int, generation: int) -> float:
        started = time.perf_counter()
        self.extractor.fit(
            self.buffer, epochs, self.settings.max_updates, stream(self.seed, Purpose.FEATURE_TRAINING, generation)
        )
        return time.perf_counter() - started

    # -- checkpoint ------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, dict[str, np.ndarray]]:
        return {"extractor": self.extractor.state_dict(), "buffer": self.buffer.state_dict()}

    def load_state_dict(self, state: dict[str, dict[str, np.ndarray]]) -> None:
        self.extractor.load_state_dict(state["extractor"])
        self.buffer.load_state_dict(state["buffer"])
