"""StS's and FStS's minibatch update with their LSTMs' steps compiled (features.training = "numba").

The numpy update (sequence_update) does the work that does not depend on the recurrence in
whole-array calls: the encoder's input projection, the output layer, the weight gradients but
W_hh's, Adam. What is left are the five steps of each LSTM, forward and back, a dozen numpy calls
each on arrays of a few thousand numbers, plus passes over all steps for the activations'
derivatives: most of an update (docs/benchmarks.md#feature-training). Here each direction of each
LSTM is one compiled call: the recurrent product is BLAS's gemm as before (numba's np.dot), and
everything elementwise around it is one loop over the step's units, the gates' derivatives
computed where they are used instead of stored. The arithmetic is float32 as in numpy and torch,
but tanh and the sigmoids are numba_support.tanh_float32 (a rational function, within 6 ulp) and
W_hh's gradient is summed in another order, so the numbers are torch's to float32 rounding, not
numpy's bits.
"""

from __future__ import annotations

import numpy as np
import torch

from evofeat.features.adam_compiled import CompiledAdam
from evofeat.features.models import SequenceToSequence
from evofeat.features.sequence_update import SequenceUpdate, _LSTMWeights, _Recurrence
from evofeat.nets.numba_support import compiled_training, njit, require_numba, tanh_float32


@njit
def _forward(projected, w_hh_t, scale, act, c, tc, h, h_prev, gates):
    """The LSTM from a zero state: projected (B, steps or 1, 4H) is x_t W_ih^T + b (one row for
    the same input at every step), w_hh_t is W_hh^T. Writes the gates' activations (i, f, g, o)
    to act (steps, B, 4H), the cells to c[t + 1], tanh(c_t) to tc and h_t to h (B, steps, H).
    A gate's activation is s tanh(s x) + 1 - s, s = scale's 1/2 for the sigmoids and 1 for g.
    The loops stay short in arrays: with few of them the compiler vectorises them (checking
    that they do not overlap), with many it gave up and made every tanh a scalar one."""
    steps, batch, hidden = tc.shape
    for t in range(steps):
        pre = projected[:, t if projected.shape[1] > 1 else 0]
        if t == 0:
            gates[...] = pre
        else:
            np.dot(h_prev, w_hh_t, gates)
            gates += pre
        a = act[t]
        for b in range(batch):
            for r in range(4 * hidden):
                s = scale[r]
                a[b, r] = s * tanh_float32(s * gates[b, r]) + (np.float32(1.0) - s)
        c_prev, c_next, tanh_c = c[t], c[t + 1], tc[t]
        for b in range(batch):
            for u in range(hidden):
                c_next[b, u] = a[b, hidden + u] * c_prev[b, u] + a[b, u] * a[b, 2 * hidden + u]
            for u in range(hidden):
                tanh_c[b, u] = tanh_float32(c_next[b, u])
            for u in range(hidden):
                h_prev[b, u] = a[b, 3 * hidden + u] * tanh_c[b, u]
        h[:, t] = h_prev


@njit
def _backward(act, c, tc, h, dh_out, dh_last, w_hh, dgates, dw_hh, d, dh, dc_next, dc_step, h_prev, dw_step):
    """BPTT given dh_out (B, steps, H), the loss's gradient with respect to each step's output,
    and dh_last (B, H), with respect to the last state (zeros where there is none): the gate
    pre-activations' gradients into dgates[b, t] and W_hh's into dw_hh."""
    steps, batch, hidden = tc.shape
    dw_hh[...] = 0.0
    dh[...] = dh_last
    dc_next[...] = 0.0
    one = np.float32(1.0)
    for t in range(steps - 1, -1, -1):
        a, c_prev, tanh_c = act[t], c[t], tc[t]
        for b in range(batch):  # short loops again, for the compiler (see _forward)
            grad_h, grad_c, dc, d_b, a_b = dh[b], dc_next[b], dc_step[b], d[b], a[b]
            for u in range(hidden):
                grad_h[u] += dh_out[b, t, u]
            for u in range(hidden):
                dc[u] = grad_h[u] * a_b[3 * hidden + u] * (one - tanh_c[b, u] * tanh_c[b, u]) + grad_c[u]
            for u in range(hidden):
                i = a_b[u]
                d_b[u] = dc[u] * a_b[2 * hidden + u] * (i * (one - i))
            for u in range(hidden):
                f = a_b[hidden + u]
                d_b[hidden + u] = dc[u] * c_prev[b, u] * (f * (one - f))
            for u in range(hidden):
                g = a_b[2 * hidden + u]
                d_b[2 * hidden + u] = dc[u] * a_b[u] * (one - g * g)
            for u in range(hidden):
                o = a_b[3 * hidden + u]
                d_b[3 * hidden + u] = grad_h[u] * tanh_c[b, u] * (o * (one - o))
            for u in range(hidden):
                grad_c[u] = dc[u] * a_b[hidden + u]
        dgates[:, t] = d
        if t > 0:  # the first step starts from h = 0: no recurrent product, no gradient through it
            h_prev[...] = h[:, t - 1]
            np.dot(d.T, h_prev, dw_step)
            dw_hh += dw_step
            np.dot(d, w_hh, dh)


class _CompiledRecurrence(_Recurrence):
    """_Recurrence whose steps are the compiled `_forward` and `_backward`; the layouts of its
    results (h, dgates) are the numpy recurrence's, so the rest of the update reads them alike."""

    def __init__(self, w: _LSTMWeights, steps: int, batch: int, gates_batch_major: bool) -> None:
        super().__init__(w, steps, batch, gates_batch_major)
        hidden = w.hidden
        self._h_prev = np.empty((batch, hidden), np.float32)
        self._d = np.empty((batch, 4 * hidden), np.float32)
        self._no_dh_out = np.zeros((batch, steps, hidden), np.float32)
        self._no_dh_last = np.zeros((batch, hidden), np.float32)
        self._scale = np.full(4 * hidden, 0.5, np.float32)  # the sigmoids' 1/2, g's 1
        self._scale[2 * hidden : 3 * hidden] = 1.0
        self._dgates_bt = self.dgates if gates_batch_major else self.dgates.transpose(1, 0, 2)  # [b, t]

    def forward(self, projected: np.ndarray) -> None:
        _forward(projected, self.w.w_hh.T, self._scale, self.act, self.c, self.tc, self.h, self._h_prev, self._gates)

    def backward(self, dh_out: np.ndarray | None, dh_last: np.ndarray | None, dw_hh: np.ndarray) -> None:
        _backward(
            self.act, self.c, self.tc, self.h, self._no_dh_out if dh_out is None else dh_out,
            self._no_dh_last if dh_last is None else dh_last, self.w.w_hh, self._dgates_bt, dw_hh, self._d,
            self._dh, self._dc_next, self._dc, self._h_prev, self._dw,
        )


class CompiledSequenceUpdate(SequenceUpdate):
    """SequenceUpdate whose LSTM steps are compiled (needs evofeat[numba])."""

    recurrence = _CompiledRecurrence
    adam_class = CompiledAdam

    def __init__(self, model: SequenceToSequence, optimizer: torch.optim.Adam, training: str) -> None:
        require_numba(*compiled_training(training))
        super().__init__(model, optimizer)
