"""The workers' per-step work compiled with numba (`eval.kernels = "numba"`, opt-in): the feature
kernels' steps and the policy's forward pass, as loops over each row's own numbers.

numpy's versions (feature_kernels, mlp_policy) spend most of a one-row step in the interpreter and
in numpy's dispatch over arrays of a few hundred values. Here a step is one call per kernel. A
row's products run over its own inputs in a fixed order (each output accumulates its inputs one by
one, which the compiler vectorises over outputs without reordering any sum), so a row's result
still does not depend on the other rows, the worker count or the chunking. No fastmath: the bits
are the same from run to run and after a resume. They are not numpy's: BLAS sums in blocks, and
tanh comes from another library, so the two paths agree to rounding, not bit for bit
(tests/nets/test_compiled_kernels.py holds them together over whole episodes).

Episode starts stay numpy's (`start_rows`, once per episode): only the steps are compiled.
Functions compile on first use and are cached on disk (numba's `cache=True`, beside this file or
in the user's cache when that is read-only), so a worker loads rather than compiles them.
"""

from __future__ import annotations

import numpy as np

from evofeat.nets.feature_kernels import (
    AEFMKernel, AEKernel, ExtractorWeights, IdentityKernel, Kernel, Rows, SequenceKernel,
)
from evofeat.nets.mlp_policy import MLPPolicy
from evofeat.nets.numba_support import njit, require_numba, tanh


@njit
def _affine(x, w, b, out):
    """out = x @ w + b for one row x (n,), w (n, m): each output accumulates x_j w_j in j's order."""
    for i in range(w.shape[1]):
        out[i] = b[i]
    for j in range(w.shape[0]):
        xj = x[j]
        for i in range(w.shape[1]):
            out[i] += xj * w[j, i]


@njit
def _accumulate(x, w, out):
    """out += x @ w for one row x (n,)."""
    for j in range(w.shape[0]):
        xj = x[j]
        for i in range(w.shape[1]):
            out[i] += xj * w[j, i]


@njit
def _standardize(obs, mean, inv_std, bound, out):
    """feature_kernels' standardisation of one row, clipped to ±bound (inf: no clip)."""
    for j in range(obs.size):
        value = (obs[j] - mean[j]) * inv_std[j]
        out[j] = min(max(value, -bound), bound)


@njit
def _lstm_cell(gates, c, h_out, c_out):
    """feature_kernels.lstm_cell for one row: gates in torch's order (input, forget, cell, output),
    the sigmoid as (1 + tanh(x/2)) / 2 as there."""
    hidden = c.size
    for u in range(hidden):
        i = (1.0 + tanh(0.5 * gates[u])) * 0.5
        f = (1.0 + tanh(0.5 * gates[hidden + u])) * 0.5
        o = (1.0 + tanh(0.5 * gates[3 * hidden + u])) * 0.5
        cell = f * c[u] + i * tanh(gates[2 * hidden + u])
        c_out[u] = cell
        h_out[u] = o * tanh(cell)


@njit
def _encode(obs, mean, inv_std, bound, w, b, out):
    """The autoencoder's code tanh(W s(o) + b) of each row of obs."""
    z = np.empty(mean.size)
    for k in range(obs.shape[0]):
        _standardize(obs[k], mean, inv_std, bound, z)
        _affine(z, w, b, out[k])
        for i in range(out.shape[1]):
            out[k, i] = tanh(out[k, i])


@njit
def _sequence_features(rows, obs, mean, inv_std, bound, w_ih, w_hh, b, h, c, out):
    """SequenceKernel.features: one LSTM step of each of a row's staggered windows, in place.
    Window w has read w fewer inputs than window 0; its new state goes to slot w - 1, read already;
    the last slot is a new window's zero state, whose recurrent product is zero."""
    window = h.shape[1]
    z = np.empty(mean.size)
    projected = np.empty(b.size)
    gates = np.empty(b.size)
    done = np.empty(h.shape[2])
    for k in range(rows.size):
        r = rows[k]
        _standardize(obs[k], mean, inv_std, bound, z)
        _affine(z, w_ih, b, projected)
        for w in range(window):
            gates[:] = projected
            if w < window - 1:
                _accumulate(h[r, w], w_hh, gates)
            if w == 0:  # the complete window: its state gives the feature and is dropped
                _lstm_cell(gates, c[r, 0], out[k], done)
            else:
                _lstm_cell(gates, c[r, w], h[r, w - 1], c[r, w - 1])


