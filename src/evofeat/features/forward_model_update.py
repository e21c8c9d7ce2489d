"""The minibatch update of AE-FM (the autoencoder and the forward model's LSTM over its codes)
written out in numpy: forward pass, backpropagation through time by hand, and torch's Adam
(`FlatAdam`), on the torch model's own parameter and optimiser memory.

Why: an AE-FM update is one chunk of 50 steps by default (`batch_size // sequence_steps`
sequences), so torch eager spends it on dispatch: 50 LSTM steps forward and back at batch 1.
Here a step is as few whole-row operations as the LSTM allows, which a layout of its own makes
possible:

- the gates are computed in the order o, i, f, g from one gemm over [h_{t-1}, z_t, a_t, 1]
  (recurrent and input weights and both biases side by side), with the sigmoid gates' rows
  halved, so one tanh gives all four activations (sigmoid(x) = (1 + tanh(x/2)) / 2);
- the cell sits beside g, so [i, f] * [g, c_{t-1}] and one addition make c_t;
- backward, [dh_t, dc_{t+1}] and [o_t (1 - tanh(c_t)^2), f_{t+1}] sit side by side likewise,
  and the output head's gradient sits beside the gates' gradient, so dh_t is one gemm; every
  factor that does not depend on the recurrence is computed once for all steps.

The numbers are torch's within float32 rounding, not bit for bit (a test holds them to the
reference over hundreds of updates), which is why this path has a `features.training` value of
its own ("numpy-aefm") and runs written with "numpy" keep training AE-FM with torch.
"""

from __future__ import annotations

import numpy as np
import torch

from evofeat.features.models import AutoEncoderForwardModel
from evofeat.features.sequence_update import FlatAdam


class _Workspace:
    """The buffers of one minibatch shape, N chunks of L steps. The LSTM's are (step, unit,
    chunk): every operand of a step is then one contiguous block, which numpy runs as a single
    loop (a strided view of a few hundred numbers costs several times as much)."""

    def __init__(self, chunks: int, steps: int, obs: int, act: int, hidden: int) -> None:
        n, L, H = chunks, steps, hidden
        self.width = 2 * H + act + 1
        self.x = np.zeros((L + 1, self.width, n), np.float32)  # [h_{t-1}, z_t, a_t, 1]; x[t + 1, :H] = h_t
        self.x[:, -1] = 1.0
        self.y = np.zeros((L + 1, 5, H, n), np.float32)  # sigmoid(o, i, f), tanh(g), c_{t-1}
        self.tc = np.empty((L, H, n), np.float32)
        self.ic = np.empty((2, H, n), np.float32)
        self.deriv = np.empty((L, 4, H, n), np.float32)
        self.dgate_o = np.empty((L, H, n), np.float32)  # dz_o = dh * this
        self.dgate_ifg = np.empty((L, 3, H, n), np.float32)  # dz_{i,f,g} = dc * this
        self.q_f = np.zeros((L, 2, H, n), np.float32)  # [o (1 - tanh(c)^2), f_{t+1}]
        self.dh_dc = np.zeros((L + 1, 2, H, n), np.float32)  # dh_dc[t + 1] = [dh_t, dc_{t+1}]
        self.prod = np.empty((2, H, n), np.float32)
        self.e = np.zeros((L + 1, 5, H, n), np.float32)  # e[t] = [dz_t (o, i, f, g), dhead_{t-1}]
        self.obs2 = np.empty((2 * n * L, obs), np.float32)  # o_t and o_{t+1}: one gemm codes both
        self.z2 = np.empty((2 * n * L, H), np.float32)
        self.recon = np.empty((n * L, obs), np.float32)
        self.dz = np.empty((n * L, H), np.float32)
        self.dz_act = np.empty((n * L, H), np.float32)
        self.states = np.empty((L, n, H), np.float32)  # h_t as rows (t, n) for the head
        self.pred = np.empty((L * n, H), np.float32)
        self.d_head = np.empty((L, n, H), np.float32)
        self.dw = np.empty((4 * H, self.width), np.float32)
        # each step's operands as views made once: numpy's cost at this size is per call
        flat = lambda a: a.reshape(-1)  # a view: every block here is contiguous
        x, y, e, dh_dc = self.x, self.y, self.e, self.dh_dc
        self.forward_steps = [
            (
                x[t],  # x_t
                y[t, :4].reshape(4 * H, n),  # the gates, for the gemm ...
                flat(y[t, :4]),  # ... and for tanh
                flat(y[t, :3]),  # the sigmoid gates
                flat(y[t, 1:3]),  # [i, f]
                flat(y[t, 3:5]),  # [g, c_{t-1}]
                flat(y[t + 1, 4]),  # c_t
                flat(self.tc[t]),  # tanh(c_t)
                flat(y[t, 0]),  # o
                flat(x[t + 1, :H]),  # h_t
            )
            for t in range(L)
        ]
        self.backward_steps = [
            (
                e[t + 1].reshape(5 * H, n),  # [dz_{t+1}, dhead_t]
                dh_dc[t + 1, 0],  # dh_t, for the gemm ...
                flat(dh_dc[t + 1, 0]),  # ... and flat
                flat(dh_dc[t + 1]),  # [dh_t, dc_{t+1}]
                flat(self.q_f[t]),  # their factors
                flat(dh_dc[t, 1]),  # dc_t
                flat(self.dgate_o[t]),
                flat(e[t, 0]),  # dz_o
                dh_dc[t, 1].reshape(1, H * n),  # dc_t, broadcast over ...
                self.dgate_ifg[t].reshape(3, H * n),
                e[t, 1:4].reshape(3, H * n),  # ... dz_i, dz_f, dz_g
            )
            for t in reversed(range(L))
        ]
        self.ic, self.ic_halves = flat(self.ic), (flat(self.ic[0]), flat(self.ic[1]))
        self.prod, self.prod_halves = flat(self.prod), (flat(self.prod[0]), flat(self.prod[1]))


