"""A saved agent (best.npz): the policy's parameters and everything it needs to act exactly as it
was evolved: input normalisation and the numpy weights of its feature extractor.

Stored as plain arrays (no pickle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evofeat.arrays import flatten, nest
from evofeat.errors import EvofeatError
from evofeat.nets.feature_kernels import ExtractorWeights
from evofeat.rollout.lockstep import EpisodeBatch

EXTRACTOR = "extractor"  # the extractor's arrays are stored as extractor/NAME


@dataclass
class Agent:
    env_id: str
    condition: str
    hidden: int
    params: np.ndarray
    norm_mean: np.ndarray | None
    norm_inv_std: np.ndarray | None
    fitness: float
    generation: int
    extractor: ExtractorWeights | None = None

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = {
            "env_id": np.array(self.env_id),
            "condition": np.array(self.condition),
            "hidden": np.array(self.hidden),
            "params": self.params,
            "fitness": np.array(self.fitness),
            "generation": np.array(self.generation),
        }
        if self.norm_mean is not None:
            arrays["norm_mean"] = self.norm_mean
            arrays["norm_inv_std"] = self.norm_inv_std
        if self.extractor is not None:
            arrays["extractor_kind"] = np.array(self.extractor.kind)
            arrays["extractor_version"] = np.array(self.extractor.version)
            arrays.update(flatten({EXTRACTOR: self.extractor.arrays}))
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> Agent:
        try:
            extractor = None
            if "extractor_kind" in arrays:
                extractor = ExtractorWeights(
                    kind=str(arrays["extractor_kind"]),
                    arrays=nest({k: v for k, v in arrays.items() if k.startswith(f"{EXTRACTOR}/")}).get(EXTRACTOR, {}),
                    version=int(arrays["extractor_version"]),
                )
            return cls(
                env_id=str(arrays["env_id"]),
                condition=str(arrays["condition"]),
                hidden=int(arrays["hidden"]),
                params=np.asarray(arrays["params"], dtype=np.float64),
                norm_mean=arrays.get("norm_mean"),
                norm_inv_std=arrays.get("norm_inv_std"),
                fitness=float(arrays["fitness"]),
                generation=int(arrays["generation"]),
                extractor=extractor,
            )
        except KeyError as err:
            raise EvofeatError(f"agent file lacks {err.args[0]!r}: not an evofeat agent") from None

    def episodes(self, seeds: np.ndarray) -> EpisodeBatch:
        """A batch that plays this agent once per seed."""
        seeds = np.asarray(seeds)
        return EpisodeBatch(
            params=np.broadcast_to(self.params, (seeds.size, self.params.size)),
            seeds=seeds,
            norm_mean=self.norm_mean,
            norm_inv_std=self.norm_inv_std,
            extractor=self.extractor,
        )
