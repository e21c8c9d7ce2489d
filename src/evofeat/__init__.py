"""evofeat: evolution strategies for robot control with self-supervised feature extractors."""

import evofeat.envs  # noqa: F401  (registers the evofeat/ gymnasium environments)

__version__ = "0.1.0"
