"""The centroid's data for feature learning (DESIGN §5, issue 10): whole episodes, one segment of
`segment_steps` transitions per episode at an offset drawn uniformly over it, topped up with more
episodes until the segments hold `needed` transitions."""

from dataclasses import fields

import numpy as np

from evofeat.config import Condition, FeaturesSection
from evofeat.features.phase import FeatureLearning
from evofeat.rollout.lockstep import EpisodeBatch, EpisodeResults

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


def phase(needed=150):
    learning = FeatureLearning(Condition.parse("StS*"), FeaturesSection(segment_steps=100), OBS, ACT, seed=3)
    learning.buffer.capacity = needed * 100  # replace_fraction 0.01
    assert learning.needed == needed
    return learning


def test_segments_of_long_episodes_spread_over_the_whole_episode():
    learning = phase()
    offsets, lengths = [], []
    for generation in range(1, 41):
        first = counting_episodes([1000, 1000])
        segments, steps = learning.centroid_data(first, None, generation)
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
    learning = phase()
    asked = []

    def more(round_, remaining):
        asked.append((round_, remaining))
        return counting_episodes([30] * -(-remaining // 100))

    segments, steps = learning.centroid_data(counting_episodes([30, 30]), more, generation=7)
    assert [len(a) for _, a in segments] == [30] * 5
    assert all(obs[0, 0] == 0 for obs, _ in segments)
    assert asked == [(1, 90), (2, 60), (3, 30)]
    assert steps == 150


def test_the_segments_depend_on_the_run_seed_and_generation_only():
    a = phase().centroid_data(counting_episodes([700, 900]), None, 5)[0]
    b = phase().centroid_data(counting_episodes([700, 900]), None, 5)[0]
    c = phase().centroid_data(counting_episodes([700, 900]), None, 6)[0]
    assert [s[0][0, 0] for s in a] == [s[0][0, 0] for s in b]
    assert [s[0][0, 0] for s in a] != [s[0][0, 0] for s in c]


def test_a_centroid_batch_plays_whole_episodes():
    learning = phase()
    batch = learning.centroid_batch(np.zeros(7), (None, None), generation=2, round_=0, remaining=150)
    assert len(batch) == 2 and batch.record
    assert "max_steps" not in {f.name for f in fields(EpisodeBatch)}  # no batch can cut its episodes
