"""What the policy sees of its input, one treatment for every condition (docs/design.md#policy-input):
the input as it is (raw), normalised by running statistics of the ES samples' inputs, or by the
buffer's statistics under the extractor in use (taken after pre-training and, in * runs, after
each training phase); then times policy.input_scale."""

from __future__ import annotations

import numpy as np

from evofeat.config import PolicySection
from evofeat.nets import RunningNormalizer
from evofeat.rollout.batch import EpisodeResults, Norm
from evofeat.seeding import Purpose, stream
from evofeat.training.feature_phase import FeaturePhase


class PolicyInput:
    def __init__(self, policy: PolicySection, n_inputs: int, seed: int) -> None:
        self.normalizer = RunningNormalizer(n_inputs)
        self.n_inputs = n_inputs
        self.seed = seed
        self.scale = policy.input_scale
        self.fraction = policy.normalize_fraction
        self.normalizes = policy.input != "raw"
        self.from_buffer = policy.input == "buffer"

    def arrays(self) -> Norm:
        """The (mean, 1/std) the workers apply, times the scale; raw × a scale is the same
        transform with mean 0 and 1/std the scale."""
        if self.normalizes:
            mean, inv_std = self.normalizer.transform_arrays()
            return (mean, inv_std * self.scale) if self.scale != 1.0 else (mean, inv_std)
        if self.scale != 1.0:
            return np.zeros(self.n_inputs), np.full(self.n_inputs, self.scale)
        return None, None

    def collecting(self, generation: int, episodes: int) -> np.ndarray:
        """Which of a generation's sample episodes collect input statistics: a share
        policy.normalize_fraction of them, under running statistics."""
        if self.normalizes and not self.from_buffer:
            return stream(self.seed, Purpose.NORMALIZATION, generation).random(episodes) < self.fraction
        return np.zeros(episodes, dtype=bool)

    def update(self, results: EpisodeResults) -> None:
        """The samples' input sums, in episode order (so they do not depend on the workers)."""
        self.normalizer.update(results.input_sum.sum(axis=0), results.input_sumsq.sum(axis=0), results.input_count.sum())

    def restart(self, features: FeaturePhase) -> None:
        """A new extractor is in use: with `buffer`, its statistics on the buffer replace the old."""
        if self.from_buffer:
            self.normalizer.restart(*features.feature_sums())