class ForwardModelUpdate:
    """Minibatch updates of an AutoEncoderForwardModel with its torch Adam optimiser, in numpy."""

    adam_class = FlatAdam  # (adam_compiled: the same numbers, compiled)

    def __init__(self, model: AutoEncoderForwardModel, optimizer: torch.optim.Adam) -> None:
        self.adam = self.adam_class(model, optimizer)
        view = lambda p: p.detach().numpy()
        ae, lstm = model.ae, model.lstm
        self.enc_w, self.enc_b = view(ae.encoder.weight), view(ae.encoder.bias)  # (H, obs)
        self.dec_w, self.dec_b = view(ae.decoder.weight), view(ae.decoder.bias)  # (obs, H)
        self.w_ih, self.w_hh = view(lstm.weight_ih_l0), view(lstm.weight_hh_l0)  # (4H, H + act), (4H, H)
        self.b_ih, self.b_hh = view(lstm.bias_ih_l0), view(lstm.bias_hh_l0)
        self.head_w, self.head_b = view(model.head.weight), view(model.head.bias)
        H = self.hidden = self.w_hh.shape[1]
        gate = lambda k: np.arange(k * H, (k + 1) * H)  # torch's order: i, f, g, o
        self.order = np.concatenate([gate(3), gate(0), gate(1), gate(2)])  # ours: o, i, f, g
        self.unorder = np.argsort(self.order)
        self.scale = np.where(np.arange(4 * H) < 3 * H, np.float32(0.5), np.float32(1.0)).astype(np.float32)[:, None]
        self._torch_order = np.empty((4 * H, H + self.w_ih.shape[1] + 1), np.float32)  # [W_hh, W_ih, b]
        self.w_gates = np.empty_like(self._torch_order)  # the same, ordered, the sigmoid gates' rows halved
        self.w_back = np.empty((5 * H, H), np.float32)  # [W_hh ordered; head]: dh_t from e[t + 1] in one gemm
        self._workspaces: dict[tuple[int, ...], _Workspace] = {}

    def sync(self) -> None:
        """Write Adam's step count into the torch optimiser's state (before it is saved)."""
        self.adam.sync()

    def _arrange_weights(self) -> None:
        H, source = self.hidden, self._torch_order
        source[:, :H] = self.w_hh
        source[:, H:-1] = self.w_ih
        np.add(self.b_ih, self.b_hh, out=source[:, -1])
        np.take(source, self.order, axis=0, out=self.w_gates)
        self.w_gates *= self.scale
        np.take(self.w_hh, self.order, axis=0, out=self.w_back[: 4 * H])
        self.w_back[4 * H :] = self.head_w

    def _backward_into_grads(self, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray, mask: np.ndarray) -> float:
        key = (*obs.shape, actions.shape[2])
        if key not in self._workspaces:
            self._workspaces[key] = _Workspace(*key, self.hidden)
        ws = self._workspaces[key]
        self._arrange_weights()
        weight = mask.astype(np.float32)  # (n, L)
        z, target, loss = self._autoencoder(ws, obs, next_obs, weight)
        self._recurrence(ws, z, actions)
        loss += self._head(ws, target, weight)
        self._backward_through_time(ws)
        return loss

    def _autoencoder(
        self, ws: _Workspace, obs: np.ndarray, next_obs: np.ndarray, weight: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """The AE's forward and backward over rows (n, t); returns the codes of o_t and of the
        targets o_{t+1} (one gemm codes both) and the reconstruction loss."""
        grad, rows, n_obs = self.adam.grad, weight.size, obs.shape[2]
        ws.obs2[:rows] = obs.reshape(rows, n_obs)
        ws.obs2[rows:] = next_obs.reshape(rows, n_obs)
        z2 = np.matmul(ws.obs2, self.enc_w.T, out=ws.z2)
        z2 += self.enc_b
        np.tanh(z2, out=z2)
        z = z2[:rows]
        error = np.matmul(z, self.dec_w.T, out=ws.recon)
        error += self.dec_b
        error -= ws.obs2[:rows]
        weighted = error * weight.reshape(rows, 1)
        scale = float(weight.sum()) * n_obs
        loss = float(np.vdot(weighted, error)) / scale
        weighted *= np.float32(2.0 / scale)
        np.matmul(weighted.T, z, out=grad["ae.decoder.weight"])
        np.sum(weighted, axis=0, out=grad["ae.decoder.bias"])
        dz = np.matmul(weighted, self.dec_w, out=ws.dz)
        np.multiply(z, z, out=ws.dz_act)
        np.subtract(1.0, ws.dz_act, out=ws.dz_act)
        dz *= ws.dz_act
        np.matmul(dz.T, ws.obs2[:rows], out=grad["ae.encoder.weight"])
        np.sum(dz, axis=0, out=grad["ae.encoder.bias"])
        return z, z2[rows:], loss

    def _recurrence(self, ws: _Workspace, z: np.ndarray, actions: np.ndarray) -> None:
        """The LSTM over [z_t, a_t] from a zero state."""
        n, L, _ = actions.shape
        H = self.hidden
        ws.x[:L, H : 2 * H] = z.reshape(n, L, H).transpose(1, 2, 0)
        ws.x[:L, 2 * H : -1] = actions.transpose(1, 2, 0)
        self._forward_steps(ws)

    def _forward_steps(self, ws: _Workspace) -> None:
        """The recurrence's steps: eight numpy calls each."""
        w_gates, half, ic, (ic_g, ic_c) = self.w_gates, np.float32(0.5), ws.ic, ws.ic_halves
        for x_t, gates_2d, gates, sig, i_f, g_c, c, tanh_c, o, h in ws.forward_steps:
            np.dot(w_gates, x_t, out=gates_2d)
            np.tanh(gates, out=gates)
            np.multiply(sig, half, out=sig)
            np.add(sig, half, out=sig)
            np.multiply(i_f, g_c, out=ic)  # [i g, f c_{t-1}]
            np.add(ic_g, ic_c, out=c)
            np.tanh(c, out=tanh_c)
            np.multiply(o, tanh_c, out=h)

    def _head(self, ws: _Workspace, target: np.ndarray, weight: np.ndarray) -> float:
        """The prediction of z_{t+1} from h_t, forward and backward; returns its loss and leaves
        its gradient with respect to h_t beside the gates' in ws.e."""
        grad, (n, L), H = self.adam.grad, weight.shape, self.hidden
        states = ws.states
        states[...] = ws.x[1:, :H].transpose(0, 2, 1)
        states = states.reshape(L * n, H)
        error = np.matmul(states, self.head_w.T, out=ws.pred).reshape(L, n, H)
        error += self.head_b
        error -= target.reshape(n, L, H).transpose(1, 0, 2)
        d_head = np.multiply(error, weight.T[:, :, None], out=ws.d_head)
        scale = float(weight.sum()) * H
        loss = float(np.vdot(d_head, error)) / scale
        d_head *= np.float32(2.0 / scale)
        d_head_rows = d_head.reshape(L * n, H)
        np.matmul(d_head_rows.T, states, out=grad["head.weight"])
        np.sum(d_head_rows, axis=0, out=grad["head.bias"])
        ws.e[1:, 4] = d_head.transpose(0, 2, 1)
        return loss

    def _backward_through_time(self, ws: _Workspace) -> None:
        """The LSTM's gradients: the factors that do not depend on the recurrence for all steps
        at once, then the steps, then the weights' gradients in one gemm."""
        grad, H, y, tc = self.adam.grad, self.hidden, ws.y, ws.tc
        L, _, n = tc.shape
        act, deriv = y[:L, :4], ws.deriv
        np.subtract(1.0, act, out=deriv)
        deriv[:, :3] *= act[:, :3]  # sigmoid' = s (1 - s) ...
        np.multiply(act[:, 3], act[:, 3], out=deriv[:, 3])
        np.subtract(1.0, deriv[:, 3], out=deriv[:, 3])  # ... and tanh' = 1 - g^2
        np.multiply(tc, deriv[:, 0], out=ws.dgate_o)
        np.multiply(y[:L, 3:5], deriv[:, 1:3], out=ws.dgate_ifg[:, :2])  # g, c_{t-1} for i, f
        np.multiply(act[:, 1], deriv[:, 3], out=ws.dgate_ifg[:, 2])  # i for g
        dc_of = ws.q_f[:, 0]
        np.multiply(tc, tc, out=dc_of)
        np.subtract(1.0, dc_of, out=dc_of)
        dc_of *= act[:, 0]
        ws.q_f[:-1, 1] = act[1:, 2]
        self._backward_steps(ws)
        d_gates = ws.e[:L, :4].reshape(L, 4 * H, n).transpose(1, 0, 2).reshape(4 * H, L * n)  # views at n = 1
        dw = np.matmul(d_gates, ws.x[:L].transpose(0, 2, 1).reshape(L * n, ws.width), out=ws.dw)
        np.take(dw[:, :H], self.unorder, axis=0, out=grad["lstm.weight_hh_l0"])
        np.take(dw[:, H:-1], self.unorder, axis=0, out=grad["lstm.weight_ih_l0"])
        np.take(dw[:, -1], self.unorder, out=grad["lstm.bias_ih_l0"])
        grad["lstm.bias_hh_l0"][...] = grad["lstm.bias_ih_l0"]

    def _backward_steps(self, ws: _Workspace) -> None:
        """Backward through the recurrence's steps: five numpy calls each."""
        w_back_t, prod, (prod_h, prod_c) = self.w_back.T, ws.prod, ws.prod_halves
        for e_next, dh_2d, dh, dh_dc, factors, dc, dz_o_of, dz_o, dc_row, dz_ifg_of, dz_ifg in ws.backward_steps:
            np.dot(w_back_t, e_next, out=dh_2d)
            np.multiply(dh_dc, factors, out=prod)
            np.add(prod_h, prod_c, out=dc)
            np.multiply(dh, dz_o_of, out=dz_o)
            np.multiply(dc_row, dz_ifg_of, out=dz_ifg)

    def __call__(self, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray, mask: np.ndarray) -> float:
        """One update on a minibatch of chunks (N, L, ·) and their mask (N, L); returns its loss
        (reconstruction plus prediction MSE) before the step."""
        loss = self._backward_into_grads(obs, actions, next_obs, mask)
        self.adam.step()
        return loss
