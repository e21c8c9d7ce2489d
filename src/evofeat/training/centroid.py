"""Fresh data of the centroid's behaviour, every generation (DESIGN §5): the MSE of a frozen
extractor is measured on it, and in `*` conditions it renews `replace_fraction` of the buffer.

A round of centroid episodes is run whole; round r has as many episodes as the transitions rounds
0..r-1 left to fill would take if each gave a whole segment. The sampler gets the run's backend
once and asks it for further rounds itself.
"""

from __future__ import annotations

import math

import numpy as np

from evofeat.rollout import Backend
from evofeat.rollout.batch import EpisodeBatch, EpisodeResults, Norm, Trajectory
from evofeat.seeding import Purpose, episode_seeds, round_index, stream
from evofeat.training.feature_phase import FeaturePhase

Request = tuple[int, int, int]  # episodes start..stop of a round: (round, start, stop)


class CentroidSampler:
    """Plans, runs and cuts a generation's centroid episodes into segments."""

    def __init__(self, features: FeaturePhase, segment_steps: int, seed: int, backend: Backend | None) -> None:
        """`backend`: where further rounds run (None: a sampler that only makes batches)."""
        self.features = features
        self.segment_steps = segment_steps
        self.seed = seed
        self.backend = backend
        # transitions a centroid episode gave lately, to plan rounds ahead (a whole segment until
        # some have run: rounds are then planned one at a time); it changes work, never numbers
        self._per_episode = float(segment_steps)
        self._ahead: list[Request] = []
        self._center: np.ndarray | None = None
        self._norm: Norm = (None, None)

    def round_count(self, remaining: int) -> int:
        """Episodes in a round that must still yield `remaining` transitions: enough if each
        gives a whole segment."""
        return max(1, math.ceil(remaining / self.segment_steps))

    def batch(self, center: np.ndarray, norm: Norm, generation: int, round_: int, start: int, stop: int) -> EpisodeBatch:
        """Episodes start..stop of a round of whole centroid episodes (up to eval.max_steps); an
        episode's seed depends on its round and place in it, not on how many are asked for."""
        seeds = episode_seeds(self.seed, Purpose.FEATURE_EPISODES, round_index(generation, round_), stop)[start:]
        return EpisodeBatch(
            params=np.broadcast_to(center, (len(seeds), center.size)),
            seeds=seeds,
            norm_mean=norm[0],
            norm_inv_std=norm[1],
            extractor=self.features.weights(),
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

    def first_batches(self, center: np.ndarray, norm: Norm, generation: int) -> list[EpisodeBatch]:
        """This generation's centroid episodes to run with its post-evaluation: round 0 and the
        rounds that episodes as long as the last generation's would need (none without an
        extractor). `collect` runs any further ones with the same centre and normalisation."""
        self._center, self._norm = center, norm
        self._ahead = self.plan_rounds(0, self.features.needed, {})
        return [self.batch(center, norm, generation, *request) for request in self._ahead]

    def collect(self, first: list[EpisodeResults], generation: int) -> tuple[list[Trajectory], int]:
        """This generation's segments of the centroid's behaviour and the environment steps they cost.

        One segment of `segment_steps` transitions per whole episode, at an offset drawn uniformly
        over the episode from the run's stream (the authors' `rollout_experience`); an episode
        shorter than a segment goes in whole, and the last segment is cut to what is still needed.
        `first` holds the results of the batches `first_batches` gave."""
        planned, self._ahead = self._ahead, []
        if len(first) != len(planned):
            raise ValueError(f"{len(first)} results for the {len(planned)} centroid rounds first_batches planned")
        segments: list[Trajectory] = []
        left = self.features.needed
        if left == 0:
            return segments, 0
        got = {round_: results for (round_, _, _), results in zip(planned, first)}
        steps, round_, gave = 0, 0, []
        while True:
            count = self.round_count(left)
            have = got.get(round_)
            if have is None or len(have.steps) < count:
                if gave:
                    self._per_episode = float(np.mean(gave))
                requests = self.plan_rounds(round_, left, {r: len(results.steps) for r, results in got.items()})
                for (r, start, _), results in zip(requests, self._run(requests, generation)):
                    got[r] = results if start == 0 else EpisodeResults.concatenate([got[r], results])
                have = got[round_]
            rng = stream(self.seed, Purpose.FEATURE_SEGMENTS, round_index(generation, round_))
            steps += int(have.steps[:count].sum())
            for obs, actions in have.trajectories[:count]:
                gave.append(min(self.segment_steps, len(actions)))
                if left <= 0:
                    continue
                n = min(self.segment_steps, len(actions), left)
                begin = int(rng.integers(0, len(actions) - n + 1))
                segments.append((obs[begin : begin + n + 1], actions[begin : begin + n]))
                left -= n
            if left <= 0:
                self._per_episode = float(np.mean(gave))
                return segments, steps
            round_ += 1

    def _run(self, requests: list[Request], generation: int) -> list[EpisodeResults]:
        batches = [self.batch(self._center, self._norm, generation, *request) for request in requests]
        return self.backend.evaluate_many(batches)
