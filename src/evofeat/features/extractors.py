"""Extractors with one interface: samples from a buffer, a loss, training, MSE, numpy export.

`fit` counts an epoch as one pass over every training sample in the buffer (DESIGN §5) and can be
capped by `max_updates`; minibatch order comes from a numpy generator the caller seeds, so
training is reproducible and resumable without torch's global RNG.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import nn

from evofeat.config import FeaturesSection
from evofeat.features.buffer import EpisodeBuffer
from evofeat.features.forward_model_update import ForwardModelUpdate
from evofeat.features.models import AutoEncoder, AutoEncoderForwardModel, SequenceToSequence
from evofeat.features.sequence_update import SequenceUpdate
from evofeat.nets.feature_kernels import ExtractorWeights, clip_standardized

EpochCallback = Callable[[int, int, float], None]
NUMPY_TRAINING = {
    "torch": (), "numpy": ("StS", "FStS"), "numpy-aefm": ("StS", "FStS", "AE-FM"), "numba-aefm": ("StS", "FStS", "AE-FM"),
    "numba": ("StS", "FStS", "AE-FM"),
}
"""The extractors each features.training value trains with an update written out in numpy (on
the CPU). A value never gains an extractor: a config.toml must compute what it computed when it
was written, and a numpy update equals torch's only within float32 rounding."""
COMPILED_TRAINING = {"numba-aefm": ("AE-FM",), "numba": ("StS", "FStS", "AE-FM")}
"""Of those, the ones whose update has its recurrence compiled with numba."""
STD_FLOOR = 1e-2  # a sensor constant in random data (a foot never touching) must not blow up later
EVAL_CHUNK = 4096


@dataclass(frozen=True)
class Samples:
    """An extractor's samples over a buffer, built on demand: `take(indices)` gives those samples'
    arrays alone (None: all of them), equal bit for bit to indexing the whole set, since every
    value is a gather and an elementwise standardisation. A generation's training (10 minibatches)
    and error (2,048 samples) read a few of a buffer's tens of thousands."""

    count: int
    take: Callable[[np.ndarray | None], tuple[np.ndarray, ...]]


def _rows(index: np.ndarray, chosen: np.ndarray | None) -> np.ndarray:
    return index if chosen is None else index[chosen]


@dataclass(frozen=True)
class ExtractorSettings:
    """The [features] keys an extractor reads; their defaults live in config.FeaturesSection."""

    hidden: int
    window: int
    batch_size: int
    lr: float
    sequence_steps: int
    standardize_clip: float
    device: str
    training: str

    @classmethod
    def of(cls, section: FeaturesSection) -> ExtractorSettings:
        return cls(**{f.name: getattr(section, f.name) for f in fields(cls)})


