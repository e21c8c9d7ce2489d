"""AE-FM's minibatch update with its LSTM's steps compiled (features.training = "numba-aefm").

The numpy update (forward_model_update) already does everything that does not depend on the
recurrence in whole-array calls. What is left are the 50 steps of a chunk, forward and back, eight
and five numpy calls each on arrays of a few hundred numbers, where the calls cost more than their
arithmetic. Here each direction is one compiled call over all steps, on the same workspace and in
the same float32 arithmetic, operation for operation. Only the order of a product's sum differs
from BLAS's (each gate accumulates its inputs in index order), and tanh is evaluated in float64
and rounded, so the numbers are numpy-aefm's and torch's to float32 rounding, not bit for bit.
"""

from __future__ import annotations

import numpy as np
import torch

from evofeat.features.adam_compiled import CompiledAdam
from evofeat.features.forward_model_update import ForwardModelUpdate, _Workspace
from evofeat.features.models import AutoEncoderForwardModel
from evofeat.nets.numba_support import compiled_training, njit, require_numba, tanh


@njit
def _forward(w_t, x, y, tc):
    """The recurrence over x (L + 1, width, n) from a zero state; w_t (width, 4H) is the ordered
    gate weights (o, i, f, g, the sigmoid rows halved) transposed. Writes the activations and
    c_{t-1} to y (L + 1, 5, H, n), tanh(c_t) to tc and h_t to x[t + 1, :H]."""
    steps, hidden, chunks = tc.shape
    width, n_gates = w_t.shape
    half = np.float32(0.5)
    gates = np.empty(n_gates, np.float32)
    for t in range(steps):
        for k in range(chunks):
            gates[:] = 0.0
            for j in range(width):
                xj = x[t, j, k]
                for r in range(n_gates):
                    gates[r] += xj * w_t[j, r]
            for u in range(hidden):
                o = np.float32(tanh(gates[u])) * half + half
                i = np.float32(tanh(gates[hidden + u])) * half + half
                f = np.float32(tanh(gates[2 * hidden + u])) * half + half
                g = np.float32(tanh(gates[3 * hidden + u]))
                c = i * g + f * y[t, 4, u, k]
                tanh_c = np.float32(tanh(c))
                y[t, 0, u, k], y[t, 1, u, k], y[t, 2, u, k], y[t, 3, u, k] = o, i, f, g
                y[t + 1, 4, u, k] = c
                tc[t, u, k] = tanh_c
                x[t + 1, u, k] = o * tanh_c


@njit
def _backward(w_back, e, dh_dc, q_f, dgate_o, dgate_ifg):
    """Backward through the steps, last first: dh_t from [dz_{t+1}, dhead_t] through
    w_back (5H, H) = [W_hh ordered; head], then dc_t and the gates' gradients into e[t]."""
    steps, _, hidden, chunks = q_f.shape
    rows = w_back.shape[0]
    dh = np.empty(hidden, np.float32)
    for t in range(steps - 1, -1, -1):
        for k in range(chunks):
            dh[:] = 0.0
            for r in range(rows):
                er = e[t + 1, r // hidden, r % hidden, k]
                for u in range(hidden):
                    dh[u] += er * w_back[r, u]
            for u in range(hidden):
                dc = dh[u] * q_f[t, 0, u, k] + dh_dc[t + 1, 1, u, k] * q_f[t, 1, u, k]
                dh_dc[t + 1, 0, u, k] = dh[u]
                dh_dc[t, 1, u, k] = dc
                e[t, 0, u, k] = dh[u] * dgate_o[t, u, k]
                e[t, 1, u, k] = dc * dgate_ifg[t, 0, u, k]
                e[t, 2, u, k] = dc * dgate_ifg[t, 1, u, k]
                e[t, 3, u, k] = dc * dgate_ifg[t, 2, u, k]


class CompiledForwardModelUpdate(ForwardModelUpdate):
    """ForwardModelUpdate whose recurrence steps are the compiled `_forward` and `_backward`, and
    whose Adam step is compiled too (the same numbers)."""

    adam_class = CompiledAdam

    def __init__(self, model: AutoEncoderForwardModel, optimizer: torch.optim.Adam, training: str) -> None:
        require_numba(*compiled_training(training))
        super().__init__(model, optimizer)
        self._w_gates_t = np.empty(self.w_gates.T.shape, np.float32)

    def _arrange_weights(self) -> None:
        super()._arrange_weights()
        self._w_gates_t[...] = self.w_gates.T

    def _forward_steps(self, ws: _Workspace) -> None:
        _forward(self._w_gates_t, ws.x, ws.y, ws.tc)

    def _backward_steps(self, ws: _Workspace) -> None:
        _backward(self.w_back, ws.e, ws.dh_dc, ws.q_f, ws.dgate_o, ws.dgate_ifg)
