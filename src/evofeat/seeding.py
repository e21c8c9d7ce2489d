"""Random streams named by (run seed, purpose, generation), never global state (DESIGN §9).

Any process can recompute a generation's episode seeds or noise from these three numbers, which is
what makes results independent of the backend, the worker count and of resuming.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Purpose(IntEnum):
    INIT = 0
    ES_EPISODES = 1
    POST_EPISODES = 2
    NORMALIZATION = 3
    EVAL_EPISODES = 4
    ACTION_NOISE = 5  # also the random actions of the initial dataset's episodes
    RANDOM_EPISODES = 6
    FEATURE_EPISODES = 7
    FEATURE_TRAINING = 8
    FEATURE_INIT = 9
    FEATURE_MSE = 10
    FEATURE_SEGMENTS = 11


def stream(run_seed: int, purpose: Purpose, generation: int = 0) -> np.random.Generator:
    return np.random.default_rng([int(run_seed), int(purpose), int(generation)])


def episode_seeds(run_seed: int, purpose: Purpose, generation: int, count: int) -> np.ndarray:
    """`count` environment seeds (non-negative int64) for one purpose of one generation."""
    words = np.random.SeedSequence([int(run_seed), int(purpose), int(generation)]).generate_state(count)
    return words.astype(np.int64)


def round_index(generation: int, round_: int) -> int:
    """The `generation` argument of the streams and seeds of one round of a generation's centroid
    episodes (DESIGN §5). Unique while a generation has fewer than 1,000 rounds; a round asks for
    every transition still missing, so only episodes of a transition or two could need that many."""
    return generation * 1000 + round_