@njit
def _forward_model_step(rows, z, actions, w, b, h, c):
    """AEFMKernel.acted: the forward model's LSTM over [z_t, a_t], w = [W_ih; W_hh]^T."""
    n_z, n_a = z.shape[1], actions.shape[1]
    x = np.empty(n_z + n_a + h.shape[1])
    gates = np.empty(b.size)
    for k in range(rows.size):
        r = rows[k]
        x[:n_z] = z[r]
        x[n_z : n_z + n_a] = actions[k]
        x[n_z + n_a :] = h[r]
        _affine(x, w, b, gates)
        _lstm_cell(gates, c[r], h[r], c[r])


@njit
def _mlp_forward(params, x, n_in, hidden, n_out, out):
    """MLPPolicy's forward pass, row k with its own parameters params[k] (W1, b1, W2, b2 row-major)."""
    b1_at, w2_at = n_in * hidden, n_in * hidden + hidden
    b2_at = w2_at + hidden * n_out
    act = np.empty(hidden)
    for k in range(x.shape[0]):
        p = params[k]
        w1 = p[:b1_at].reshape(n_in, hidden)
        _affine(x[k], w1, p[b1_at:w2_at], act)
        for u in range(hidden):
            act[u] = tanh(act[u])
        _affine(act, p[w2_at:b2_at].reshape(hidden, n_out), p[b2_at : b2_at + n_out], out[k])


def _indices(rows: Rows, n: int) -> np.ndarray:
    if isinstance(rows, slice):
        return np.arange(rows.start or 0, (rows.start or 0) + n)
    return np.ascontiguousarray(rows, dtype=np.int64)


def _rowwise(obs: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(obs, dtype=np.float64)


class CompiledAEKernel(AEKernel):
    def code(self, obs: np.ndarray) -> np.ndarray:
        out = np.empty((obs.shape[0], self.enc_b.size))
        _encode(_rowwise(obs), self.obs_mean, self.obs_inv_std, self.obs_clip, self.enc_w, self.enc_b, out)
        return out


class CompiledAEFMKernel(AEFMKernel):
    code = CompiledAEKernel.code

    def acted(self, rows: Rows, actions: np.ndarray) -> None:
        index = _indices(rows, actions.shape[0])
        _forward_model_step(index, self._z, _rowwise(actions), self.fm_w, self.fm_b, self._h, self._c)


class CompiledSequenceKernel(SequenceKernel):
    def features(self, rows: Rows, obs: np.ndarray) -> np.ndarray:
        out = np.empty((obs.shape[0], self.feature_dim))
        _sequence_features(
            _indices(rows, obs.shape[0]), _rowwise(obs), self.obs_mean, self.obs_inv_std, self.obs_clip,
            self.w_ih, self.w_hh, self.enc_b, self._h, self._c, out,
        )
        return out


COMPILED_KERNELS = {
    "AE": CompiledAEKernel, "AE-FM": CompiledAEFMKernel, "StS": CompiledSequenceKernel, "FStS": CompiledSequenceKernel,
}


def make_compiled_kernel(weights: ExtractorWeights | None, obs_dim: int) -> Kernel:
    """feature_kernels.make_kernel's kernel, its steps compiled (EtE's identity has none)."""
    require_numba()
    if weights is None:
        return IdentityKernel(obs_dim)
    return COMPILED_KERNELS[weights.kind](weights.arrays)


class CompiledMLPPolicy(MLPPolicy):
    """MLPPolicy whose `layers` are the parameter rows themselves, for the compiled forward pass."""

    def __init__(self, n_inputs: int, n_outputs: int, hidden: int = 64) -> None:
        require_numba()
        super().__init__(n_inputs, n_outputs, hidden)

    def layers(self, params: np.ndarray) -> np.ndarray:  # type: ignore[override]
        params = np.asarray(params, dtype=np.float64)
        if params.ndim != 2 or params.shape[1] != self.n_params:
            raise ValueError(f"expected parameters of shape (K, {self.n_params}), got {params.shape}")
        return np.ascontiguousarray(params)

    def forward_layers(self, layers: np.ndarray, x: np.ndarray) -> np.ndarray:  # type: ignore[override]
        out = np.empty((x.shape[0], self.n_outputs))
        _mlp_forward(layers, _rowwise(x), self.n_inputs, self.hidden, self.n_outputs, out)
        return out
