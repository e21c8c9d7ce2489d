"""Config schema versions (docs/design.md#config-schema) and the policy's input treatment: a file
written before a setting existed computes what it computed then, and both twins of a condition
see their features the same way."""

import json
import math

import numpy as np
import pytest
import tomli_w

from evofeat.config import load_config
from evofeat.errors import EvofeatError
from evofeat.nets import MLPPolicy
from evofeat.rundir.store import RunStore, load_npz
from evofeat.schema import SCHEMA
from evofeat.training.checkpoints import recorded_settings, run_settings
from evofeat.training.trainer import Trainer
from helpers import FEATURES, train
from helpers import metrics_without_time as compared


def write(tmp_path, tables, name="config.toml"):
    path = tmp_path / name
    path.write_text(tomli_w.dumps(tables))
    return path


@pytest.mark.parametrize(
    ("condition", "policy", "expected"),
    [
        ("StS*", {"normalize": True}, "raw"),  # schema 1's default for * runs
        ("StS*", {"normalize": True, "continual_features": "buffer"}, "buffer"),
        ("StS*", {"normalize": False, "continual_features": "running"}, "raw"),
        ("StS", {"normalize": True, "continual_features": "raw"}, "running"),  # frozen: always running
        ("StS", {"normalize": False}, "raw"),
        ("EtE", {}, "running"),
    ],
)
def test_a_file_without_schema_is_read_as_schema_1(tmp_path, condition, policy, expected):
    path = write(tmp_path, {"run": {"condition": condition}, "policy": policy})
    config = load_config(path)
    assert config.policy.input == expected and config.policy.input_scale == 1.0
    assert config.features.training == "torch"  # schema 1 predates features.training
    assert config.policy.init == "norm-c" and config.run.budget_counts == "all"


def test_written_config_carries_the_schema_and_reads_back_equal(tmp_path):
    config = load_config(None, {("run", "condition"): "AE*", ("policy", "input"): "buffer"}).resolved()
    store = RunStore.create(tmp_path / "run", config)
    assert store.config_path.read_text().startswith(f"schema = {SCHEMA}\n")
    assert store.load_config() == config
    # settings given in code are the current schema: no migration of their defaults
    assert load_config({"run": {"condition": "StS*"}}).features.training == "numpy-aefm"


def test_schemas_evofeat_cannot_read_are_refused(tmp_path):
    with pytest.raises(EvofeatError, match=r"schema = 4: this evofeat reads schemas 1 to 3; a later evofeat wrote it"):
        load_config(write(tmp_path, {"schema": 4}))
    with pytest.raises(EvofeatError, match="schema = 'two'"):
        load_config(write(tmp_path, {"schema": "two"}))


def test_settings_of_another_schema_are_refused_with_their_replacement(tmp_path):
    with pytest.raises(EvofeatError, match=r"policy.normalize is a setting of schema 1; schema 2 replaced it with policy.input"):
        load_config(None, sets=["policy.normalize=false"])
    with pytest.raises(EvofeatError, match=r"policy.input is a setting of schema 2.*add `schema = 2`"):
        load_config(write(tmp_path, {"policy": {"input": "raw"}}))


def test_buffer_statistics_need_an_extractor():
    with pytest.raises(EvofeatError, match="policy.input = 'buffer' needs an extractor's buffer, and EtE has none"):
        load_config(None, {("policy", "input"): "buffer"})


def test_a_checkpoint_recorded_under_schema_1_resumes(tmp_path, tiny_config):
    """Runs checkpointed before schema 2 (settings recorded without `schema`, with
    policy.normalize and continual_features) resume under today's code."""
    config = tiny_config(run__condition="StS*", policy__input="raw", **FEATURES)
    store = RunStore.create(tmp_path / "run", config.resolved())
    trainer = Trainer(config, store)
    state = trainer.state_dict()
    settings = json.loads(str(state["run"]["settings"]))
    del settings["schema"], settings["run"]["budget_counts"]
    settings["policy"] = {k: v for k, v in settings["policy"].items() if k not in ("input", "input_scale", "init")}
    settings["policy"].update(normalize=True, continual_features="raw")
    state["run"]["settings"] = np.array(json.dumps(settings))
    store.save_checkpoint(state)
    Trainer(config, store)  # accepted
    settings["policy"]["continual_features"] = "running"
    state["run"]["settings"] = np.array(json.dumps(settings))
    store.save_checkpoint(state)
    with pytest.raises(EvofeatError, match="policy.input: 'running' there, 'raw' now"):
        Trainer(config, store)


