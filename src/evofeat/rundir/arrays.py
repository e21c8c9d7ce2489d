"""Nested state dictionaries as the flat "part/name" keys of an npz archive, and back: checkpoints,
pre-training caches and saved agents are stored this way."""

from __future__ import annotations

import numpy as np


def nest(flat: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    """{'es/center': a} -> {'es': {'center': a}}: checkpoints are state dicts of components."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for key, value in flat.items():
        part, _, name = key.partition("/")
        out.setdefault(part, {})[name] = value
    return out


def flatten(nested: dict[str, dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {f"{part}/{name}": np.asarray(v) for part, state in nested.items() for name, v in state.items()}
