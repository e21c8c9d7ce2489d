"""The centroid's data for feature learning (training.centroid, DESIGN §5, issue 10): whole episodes, one segment of
`segment_steps` transitions per episode at an offset drawn uniformly over it, topped up with more
episodes until the segments hold `needed` transitions."""

from dataclasses import fields

import numpy as np
import pytest

from evofeat.config import Condition, FeaturesSection
from evofeat.rollout.batch import EpisodeBatch, EpisodeResults
from evofeat.seeding import Purpose, episode_seeds, round_index, stream
from evofeat.training.centroid import CentroidSampler
from evofeat.training.feature_phase import FeatureLearning

OBS, ACT = 3, 2


def counting_episodes(lengths):
    """Episodes whose first observation number is the step index, so a segment shows its offset."""
    trajectories = []
    for length in lengths:
        obs = np.zeros((length + 1, OBS))
        obs[:, 0] = np.arange(length + 1)
        trajectories.append((obs, np.zeros((length, ACT))))
    n = len(lengths)
    zeros = np.zeros(n)
    return EpisodeResults(zeros, np.array(lengths), zeros, zeros, zeros, trajectories)


class Played:
    """A backend whose episodes are `play(batch)`; it counts its calls and keeps their batches."""

    def __init__(self, play):
        self.play, self.calls = play, []

    def evaluate_many(self, batches):
        self.calls.append(batches)
        return [self.play(batch) for batch in batches]


def sampler(needed=150, backend=None):
    learning = FeatureLearning(Condition.parse("StS*"), FeaturesSection(segment_steps=100), OBS, ACT, seed=3)
    learning.buffer.capacity = needed * 100  # replace_fraction 0.01
    assert learning.needed == needed
    return CentroidSampler(learning, segment_steps=100, seed=3, backend=backend)


def rounds_of(batches, generation):
    """(round, start, stop) of each batch, recognised by its seeds."""
    found = []
    for batch in batches:
        for round_ in range(20):
            seeds = episode_seeds(3, Purpose.FEATURE_EPISODES, round_index(generation, round_), 50)
            start = int(np.flatnonzero(seeds == batch.seeds[0])[0]) if batch.seeds[0] in seeds else None
            if start is not None:
                found.append((round_, start, start + len(batch)))
                break
    return found


def test_segments_of_long_episodes_spread_over_the_whole_episode():
    centroid = sampler()
    offsets, lengths = [], []
    for generation in range(1, 41):
        centroid.first_batches(np.zeros(7), (None, None), generation)
        segments, steps = centroid.collect([counting_episodes([1000, 1000])], generation)
        assert steps == 2000  # every step of the centroid's episodes counts
        assert [len(a) for _, a in segments] == [100, 50]
        for obs, actions in segments:
            begin = int(obs[0, 0])
            np.testing.assert_array_equal(obs[:, 0], np.arange(begin, begin + len(actions) + 1))
            offsets.append(begin)
            lengths.append(len(actions))
    ends = np.add(offsets, lengths)
    assert ends.max() <= 1000
    assert min(offsets) < 150 and max(offsets) > 800, "offsets should cover the whole episode"
    assert np.mean(np.array(offsets) > 500) > 0.3


def test_short_episodes_go_in_whole_and_more_are_played_until_enough():
    backend = Played(lambda batch: counting_episodes([30] * len(batch)))
    centroid = sampler(backend=backend)
    assert [len(b) for b in centroid.first_batches(np.zeros(7), (None, None), 7)] == [2]
    segments, steps = centroid.collect([counting_episodes([30, 30])], generation=7)
    assert [len(a) for _, a in segments] == [30] * 5
    assert all(obs[0, 0] == 0 for obs, _ in segments)
    # round r has ceil(left / 100) episodes: 1 for the 90, 60 and 30 transitions left after
    # round 0; with 30 per episode seen, the three rounds are planned and run in one call
    assert [rounds_of(batches, 7) for batches in backend.calls] == [[(1, 0, 1), (2, 0, 1), (3, 0, 1)]]
    assert steps == 150


