"""The episode buffer of feature learning (DESIGN §5).

Whole episodes (or contiguous segments of them) of observations o_0..o_T and actions a_0..a_{T-1}.
Its capacity is fixed by the initial random-action dataset; new data push the oldest episodes out.
Training samples are built by index arithmetic on one concatenated array, so a window never mixes
two episodes and building all of them is one vectorised gather.
"""

from __future__ import annotations

import numpy as np


class EpisodeBuffer:
    """Episodes change only through `add` and `load_state_dict`, and their arrays never change:
    the stacked arrays are kept until then. Without *, the buffer never changes after pre-training,
    and a generation's checkpoint snapshot would otherwise stack all of it again."""

    def __init__(self, capacity: int | None = None) -> None:
        self.capacity = capacity
        self.episodes: list[tuple[np.ndarray, np.ndarray]] = []
        self._stacked: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def transitions(self) -> int:
        return sum(len(a) for _, a in self.episodes)

    def add(self, obs: np.ndarray, actions: np.ndarray) -> None:
        """Append one episode (len(obs) == len(actions) + 1), then drop the oldest beyond capacity."""
        obs = np.asarray(obs, dtype=np.float32)
        actions = np.asarray(actions, dtype=np.float32)
        if len(actions) < 1 or len(obs) != len(actions) + 1:
            raise ValueError(f"an episode needs T >= 1 actions and T + 1 observations, got {len(actions)}, {len(obs)}")
        self.episodes.append((obs, actions))
        self._stacked = None
        if self.capacity is not None:
            total = self.transitions
            while total > self.capacity and len(self.episodes) > 1:
                total -= len(self.episodes.pop(0)[1])

    def freeze_capacity(self) -> None:
        """From now on the buffer keeps its current number of transitions."""
        self.capacity = self.transitions

    def concatenated(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All observations and actions stacked, and each episode's first observation row (shared
        until the buffer changes: read them, never write)."""
        if self._stacked is None:
            obs = np.concatenate([o for o, _ in self.episodes])
            actions = np.concatenate([a for _, a in self.episodes])
            lengths = np.array([len(a) for _, a in self.episodes])
            obs_starts = np.concatenate([[0], np.cumsum(lengths + 1)[:-1]])
            for array in (obs, actions, obs_starts):
                array.flags.writeable = False
            self._stacked = obs, actions, obs_starts
        return self._stacked

    def step_index(self) -> tuple[np.ndarray, np.ndarray]:
        """(row of o_t in the stacked observations, t) for every transition of every episode."""
        lengths = np.array([len(a) for _, a in self.episodes])
        obs_starts = np.concatenate([[0], np.cumsum(lengths + 1)[:-1]])
        t = np.concatenate([np.arange(n) for n in lengths])
        return np.repeat(obs_starts, lengths) + t, t

    def window_index(self, window: int, shift: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """For every step t, the rows of the stacked observations of its input window
        o_{t-w+1..t} and of its targets o_{t-w+1+shift..t+shift}, (N, window) each; before an
        episode's start the window repeats o_0 (as at inference)."""
        rows, t = self.step_index()
        offsets = np.arange(-window + 1, 1)
        inputs = rows[:, None] - t[:, None] + np.maximum(t[:, None] + offsets, 0)
        targets = rows[:, None] - t[:, None] + np.maximum(t[:, None] + offsets + shift, 0)
        return inputs, targets

    def sequence_index(self, length: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Chunks of at most `length` steps, as rows of the stacked observations (o_t; o_{t+1} is
        the next row) and actions, (N, length) each, and a mask of the valid steps; chunks never
        cross an episode boundary."""
        _, _, obs_starts = self.concatenated()
        act_starts = obs_starts - np.arange(len(obs_starts))
        starts_o, starts_a, sizes = [], [], []
        for (o, a), so, sa in zip(self.episodes, obs_starts, act_starts):
            for begin in range(0, len(a), length):
                starts_o.append(so + begin)
                starts_a.append(sa + begin)
                sizes.append(min(length, len(a) - begin))
        steps = np.arange(length)
        sizes = np.array(sizes)
        mask = steps[None, :] < sizes[:, None]
        clipped = np.minimum(steps[None, :], sizes[:, None] - 1)
        o_idx = np.array(starts_o)[:, None] + clipped
        a_idx = np.array(starts_a)[:, None] + clipped
        return o_idx, a_idx, mask

    def all_observations(self) -> np.ndarray:
        return self.concatenated()[0]

    def state_dict(self) -> dict[str, np.ndarray]:
        if not self.episodes:
            return {"capacity": np.array(-1 if self.capacity is None else self.capacity)}
        obs, actions, _ = self.concatenated()
        return {
            "capacity": np.array(-1 if self.capacity is None else self.capacity),
            "obs": obs,
            "actions": actions,
            "lengths": np.array([len(a) for _, a in self.episodes]),
        }

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        capacity = int(state["capacity"])
        self.capacity = None if capacity < 0 else capacity
        self.episodes = []
        self._stacked = None
        if "lengths" not in state:
            return
        o_at = a_at = 0
        for n in np.asarray(state["lengths"]).tolist():
            self.episodes.append((state["obs"][o_at : o_at + n + 1], state["actions"][a_at : a_at + n]))
            o_at += n + 1
            a_at += n
