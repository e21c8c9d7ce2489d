"""The minibatch update of the sequence-to-sequence extractors (StS, FStS) written out in numpy:
forward pass, backpropagation through time by hand, and Adam, on the torch model's own parameter
and optimiser memory.

Why: in torch eager on one CPU thread an update is mostly the dispatch of many small operations
(two 5-step LSTMs, their backward, Adam over 11 tensors; docs/benchmarks.md#feature-training);
numpy's per-operation cost is a fraction of torch's, and what the model allows is shared: the
decoder's input is the encoder's final state at every step, so its input projection is computed
once, and the first step of each LSTM (zero state) needs no recurrent product. The math is
torch's (nn.LSTM with gates i, f, g, o, MSE, torch.optim.Adam); a test holds the weights to the
reference's within float32 rounding over hundreds of updates. Parameters and Adam state are numpy
views of the torch tensors, so checkpoints, export and the torch reference (`features.training =
"torch"`) see one model; call `sync` before the optimiser's state is read.

Every number of an update is the one the first version of this file computed (the runs of
`features.training = "numpy"` must compute again what they computed): later versions changed only
where the numbers go (preallocated buffers, `out=`, work that does not depend on the recurrence
done once for all steps), never an operation or its order, and a gemm's operands only by their
strides.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from evofeat.features.models import SequenceToSequence


class FlatAdam:
    """torch.optim.Adam's arithmetic on a model whose parameters, gradients and two moments live
    in three flat float32 buffers (the torch tensors become views of them), so a step is a dozen
    whole-buffer operations instead of a dozen per tensor. Made at the start of a training phase;
    it takes over the optimiser's moments and step count and gives them back with `sync`."""

    def __init__(self, model: nn.Module, optimizer: torch.optim.Adam) -> None:
        if len(optimizer.param_groups) != 1:
            raise ValueError("one parameter group expected")
        group = optimizer.param_groups[0]
        if group["amsgrad"] or group["maximize"] or group["weight_decay"]:
            raise ValueError("plain Adam expected (no amsgrad, maximize or weight decay)")
        self.group = group
        params = list(model.parameters())
        total = sum(p.numel() for p in params)
        self.values, self.grads = np.empty(total, np.float32), np.zeros(total, np.float32)
        self.exp_avg, self.exp_avg_sq = np.zeros(total, np.float32), np.zeros(total, np.float32)
        self._scratch = np.empty(total, np.float32)
        self.grad: dict[str, np.ndarray] = {}  # each parameter's part of `grads`, in its shape, by name
        steps = set()
        offset = 0
        for name, p in model.named_parameters():
            n, shape = p.numel(), tuple(p.shape)
            part = slice(offset, offset + n)
            self.values[part] = p.detach().numpy().ravel()
            state = optimizer.state[p]
            if state:
                self.exp_avg[part] = state["exp_avg"].numpy().ravel()
                self.exp_avg_sq[part] = state["exp_avg_sq"].numpy().ravel()
                steps.add(float(state["step"]))
            else:
                steps.add(0.0)
            p.data = torch.from_numpy(self.values[part]).view(shape)
            state["exp_avg"] = torch.from_numpy(self.exp_avg[part]).view(shape)
            state["exp_avg_sq"] = torch.from_numpy(self.exp_avg_sq[part]).view(shape)
            state["step"] = torch.tensor(0.0)
            self.grad[name] = self.grads[part].reshape(shape)
            offset += n
        if len(steps) != 1:
            raise ValueError(f"Adam's parameters have different step counts: {sorted(steps)}")
        self._states = [optimizer.state[p] for p in params]
        self.step_count = int(steps.pop())
        self.sync()

    def sync(self) -> None:
        """Write Adam's step count into the torch optimiser's state (before it is saved)."""
        for state in self._states:
            state["step"].fill_(float(self.step_count))

    def step(self) -> None:
        """One Adam step from the gradients in `grads`."""
        beta1, beta2 = self.group["betas"]
        self.step_count += 1
        grad, m, v, scratch = self.grads, self.exp_avg, self.exp_avg_sq, self._scratch
        np.subtract(grad, m, out=scratch)
        scratch *= np.float32(1.0 - beta1)
        m += scratch  # torch: exp_avg.lerp_(grad, 1 - beta1)
        v *= np.float32(beta2)
        np.multiply(grad, grad, out=scratch)
        scratch *= np.float32(1.0 - beta2)
        v += scratch
        np.sqrt(v, out=scratch)
        scratch /= np.float32(math.sqrt(1.0 - beta2**self.step_count))
        scratch += np.float32(self.group["eps"])
        np.divide(m, scratch, out=scratch)
        scratch *= np.float32(self.group["lr"] / (1.0 - beta1**self.step_count))
        self.values -= scratch