class Extractor:
    """Base: subclasses define the model, `_samples(buffer)` and `_loss(*batch)`."""

    kind = ""
    model: nn.Module

    def __init__(self, obs_dim: int, act_dim: int, settings: ExtractorSettings, seed: int) -> None:
        self.obs_dim, self.act_dim, self.settings = obs_dim, act_dim, settings
        self.device = torch.device(settings.device)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.model = self._build().to(self.device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=settings.lr)
        self.obs_mean = np.zeros(obs_dim)
        self.obs_std = np.ones(obs_dim)
        self.version = 0
        self._exported: ExtractorWeights | None = None

    # -- what subclasses define ---------------------------------------------------------------

    def _build(self) -> nn.Module:
        raise NotImplementedError

    def _samples(self, buffer: EpisodeBuffer) -> Samples:
        raise NotImplementedError

    def _loss(self, *batch: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _export_arrays(self) -> dict[str, np.ndarray]:
        return self.model.export()

    def _minibatch(self) -> int:
        return self.settings.batch_size

    def _numpy_update(self) -> SequenceUpdate | ForwardModelUpdate | None:
        """An update written out in numpy for this model, where `features.training` asks for one
        on the CPU (NUMPY_TRAINING); None: torch autograd and Adam."""
        return None

    def _numpy_training(self) -> bool:
        return self.kind in NUMPY_TRAINING[self.settings.training] and self.device.type == "cpu"

    def _compiled_training(self) -> bool:
        return self.kind in COMPILED_TRAINING.get(self.settings.training, ())

    # -- shared ---------------------------------------------------------------------------------

    @property
    def feature_dim(self) -> int:
        return self.settings.hidden

    def set_standardization(self, observations: np.ndarray) -> None:
        """Statistics of the initial random dataset; fixed for the rest of the run (DESIGN §4), the
        standardised values clipped to ±features.standardize_clip."""
        self.obs_mean = observations.mean(axis=0).astype(np.float64)
        self.obs_std = np.maximum(observations.std(axis=0), STD_FLOOR).astype(np.float64)
        self._exported = None

    def _standardize(self, obs: np.ndarray) -> np.ndarray:
        return clip_standardized((obs - self.obs_mean) / self.obs_std, self.settings.standardize_clip).astype(np.float32)

    def _tensors(self, arrays: tuple[np.ndarray, ...]) -> list[torch.Tensor]:
        return [torch.from_numpy(np.ascontiguousarray(a)).to(self.device) for a in arrays]

    def updates_per_epoch(self, buffer: EpisodeBuffer, scale: float = 1.0) -> int:
        """Minibatch updates in one epoch over `buffer`, or over `scale` times its samples."""
        return math.ceil(self._samples(buffer).count * scale / self._minibatch())

    def fit(
        self,
        buffer: EpisodeBuffer,
        epochs: int,
        max_updates: int | None,
        rng: np.random.Generator,
        start_epoch: int = 0,
        updates_done: int = 0,
        on_epoch: EpochCallback | None = None,
    ) -> int:
        """Train epochs start_epoch..epochs-1; returns the minibatch updates made, `updates_done`
        included. A pre-training resumed at `start_epoch` first draws the permutations of the
        epochs already done, so its minibatches are those of one that never stopped.
        `on_epoch(epochs done, updates, mean loss of the epoch)` follows each epoch."""
        update = self._numpy_update()
        if update is None:
            self.model.train()
        samples = self._samples(buffer)
        n, size = samples.count, self._minibatch()
        # a phase capped below one pass over the samples (a generation's) builds its minibatches
        # alone; one that reads them all, or several times (pre-training), builds them once
        whole = max_updates is None or (max_updates - updates_done) * size >= n
        if whole:
            arrays = samples.take(None)
            data = [np.ascontiguousarray(a) for a in arrays] if update is not None else self._tensors(arrays)
        for _ in range(start_epoch):
            rng.permutation(n)
        updates = updates_done
        for epoch in range(start_epoch, epochs):
            if max_updates is not None and updates >= max_updates:
                break
            order = rng.permutation(n)
            if whole and update is None:
                order = torch.from_numpy(order).to(self.device)
            total, count = 0.0, 0
            for start in range(0, n, size):
                if max_updates is not None and updates >= max_updates:
                    break
                idx = order[start : start + size]
                batch = [d[idx] for d in data] if whole else samples.take(idx)
                if update is not None:
                    loss = update(*batch)
                else:
                    loss = self._torch_update(batch if whole else self._tensors(batch))
                updates += 1
                if on_epoch is not None:
                    total, count = total + float(loss), count + 1
            if on_epoch is not None:
                if update is not None:
                    update.sync()  # the callback may checkpoint the optimiser
                on_epoch(epoch + 1, updates, total / count if count else float("nan"))
        if update is not None:
            update.sync()
        if updates:
            self.version += 1
            self._exported = None
        return updates

    def _torch_update(self, batch: list[torch.Tensor]) -> torch.Tensor:
        """One update by autograd and torch's Adam; the loss stays a tensor (reading it would
        wait for a GPU)."""
        loss = self._loss(*batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return loss.detach()

    @torch.no_grad()
    def mse(self, buffer: EpisodeBuffer, max_samples: int | None = None, rng: np.random.Generator | None = None) -> float:
        """Mean loss over the samples of `buffer` (the offset of the paper's figure 3), or over a
        random subset of `max_samples` of them to bound the cost on a large buffer."""
        samples = self._samples(buffer)
        n, keep = samples.count, None
        if max_samples is not None and n > max_samples:
            keep, n = np.sort(rng.choice(n, max_samples, replace=False)), max_samples
        data = self._tensors(samples.take(keep))
        total = 0.0
        self.model.eval()
        for start in range(0, n, EVAL_CHUNK):
            part = [d[start : start + EVAL_CHUNK] for d in data]
            total += float(self._loss(*part)) * part[0].shape[0]
        return total / n

    def export(self) -> ExtractorWeights:
        """numpy weights for the workers (cached until the next training phase)."""
        if self._exported is None:
            arrays = {k: np.array(v) for k, v in self._export_arrays().items()}
            arrays.update(obs_mean=self.obs_mean.copy(), obs_std=self.obs_std.copy())
            if math.isfinite(self.settings.standardize_clip):  # schema 2's exports stay as they were
                arrays["obs_clip"] = np.array(self.settings.standardize_clip)
            self._exported = ExtractorWeights(self.kind, arrays, self.version)
        return self._exported

    def state_dict(self) -> dict[str, np.ndarray]:
        """A snapshot, arrays of its own: `.numpy()` shares memory with the weights and Adam's
        moments, which training changes in place, and a trainer keeps a generation's state in
        memory until it is written (run.checkpoint_s)."""
        state = {f"model.{k}": v.detach().cpu().numpy().copy() for k, v in self.model.state_dict().items()}
        params = list(self.model.parameters())
        for i, p in enumerate(params):
            for name, value in self.optimizer.state.get(p, {}).items():
                state[f"adam.{i}.{name}"] = value.detach().cpu().numpy().copy()
        state.update(obs_mean=self.obs_mean.copy(), obs_std=self.obs_std.copy(), version=np.array(self.version))
        return state

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        self.model.load_state_dict(
            {k[len("model.") :]: torch.from_numpy(np.array(v)) for k, v in state.items() if k.startswith("model.")}
        )
        opt_state = self.optimizer.state_dict()
        opt_state["state"] = {}
        for key, value in state.items():
            if key.startswith("adam."):
                _, index, name = key.split(".", 2)
                opt_state["state"].setdefault(int(index), {})[name] = torch.from_numpy(np.array(value))
        self.optimizer.load_state_dict(opt_state)
        self.obs_mean = np.array(state["obs_mean"], dtype=np.float64)
        self.obs_std = np.array(state["obs_std"], dtype=np.float64)
        self.version = int(state["version"])
        self._exported = None


class AEExtractor(Extractor):
    kind = "AE"

    def _build(self) -> nn.Module:
        return AutoEncoder(self.obs_dim, self.settings.hidden)

    def _samples(self, buffer: EpisodeBuffer) -> Samples:
        obs, _, _ = buffer.concatenated()
        rows, _ = buffer.step_index()
        return Samples(len(rows), lambda chosen: (self._standardize(obs[_rows(rows, chosen)]),))

    def _loss(self, obs: torch.Tensor) -> torch.Tensor:
        return self.model.loss(obs)


class AEFMExtractor(Extractor):
    """Policy input [z_t, h_t] (2H); the MSE is reconstruction plus prediction error."""

    kind = "AE-FM"

    @property
    def feature_dim(self) -> int:
        return 2 * self.settings.hidden

    def _build(self) -> nn.Module:
        return AutoEncoderForwardModel(self.obs_dim, self.act_dim, self.settings.hidden)

    def _minibatch(self) -> int:
        """Sequences per update, so that an update sees about `batch_size` transitions as with
        the other extractors (50 steps of one sequence by default)."""
        return max(1, self.settings.batch_size // self.settings.sequence_steps)

    def _samples(self, buffer: EpisodeBuffer) -> Samples:
        obs, actions, _ = buffer.concatenated()
        o_idx, a_idx, mask = buffer.sequence_index(self.settings.sequence_steps)

        def take(chosen: np.ndarray | None) -> tuple[np.ndarray, ...]:
            o = _rows(o_idx, chosen)
            return (
                self._standardize(obs[o]), actions[_rows(a_idx, chosen)].astype(np.float32),
                self._standardize(obs[o + 1]), _rows(mask, chosen),
            )

        return Samples(len(mask), take)

    def _loss(self, obs, actions, next_obs, mask) -> torch.Tensor:
        recon, pred = self.model.losses(obs, actions, next_obs, mask)
        return recon + pred

    def _numpy_update(self) -> ForwardModelUpdate | None:
        if not self._numpy_training():
            return None
        if self._compiled_training():  # numba loads only when asked for
            from evofeat.features.forward_model_compiled import CompiledForwardModelUpdate

            return CompiledForwardModelUpdate(self.model, self.optimizer, self.settings.training)
        return ForwardModelUpdate(self.model, self.optimizer)


class SequenceExtractor(Extractor):
    """StS (shift 0) reconstructs the window; FStS (shift 1) outputs the last 4 and the next one."""

    shift = 0

    def _build(self) -> nn.Module:
        return SequenceToSequence(self.obs_dim, self.settings.hidden)

    def _samples(self, buffer: EpisodeBuffer) -> Samples:
        obs, _, _ = buffer.concatenated()
        inputs, targets = buffer.window_index(self.settings.window, self.shift)
        return Samples(
            len(inputs),
            lambda chosen: (self._standardize(obs[_rows(inputs, chosen)]), self._standardize(obs[_rows(targets, chosen)])),
        )

    def _loss(self, windows, targets) -> torch.Tensor:
        return self.model.loss(windows, targets)

    def _export_arrays(self) -> dict[str, np.ndarray]:
        return {**self.model.export(), "window": np.array(self.settings.window)}

    def _numpy_update(self) -> SequenceUpdate | None:
        if not self._numpy_training():
            return None
        if self._compiled_training():  # numba loads only when asked for
            from evofeat.features.sequence_compiled import CompiledSequenceUpdate

            return CompiledSequenceUpdate(self.model, self.optimizer, self.settings.training)
        return SequenceUpdate(self.model, self.optimizer)


class StSExtractor(SequenceExtractor):
    kind = "StS"


class FStSExtractor(SequenceExtractor):
    kind = "FStS"
    shift = 1


EXTRACTORS: dict[str, type[Extractor]] = {
    cls.kind: cls for cls in (AEExtractor, AEFMExtractor, StSExtractor, FStSExtractor)
}
