"""numpy inference kernels that rollout workers run (no torch here), and their numba-compiled twins."""

from __future__ import annotations

from collections.abc import Callable

from evofeat.nets.feature_kernels import ExtractorWeights, Kernel, make_kernel
from evofeat.nets.mlp_policy import MLPPolicy
from evofeat.nets.normalizer import RunningNormalizer

__all__ = ["MLPPolicy", "RunningNormalizer", "step_functions"]


def step_functions(kernels: str) -> tuple[Callable[[ExtractorWeights | None, int], Kernel], type[MLPPolicy]]:
    """The feature kernel maker and the policy class of `eval.kernels`. numba loads only when it is
    asked for (its import alone costs a worker most of a second)."""
    if kernels == "numba":
        from evofeat.nets.compiled_kernels import CompiledMLPPolicy, make_compiled_kernel

        return make_compiled_kernel, CompiledMLPPolicy
    if kernels != "numpy":
        raise ValueError(f"unknown kernels {kernels!r}: use numpy or numba")
    return make_kernel, MLPPolicy
