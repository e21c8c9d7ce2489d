"""numpy inference of the feature extractors, batched over the K episodes a worker steps (DESIGN §4).

Every extractor's weights are shared by all K individuals, but each row is still multiplied on its
own (`rowwise_matmul`): a BLAS product over K rows gives a row different last bits depending on K,
and K changes as episodes end and with the number of workers. Results must not.

Kernels keep the per-episode state (the 5-step window, the forward model's LSTM state) for all K
rows and are driven by the evaluator: `start` at reset, `features` each step, `acted` once the
actions of that step are known.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def rowwise_matmul(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """x (K, n) @ w (n, m), each row by its own product so a row's result does not depend on K."""
    return np.matmul(x[:, None, :], w)[:, 0, :]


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


class IdentityKernel:
    """EtE: the policy sees the observation."""

    def __init__(self, obs_dim: int) -> None:
        self.feature_dim = obs_dim

    def start(self, obs: np.ndarray) -> None:
        pass

    def features(self, rows: np.ndarray, obs: np.ndarray) -> np.ndarray:
        return obs

    def acted(self, rows: np.ndarray, actions: np.ndarray) -> None:
        pass


class _Standardized:
    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        self.obs_mean = arrays["obs_mean"]
        self.obs_inv_std = 1.0 / arrays["obs_std"]

    def standardize(self, obs: np.ndarray) -> np.ndarray:
        return (obs - self.obs_mean) * self.obs_inv_std


class AEKernel(_Standardized):
    """AE: z_t = tanh(W o_t + b), the autoencoder's code."""

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        super().__init__(arrays)
        self.enc_w, self.enc_b = arrays["enc_w"], arrays["enc_b"]
        self.feature_dim = self.enc_b.size

    def code(self, obs: np.ndarray) -> np.ndarray:
        return np.tanh(rowwise_matmul(self.standardize(obs), self.enc_w) + self.enc_b)

    def start(self, obs: np.ndarray) -> None:
        pass

    def features(self, rows: np.ndarray, obs: np.ndarray) -> np.ndarray:
        return self.code(obs)

    def acted(self, rows: np.ndarray, actions: np.ndarray) -> None:
        pass


class AEFMKernel(AEKernel):
    """AE-FM: [z_t, h_t], h_t the forward model's LSTM state before a_t is chosen; the state runs
    over the whole episode and is zero at its start."""

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        super().__init__(arrays)
        self.fm_w, self.fm_b = arrays["fm_w"], arrays["fm_b"]
        self.hidden = self.fm_b.size // 4
        self.feature_dim = self.enc_b.size + self.hidden
        self._h = self._c = self._z = np.zeros((0, self.hidden))

    def start(self, obs: np.ndarray) -> None:
        k = obs.shape[0]
        self._h = np.zeros((k, self.hidden))
        self._c = np.zeros((k, self.hidden))
        self._z = np.zeros((k, self.enc_b.size))

    def features(self, rows: np.ndarray, obs: np.ndarray) -> np.ndarray:
        z = self.code(obs)
        self._z[rows] = z
        return np.concatenate([z, self._h[rows]], axis=1)

    def acted(self, rows: np.ndarray, actions: np.ndarray) -> None:
        x = np.concatenate([self._z[rows], actions], axis=1)
        self._h[rows], self._c[rows] = lstm_step(x, self._h[rows], self._c[rows], self.fm_w, self.fm_b)


class SequenceKernel(_Standardized):
    """StS and FStS: the encoder LSTM's final state over the window o_{t-4..t}; at an episode's
    start the window is filled with o_0.

    The encoder restarts from a zero state on every window, so each step runs `window` LSTM steps.
    What can be shared is shared: an observation's input projection W_ih·o + b is computed once,
    when it enters the window, and the first step of a window needs no recurrent product.
    """

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        super().__init__(arrays)
        w, self.enc_b = arrays["enc_w"], arrays["enc_b"]
        n_in = self.obs_mean.size
        self.w_ih, self.w_hh = np.ascontiguousarray(w[:n_in]), np.ascontiguousarray(w[n_in:])
        self.window = int(arrays["window"])
        self.feature_dim = self.enc_b.size // 4
        self._projected = np.zeros((0, self.window, self.enc_b.size))

    def _project(self, obs: np.ndarray) -> np.ndarray:
        return rowwise_matmul(self.standardize(obs), self.w_ih) + self.enc_b

    def start(self, obs: np.ndarray) -> None:
        self._projected = np.repeat(self._project(obs)[:, None, :], self.window, axis=1)

    def features(self, rows: np.ndarray, obs: np.ndarray) -> np.ndarray:
        projected = np.concatenate([self._projected[rows, 1:], self._project(obs)[:, None, :]], axis=1)
        self._projected[rows] = projected
        h, c = lstm_cell(projected[:, 0], np.zeros((len(rows), self.feature_dim)))
        for t in range(1, self.window):
            h, c = lstm_cell(projected[:, t] + rowwise_matmul(h, self.w_hh), c)
        return h

    def acted(self, rows: np.ndarray, actions: np.ndarray) -> None:
        pass


KERNELS = {"AE": AEKernel, "AE-FM": AEFMKernel, "StS": SequenceKernel, "FStS": SequenceKernel}


def make_kernel(weights: ExtractorWeights | None, obs_dim: int):
    """The kernel for `weights`; None (EtE) gives the identity."""
    if weights is None:
        return IdentityKernel(obs_dim)
    return KERNELS[weights.kind](weights.arrays)