def test_raw_times_a_scale_is_the_features_times_the_scale(tmp_path, tiny_config):
    """The authors' `hidden_state*5.0`: the policy's input is 5 h, unnormalised, in evaluation
    and in the agent a run saves."""
    config = tiny_config(run__condition="StS", policy__input="raw", policy__input_scale=5.0, **FEATURES)
    store = train(tmp_path, "run", config)
    best = load_npz(store.best_path)
    np.testing.assert_array_equal(best["norm_mean"], np.zeros(16))
    np.testing.assert_array_equal(best["norm_inv_std"], np.full(16, 5.0))
    unscaled = compared(train(tmp_path, "unscaled", tiny_config(run__condition="StS", policy__input="raw", **FEATURES)))
    assert compared(store)[0]["gen_mean_fitness"] != unscaled[0]["gen_mean_fitness"]


def test_buffer_statistics_of_a_frozen_extractor_are_its_pretraining_data(tmp_path, tiny_config):
    config = tiny_config(run__condition="AE", policy__input="buffer", **FEATURES)
    store = RunStore.create(tmp_path / "run", config.resolved())
    trainer = Trainer(config, store)
    seen = []
    trainer.run(lambda row: seen.append((trainer.input.normalizer.count, trainer.input.normalizer.sum.copy())))
    total, total_sq, count = trainer.features.feature_sums()
    assert len(seen) >= 2
    for n, sums in seen:  # the buffer's features, never updated by the samples' episodes
        assert n == count == trainer.features.buffer.transitions
        np.testing.assert_array_equal(sums, total)


def test_unit_norm_init_is_one_vector_of_norm_one_over_all_parameters():
    policy = MLPPolicy(22, 6, 64)
    params = policy.initial_params(np.random.default_rng(3), "unit-norm")
    assert params.shape == (policy.n_params,)
    assert np.linalg.norm(params) == pytest.approx(1.0, abs=1e-12)
    expected = np.random.default_rng(3).standard_normal(policy.n_params)
    np.testing.assert_allclose(params, expected / np.linalg.norm(expected), rtol=1e-15)
    assert np.all(policy.layers(params[None])[1] != 0)  # biases are drawn too


def test_budget_counting_the_es_samples_alone(tmp_path, tiny_config):
    store = train(tmp_path, "run", tiny_config(run__budget_counts="es", run__steps=400))
    rows = store.read_metrics()
    assert all(int(r["steps"]) == int(r["steps_es"]) for r in rows)
    assert int(rows[-1]["steps_es"]) >= 400 > int(rows[-2]["steps_es"])
    assert int(rows[-1]["steps_post"]) > 0
    assert run_settings(load_config(None, {("run", "budget_counts"): "es"}))["run"]["budget_counts"] == "es"


def test_schema_2_leaves_the_extractors_inputs_unbounded_and_schema_3_clips_them_at_10(tmp_path):
    """A schema 2 config.toml (every committed grid's) computes as it did: no bound, written back
    as `inf`, which TOML and the checkpoint's JSON both read back."""
    old = load_config(write(tmp_path, {"schema": 2, "run": {"condition": "StS*"}}))
    assert old.features.standardize_clip == math.inf
    assert load_config(write(tmp_path, {"schema": 3, "run": {"condition": "StS*"}}, "new.toml")).features.standardize_clip == 10.0
    assert load_config({"run": {"condition": "StS*"}}).features.standardize_clip == 10.0  # settings given in code
    store = RunStore.create(tmp_path / "run", old.resolved())
    assert "standardize_clip = inf" in store.config_path.read_text()
    assert store.load_config() == old.resolved()
    recorded = json.loads(str(recorded_settings(old.resolved())["settings"]))
    assert recorded["features"]["standardize_clip"] == math.inf
    # schema 2 with the bound asked for (the FStS pair re-run under schema 3's standardisation)
    bounded = load_config(write(tmp_path, {"schema": 2, "features": {"standardize_clip": 10.0}}, "bounded.toml"))
    assert bounded.features.standardize_clip == 10.0


def test_schema_3_trains_ae_fm_in_numpy_and_schema_2_in_torch(tmp_path):
    assert load_config(write(tmp_path, {"schema": 2, "run": {"condition": "AE-FM*"}})).features.training == "numpy"
    assert load_config(write(tmp_path, {"schema": 3, "run": {"condition": "AE-FM*"}}, "new.toml")).features.training == "numpy-aefm"
    kept = load_config(write(tmp_path, {"schema": 2, "features": {"training": "torch"}}, "torch.toml"))
    assert kept.features.training == "torch"