@pytest.mark.parametrize("spread", [0.2, 1.0])
@pytest.mark.parametrize("seed", range(3))
def test_rounds_planned_ahead_give_the_data_of_rounds_run_one_after_another(seed, spread):
    """Whatever the plan guessed, the segments and steps are those of running each round once
    the one before has shown what is left. An episode's length is a function of its seed, as its
    return is in a run: around a generation's typical length, ±20% (a centroid's episodes) or
    anywhere from 0 to twice it."""
    rng = np.random.default_rng(seed)
    lengths = {}

    def play(batch, generation):
        typical = 10 + 15 * generation
        drawn = [lengths.setdefault(int(s), int(typical * rng.uniform(1 - spread, 1 + spread)) + 1) for s in batch.seeds]
        return counting_episodes(drawn)

    def one_after_another(centroid, generation):
        nonlocal rounds
        segments, steps, round_, left = [], 0, 0, centroid.features.needed
        while True:
            rounds += 1
            batch = centroid.batch(np.zeros(7), (None, None), generation, round_, 0, centroid.round_count(left))
            segments_r, steps_r, left = _consume(centroid, play(batch, generation), generation, round_, left)
            segments += segments_r
            steps += steps_r
            if left <= 0:
                return segments, steps
            round_ += 1

    backend = Played(None)
    planned = sampler(needed=400, backend=backend)
    rounds = 0
    generations = range(1, 9)
    for generation in generations:
        backend.play = lambda batch, generation=generation: play(batch, generation)
        first = [play(b, generation) for b in planned.first_batches(np.zeros(7), (None, None), generation)]
        segments, steps = planned.collect(first, generation)
        expected_segments, expected_steps = one_after_another(sampler(needed=400), generation)
        assert steps == expected_steps
        assert len(segments) == len(expected_segments)
        for (obs, actions), (obs_e, actions_e) in zip(segments, expected_segments):
            np.testing.assert_array_equal(obs, obs_e)
            assert len(actions) == len(actions_e)
    # run one after another, every round after a generation's first is a call of its own
    sequential_calls = rounds - len(generations)
    calls = len(backend.calls)
    assert calls < (sequential_calls / 3 if spread < 0.5 else sequential_calls), (calls, sequential_calls)


def _consume(centroid, results, generation, round_, left):
    """One round of collect's rule, written out: whole episodes, one segment each at an offset
    drawn from the round's stream, the last cut to what is left."""
    rng = stream(centroid.seed, Purpose.FEATURE_SEGMENTS, generation * 1000 + round_)
    segments = []
    for obs, actions in results.trajectories:
        if left <= 0:
            break
        n = min(centroid.segment_steps, len(actions), left)
        begin = int(rng.integers(0, len(actions) - n + 1))
        segments.append((obs[begin : begin + n + 1], actions[begin : begin + n]))
        left -= n
    return segments, int(results.steps.sum()), left


def test_the_segments_depend_on_the_run_seed_and_generation_only():
    def segments(generation):
        centroid = sampler()
        centroid.first_batches(np.zeros(7), (None, None), generation)
        return centroid.collect([counting_episodes([700, 900])], generation)[0]

    a, b, c = segments(5), segments(5), segments(6)
    assert [s[0][0, 0] for s in a] == [s[0][0, 0] for s in b]
    assert [s[0][0, 0] for s in a] != [s[0][0, 0] for s in c]


def test_a_centroid_batch_plays_whole_episodes():
    centroid = sampler()
    batch = centroid.batch(np.zeros(7), (None, None), generation=2, round_=0, start=0, stop=2)
    assert len(batch) == 2 and batch.record
    tail = centroid.batch(np.zeros(7), (None, None), generation=2, round_=0, start=1, stop=3)
    np.testing.assert_array_equal(tail.seeds[:1], batch.seeds[1:])  # a seed depends on its place alone
    assert "max_steps" not in {f.name for f in fields(EpisodeBatch)}  # no batch can cut its episodes
