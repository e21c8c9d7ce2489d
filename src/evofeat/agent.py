"""A saved agent (best.npz): the policy's parameters and everything it needs to act exactly as it
was evolved: input normalisation and the numpy weights of its feature extractor.

Stored as plain arrays (no pickle). From Python an agent also acts step by step (`reset`, `act`),
on one observation or on a batch of them, one episode per row (a gymnasium vector env), carrying
its extractor's window or LSTM state per episode as the evaluator does, and evaluates itself on
fresh episodes (`evaluate`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from evofeat.config import episode_steps
from evofeat.envs.make import env_dimensions, make_env
from evofeat.errors import EvofeatError
from evofeat.messages import count
from evofeat.nets import step_functions
from evofeat.nets.feature_kernels import ExtractorWeights
from evofeat.nets.normalizer import normalize
from evofeat.rollout.batch import EpisodeBatch, EpisodeResults, EvaluatorSpec
from evofeat.rollout.lockstep import ActionSpace
from evofeat.rundir.arrays import flatten, nest
from evofeat.seeding import Purpose, episode_seeds

EXTRACTOR = "extractor"  # the extractor's arrays are stored as extractor/NAME


@dataclass(repr=False)
class Agent:
    env_id: str
    condition: str
    hidden: int
    params: np.ndarray
    norm_mean: np.ndarray | None
    norm_inv_std: np.ndarray | None
    fitness: float
    generation: int
    extractor: ExtractorWeights | None = None
    # how its episodes run (episode length, action noise, env options); not stored in best.npz,
    # a run's config gives it (evofeat.api.Run.best_agent)
    spec: EvaluatorSpec | None = field(default=None, compare=False, repr=False)
    _acting: Any = field(default=None, init=False, compare=False, repr=False)

    def __repr__(self) -> str:  # the arrays are thousands of numbers: say what they are
        extractor = f", {self.extractor.kind} extractor" if self.extractor is not None else ""
        return (
            f"Agent({self.env_id}, {self.condition}, generation {self.generation}, fitness {self.fitness:.2f}, "
            f"{self.params.size:,} policy parameters{extractor})"
        )

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = {
            "env_id": np.array(self.env_id),
            "condition": np.array(self.condition),
            "hidden": np.array(self.hidden),
            "params": self.params,
            "fitness": np.array(self.fitness),
            "generation": np.array(self.generation),
        }
        if self.norm_mean is not None:
            arrays["norm_mean"] = self.norm_mean
            arrays["norm_inv_std"] = self.norm_inv_std
        if self.extractor is not None:
            arrays["extractor_kind"] = np.array(self.extractor.kind)
            arrays["extractor_version"] = np.array(self.extractor.version)
            arrays.update(flatten({EXTRACTOR: self.extractor.arrays}))
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> Agent:
        try:
            extractor = None
            if "extractor_kind" in arrays:
                extractor = ExtractorWeights(
                    kind=str(arrays["extractor_kind"]),
                    arrays=nest({k: v for k, v in arrays.items() if k.startswith(f"{EXTRACTOR}/")}).get(EXTRACTOR, {}),
                    version=int(arrays["extractor_version"]),
                )
            return cls(
                env_id=str(arrays["env_id"]),
                condition=str(arrays["condition"]),
                hidden=int(arrays["hidden"]),
                params=np.asarray(arrays["params"], dtype=np.float64),
                norm_mean=arrays.get("norm_mean"),
                norm_inv_std=arrays.get("norm_inv_std"),
                fitness=float(arrays["fitness"]),
                generation=int(arrays["generation"]),
                extractor=extractor,
            )
        except KeyError as err:
            raise EvofeatError(f"agent file lacks {err.args[0]!r}: not an evofeat agent") from None

    def episodes(self, seeds: np.ndarray) -> EpisodeBatch:
        """A batch that plays this agent once per seed."""
        seeds = np.asarray(seeds)
        return EpisodeBatch(
            params=np.broadcast_to(self.params, (seeds.size, self.params.size)),
            seeds=seeds,
            norm_mean=self.norm_mean,
            norm_inv_std=self.norm_inv_std,
            extractor=self.extractor,
        )

    # -- from Python ------------------------------------------------------------------------

    def evaluator_spec(self) -> EvaluatorSpec:
        """The run's episode settings, or the environment's own episode length without noise."""
        if self.spec is not None:
            return self.spec
        return EvaluatorSpec(env_id=self.env_id, hidden=self.hidden, max_steps=episode_steps(self.env_id), action_noise=0.0)

    def evaluate(self, episodes: int = 10, seed: int = 0, workers: int = 1, backend: str = "serial") -> np.ndarray:
        """Returns of `episodes` fresh episodes, as `evofeat eval RUN --episodes N --seed S` gives
        them: the episode seeds come from `seed`, not from the run's seed."""
        return self.play(episodes, seed, workers, backend).returns

    def play(
        self, episodes: int, seed: int = 0, workers: int = 1, backend: str = "serial", ray_address: str | None = None
    ) -> EpisodeResults:
        """`evaluate` with each episode's steps too (what `evofeat eval` prints)."""
        from evofeat.rollout import make_backend

        if episodes < 1:
            raise EvofeatError(f"episodes must be at least 1, got {episodes}")
        runner = make_backend(backend, self.evaluator_spec(), max(1, min(workers, episodes)), ray_address)
        try:
            return runner.evaluate(self.episodes(episode_seeds(seed, Purpose.EVAL_EPISODES, 0, episodes)))
        finally:
            runner.close()

    def reset(self, rows: Any = None) -> None:
        """Forget the current episodes: the next `act` starts new ones (its observation fills the
        extractor's window, the forward model's state starts at zero), as many as it has rows.
        `rows` (indices or a boolean mask): only those episodes of a batch start again, as a
        vector env's rows do when their episodes end; the others go on."""
        if rows is None or self._acting is None:
            self._acting = None
        else:
            self._acting.restart(np.asarray(rows))

    def act(self, obs: Any) -> np.ndarray | int:
        """The action for one observation (shape (obs_dim,)), or one per row of a batch (shape
        (n, obs_dim), one episode per row, each carrying its own extractor state), as the evaluator
        computes it (without the run's action noise): clipped to a Box, or a Discrete space's choice
        (an int, or one per row). Call `reset` before each episode; between batches, the number of
        rows stays the same until a `reset`."""
        obs = np.asarray(obs, dtype=np.float64)
        batch = obs.ndim == 2
        if obs.ndim not in (1, 2):
            raise EvofeatError(f"act takes one observation or a batch (n, obs_dim) of them, got shape {obs.shape}")
        rows = obs if batch else obs.reshape(1, -1)
        if self._acting is None:
            self._acting = _Acting(self, rows)
        actions = self._acting.act(rows)
        if batch:
            return actions
        return int(actions[0]) if self._acting.actions.discrete else actions[0]


