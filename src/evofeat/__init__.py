"""evofeat: evolution strategies for robot control with self-supervised feature extractors.

From Python: `evofeat.train`, `resume`, `load_run`, `experiment`, `report`, `claims_table` and `inputs_table` (evofeat.api), the
`Run` they return and its `Agent`. They are imported on first use, so a process that needs only
the environments or the rollout workers never loads torch.
"""

from __future__ import annotations

from typing import Any

import evofeat.envs  # noqa: F401  (registers the evofeat/ gymnasium environments)
from evofeat._version import __version__

__all__ = ["Agent", "Run", "claims_table", "experiment", "inputs_table", "load_run", "report", "resume", "train", "__version__"]
API = {"Run", "claims_table", "experiment", "inputs_table", "load_run", "report", "resume", "train"}


def __dir__() -> list[str]:
    """The lazy names too, so that dir(evofeat) and completion show train, resume, ..."""
    return sorted(set(globals()) | set(__all__))


def __getattr__(name: str) -> Any:
    if name in API:
        import importlib

        return getattr(importlib.import_module("evofeat.api"), name)
    if name == "Agent":
        from evofeat.agent import Agent

        return Agent
    raise AttributeError(f"module 'evofeat' has no attribute {name!r}")
