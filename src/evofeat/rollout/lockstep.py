"""Step environments in lockstep, continuously batched: one policy (and extractor) forward pass per
step for the rows in use, and an ended episode's row takes the next episode waiting (DESIGN §1, §8).

The physics step is the floor. More rows share the numpy calls, but each pybullet world stepped in
turn costs cache; `EvaluatorSpec.rows` (parallel.rows) sets how many, and results never depend on it.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from evofeat.envs.make import env_dimensions, make_env, resets_fresh
from evofeat.nets import step_functions
from evofeat.nets.feature_kernels import ExtractorWeights
from evofeat.nets.normalizer import normalize
from evofeat.rollout.batch import MAX_ENVS, EpisodeBatch, EpisodeResults, EvaluatorSpec
from evofeat.seeding import Purpose

StepHook = Callable[[int, gymnasium.Env], None]


@dataclass(frozen=True)
class ActionSpace:
    """How the policy's outputs become actions. A Box's are clipped to its bounds. A Discrete
    space's choice is the output with the largest value (argmax, as EvoTorch's GymNE does), and
    what the extractors and the recorded data see is that choice one-hot, a vector like a Box's
    actions, so the random dataset and every extractor work unchanged."""

    dim: int
    low: np.ndarray
    high: np.ndarray
    start: int | None = None  # Discrete: the number of its first choice; None: a Box

    @classmethod
    def of(cls, env: gymnasium.Env) -> ActionSpace:
        dim = env_dimensions(env)[1]
        space = env.action_space
        if isinstance(space, gymnasium.spaces.Discrete):
            return cls(dim, np.zeros(dim), np.ones(dim), int(space.start))
        return cls(
            dim,
            np.broadcast_to(space.low.ravel().astype(np.float64), (dim,)),
            np.broadcast_to(space.high.ravel().astype(np.float64), (dim,)),
        )

    @property
    def discrete(self) -> bool:
        return self.start is not None

    def from_outputs(self, outputs: np.ndarray) -> np.ndarray:
        """Policy outputs (K, dim) -> actions as recorded: clipped in place, or one-hot choices."""
        if self.discrete:
            return _one_hot(outputs.argmax(axis=1), self.dim)
        np.maximum(outputs, self.low, out=outputs)  # np.clip's values, less overhead
        np.minimum(outputs, self.high, out=outputs)
        return outputs

    def random(self, rng: np.random.Generator) -> np.ndarray:
        """A uniformly random action, as recorded (the initial dataset)."""
        if self.discrete:
            return _one_hot(np.array([rng.integers(self.dim)]), self.dim)[0]
        return rng.uniform(self.low, self.high)

    def for_env(self, actions: np.ndarray) -> np.ndarray:
        """Recorded actions (K, dim) -> what env.step takes, row by row."""
        return self.start + actions.argmax(axis=1) if self.discrete else actions


def _one_hot(choices: np.ndarray, dim: int) -> np.ndarray:
    out = np.zeros((choices.size, dim))
    out[np.arange(choices.size), choices] = 1.0
    return out


class LockstepEvaluator:
    """Owns a growing pool of environments of one id and runs episode batches on them.

    Every episode starts on an environment in the state of a new one (see `resets_fresh`), so its
    result depends on its parameters, seed and normalisation alone, never on the row it ran in, the
    chunk it came with or the worker that ran it."""

    def __init__(self, spec: EvaluatorSpec) -> None:
        self.spec = spec
        self._envs: list[gymnasium.Env] = [self._make_env()]
        self._used = [False]
        self.obs_dim, self.act_dim = env_dimensions(self._envs[0])
        self.actions = ActionSpace.of(self._envs[0])
        self._make_kernel, self.policy_class = step_functions(spec.kernels)
        self._kernel_key: tuple[str, int] | None = None
        self._kernel = self._make_kernel(None, self.obs_dim)

    def _make_env(self) -> gymnasium.Env:
        kwargs = dict(self.spec.env_kwargs)
        if self.spec.render_mode is not None:
            kwargs["render_mode"] = self.spec.render_mode
        return make_env(self.spec.env_id, **kwargs)

    def fresh_env(self, row: int) -> gymnasium.Env:
        """Row `row`'s environment, ready for a new episode (made anew unless it resets fresh)."""
        while len(self._envs) <= row:
            self._envs.append(self._make_env())
            self._used.append(False)
        if self._used[row] and not resets_fresh(self._envs[row]):
            self._envs[row].close()
            self._envs[row] = self._make_env()
        self._used[row] = True
        return self._envs[row]

    def kernel(self, weights: ExtractorWeights | None):
        """The feature kernel for `weights`, rebuilt only when the extractor's version changes."""
        key = None if weights is None else weights.key
        if key != self._kernel_key:
            if weights is not None and not weights.arrays:  # the pool sends arrays to a worker once
                raise RuntimeError(f"extractor version {weights.version} came without its weights")
            self._kernel = self._make_kernel(weights, self.obs_dim)
            self._kernel_key = key
        return self._kernel

    def run(self, batch: EpisodeBatch, on_step: StepHook | None = None) -> EpisodeResults:
        """All episodes of `batch`. `on_step(k, env)` is called after every step of episode k (and
        once after its reset), e.g. to render frames."""
        results: list[EpisodeResults] = []
        chunks = iter([batch])
        self.serve(lambda block: next(chunks, None), results.append, on_step)
        return results[0]

    def serve(
        self,
        receive: Callable[[bool], EpisodeBatch | None],
        send: Callable[[EpisodeResults], None],
        on_step: StepHook | None = None,
    ) -> None:
        """Run the chunks `receive` gives, continuously batched: an ended episode's row takes the
        next episode waiting, of the same chunk or of the next one, so rows stay full until no
        episode is left. `receive(block)` returns the next chunk, or None: nothing has arrived yet
        (block False) or no chunk will come (block True, asked only when every row is idle). Each
        chunk's results go to `send`, in the order the chunks came.

        Rows step together only while they share an extractor and the kind of actions (policy or
        random): a chunk that differs waits until the rows in use have ended."""
        unsent: deque[_Chunk] = deque()  # received, results not yet sent
        waiting: deque[_Chunk] = deque()  # with episodes not yet started
        rows: _Rows | None = None
        while True:
            idle = rows is None or not rows.busy
            if not waiting and (idle or rows.free):
                batch = receive(idle)
                if batch is not None:
                    chunk = _Chunk(batch, self.kernel(batch.extractor).feature_dim)
                    unsent.append(chunk)
                    if len(batch):
                        waiting.append(chunk)
                elif idle:
                    return
            if waiting and (rows is None or not rows.accepts(waiting[0].batch)) and idle:
                rows = _Rows(self, waiting[0].batch, on_step)
            while waiting and rows is not None and rows.free and rows.accepts(waiting[0].batch):
                if rows.start(waiting[0]):
                    waiting.popleft()
            if rows is not None and rows.busy:
                rows.step()
            while unsent and unsent[0].done:
                send(unsent.popleft().results)

    def close(self) -> None:
        for env in self._envs:
            env.close()
        self._envs.clear()


