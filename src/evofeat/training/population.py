"""A generation's population as episodes: who plays which seeds (DESIGN §1, §9)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evofeat.es import Strategy
from evofeat.nets.feature_kernels import ExtractorWeights
from evofeat.rollout.batch import EpisodeBatch, EpisodeResults, Norm
from evofeat.seeding import Purpose, episode_seeds


@dataclass
class EvaluatedPopulation:
    """A generation's population, the normalisation it was evaluated with, and its results."""

    population: np.ndarray
    norm: Norm
    results: EpisodeResults


def sample_seeds(es: Strategy, run_seed: int, generation: int, episodes: int) -> np.ndarray:
    """The seeds of a generation's samples, individual by individual: the two members of a
    mirrored pair play the same ones, so their difference in fitness is the perturbation's and not
    the episodes'; other strategies' members are independent draws, and play episodes of their own."""
    pairs = es.sample_size
    if not es.mirrored:
        return episode_seeds(run_seed, Purpose.ES_EPISODES, generation, 2 * pairs * episodes)
    pair_seeds = episode_seeds(run_seed, Purpose.ES_EPISODES, generation, pairs * episodes)
    return np.repeat(pair_seeds.reshape(pairs, 1, episodes), 2, axis=1).ravel()


def population_batch(
    population: np.ndarray, seeds: np.ndarray, norm: Norm, collect: np.ndarray, extractor: ExtractorWeights | None
) -> EpisodeBatch:
    """Each individual plays len(seeds) / len(population) episodes, its seeds in order."""
    episodes = len(seeds) // len(population)
    return EpisodeBatch(np.repeat(population, episodes, axis=0), seeds, norm[0], norm[1], collect, extractor=extractor)
