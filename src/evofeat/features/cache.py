"""What pre-training leaves, kept on disk (DESIGN §5): a condition and its * twin differ only after
pre-training, so the paper's 500 epochs are paid once for both."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evofeat.config import differences, fingerprint
from evofeat.errors import EvofeatError
from evofeat.rundir.arrays import flatten, nest
from evofeat.rundir.store import load_npz, save_npz_atomic


@dataclass(frozen=True)
class Pretrained:
    """What pre-training leaves: the feature phase's state_dict() and the steps of the random dataset,
    which every run using it still counts against its own budget."""

    state: dict[str, dict[str, np.ndarray]]
    steps: int


class PretrainedCache:
    """A folder of pre-trained extractors, NAME/pretrained.npz, one per (environment, extractor,
    seed): the paper's 500 pre-training epochs are paid once for a condition and its * twin.

    Each entry stores the settings it was computed from and their fingerprint; loading it under
    other settings is refused, so a cache never silently stands in for a different pre-training.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, name: str) -> Path:
        return self.root / name / "pretrained.npz"

    def load(self, name: str, settings: dict[str, Any]) -> Pretrained | None:
        path = self.path(name)
        if not path.is_file():
            return None
        arrays = load_npz(path)
        stored = json.loads(str(arrays.pop("cache/settings")))
        if str(arrays.pop("cache/fingerprint")) != fingerprint(settings):
            raise EvofeatError(
                f"{path.parent} was pre-trained with other settings ({'; '.join(differences(stored, settings))}): "
                "remove it or use another pre-training folder"
            )
        steps = int(arrays.pop("cache/steps_features"))
        return Pretrained(nest(arrays), steps)

    def save(self, name: str, settings: dict[str, Any], pretrained: Pretrained) -> None:
        path = self.path(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_npz_atomic(
            path,
            {
                **flatten(pretrained.state),
                "cache/settings": np.array(json.dumps(settings, sort_keys=True)),
                "cache/fingerprint": np.array(fingerprint(settings)),
                "cache/steps_features": np.array(pretrained.steps),
            },
        )