class _LSTMWeights:
    """numpy views of one nn.LSTM layer's weights (gates i, f, g, o along the 4H axis)."""

    def __init__(self, lstm: nn.LSTM) -> None:
        self.w_ih = lstm.weight_ih_l0.detach().numpy()  # (4H, in)
        self.w_hh = lstm.weight_hh_l0.detach().numpy()  # (4H, H)
        self.b_ih = lstm.bias_ih_l0.detach().numpy()
        self.b_hh = lstm.bias_hh_l0.detach().numpy()
        self.hidden = self.w_hh.shape[1]


class _Recurrence:
    """One LSTM from a zero state over `steps` steps at one batch size, forward and backward, in
    buffers kept from update to update. The hidden states are stored batch-major, (B, steps, H),
    so the decoder's are the output layer's rows as they are; the gate gradients batch-major or
    time-major, as their consumer reads them (the encoder's: a gemm over (B*steps) rows; the
    decoder's: a sum over the steps)."""

    def __init__(self, w: _LSTMWeights, steps: int, batch: int, gates_batch_major: bool) -> None:
        hidden = w.hidden
        self.w, self.steps = w, steps
        self.act = np.empty((steps, batch, 4 * hidden), np.float32)  # sigmoid(i, f, o), tanh(g)
        self.deriv = np.empty_like(self.act)  # each gate's activation derivative
        self.c = np.zeros((steps + 1, batch, hidden), np.float32)  # c[t + 1]: the cell after step t
        self.tc = np.empty((steps, batch, hidden), np.float32)
        self.h = np.empty((batch, steps, hidden), np.float32)
        self.gc_i = np.empty((steps, batch, 3, hidden), np.float32)  # g, c_prev, i: dc's factors
        self.dtanh_o = np.empty((steps, batch, hidden), np.float32)  # (1 - tanh(c)^2) o
        if gates_batch_major:
            self.dgates = np.empty((batch, steps, 4 * hidden), np.float32)
            self.dgate = [self.dgates[:, t] for t in range(steps)]
        else:
            self.dgates = np.empty((steps, batch, 4 * hidden), np.float32)
            self.dgate = list(self.dgates)
        self._gates = np.empty((batch, 4 * hidden), np.float32)
        self._ig = np.empty((batch, hidden), np.float32)
        self._dh = np.empty((batch, hidden), np.float32)
        self._dh_next = np.empty((batch, hidden), np.float32)
        self._dc = np.empty((batch, hidden), np.float32)
        self._dc_next = np.empty((batch, hidden), np.float32)
        self._dw = np.empty_like(w.w_hh)

    def forward(self, projected: np.ndarray) -> None:
        """projected[:, t] = x_t W_ih^T + b, (B, steps, 4H), or (B, 1, 4H) for the same input at
        every step; the hidden states land in self.h."""
        w, hidden, act = self.w, self.w.hidden, self.act
        g_part = slice(2 * hidden, 3 * hidden)
        for t in range(self.steps):
            pre = projected[:, t if projected.shape[1] > 1 else 0]
            if t == 0:
                gates = pre
            else:
                gates = np.matmul(self.h[:, t - 1], w.w_hh.T, out=self._gates)
                gates += pre
            a = act[t]
            np.negative(gates, out=a)  # sigmoid(x) = 1 / (1 + exp(-x))
            np.exp(a, out=a)
            a += 1.0
            np.reciprocal(a, out=a)
            np.tanh(gates[:, g_part], out=a[:, g_part])
            i, f, g, o = (a[:, k * hidden : (k + 1) * hidden] for k in range(4))
            c = self.c[t + 1]
            np.multiply(f, self.c[t], out=c)
            np.multiply(i, g, out=self._ig)
            c += self._ig
            np.tanh(c, out=self.tc[t])
            np.multiply(o, self.tc[t], out=self.h[:, t])
        deriv, g_act, g_deriv = self.deriv, act[..., g_part], self.deriv[..., g_part]
        np.subtract(1.0, act, out=deriv)
        deriv *= act  # sigmoid' = s (1 - s) ...
        np.multiply(g_act, g_act, out=g_deriv)
        np.subtract(1.0, g_deriv, out=g_deriv)  # ... and tanh' = 1 - g^2
        self.gc_i[:, :, 0] = g_act
        self.gc_i[:, :, 1] = self.c[:-1]
        self.gc_i[:, :, 2] = act[..., :hidden]
        np.multiply(self.tc, self.tc, out=self.dtanh_o)
        np.subtract(1.0, self.dtanh_o, out=self.dtanh_o)
        self.dtanh_o *= act[..., 3 * hidden :]

    def backward(self, dh_out: np.ndarray | None, dh_last: np.ndarray | None, dw_hh: np.ndarray) -> None:
        """BPTT: the gradients of the gate pre-activations at every step into self.dgate, and of
        W_hh into dw_hh, given the loss's gradient with respect to each step's output (B, steps,
        H; None: none) and to the last state (None: none)."""
        w, hidden = self.w, self.w.hidden
        dh_next, have_dc_next = dh_last, False
        dw_hh.fill(0.0)
        for t in reversed(range(self.steps)):
            a = self.act[t]
            if dh_out is None:
                dh = dh_next
            elif dh_next is None:
                dh = dh_out[:, t]
            else:
                dh = np.add(dh_out[:, t], dh_next, out=self._dh)
            dc = np.multiply(self.dtanh_o[t], dh, out=self._dc)
            if have_dc_next:
                dc += self._dc_next
            d = self.dgate[t]
            np.multiply(dc[:, None, :], self.gc_i[t], out=d[:, : 3 * hidden].reshape(-1, 3, hidden))
            np.multiply(dh, self.tc[t], out=d[:, 3 * hidden :])
            d *= self.deriv[t]
            np.multiply(dc, a[:, hidden : 2 * hidden], out=self._dc_next)
            have_dc_next = True
            if t > 0:  # the first step starts from h = 0: no recurrent product, no gradient through it
                np.matmul(d.T, self.h[:, t - 1], out=self._dw)
                dw_hh += self._dw
                dh_next = np.matmul(d, w.w_hh, out=self._dh_next)
            else:
                dh_next = None


