"""Continuous batching in the lockstep evaluator: a row freed by an ended episode takes the next
episode waiting, of its chunk or of the next one, and no episode's numbers change for it."""

from dataclasses import replace

import numpy as np
import pytest

import evofeat  # noqa: F401  (registers the environments)
from evofeat.config import FeaturesSection
from evofeat.features import EXTRACTORS, ExtractorSettings
from evofeat.nets.feature_kernels import make_kernel
from evofeat.nets.mlp_policy import MLPPolicy
from evofeat.rollout.batch import EpisodeBatch, EvaluatorSpec
from evofeat.rollout import lockstep
from evofeat.rollout.lockstep import LockstepEvaluator

SPEC = EvaluatorSpec("evofeat/Walker2DBullet-v0", hidden=8, max_steps=60, action_noise=0.01, rows=3)


@pytest.fixture(scope="module")
def evaluator():
    return LockstepEvaluator(SPEC)


@pytest.fixture(scope="module")
def compiled_evaluator():
    pytest.importorskip("numba")
    return LockstepEvaluator(replace(SPEC, kernels="numba"))


def weights(kind, evaluator, version=1):
    extractor = EXTRACTORS[kind](evaluator.obs_dim, evaluator.act_dim, ExtractorSettings.of(FeaturesSection(hidden=8)), seed=3)
    extractor.set_standardization(np.random.default_rng(0).normal(0.0, 1.0, (50, evaluator.obs_dim)))
    exported = extractor.export()
    return type(exported)(exported.kind, exported.arrays, version)


def batch(evaluator, extractor, seeds, scale=1.0, **fields):
    """Episodes of different lengths: the walkers fall after different numbers of steps."""
    features = evaluator.obs_dim if extractor is None else make_kernel(extractor, evaluator.obs_dim).feature_dim
    policy = MLPPolicy(features, evaluator.act_dim, SPEC.hidden)
    rng = np.random.default_rng(int(seeds[0]))
    params = np.stack([policy.initial_params(rng) * scale for _ in seeds])
    return EpisodeBatch(
        params, np.asarray(seeds), norm_mean=np.full(features, 0.1), norm_inv_std=np.full(features, 0.9),
        collect=np.arange(len(seeds)) % 2 == 0, extractor=extractor, **fields,
    )


def alone(evaluator, b, k):
    """Episode k of batch b, run on its own in one row."""
    one = EpisodeBatch(
        b.params[k : k + 1], b.seeds[k : k + 1], b.norm_mean, b.norm_inv_std,
        None if b.collect is None else b.collect[k : k + 1], b.extractor, b.record, b.random_actions,
    )
    return evaluator.run(one)


def serve(evaluator, chunks, arrive_after=0):
    """Serve `chunks`; each after the first arrives once `arrive_after` steps have run with rows free."""
    pending, sent, asked = list(chunks), [], [0]

    def receive(block):
        asked[0] += 1
        if pending and (block or asked[0] > arrive_after):
            asked[0] = 0
            return pending.pop(0)
        return None

    evaluator.serve(receive, sent.append)
    return sent


@pytest.mark.parametrize("kernels", ["numpy", "numba"])
@pytest.mark.parametrize("kind", [None, "AE-FM", "StS"])
def test_every_episode_equals_its_run_alone_whatever_rows_and_chunks_it_shared(request, kind, kernels):
    evaluator = request.getfixturevalue("evaluator" if kernels == "numpy" else "compiled_evaluator")
    extractor = None if kind is None else weights(kind, evaluator)
    chunks = [
        batch(evaluator, extractor, [11, 12, 13, 14, 15], scale=30.0),
        batch(evaluator, extractor, [21], scale=30.0, record=True),
        batch(evaluator, extractor, [31, 32, 33, 34], scale=30.0),
    ]
    for arrive_after in (0, 7):
        results = serve(evaluator, chunks, arrive_after)
        assert len(results) == len(chunks)
        for b, r in zip(chunks, results):
            for k in range(len(b)):
                one = alone(evaluator, b, k)
                assert r.returns[k] == one.returns[0] and r.steps[k] == one.steps[0]
                np.testing.assert_array_equal(r.input_sum[k], one.input_sum[0])
                np.testing.assert_array_equal(r.input_sumsq[k], one.input_sumsq[0])
                assert r.input_count[k] == one.input_count[0]
                if b.record:
                    np.testing.assert_array_equal(r.trajectories[k][0], one.trajectories[0][0])
                    np.testing.assert_array_equal(r.trajectories[k][1], one.trajectories[0][1])
        assert len(set(np.concatenate([r.steps for r in results]))) > 3  # lengths differ: rows were refilled


def test_rows_stay_full_while_episodes_wait_and_chunks_of_another_kind_wait_for_the_rows(evaluator, monkeypatch):
    steps = []
    original_step = lockstep._Rows.step

    def counting_step(rows):
        steps.append((rows.active.size + len(rows._started), rows.random))
        original_step(rows)

    monkeypatch.setattr(lockstep._Rows, "step", counting_step)
    policy = [batch(evaluator, None, [41 + i for i in range(4)], scale=30.0) for _ in range(3)]
    random = EpisodeBatch(np.zeros((2, 0)), np.array([51, 52]), random_actions=True)
    results = serve(evaluator, [policy[0], policy[1], random, policy[2]])
    total = sum(int(r.steps.sum()) for r in results)
    assert [len(r.steps) for r in results] == [4, 4, 2, 4]
    # the random chunk's rows never step together with policy rows
    kinds = [random_rows for _, random_rows in steps]
    first, last = kinds.index(True), len(kinds) - 1 - kinds[::-1].index(True)
    assert all(kinds[first : last + 1]) and not any(kinds[:first]) and not any(kinds[last + 1 :])
    # 8 policy episodes came before the random chunk: the rows were full for the first half of their steps
    full = [n for n, random_rows in steps[:first] if not random_rows]
    assert full[: len(full) // 2] == [3] * (len(full) // 2)
    assert sum(n for n, _ in steps) == total  # every row-step was one environment step
