"""numpy inference kernels that rollout workers run (no torch here)."""

from evofeat.nets.mlp_policy import MLPPolicy
from evofeat.nets.normalizer import RunningNormalizer

__all__ = ["MLPPolicy", "RunningNormalizer"]