class _Workspace:
    """The buffers of one batch size (an epoch's last minibatch is smaller)."""

    def __init__(
        self, recurrence: type[_Recurrence], encoder: _LSTMWeights, decoder: _LSTMWeights, batch: int, steps: int,
        obs: int,
    ) -> None:
        hidden = encoder.hidden
        self.encoder = recurrence(encoder, steps, batch, gates_batch_major=True)
        self.decoder = recurrence(decoder, steps, batch, gates_batch_major=False)
        self.projected = np.empty((batch, steps, 4 * hidden), np.float32)
        self.dec_in = np.empty((batch, 4 * hidden), np.float32)
        self.error = np.empty((batch * steps, obs), np.float32)
        self.squared = np.empty_like(self.error)
        self.d_states = np.empty((batch, steps, hidden), np.float32)
        self.d_dec_in = np.empty((batch, 4 * hidden), np.float32)
        self.d_code = np.empty((batch, hidden), np.float32)
        self.enc_bias = np.empty(4 * hidden, np.float32)
        self.dec_bias = np.empty(4 * hidden, np.float32)


class SequenceUpdate:
    """Minibatch updates of a SequenceToSequence model with its torch Adam optimiser, in numpy."""

    recurrence = _Recurrence  # the LSTMs' steps forward and back (sequence_compiled: compiled)
    adam_class = FlatAdam  # (adam_compiled: the same numbers, compiled)

    def __init__(self, model: SequenceToSequence, optimizer: torch.optim.Adam) -> None:
        self.adam = self.adam_class(model, optimizer)
        self.encoder = _LSTMWeights(model.encoder)
        self.decoder = _LSTMWeights(model.decoder)
        self.out_w = model.output.weight.detach().numpy()  # (obs, H)
        self.out_b = model.output.bias.detach().numpy()
        self._workspaces: dict[tuple[int, int, int], _Workspace] = {}

    def sync(self) -> None:
        """Write Adam's step count into the torch optimiser's state (before it is saved)."""
        self.adam.sync()

    def _backward_into_grads(self, windows: np.ndarray, targets: np.ndarray) -> float:
        batch, steps, obs = windows.shape
        key = (batch, steps, obs)
        if key not in self._workspaces:
            self._workspaces[key] = _Workspace(self.recurrence, self.encoder, self.decoder, batch, steps, obs)
        ws = self._workspaces[key]
        enc, dec, grad = self.encoder, self.decoder, self.adam.grad
        flat = windows.reshape(batch * steps, obs)
        projected = ws.projected
        np.matmul(flat, enc.w_ih.T, out=projected.reshape(batch * steps, -1))
        projected += np.add(enc.b_ih, enc.b_hh, out=ws.enc_bias)
        ws.encoder.forward(projected)
        code = ws.encoder.h[:, -1]
        dec_in = np.matmul(code, dec.w_ih.T, out=ws.dec_in)  # the same input at every step: projected once
        dec_in += np.add(dec.b_ih, dec.b_hh, out=ws.dec_bias)
        ws.decoder.forward(dec_in[:, None])
        states = ws.decoder.h.reshape(batch * steps, dec.hidden)
        error = np.matmul(states, self.out_w.T, out=ws.error)
        error += self.out_b
        error -= targets.reshape(batch * steps, obs)
        loss = float(np.mean(np.multiply(error, error, out=ws.squared), dtype=np.float64))

        d_out = error
        d_out *= np.float32(2.0 / error.size)
        np.matmul(d_out.T, states, out=grad["output.weight"])
        np.sum(d_out, axis=0, out=grad["output.bias"])
        d_states = ws.d_states
        np.matmul(d_out, self.out_w, out=d_states.reshape(batch * steps, dec.hidden))
        ws.decoder.backward(d_states, None, grad["decoder.weight_hh_l0"])
        d_dec_in = np.sum(ws.decoder.dgates, axis=0, out=ws.d_dec_in)
        ws.encoder.backward(None, np.matmul(d_dec_in, dec.w_ih, out=ws.d_code), grad["encoder.weight_hh_l0"])
        d_projected = ws.encoder.dgates.reshape(batch * steps, -1)
        np.matmul(d_projected.T, flat, out=grad["encoder.weight_ih_l0"])
        np.sum(d_projected, axis=0, out=grad["encoder.bias_ih_l0"])
        grad["encoder.bias_hh_l0"][...] = grad["encoder.bias_ih_l0"]
        np.matmul(d_dec_in.T, code, out=grad["decoder.weight_ih_l0"])
        np.sum(d_dec_in, axis=0, out=grad["decoder.bias_ih_l0"])
        grad["decoder.bias_hh_l0"][...] = grad["decoder.bias_ih_l0"]
        return loss

    def __call__(self, windows: np.ndarray, targets: np.ndarray) -> float:
        """One update on a minibatch (B, window, obs) float32; returns its loss before the step."""
        loss = self._backward_into_grads(windows, targets)
        self.adam.step()
        return loss