class _Chunk:
    """A chunk's episodes, started in order, and its results, filled in as they end."""

    def __init__(self, batch: EpisodeBatch, feature_dim: int) -> None:
        k = len(batch)
        self.batch, self.started, self.left = batch, 0, k
        self.results = EpisodeResults(
            np.zeros(k), np.zeros(k, dtype=np.int64), np.zeros((k, feature_dim)), np.zeros((k, feature_dim)),
            np.zeros(k), [None] * k if batch.record else None,  # type: ignore[list-item]
        )

    @property
    def done(self) -> bool:
        return self.left == 0


class _Rows:
    """spec.rows environments stepped together, each playing an episode of some chunk.

    Per-episode accumulators live per row and go to the episode's chunk when it ends; the policy's
    parameters, the normalisation and the collect flags of the rows in use are gathered again only
    when rows start or end episodes."""

    def __init__(self, evaluator: LockstepEvaluator, batch: EpisodeBatch, on_step: StepHook | None) -> None:
        self.spec, self.on_step = evaluator.spec, on_step
        self.key = _compatibility(batch)
        self.kernel = evaluator.kernel(batch.extractor)
        self.random = batch.random_actions
        self.actions = evaluator.actions
        width = self.width = max(1, min(self.spec.rows, MAX_ENVS))
        self.fresh_env = evaluator.fresh_env
        self.envs: list[gymnasium.Env | None] = [None] * width
        self.kernel.reserve(width)
        self.policy = evaluator.policy_class(self.kernel.feature_dim, evaluator.act_dim, self.spec.hidden)
        d = self.kernel.feature_dim
        self.obs = np.zeros((width, evaluator.obs_dim))
        self.params = np.zeros((width, self.policy.n_params))
        self.norm = np.zeros((2, width, d))
        self.collect = np.zeros(width, dtype=bool)
        self.input_sum, self.input_sumsq, self.input_count = np.zeros((width, d)), np.zeros((width, d)), np.zeros(width)
        self.returns, self.steps = [0.0] * width, [0] * width  # Python numbers: the per-row loop is the hot path
        self.episode: list[tuple[_Chunk, int] | None] = [None] * width
        self.rngs: list[np.random.Generator | None] = [None] * width
        self.trajectories: list[tuple[list, list] | None] = [None] * width
        self.active = np.zeros(0, dtype=np.int64)
        self._started: list[int] = []
        self._changed = False

    @property
    def busy(self) -> bool:
        return bool(self.active.size or self._started)

    @property
    def free(self) -> bool:
        return self.active.size + len(self._started) < self.width

    def accepts(self, batch: EpisodeBatch) -> bool:
        return _compatibility(batch) == self.key

    def start(self, chunk: _Chunk) -> bool:
        """The chunk's next episode in a free row; True when it was the chunk's last."""
        taken = set(self.active.tolist()) | set(self._started)
        row = next(r for r in range(self.width) if r not in taken)
        j, batch = chunk.started, chunk.batch
        chunk.started += 1
        env = self.envs[row] = self.fresh_env(row)
        self.obs[row] = np.asarray(env.reset(seed=int(batch.seeds[j]))[0]).ravel()
        if self.on_step is not None:
            self.on_step(j, env)
        if not self.random:
            self.params[row] = batch.params[j]
        if batch.norm_mean is not None:
            self.norm[0, row], self.norm[1, row] = batch.norm_mean, batch.norm_inv_std
        self.collect[row] = batch.collect is not None and bool(batch.collect[j])
        self.input_sum[row] = self.input_sumsq[row] = 0.0
        self.input_count[row] = 0.0
        self.returns[row], self.steps[row] = 0.0, 0
        self.episode[row] = (chunk, j)
        noisy = batch.random_actions or self.spec.action_noise > 0
        self.rngs[row] = np.random.default_rng([int(batch.seeds[j]), int(Purpose.ACTION_NOISE)]) if noisy else None
        self.trajectories[row] = ([self.obs[row].copy()], []) if batch.record else None
        self._started.append(row)
        return chunk.started == len(batch)

    def _gather(self) -> None:
        """Begin the episodes started since the last step, and gather the rows in use."""
        if self._started:
            started = np.array(self._started)
            self.kernel.start_rows(started, self.obs[started])
            self.active = np.sort(np.concatenate([self.active, started]))
            self._started = []
        active = self.active
        # rows in use side by side (always so with one row) are a slice: views instead of copies
        contiguous = active.size and active[-1] - active[0] == active.size - 1
        self._rows = slice(int(active[0]), int(active[-1]) + 1) if contiguous else active
        self._active_list = active.tolist()
        self._layers = None if self.random else self.policy.layers(self.params[active])
        self._norm = self.norm[:, active] if self.key[2] else None
        self._collect = self.collect[active]
        self._any_collect = bool(self._collect.any())
        self._changed = False

    def step(self) -> None:
        """One step of every row in use; rows whose episode ends give its results to its chunk."""
        if self._started or self._changed:
            self._gather()
        active, rows = self.active, self._rows
        x = self.kernel.features(rows, self.obs[rows])
        if self.random:
            actions = np.array([self.actions.random(self.rngs[i]) for i in active])
        else:
            if self._any_collect:
                seen, collecting = x[self._collect], active[self._collect]
                self.input_sum[collecting] += seen
                self.input_sumsq[collecting] += seen * seen
                self.input_count[collecting] += 1
            if self._norm is not None:
                x = normalize(x, self._norm[0], self._norm[1])
            actions = self.policy.forward_layers(self._layers, x)
            if self.spec.action_noise > 0:
                for row, i in enumerate(active):
                    actions[row] += self.rngs[i].normal(0.0, self.spec.action_noise, self.actions.dim)
            actions = self.actions.from_outputs(actions)
        self.kernel.acted(rows, actions)
        taken = self.actions.for_env(actions)
        ended = []
        max_steps, on_step, envs, obs, returns, steps = (
            self.spec.max_steps, self.on_step, self.envs, self.obs, self.returns, self.steps
        )
        for row, i in enumerate(self._active_list):
            o, r, terminated, truncated, _ = envs[i].step(taken[row])
            returns[i] += float(r)
            steps[i] += 1
            obs[i] = np.asarray(o).ravel()
            if on_step is not None:
                on_step(self.episode[i][1], envs[i])
            if self.trajectories[i] is not None:
                self.trajectories[i][0].append(obs[i].copy())
                self.trajectories[i][1].append(actions[row].copy())
            if terminated or truncated or steps[i] >= max_steps:
                ended.append(row)
                self._end(i)
        if ended:
            self.active = np.delete(active, ended)
            self._changed = True

    def _end(self, row: int) -> None:
        chunk, j = self.episode[row]
        results = chunk.results
        results.returns[j], results.steps[j] = self.returns[row], self.steps[row]
        results.input_sum[j], results.input_sumsq[j] = self.input_sum[row], self.input_sumsq[row]
        results.input_count[j] = self.input_count[row]
        if self.trajectories[row] is not None:
            o, a = self.trajectories[row]
            results.trajectories[j] = (np.array(o), np.array(a).reshape(len(a), self.actions.dim))
        self.episode[row] = self.trajectories[row] = self.rngs[row] = None
        chunk.left -= 1


def _compatibility(batch: EpisodeBatch) -> tuple[Any, bool, bool]:
    """What rows stepped together must share: extractor version, action kind, normalisation on/off."""
    key = None if batch.extractor is None else batch.extractor.key
    return key, batch.random_actions, batch.norm_mean is not None
