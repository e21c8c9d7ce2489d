"""The compiled step (eval.kernels = "numba"): numpy's numbers to rounding over whole episodes, each
row's numbers independent of the others (so of the worker count), and runs that repeat and resume
exactly within the path."""

import json
import math

import numpy as np
import pytest
import torch

from evofeat.config import FeaturesSection
from evofeat.errors import EvofeatError
from evofeat.features import EXTRACTORS, ExtractorSettings
from evofeat.nets import MLPPolicy, step_functions
from evofeat.nets import compiled_kernels as compiled
from evofeat.nets import numba_support
from evofeat.nets.feature_kernels import make_kernel
from evofeat.rundir.store import RunStore
from evofeat.training.preflight import check_runnable
from evofeat.training.trainer import Trainer
from helpers import FEATURES, metrics_without_time, stop_after, train

pytest.importorskip("numba")

OBS, ACT, EPISODE = 7, 3, 300


def exported(kind, clip):
    """An extractor's numpy weights, moved off their initialisation so that every gate matters."""
    ex = EXTRACTORS[kind](OBS, ACT, ExtractorSettings.of(FeaturesSection(hidden=16, standardize_clip=clip)), seed=3)
    ex.set_standardization(np.random.default_rng(3).normal(0.2, 1.5, (200, OBS)))
    with torch.no_grad():
        for p in ex.model.parameters():
            p.add_(torch.randn_like(p, generator=torch.Generator().manual_seed(4)) * 0.4)
    ex._exported = None
    return ex.export()


def play(kernel, obs, actions, restarts):
    """Features of 4 rows over a whole episode of `obs` (4, T, OBS), rows restarting where asked."""
    rows = np.arange(obs.shape[0])
    kernel.start(obs[:, 0])
    features = []
    for t in range(obs.shape[1]):
        if t in restarts:
            kernel.start_rows(np.array(restarts[t]), obs[restarts[t], t])
        features.append(kernel.features(rows, obs[:, t]))
        kernel.acted(rows, actions[:, t])
    return np.stack(features, axis=1)


def test_the_tanh_is_libm_tanh_to_a_few_ulps():
    rng = np.random.default_rng(0)
    x = np.concatenate([
        rng.normal(0, 4, 20_000), rng.normal(0, 1e-6, 1000), np.linspace(-25, 25, 5001),
        [0.0, -0.0, 5e-324, 1e-300, 19.99, 20.0, 20.01, 700.0, -700.0, np.inf, -np.inf],
    ])
    ours = np.array([numba_support.tanh(v) for v in x[:50]] + [0.0] * (x.size - 50))  # as a scalar function too
    out = np.empty_like(x)
    compiled._encode(x[:, None], np.zeros(1), np.ones(1), math.inf, np.ones((1, 1)), np.zeros(1), out[:, None])
    np.testing.assert_array_equal(ours[:50], out[:50])
    expected = np.tanh(x)
    np.testing.assert_allclose(out, expected, rtol=2e-15, atol=0)
    assert math.copysign(1.0, numba_support.tanh(-0.0)) == -1.0
    assert np.isnan(numba_support.tanh(math.nan))


def test_the_float32_tanh_is_tanh_to_float32_rounding():
    """The compiled StS/FStS training's tanh, against float64's rounded to float32: within 6 ulp
    (4e-7 relative) everywhere, odd, and 1 where float32's tanh is."""
    x = np.concatenate([np.linspace(-12, 12, 24_001), np.random.default_rng(0).normal(0, 0.01, 1000), [0.0, 1e-30]])
    x = x.astype(np.float32)
    ours = np.array([numba_support.tanh_float32(v) for v in x], np.float32)
    expected = np.tanh(x.astype(np.float64))
    np.testing.assert_allclose(ours, expected, rtol=4e-7, atol=0)
    assert np.all(np.abs(ours.astype(np.float64) - expected) <= 6 * np.spacing(np.abs(expected).astype(np.float32)))
    np.testing.assert_array_equal(ours, -np.array([numba_support.tanh_float32(-v) for v in x], np.float32))
    assert ours[x >= 9].min() == 1.0


@pytest.mark.parametrize("clip", [math.inf, 1.5])
@pytest.mark.parametrize("kind", ["AE", "AE-FM", "StS", "FStS"])
def test_compiled_kernels_give_numpys_features_over_whole_episodes(kind, clip):
    weights = exported(kind, clip)
    rng = np.random.default_rng(5)
    obs = rng.normal(0.2, 2.0, (4, EPISODE, OBS))
    actions = rng.uniform(-1, 1, (4, EPISODE, ACT))
    restarts = {40: [1], 170: [0, 3]}  # rows whose next episode begins mid-way
    numpy_features = play(make_kernel(weights, OBS), obs, actions, restarts)
    compiled_features = play(compiled.make_compiled_kernel(weights, OBS), obs, actions, restarts)
    assert not np.array_equal(compiled_features, numpy_features)  # another path, not numpy's code again
    np.testing.assert_allclose(compiled_features, numpy_features, rtol=1e-6, atol=1e-7)  # float32's tolerance
    assert np.abs(compiled_features - numpy_features).max() < 1e-12  # in fact float64's rounding


