"""The torch models of the four extractors (DESIGN §4), H hidden units each.

Only training happens in torch; `export` of every model gives the numpy arrays that
`evofeat.nets.feature_kernels` runs in the workers.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().double().numpy()


def lstm_arrays(lstm: nn.LSTM) -> tuple[np.ndarray, np.ndarray]:
    """torch LSTM (one layer) -> (w, b) with w = [W_ih; W_hh]^T, b = b_ih + b_hh (kernel layout)."""
    w = np.concatenate([_np(lstm.weight_ih_l0).T, _np(lstm.weight_hh_l0).T], axis=0)
    return w, _np(lstm.bias_ih_l0) + _np(lstm.bias_hh_l0)


class AutoEncoder(nn.Module):
    """o_t -> Dense(H, tanh) = z_t -> Dense(obs, linear); trained to reconstruct o_t."""

    def __init__(self, obs_dim: int, hidden: int) -> None:
        super().__init__()
        self.encoder = nn.Linear(obs_dim, hidden)
        self.decoder = nn.Linear(hidden, obs_dim)

    def code(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.encoder(obs))

    def loss(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.mean((self.decoder(self.code(obs)) - obs) ** 2)

    def export(self) -> dict[str, np.ndarray]:
        return {"enc_w": _np(self.encoder.weight).T.copy(), "enc_b": _np(self.encoder.bias)}


class AutoEncoderForwardModel(nn.Module):
    """The AE, plus an LSTM over [z_t, a_t] whose output predicts z_{t+1} (Ha & Schmidhuber 2018).

    The AE learns from reconstruction only: the forward model's inputs and targets are detached
    codes, so prediction error does not reshape z.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: int) -> None:
        super().__init__()
        self.ae = AutoEncoder(obs_dim, hidden)
        self.lstm = nn.LSTM(hidden + act_dim, hidden, batch_first=True)
        self.head = nn.Linear(hidden, hidden)

    def losses(
        self, obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Masked reconstruction and prediction MSE over chunks (N, L, ·)."""
        weight = mask.unsqueeze(-1).float()
        recon = self.ae.decoder(self.ae.code(obs))
        recon_mse = ((recon - obs) ** 2 * weight).sum() / (weight.sum() * obs.shape[-1])
        z = self.ae.code(obs).detach()
        target = self.ae.code(next_obs).detach()
        out, _ = self.lstm(torch.cat([z, actions], dim=-1))
        pred_mse = ((self.head(out) - target) ** 2 * weight).sum() / (weight.sum() * target.shape[-1])
        return recon_mse, pred_mse

    def export(self) -> dict[str, np.ndarray]:
        fm_w, fm_b = lstm_arrays(self.lstm)
        return {**self.ae.export(), "fm_w": fm_w, "fm_b": fm_b}


class SequenceToSequence(nn.Module):
    """LSTM encoder over a window -> final state h_t; LSTM decoder fed h_t at every step -> Dense(obs).

    StS reconstructs the window o_{t-4..t}; FStS (same architecture) outputs o_{t-3..t+1}.
    """

    def __init__(self, obs_dim: int, hidden: int) -> None:
        super().__init__()
        self.encoder = nn.LSTM(obs_dim, hidden, batch_first=True)
        self.decoder = nn.LSTM(hidden, hidden, batch_first=True)
        self.output = nn.Linear(hidden, obs_dim)

    def code(self, windows: torch.Tensor) -> torch.Tensor:
        _, (h, _) = self.encoder(windows)
        return h[-1]

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        h = self.code(windows)
        out, _ = self.decoder(h.unsqueeze(1).expand(-1, windows.shape[1], -1))
        return self.output(out)

    def loss(self, windows: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        return torch.mean((self.forward(windows) - targets) ** 2)

    def export(self) -> dict[str, np.ndarray]:
        enc_w, enc_b = lstm_arrays(self.encoder)
        return {"enc_w": enc_w, "enc_b": enc_b}
