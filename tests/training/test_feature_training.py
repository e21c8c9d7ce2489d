"""Runs with feature extractors: the * schedule, saved agents, pre-training stops, input statistics,
features.overlap (their determinism across workers and resume: tests/determinism/)."""

import numpy as np
import pytest

from evofeat.rundir.store import RunStore, load_npz
from evofeat.training.trainer import Trainer
from helpers import FEATURES, stop_after
from helpers import metrics_without_time as compared
from helpers import train_with_versions as run


@pytest.mark.slow
def test_star_condition_keeps_learning_and_tracks_policy_data(tmp_path, tiny_config):
    # running statistics, as StS has, so that generation 1 sees the same inputs in both runs
    star_config = tiny_config(run__condition="StS*", policy__input="running", **FEATURES)
    star_store, star, star_versions = run(tmp_path, "star", star_config)
    base_store, base, base_versions = run(tmp_path, "base", tiny_config(run__condition="StS", **FEATURES))
    assert len(star_versions) >= 3
    # * : new weights every generation; without *: the pre-trained weights forever
    assert star_versions == list(range(2, 2 + len(star_versions)))
    assert set(base_versions) == {1}
    star_rows, base_rows = star_store.read_metrics(), base_store.read_metrics()
    assert all(r["feature_train_time"] > 0 for r in star_rows)
    assert all(r["feature_train_time"] == 0 for r in base_rows)
    assert all(r["steps_features"] > 0 for r in star_rows + base_rows)
    # same seed and pre-training: generation 1 is identical; afterwards * fits the policy's data better
    assert star_rows[0]["gen_best_fitness"] == base_rows[0]["gen_best_fitness"]
    last = min(len(star_rows), len(base_rows)) - 1
    assert star_rows[last]["feature_mse_policy"] < base_rows[last]["feature_mse_policy"]
    agent = load_npz(star_store.best_path)
    assert str(agent["extractor_kind"]) == "StS" and "extractor/enc_w" in agent


@pytest.mark.slow
def test_saved_agent_replays_with_the_features_it_was_evolved_with(tmp_path, tiny_config):
    from evofeat.agent import Agent
    from evofeat.rollout import SerialBackend
    from evofeat.training.preflight import evaluator_spec

    config = tiny_config(run__condition="AE-FM*", **FEATURES)
    store, trainer, _ = run(tmp_path, "run", config)
    agent = Agent.from_arrays(load_npz(store.best_path))
    assert agent.extractor is not None and agent.extractor.kind == "AE-FM"
    backend = SerialBackend(evaluator_spec(trainer.config))
    try:
        replay = backend.evaluate(agent.episodes(trainer.post_seeds()))
    finally:
        backend.close()
    assert float(replay.returns.mean()) == store.read_metrics()[-1]["best_post_fitness"]


