"""numba where it is installed (evofeat[numba]), for the opt-in compiled paths: the workers' step
(eval.kernels = "numba", compiled_kernels) and the extractors' updates (features.training =
"numba-aefm": AE-FM's, "numba": StS's and FStS's too)."""

from __future__ import annotations

import math

import numpy as np

from evofeat.errors import EvofeatError

try:
    import numba
except ImportError:  # the default path needs nothing compiled
    numba = None


# the setting that asks for numba and the one to use instead, for each compiled path
COMPILED_STEP = ("eval.kernels = 'numba'", "eval.kernels = 'numpy'")


def compiled_training(training: str) -> tuple[str, str]:
    return f"features.training = {training!r}", "features.training = 'numpy-aefm'"


def require_numba(setting: str = COMPILED_STEP[0], instead: str = COMPILED_STEP[1]) -> None:
    if numba is None:
        raise EvofeatError(f"{setting} needs numba: pip install 'evofeat[numba]' (or use {instead})")


def njit(function=None, **options):
    """Compiled when numba is there; the module still imports without it (require_numba says why
    a compiled kernel cannot be built). numpy's error model: division by zero gives inf as in
    numpy, rather than a Python exception whose check keeps every loop scalar."""
    if function is None:
        return lambda f: njit(f, **options)
    return numba.njit(cache=True, error_model="numpy", **options)(function) if numba is not None else function


@njit(inline="always")
def tanh(x):
    """tanh to within a few ulps (1e-15 relative; x itself below 1e-8, ±1 beyond 20, NaN for NaN),
    in arithmetic alone, so that a loop of them is vectorised: libm's tanh is a call per value, and
    the LSTMs' tanh and sigmoids were most of a compiled step. m = e^(2|x|) - 1 from its Taylor
    series at 2|x| / 256, then squared up eight times as e^(2y) - 1 = m (m + 2), which keeps m's
    relative precision near 0, where 1 - 2 / (e^(2|x|) + 1) would cancel; tanh|x| = m / (m + 2)."""
    a = abs(x)
    a = 20.0 if a > 20.0 else a  # tanh(20) is 1 in float64; NaN passes
    u = a * (2.0 / 256.0)
    m = u * (1.0 + u * (1 / 2 + u * (1 / 6 + u * (1 / 24 + u * (1 / 120 + u * (1 / 720 + u * (
        1 / 5040 + u * (1 / 40320 + u * (1 / 362880 + u * (1 / 3628800 + u * (1 / 39916800 + u / 479001600)))))))))))
    m = m * (m + 2.0)
    m = m * (m + 2.0)
    m = m * (m + 2.0)
    m = m * (m + 2.0)
    m = m * (m + 2.0)
    m = m * (m + 2.0)
    m = m * (m + 2.0)
    m = m * (m + 2.0)
    t = a if a < 1e-8 else m / (m + 2.0)  # tanh(a) rounds to a there, subnormals included (u would underflow)
    return math.copysign(t, x)


# tanh_float32's rational function x P(x^2) / Q(x^2): weighted least squares of the relative error
# on 40,000 Chebyshev points of [0, 9], reweighted toward the minimax (Lawson); float32's tanh is
# 1 beyond 9
_TANH32_P = (9.99999980e-01, 1.33810359e-01, 3.49559999e-03, 2.06092640e-05, 1.33548884e-08)
_TANH32_Q = (1.00000000e00, 4.67143515e-01, 2.58770282e-02, 3.28565363e-04, 7.77665641e-07)


@njit(inline="always")
def tanh_float32(x):
    """tanh of a float32 in float32 arithmetic, to 3.7e-7 relative (6 ulp), for the compiled
    training's activations: a rational function that the compiler runs 8 values at a time, where
    tanh above is float64's precision at 4 lanes and libm's tanhf one value a call."""
    a = min(max(x, np.float32(-9.0)), np.float32(9.0))
    y = a * a
    p = np.float32(_TANH32_P[4])
    p = p * y + np.float32(_TANH32_P[3])
    p = p * y + np.float32(_TANH32_P[2])
    p = p * y + np.float32(_TANH32_P[1])
    p = p * y + np.float32(_TANH32_P[0])
    q = np.float32(_TANH32_Q[4])
    q = q * y + np.float32(_TANH32_Q[3])
    q = q * y + np.float32(_TANH32_Q[2])
    q = q * y + np.float32(_TANH32_Q[1])
    q = q * y + np.float32(_TANH32_Q[0])
    one = np.float32(1.0)
    return a * p / q if y < np.float32(81.0) else (one if a > 0 else -one)  # ±1 from 9 on, as float32's
