"""Running normalisation of the policy inputs (DESIGN §3, as in evorobotpy2).

Workers accumulate sums over the steps of the episodes chosen for collection; the main process
merges them after each generation, so every member of a generation sees the same statistics.
"""

from __future__ import annotations

import numpy as np

VARIANCE_FLOOR = 0.01
CLIP = 5.0


class RunningNormalizer:
    """Mean and variance of inputs seen so far; (x - mean) / std, variance floored, clipped to ±5."""

    def __init__(self, size: int) -> None:
        self.size = int(size)
        self.count = 0.0
        self.sum = np.zeros(self.size)
        self.sumsq = np.zeros(self.size)

    def update(self, total: np.ndarray, total_sq: np.ndarray, count: float) -> None:
        """Add the sums of `count` input vectors."""
        self.sum += total
        self.sumsq += total_sq
        self.count += float(count)

    def restart(self, total: np.ndarray, total_sq: np.ndarray, count: float) -> None:
        """Forget what was seen: the statistics are now those of these sums alone."""
        self.sum, self.sumsq, self.count = np.zeros(self.size), np.zeros(self.size), 0.0
        self.update(total, total_sq, count)

    @property
    def mean(self) -> np.ndarray:
        return self.sum / self.count if self.count > 0 else np.zeros(self.size)

    @property
    def std(self) -> np.ndarray:
        if self.count == 0:
            return np.ones(self.size)
        var = self.sumsq / self.count - self.mean**2
        return np.sqrt(np.maximum(var, VARIANCE_FLOOR))

    def transform_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, 1/std): what a worker needs to apply the normalisation."""
        return self.mean, 1.0 / self.std

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"count": np.array(self.count), "sum": self.sum.copy(), "sumsq": self.sumsq.copy()}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        if np.asarray(state["sum"]).shape != (self.size,):
            raise ValueError(f"normaliser state has wrong size, expected {self.size}")
        self.count = float(state["count"])
        self.sum = np.asarray(state["sum"], dtype=np.float64).copy()
        self.sumsq = np.asarray(state["sumsq"], dtype=np.float64).copy()


def normalize(x: np.ndarray, mean: np.ndarray, inv_std: np.ndarray) -> np.ndarray:
    """(x - mean) * inv_std clipped to ±CLIP; maximum and minimum in place give np.clip's values
    without its per-call overhead (this runs every step)."""
    out = x - mean
    out *= inv_std
    np.maximum(out, -CLIP, out=out)
    np.minimum(out, CLIP, out=out)
    return out
