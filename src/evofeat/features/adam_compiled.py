"""FlatAdam's step as one compiled loop, for the compiled extractor updates (features.training =
"numba-aefm" and "numba").

numpy's step is a dozen passes over the flat buffers, each a call and a trip through memory; here
each parameter is read and written once. Every operation is the numpy step's, in its order and in
float32 (no fastmath, so nothing is fused or reordered), so the numbers are FlatAdam's bit for bit
(tests/features/test_features.py): the compiled updates keep the numbers they had.
"""

from __future__ import annotations

import math

import numpy as np

from evofeat.features.sequence_update import FlatAdam
from evofeat.nets.numba_support import njit


@njit
def _adam_step(values, grads, m, v, keep_m, beta2, keep_v, debias_v, eps, step_size):
    """FlatAdam.step's arithmetic per parameter; the constants are float32, as numpy's are."""
    for k in range(values.size):
        g = grads[k]
        mk = m[k] + (g - m[k]) * keep_m
        vk = v[k] * beta2 + (g * g) * keep_v
        m[k], v[k] = mk, vk
        values[k] -= mk / (np.sqrt(vk) / debias_v + eps) * step_size


class CompiledAdam(FlatAdam):
    def step(self) -> None:
        beta1, beta2 = self.group["betas"]
        self.step_count += 1
        _adam_step(
            self.values, self.grads, self.exp_avg, self.exp_avg_sq, np.float32(1.0 - beta1), np.float32(beta2),
            np.float32(1.0 - beta2), np.float32(math.sqrt(1.0 - beta2**self.step_count)),
            np.float32(self.group["eps"]), np.float32(self.group["lr"] / (1.0 - beta1**self.step_count)),
        )
