"""numpy inference of the feature extractors, batched over the K episodes a worker steps (DESIGN §4).

Every extractor's weights are shared by all K individuals, but each row is still multiplied on its
own (`rowwise_matmul`): a BLAS product over K rows gives a row different last bits depending on K,
and K changes as episodes end and with the number of workers. Results must not.

Kernels keep the per-episode state (the 5-step window, the forward model's LSTM state) for a fixed
set of rows and are driven by the evaluator: `reserve` the rows, `start_rows` when episodes begin in
some of them (an ended episode's row takes the next episode), `features` each step, `acted` once the
actions of that step are known.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# The rows a step is for: indices, or a slice when they lie side by side (views, not copies).
Rows = np.ndarray | slice


def rowwise_matmul(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """x (K, n) @ w (n, m), each row by its own product so a row's result does not depend on K."""
    return np.matmul(x[:, None, :], w)[:, 0, :]


def clip_standardized(values: np.ndarray, bound: float) -> np.ndarray:
    """`values` clipped to ±bound in place (config schema 3); an infinite bound, schema 2's,
    leaves them untouched, bit for bit and at no cost."""
    if math.isfinite(bound):
        np.clip(values, -bound, bound, out=values)
    return values


def lstm_cell(gates: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LSTM state update from pre-activation gates in torch's order (input, forget, cell, output)."""
    hidden = c.shape[1]
    sig = np.tanh(0.5 * gates)  # sigmoid(x) = (1 + tanh(x/2)) / 2, in place: few temporaries
    sig += 1.0
    sig *= 0.5
    i, f, o = sig[:, :hidden], sig[:, hidden : 2 * hidden], sig[:, 3 * hidden :]
    c = f * c + i * np.tanh(gates[:, 2 * hidden : 3 * hidden])
    return o * np.tanh(c), c


def lstm_step(
    x: np.ndarray, h: np.ndarray, c: np.ndarray, w: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One LSTM step; w = [W_ih; W_hh]^T, b = b_ih + b_hh."""
    return lstm_cell(rowwise_matmul(np.concatenate([x, h], axis=1), w) + b, c)


@dataclass(frozen=True)
class ExtractorWeights:
    """What a worker needs to run an extractor: its kind, numpy arrays, and a version number that
    changes whenever the weights do (so workers rebuild only when needed)."""

    kind: str
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    version: int = 0

    @property
    def key(self) -> tuple[str, int]:
        """What tells two extractors apart for a worker: kernels are rebuilt, and rows stepped
        together, by this alone."""
        return self.kind, self.version


class Kernel:
    """Stateless by default: the identity's and the autoencoder's features are the observation's alone."""

    feature_dim: int

    def reserve(self, rows: int) -> None:
        """State for `rows` rows, none of them started."""

    def start_rows(self, rows: np.ndarray, obs: np.ndarray) -> None:
        """Episodes begin in `rows`, with first observations `obs`."""

    def start(self, obs: np.ndarray) -> None:
        """One episode per row of `obs`, all beginning now."""
        self.reserve(obs.shape[0])
        self.start_rows(np.arange(obs.shape[0]), obs)

    def features(self, rows: Rows, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def acted(self, rows: Rows, actions: np.ndarray) -> None:
        pass


class IdentityKernel(Kernel):
    """EtE: the policy sees the observation."""

    def __init__(self, obs_dim: int) -> None:
        self.feature_dim = obs_dim

    def features(self, rows: Rows, obs: np.ndarray) -> np.ndarray:
        return obs


class _Standardized:
    """The extractor's standardisation: an export without `obs_clip` (schema 2's) has no bound."""

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        self.obs_mean = arrays["obs_mean"]
        self.obs_inv_std = 1.0 / arrays["obs_std"]
        self.obs_clip = float(arrays["obs_clip"]) if "obs_clip" in arrays else math.inf

    def standardize(self, obs: np.ndarray) -> np.ndarray:
        return clip_standardized((obs - self.obs_mean) * self.obs_inv_std, self.obs_clip)


class AEKernel(_Standardized, Kernel):
    """AE: z_t = tanh(W o_t + b), the autoencoder's code."""

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        super().__init__(arrays)
        self.enc_w, self.enc_b = arrays["enc_w"], arrays["enc_b"]
        self.feature_dim = self.enc_b.size

    def code(self, obs: np.ndarray) -> np.ndarray:
        return np.tanh(rowwise_matmul(self.standardize(obs), self.enc_w) + self.enc_b)

    def features(self, rows: Rows, obs: np.ndarray) -> np.ndarray:
        return self.code(obs)


class AEFMKernel(AEKernel):
    """AE-FM: [z_t, h_t], h_t the forward model's LSTM state before a_t is chosen; the state runs
    over the whole episode and is zero at its start."""

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        super().__init__(arrays)
        self.fm_w, self.fm_b = arrays["fm_w"], arrays["fm_b"]
        self.hidden = self.fm_b.size // 4
        self.feature_dim = self.enc_b.size + self.hidden
        self._h = self._c = self._z = np.zeros((0, self.hidden))

    def reserve(self, rows: int) -> None:
        self._h = np.zeros((rows, self.hidden))
        self._c = np.zeros((rows, self.hidden))
        self._z = np.zeros((rows, self.enc_b.size))

    def start_rows(self, rows: np.ndarray, obs: np.ndarray) -> None:
        self._h[rows] = self._c[rows] = self._z[rows] = 0.0

    def features(self, rows: Rows, obs: np.ndarray) -> np.ndarray:
        z = self.code(obs)
        self._z[rows] = z
        return np.concatenate([z, self._h[rows]], axis=1)

    def acted(self, rows: Rows, actions: np.ndarray) -> None:
        x = np.concatenate([self._z[rows], actions], axis=1)
        self._h[rows], self._c[rows] = lstm_step(x, self._h[rows], self._c[rows], self.fm_w, self.fm_b)


class SequenceKernel(_Standardized, Kernel):
    """StS and FStS: the encoder LSTM's final state over the window o_{t-4..t}; at an episode's
    start the window is filled with o_0.

    The encoder restarts from a zero state on every window, so a feature needs `window` LSTM steps.
    They are staggered rather than run in a row: the windows that will end at t..t+4 all read o_t
    at step t, as their 5th, 4th, ..., 1st input, so one LSTM step over 5 rows advances all of
    them, and the window that is complete gives the feature. Each row sees exactly the products
    and gates a window run on its own would (row-wise products; a zero state's recurrent product
    is exactly zero), at a fifth of the numpy calls. An observation's input projection
    W_ih·o + b is computed once, for all five.
    """

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        super().__init__(arrays)
        w, self.enc_b = arrays["enc_w"], arrays["enc_b"]
        n_in = self.obs_mean.size
        self.w_ih, self.w_hh = np.ascontiguousarray(w[:n_in]), np.ascontiguousarray(w[n_in:])
        self.window = int(arrays["window"])
        self.feature_dim = self.enc_b.size // 4
        # per row, the states of the windows that have read window - 1, ..., 1, 0 of their inputs;
        # the last is a new window's zero state and is never written
        self._h = self._c = np.zeros((0, self.window, self.feature_dim))

    def _project(self, obs: np.ndarray) -> np.ndarray:
        return rowwise_matmul(self.standardize(obs), self.w_ih) + self.enc_b

    def reserve(self, rows: int) -> None:
        self._h = np.zeros((rows, self.window, self.feature_dim))
        self._c = np.zeros((rows, self.window, self.feature_dim))

    def start_rows(self, rows: np.ndarray, obs: np.ndarray) -> None:
        """The windows in progress at t = 0 have read o_0 only, 1 to window - 1 times."""
        projected = self._project(obs)
        h, c = lstm_cell(projected, np.zeros((len(rows), self.feature_dim)))
        for read in range(1, self.window):
            self._h[rows, -1 - read], self._c[rows, -1 - read] = h, c
            if read < self.window - 1:
                h, c = lstm_cell(projected + rowwise_matmul(h, self.w_hh), c)

    def features(self, rows: Rows, obs: np.ndarray) -> np.ndarray:
        n = obs.shape[0]
        states = (n * self.window, self.feature_dim)
        gates = rowwise_matmul(self._h[rows].reshape(states), self.w_hh).reshape(n, self.window, -1)
        gates += self._project(obs)[:, None, :]
        h, c = lstm_cell(gates.reshape(states[0], -1), self._c[rows].reshape(states))
        h, c = h.reshape(n, self.window, -1), c.reshape(n, self.window, -1)
        self._h[rows, :-1], self._c[rows, :-1] = h[:, 1:], c[:, 1:]
        return h[:, 0]


KERNELS = {"AE": AEKernel, "AE-FM": AEFMKernel, "StS": SequenceKernel, "FStS": SequenceKernel}


def make_kernel(weights: ExtractorWeights | None, obs_dim: int) -> Kernel:
    """The kernel for `weights`; None (EtE) gives the identity."""
    if weights is None:
        return IdentityKernel(obs_dim)
    return KERNELS[weights.kind](weights.arrays)
