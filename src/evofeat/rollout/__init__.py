"""Evaluation of populations: lockstep batched episodes and the backends that distribute them."""

from evofeat.rollout.backends import Backend, ProcessBackend, SerialBackend, make_backend
from evofeat.rollout.batch import EpisodeBatch, EpisodeResults
from evofeat.rollout.lockstep import LockstepEvaluator

__all__ = [
    "Backend",
    "EpisodeBatch",
    "EpisodeResults",
    "LockstepEvaluator",
    "ProcessBackend",
    "SerialBackend",
    "make_backend",
]