@pytest.mark.parametrize("condition", ["AE-FM*", "StS*"])
def test_buffer_feature_statistics_are_those_of_each_episode_run_alone(condition):
    """feature_sums runs the buffer's episodes in lockstep, padded to the longest; each episode's
    features must be those its own kernel gives (LSTM state and window from its own start)."""
    from evofeat.config import Condition, FeaturesSection
    from evofeat.nets.feature_kernels import make_kernel
    from evofeat.training.feature_phase import FeatureLearning

    rng = np.random.default_rng(0)
    learning = FeatureLearning(Condition.parse(condition), FeaturesSection(hidden=8), 5, 2, seed=1)
    for length in (3, 17, 1, 9):
        learning.buffer.add(rng.normal(size=(length + 1, 5)), rng.uniform(-1, 1, (length, 2)))
    learning.extractor.set_standardization(learning.buffer.all_observations())
    total, total_sq, count = learning.feature_sums()
    seen = []
    for obs, actions in learning.buffer.episodes:
        kernel = make_kernel(learning.weights(), 5)
        kernel.start(obs[:1].astype(np.float64))
        for t in range(len(actions)):
            seen.append(kernel.features(np.arange(1), obs[t : t + 1].astype(np.float64))[0])
            kernel.acted(np.arange(1), actions[t : t + 1].astype(np.float64))
    seen = np.array(seen)
    assert count == len(seen) == 30
    np.testing.assert_allclose(total, seen.sum(axis=0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(total_sq, (seen**2).sum(axis=0), rtol=1e-12, atol=1e-12)


def test_star_policy_inputs_are_normalised_with_the_current_extractor_on_the_buffer(tmp_path, tiny_config):
    """policy.input = buffer in a * run: after every training phase the statistics are the
    buffer's features under the new extractor alone, never a mix of versions."""
    config = tiny_config(run__condition="StS*", policy__input="buffer", **FEATURES)
    store = RunStore.create(tmp_path / "run", config.resolved())
    trainer = Trainer(config, store)
    checked = []

    def check(row):
        total, total_sq, count = trainer.features.feature_sums()
        assert trainer.input.normalizer.count == count == trainer.features.buffer.transitions
        np.testing.assert_array_equal(trainer.input.normalizer.sum, total)
        np.testing.assert_array_equal(trainer.input.normalizer.sumsq, total_sq)
        checked.append(trainer.features.extractor.version)

    trainer.run(check)
    assert len(checked) >= 3 and len(set(checked)) == len(checked)


@pytest.mark.slow
def test_numbers_do_not_depend_on_the_torch_threads_the_process_started_with(tmp_path, tiny_config):
    """torch's reductions give other last bits with other thread counts; features.threads fixes
    the count, so a machine's cores (or a caller's set_num_threads) cannot change a run."""
    import torch

    config = tiny_config(run__condition="StS*", **FEATURES)
    runs = []
    for threads in (2, 1):
        torch.set_num_threads(threads)
        runs.append(compared(run(tmp_path, f"t{threads}", config)[0]))
    np.testing.assert_equal(runs[0], runs[1])


@pytest.mark.parametrize("checkpoint_s", [0, pytest.param(3600, marks=pytest.mark.slow)])
@pytest.mark.parametrize("stop_epoch", [1, pytest.param(3, marks=pytest.mark.slow)])
def test_a_pre_training_stopped_mid_way_resumes_from_its_last_epoch_with_the_same_numbers(
    tmp_path, tiny_config, checkpoint_s, stop_epoch
):
    """Written at every epoch (0 s) or kept in memory (1 hour), the last whole epoch is what a stop
    leaves, and the random dataset is written once collected: a stop in the first epoch keeps it."""
    config = tiny_config(
        run__condition="StS*", run__pretrain_checkpoint_s=checkpoint_s, **{**FEATURES, "features__pretrain_epochs": 5}
    )
    straight, _, _ = run(tmp_path, "straight", config)

    stopped = RunStore.create(tmp_path / "stopped", config.resolved())
    phases = []

    def stop_at_epoch(name, text, done, total):
        phases.append((name, done))
        if (name, done) == ("pretraining", stop_epoch):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        Trainer(config, stopped).run(None, stop_at_epoch)
    assert ("dataset", 30) in phases
    assert int(load_npz(stopped.checkpoint_path)["pretraining/epoch"]) == stop_epoch - 1  # the last whole epoch

    resumed_phases = []
    Trainer(config, RunStore.open(stopped.path)).run(None, lambda name, text, done, total: resumed_phases.append((name, done)))
    assert resumed_phases == [("pretraining", e) for e in range(stop_epoch, 6)], "no new dataset, no epoch again"
    np.testing.assert_equal(compared(stopped), compared(straight))
    a, b = load_npz(straight.checkpoint_path), load_npz(stopped.checkpoint_path)
    assert a.keys() == b.keys()
    for key in a.keys() - {"trainer/wall_time"}:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


class SampleVersions:
    """A backend recording which extractor version each generation's ES samples were played with."""

    def __init__(self, inner, sample_size):
        self.inner, self.workers, self.sample_size, self.versions = inner, inner.workers, sample_size, []

    def evaluate(self, batch):
        return self.evaluate_many([batch])[0]

    def evaluate_many(self, batches):
        self.versions += [b.extractor.version for b in batches if len(b) == 2 * self.sample_size and not b.record]
        return self.inner.evaluate_many(batches)

    def close(self):
        self.inner.close()


@pytest.mark.slow
def test_overlap_lags_the_policy_one_phase_and_stays_deterministic(tmp_path, tiny_config):
    """features.overlap: generation t's policy sees the extractor of phase t-2 (the pre-trained one
    in generations 1 and 2); the numbers are the same with 2 workers and after a stop and resume."""
    from evofeat.rollout import make_backend
    from evofeat.training.preflight import evaluator_spec

    plain_config = tiny_config(run__condition="StS*", **FEATURES)
    config = tiny_config(run__condition="StS*", features__overlap=True, **FEATURES)
    recorded = {}
    for name, c in (("plain", plain_config), ("overlap", config)):
        backend = SampleVersions(make_backend("serial", evaluator_spec(c.resolved()), 1), c.es.sample_size)
        store = RunStore.create(tmp_path / name, c.resolved())
        Trainer(c, store, backend).run()
        recorded[name] = (backend.versions, store)
    plain_versions, overlap_versions = recorded["plain"][0], recorded["overlap"][0]
    assert len(overlap_versions) >= 4
    assert plain_versions[:4] == [1, 2, 3, 4]  # pre-trained = version 1, one more per phase
    assert overlap_versions[:4] == [1, 1, 2, 3]
    overlap_rows = compared(recorded["overlap"][1])
    assert overlap_rows[0] == compared(recorded["plain"][1])[0]  # generation 1 is the same
    assert overlap_rows != compared(recorded["plain"][1])
    best = load_npz(recorded["overlap"][1].best_path)  # the champion keeps the weights it was played with
    assert int(best["extractor_version"]) in overlap_versions

    pooled = RunStore.create(tmp_path / "pooled", config.resolved())
    Trainer(tiny_config(run__condition="StS*", features__overlap=True, parallel__backend="processes",
                        parallel__workers=2, **FEATURES), pooled).run()
    np.testing.assert_equal(compared(pooled), overlap_rows)

    stopped = RunStore.create(tmp_path / "stopped", config.resolved())
    with pytest.raises(KeyboardInterrupt):
        Trainer(config, stopped).run(stop_after(3))
    Trainer(config, RunStore.open(stopped.path)).run()
    np.testing.assert_equal(compared(stopped), overlap_rows)


def test_overlap_refuses_buffer_statistics():
    from evofeat.config import load_config
    from evofeat.errors import EvofeatError

    with pytest.raises(EvofeatError, match="features.overlap cannot go with policy.input = 'buffer'"):
        load_config(None, {("run", "condition"): "StS*", ("features", "overlap"): True, ("policy", "input"): "buffer"})


def _episodes(rng, lengths, obs_dim=5, act_dim=2):
    return [(rng.normal(size=(n + 1, obs_dim)), rng.uniform(-1, 1, (n, act_dim))) for n in lengths]


def _features_alone(weights, episodes):
    """Each episode's features through its own kernel, in step order (the probe's by hand)."""
    from evofeat.nets.feature_kernels import make_kernel

    per_step: dict[int, list[np.ndarray]] = {}
    for obs, actions in episodes:
        kernel = make_kernel(weights, obs.shape[1])
        kernel.start(obs[:1].astype(np.float64))
        for t in range(len(actions)):
            per_step.setdefault(t, []).append(kernel.features(np.arange(1), obs[t : t + 1].astype(np.float64))[0])
            kernel.acted(np.arange(1), actions[t : t + 1].astype(np.float64))
    return np.array([x for t in sorted(per_step) for x in per_step[t]])


@pytest.mark.parametrize("condition", ["AE*", "StS*"])
def test_feature_drift_is_the_mean_square_move_of_the_probe_features(condition):
    """feature_drift = mean over the probe's steps and features of (f_new - f_old)^2, the probe being
    the random dataset's first PROBE_STEPS steps; a resumed phase measures the same next drift."""
    from evofeat.config import Condition, FeaturesSection
    from evofeat.training import feature_phase
    from evofeat.training.feature_phase import FeatureLearning

    settings = FeaturesSection(hidden=8, continual_epochs=1, pretrain_epochs=1)
    rng = np.random.default_rng(0)
    dataset = _episodes(rng, [300, 200, 150])
    learning = FeatureLearning(Condition.parse(condition), settings, 5, 2, seed=1)
    learning.fill(dataset)
    learning.pretrain()
    probe = [(o[: n + 1].astype(np.float32), a[:n].astype(np.float32)) for (o, a), n in zip(dataset, (256,), strict=False)]
    assert sum(len(a) for _, a in probe) == feature_phase.PROBE_STEPS
    before = _features_alone(learning.extractor.export(), probe)
    resumed = FeatureLearning(Condition.parse(condition), settings, 5, 2, seed=1)
    resumed.load_state_dict(learning.state_dict())

    segments = _episodes(rng, [60, 40])
    metrics = learning.learn(segments, generation=1)
    after = _features_alone(learning.extractor.export(), probe)
    assert metrics["feature_drift"] > 0
    assert metrics["feature_drift"] == pytest.approx(float(np.mean((after - before) ** 2)), rel=1e-9)
    assert resumed.learn(segments, generation=1)["feature_drift"] == metrics["feature_drift"]
    next_segments = _episodes(rng, [50])
    assert learning.learn(next_segments, 2)["feature_drift"] == pytest.approx(
        float(np.mean((_features_alone(learning.extractor.export(), probe) - after) ** 2)), rel=1e-9
    )

    frozen = FeatureLearning(Condition.parse(condition.rstrip("*")), settings, 5, 2, seed=1)
    frozen.fill(dataset)
    assert frozen.learn(segments, generation=1)["feature_drift"] == 0.0
    unprobed = FeatureLearning(Condition.parse(condition), settings, 5, 2, seed=1)
    state = learning.state_dict()
    del state[feature_phase.PROBE]  # a checkpoint from before the probe existed
    unprobed.load_state_dict(state)
    assert np.isnan(unprobed.learn(segments, generation=3)["feature_drift"])


def test_fewer_buffer_mse_samples_change_that_column_alone(tmp_path, tiny_config):
    """features.mse_buffer_samples is a metric's cost: its own random stream picks the samples, so
    every other number of the run, the extractor's training included, stays as it was."""
    full, _, _ = run(tmp_path, "full", tiny_config(run__condition="AE-FM*", **FEATURES))
    few, _, _ = run(tmp_path, "few", tiny_config(run__condition="AE-FM*", features__mse_buffer_samples=3, **FEATURES))
    full_rows, few_rows = compared(full), compared(few)
    assert len(full_rows) == len(few_rows) >= 3
    for a, b in zip(full_rows, few_rows, strict=True):
        assert {k: v for k, v in a.items() if k != "feature_mse_buffer"} == {
            k: v for k, v in b.items() if k != "feature_mse_buffer"
        }
        assert a["feature_mse_buffer"] != b["feature_mse_buffer"]