class _Acting:
    """The state of an agent acting step by step in n episodes at once (one per row): its kernel
    and policy layers."""

    def __init__(self, agent: Agent, first_obs: np.ndarray) -> None:
        env = make_env(agent.env_id, **dict(agent.spec.env_kwargs if agent.spec else ()))
        try:
            obs_dim, act_dim = env_dimensions(env)
            self.actions = ActionSpace.of(env)
        finally:
            env.close()
        self.obs_dim = obs_dim
        self._check(first_obs)
        make_kernel, policy_class = step_functions(agent.spec.kernels if agent.spec else "numpy")
        self.kernel = make_kernel(agent.extractor, obs_dim)
        self.policy = policy = policy_class(self.kernel.feature_dim, act_dim, agent.hidden)
        self.rows = np.arange(first_obs.shape[0])
        self.layers = policy.layers(np.broadcast_to(agent.params, (len(self.rows), agent.params.size)))
        self.norm = (agent.norm_mean, agent.norm_inv_std)
        self.kernel.start(first_obs)
        self._starting = np.zeros(len(self.rows), dtype=bool)  # rows whose next observation starts an episode

    def _check(self, obs: np.ndarray) -> None:
        if obs.shape[1] != self.obs_dim:
            raise EvofeatError(f"observations have {self.obs_dim} values here, got {obs.shape[1]}")

    def restart(self, rows: np.ndarray) -> None:
        try:
            self._starting[rows] = True
        except IndexError:
            raise EvofeatError(f"rows {rows.tolist()} are not among the {len(self.rows)} episodes this agent plays") from None

    def act(self, obs: np.ndarray) -> np.ndarray:
        self._check(obs)
        if obs.shape[0] != len(self.rows):
            raise EvofeatError(
                f"act got {count(obs.shape[0], 'observation')} but the agent plays {count(len(self.rows), 'episode')} "
                "since its last reset: call agent.reset() when the number of episodes changes"
            )
        if self._starting.any():
            self.kernel.start_rows(self.rows[self._starting], obs[self._starting])
            self._starting[:] = False
        x = self.kernel.features(self.rows, obs)
        if self.norm[0] is not None:
            x = normalize(x, *self.norm)
        actions = self.actions.from_outputs(self.policy.forward_layers(self.layers, x))
        self.kernel.acted(self.rows, actions)
        return self.actions.for_env(actions).copy()