@pytest.mark.parametrize("kind", ["AE-FM", "StS"])
def test_a_compiled_rows_features_do_not_depend_on_the_other_rows(kind):
    weights = exported(kind, 1.5)
    rng = np.random.default_rng(6)
    obs = rng.normal(0.2, 2.0, (4, 50, OBS))
    actions = rng.uniform(-1, 1, (4, 50, ACT))
    together = play(compiled.make_compiled_kernel(weights, OBS), obs, actions, {})
    for row in range(4):
        alone = play(compiled.make_compiled_kernel(weights, OBS), obs[row : row + 1], actions[row : row + 1], {})
        np.testing.assert_array_equal(alone[0], together[row])


def test_the_compiled_policy_is_the_numpy_policy_to_rounding_and_row_by_row():
    numpy_policy, compiled_policy = MLPPolicy(23, 5, 64), compiled.CompiledMLPPolicy(23, 5, 64)
    rng = np.random.default_rng(7)
    params, x = rng.normal(size=(6, numpy_policy.n_params)), rng.normal(size=(6, 23))
    ours = compiled_policy.forward_layers(compiled_policy.layers(params), x)
    np.testing.assert_allclose(ours, numpy_policy.forward(params, x), rtol=1e-12, atol=1e-12)
    for k in range(6):
        alone = compiled_policy.forward_layers(compiled_policy.layers(params[k : k + 1]), x[k : k + 1])
        np.testing.assert_array_equal(alone[0], ours[k])


def test_step_functions_pick_the_path():
    assert step_functions("numpy") == (make_kernel, MLPPolicy)
    assert step_functions("numba") == (compiled.make_compiled_kernel, compiled.CompiledMLPPolicy)


def test_a_missing_numba_is_named_before_the_run_starts(monkeypatch, tiny_config):
    monkeypatch.setattr(numba_support, "numba", None)
    with pytest.raises(EvofeatError, match=r"eval.kernels = 'numba' needs numba: pip install 'evofeat\[numba\]'"):
        check_runnable(tiny_config(eval__kernels="numba"))
    with pytest.raises(EvofeatError, match=r"features.training = 'numba-aefm' needs numba: .* features.training = 'numpy-aefm'"):
        check_runnable(tiny_config(run__condition="AE-FM*", features__training="numba-aefm"))
    with pytest.raises(EvofeatError, match=r"features.training = 'numba' needs numba: .* features.training = 'numpy-aefm'"):
        check_runnable(tiny_config(run__condition="StS*", features__training="numba"))
    check_runnable(tiny_config(features__training="numba-aefm"))  # EtE trains no extractor
    check_runnable(tiny_config(run__condition="StS*", features__training="numba-aefm"))  # StS's update is numpy's there
    check_runnable(tiny_config(run__condition="AE*", features__training="numba"))  # AE's update is torch's


@pytest.mark.parametrize(("condition", "training"), [("StS*", "numpy-aefm"), ("AE-FM*", "numpy-aefm"), ("StS*", "numba")])
def test_a_compiled_run_repeats_with_two_workers_and_follows_the_numpy_run(tmp_path, tiny_config, condition, training):
    """The compiled step, and with features.training = "numba" the compiled extractor update too."""
    compiled = {"run__condition": condition, "eval__kernels": "numba", "features__training": training, **FEATURES}
    serial = train(tmp_path, "serial", tiny_config(**compiled))
    pooled = train(tmp_path, "pooled", tiny_config(parallel__backend="processes", parallel__workers=2, **compiled))
    np.testing.assert_equal(metrics_without_time(serial), metrics_without_time(pooled))
    reference = train(tmp_path, "numpy", tiny_config(run__condition=condition, **FEATURES))
    ours, theirs = metrics_without_time(serial), metrics_without_time(reference)
    assert len(ours) == len(theirs) >= 3
    # the same episodes, returns and extractor updates, to rounding; the compiled training's
    # rounding grows through its updates into the features, and the walker's falls make it grow
    # further (returns 6e-4 apart at generation 6), so that run is held to its first two
    rtol, rows = (1e-6, len(ours)) if training == "numpy-aefm" else (1e-4, 2)
    for a, b in zip(ours[:rows], theirs[:rows], strict=True):
        assert a.keys() == b.keys() and a["steps"] == b["steps"]
        np.testing.assert_allclose([a[key] for key in a], [b[key] for key in a], rtol=rtol)
    assert RunStore(serial.path).load_config().eval.kernels == "numba"


@pytest.mark.parametrize("training", ["numpy-aefm", "numba"])
def test_a_compiled_run_resumes_to_the_uninterrupted_runs_numbers(tmp_path, tiny_config, training):
    config = tiny_config(run__condition="StS*", eval__kernels="numba", features__training=training, **FEATURES)
    straight = train(tmp_path, "straight", config)
    stopped = RunStore.create(tmp_path / "stopped", config.resolved())
    with pytest.raises(KeyboardInterrupt):
        Trainer(config, stopped).run(stop_after(2))
    Trainer(config, RunStore.open(stopped.path)).run()
    np.testing.assert_equal(metrics_without_time(stopped), metrics_without_time(straight))


def test_the_records_name_the_compiled_path_and_numbas_version(tmp_path):
    import numba

    from evofeat.api import train as api_train
    from helpers import tiny_settings

    run = api_train(
        out=tmp_path, env="walker2d", condition="EtE", steps=300, backend="serial", progress=False,
        overrides=tiny_settings(**{"eval.kernels": "numba"}),
    )
    entry = json.loads((run.path / "records.jsonl").read_text().splitlines()[0])
    assert entry["eval_kernels"] == "numba" and entry["numba"] == numba.__version__
