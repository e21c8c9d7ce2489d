"""Feature extractors: numpy export against torch, learning on a known system, the buffer, and the
AE-FM recurrent state."""

import importlib.util
import math

import numpy as np
import pytest
import torch

from evofeat.config import FeaturesSection
from evofeat.features import EXTRACTORS, EpisodeBuffer, ExtractorSettings
from evofeat.features.extractors import STD_FLOOR
from evofeat.nets.feature_kernels import make_kernel

OBS, ACT = 6, 2
NEEDS_NUMBA = pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="needs evofeat[numba]")


def oscillator_episodes(n_episodes, length, seed):
    """Three noisy coupled oscillators observed through position and velocity (6 numbers),
    driven weakly by the random actions."""
    rng = np.random.default_rng(seed)
    episodes = []
    for _ in range(n_episodes):
        phase = rng.uniform(0, 2 * np.pi, 3)
        freq = np.array([0.5, 0.8, 1.1])
        actions = rng.uniform(-1, 1, (length, ACT))
        obs = []
        for t in range(length + 1):
            drive = 0.0 if t == 0 else 0.05 * actions[t - 1].sum()
            phase = phase + freq + 0.02 * np.roll(np.sin(phase), 1) + drive
            obs.append(np.concatenate([np.sin(phase), np.cos(phase)]) + rng.normal(0, 0.01, 6))
        episodes.append((np.array(obs), actions))
    return episodes


def windows(buffer, window, shift):
    """The observation windows and targets the sequence extractors train on, unstandardised."""
    obs = buffer.all_observations()
    inputs, targets = buffer.window_index(window, shift)
    return obs[inputs], obs[targets]


def filled_buffer(episodes):
    buffer = EpisodeBuffer()
    for obs, actions in episodes:
        buffer.add(obs, actions)
    return buffer


def extractor(kind, seed=0, **settings):
    ex = EXTRACTORS[kind](OBS, ACT, ExtractorSettings.of(FeaturesSection(hidden=16, **settings)), seed=seed)
    ex.set_standardization(np.random.default_rng(seed).normal(0.3, 2.0, (100, OBS)))
    return ex


@pytest.mark.parametrize("clip", [math.inf, 1.5])  # 1.5 σ: a third of the rows clipped somewhere
@pytest.mark.parametrize("kind", ["AE", "AE-FM", "StS", "FStS"])
def test_numpy_export_matches_torch_features(kind, clip):
    ex = extractor(kind, standardize_clip=clip)
    with torch.no_grad():
        for p in ex.model.parameters():
            p.add_(torch.randn_like(p) * 0.3)
    ex._exported = None
    weights = ex.export()
    kernel = make_kernel(weights, OBS)
    rng = np.random.default_rng(1)
    obs = rng.normal(0.3, 2.0, (4, 12, OBS))  # 4 episodes of 12 steps
    actions = rng.uniform(-1, 1, (4, 12, ACT))
    std = torch.from_numpy(np.clip((obs - ex.obs_mean) / ex.obs_std, -clip, clip).astype(np.float32))
    rows = np.arange(4)
    kernel.start(obs[:, 0])
    numpy_features = []
    for t in range(12):
        numpy_features.append(kernel.features(rows, obs[:, t]))
        kernel.acted(rows, actions[:, t])
    numpy_features = np.stack(numpy_features, axis=1)

    with torch.no_grad():
        if kind == "AE":
            expected = ex.model.code(std).numpy()
        elif kind == "AE-FM":
            z = ex.model.ae.code(std)
            out, _ = ex.model.lstm(torch.cat([z, torch.from_numpy(actions.astype(np.float32))], -1))
            h_before = torch.cat([torch.zeros(4, 1, 16), out[:, :-1]], dim=1)  # state before a_t
            expected = torch.cat([z, h_before], -1).numpy()
        else:
            padded = torch.cat([std[:, :1].expand(-1, 4, -1), std], dim=1)
            expected = np.stack([ex.model.code(padded[:, t : t + 5]).numpy() for t in range(12)], axis=1)
    assert ("obs_clip" in weights.arrays) == math.isfinite(clip)  # schema 2's exports as they were
    assert numpy_features.shape == (4, 12, ex.feature_dim)
    np.testing.assert_allclose(numpy_features, expected, atol=1e-5)


def jumping_sensor_buffers(seed=0):
    """Sensor 0 is constant in the random data (std floored at STD_FLOOR) and reads π in the
    policy's, as pybullet's roll once a walker's torso pitches past 90°."""
    random_data = oscillator_episodes(20, 30, seed)
    for obs, _ in random_data:
        obs[:, 0] = 0.0
    policy_data = oscillator_episodes(4, 30, seed + 1)
    for obs, _ in policy_data:
        obs[10:, 0] = np.pi
    return filled_buffer(random_data), filled_buffer(policy_data)


@pytest.mark.parametrize("kind", ["AE", "AE-FM", "StS", "FStS"])
def test_a_sensor_constant_in_random_data_cannot_blow_up_the_loss(kind):
    """Schema 3's bound: the jump standardises to 314 unbounded, and to the bound clipped, so the
    error on the policy's data and the loss of training on it stay near bound² × 2/3 of the rows /
    6 sensors, the jumped sensor's share."""
    random_buffer, policy_buffer = jumping_sensor_buffers()
    errors, losses = {}, {}
    for clip in (math.inf, 5.0, 10.0):
        ex = EXTRACTORS[kind](OBS, ACT, ExtractorSettings.of(FeaturesSection(hidden=16, standardize_clip=clip)), seed=0)
        ex.set_standardization(random_buffer.all_observations())
        assert ex.obs_std[0] == pytest.approx(STD_FLOOR)
        ex.fit(random_buffer, epochs=2, max_updates=None, rng=np.random.default_rng(0))
        errors[clip] = ex.mse(policy_buffer)
        seen = []
        ex.fit(policy_buffer, 1, None, np.random.default_rng(1), on_epoch=lambda epoch, updates, loss: seen.append(loss))
        losses[clip] = seen[0]
    assert errors[math.inf] > 1000 and losses[math.inf] > 1000  # about 314² / 6 sensors in two rows of three
    for clip in (5.0, 10.0):  # measured 5.0-5.9 and 17-20 (against 10,200-11,300 unbounded)
        assert errors[clip] < clip**2 / 4 and losses[clip] < clip**2 / 4


def test_kernel_rows_do_not_depend_on_the_batch():
    ex = extractor("StS")
    kernel = make_kernel(ex.export(), OBS)
    obs = np.random.default_rng(0).normal(size=(7, OBS))
    kernel.start(obs)
    together = kernel.features(np.arange(7), obs)
    for k in range(7):
        single = make_kernel(ex.export(), OBS)
        single.start(obs[k : k + 1])
        np.testing.assert_array_equal(single.features(np.arange(1), obs[k : k + 1])[0], together[k])


def test_staggered_windows_equal_each_window_run_alone_bit_for_bit():
    """The sequence kernel advances five windows with one LSTM step; a feature must equal, to the
    last bit, the window o_{t-4..t} (o_0 repeated at the start) run from a zero state on its own
    (input projection plus recurrent product, as the kernel has always computed a window), also
    for rows stepped in subsets (indices) or all together (a slice) and restarted mid-way."""
    from evofeat.nets.feature_kernels import lstm_cell, rowwise_matmul

    ex = extractor("StS")
    kernel = make_kernel(ex.export(), OBS)
    rng = np.random.default_rng(2)
    kernel.reserve(3)
    windows = {}

    def begin(row, o):
        kernel.start_rows(np.array([row]), o[None])
        windows[row] = [o] * 4

    for row in range(3):
        begin(row, rng.normal(size=OBS))
    for t in range(40):
        index = slice(0, 3) if t % 3 else np.array([0, 2])  # the evaluator's two kinds of rows
        rows = np.arange(3)[index]
        obs = rng.normal(0.3, 2.0, (len(rows), OBS))
        got = kernel.features(index, obs)
        for k, row in enumerate(rows):
            windows[row] = windows[row][-4:] + [obs[k]]
            std = [kernel.standardize(o[None]) for o in windows[row]]
            projected = [rowwise_matmul(x, kernel.w_ih) + kernel.enc_b for x in std]
            h, c = lstm_cell(projected[0], np.zeros((1, kernel.feature_dim)))
            for p in projected[1:]:
                h, c = lstm_cell(p + rowwise_matmul(h, kernel.w_hh), c)
            np.testing.assert_array_equal(got[k], h[0])
        if t % 7 == 3:
            begin(1, rng.normal(size=OBS))


@pytest.mark.parametrize("kind", ["AE", pytest.param("AE-FM", marks=pytest.mark.slow), "StS", "FStS"])
def test_training_brings_mse_well_below_data_variance(kind):
    torch.set_num_threads(1)
    train = filled_buffer(oscillator_episodes(12, 60, seed=0))
    test = filled_buffer(oscillator_episodes(4, 60, seed=1))
    ex = extractor(kind, seed=3)
    ex.set_standardization(train.all_observations())
    before = ex.mse(test)
    ex.fit(train, epochs=40, max_updates=None, rng=np.random.default_rng(0))
    after = ex.mse(test)
    # standardised data have unit variance per dimension
    assert after < 0.1 < before, (before, after)


def test_fsts_predicts_the_next_observation_better_than_repeating_the_last():
    torch.set_num_threads(1)
    train = filled_buffer(oscillator_episodes(12, 60, seed=0))
    test = filled_buffer(oscillator_episodes(4, 60, seed=1))
    ex = extractor("FStS", seed=3)
    ex.set_standardization(train.all_observations())
    ex.fit(train, epochs=40, max_updates=None, rng=np.random.default_rng(0))
    inputs, targets = windows(test, 5, shift=1)
    x = torch.from_numpy(ex._standardize(inputs))
    y = ex._standardize(targets)
    with torch.no_grad():
        predicted_next = ex.model(x).numpy()[:, -1]
    model_error = np.mean((predicted_next - y[:, -1]) ** 2)
    repeat_error = np.mean((ex._standardize(inputs)[:, -1] - y[:, -1]) ** 2)
    assert model_error < 0.5 * repeat_error


@pytest.mark.parametrize("kind", ["AE", "AE-FM", "StS", "FStS"])
def test_some_samples_are_those_of_the_whole_set_bit_for_bit(kind):
    """A generation's training and error build only the samples they read (Samples.take): each
    must be the whole set's row, so that no number changes."""
    buffer = filled_buffer(oscillator_episodes(5, 37, seed=2))
    samples = extractor(kind, standardize_clip=1.5)._samples(buffer)
    chosen = np.random.default_rng(0).permutation(samples.count)[:9]
    for part, whole in zip(samples.take(chosen), samples.take(None)):
        assert part.dtype == whole.dtype and part.flags.c_contiguous
        np.testing.assert_array_equal(part, whole[chosen])


@pytest.mark.parametrize("training", ["torch", "numpy-aefm"])
@pytest.mark.parametrize("kind", ["AE", "AE-FM", "StS"])
def test_a_capped_phase_trains_as_minibatches_of_the_whole_set_would(kind, training):
    """3 updates on a buffer of many minibatches, built one minibatch at a time, against the same
    updates on minibatches indexed from the whole set, built at once."""
    buffer = filled_buffer(oscillator_episodes(50, 37, seed=2))
    capped, reference = extractor(kind, training=training), extractor(kind, training=training)
    capped.fit(buffer, epochs=1, max_updates=3, rng=np.random.default_rng(4))
    whole = [np.ascontiguousarray(a) for a in reference._samples(buffer).take(None)]
    order, size = np.random.default_rng(4).permutation(len(whole[0])), reference._minibatch()
    update = reference._numpy_update()
    for start in range(0, 3 * size, size):
        batch = [d[order[start : start + size]] for d in whole]
        if update is not None:
            update(*batch)
        else:
            reference._torch_update(reference._tensors(batch))
    if update is not None:
        update.sync()
    for (name, a), (_, b) in zip(capped.state_dict().items(), reference.state_dict().items()):
        if name != "version":
            np.testing.assert_array_equal(a, b, err_msg=name)


def test_max_updates_caps_training_and_version_changes_only_when_trained():
    buffer = filled_buffer(oscillator_episodes(3, 40, seed=0))
    ex = extractor("AE")
    assert ex.fit(buffer, epochs=5, max_updates=7, rng=np.random.default_rng(0)) == 7
    assert ex.version == 1
    assert ex.fit(buffer, epochs=0, max_updates=None, rng=np.random.default_rng(0)) == 0
    assert ex.version == 1
    # an epoch is one pass over every sample: 120 transitions in minibatches of 50 -> 3 updates
    assert ex.fit(buffer, epochs=2, max_updates=None, rng=np.random.default_rng(0)) == 6


def test_buffer_capacity_oldest_first_and_windows_within_episodes():
    buffer = EpisodeBuffer()
    for i in range(10):
        buffer.add(np.full((11, 2), float(i)), np.zeros((10, 1)))
    buffer.freeze_capacity()
    assert buffer.capacity == 100
    # one generation renews 1% of the buffer: a 1-transition segment pushes out the oldest episode
    buffer.add(np.full((2, 2), 99.0), np.zeros((1, 1)))
    assert buffer.transitions <= 100
    assert buffer.episodes[0][0][0, 0] == 1.0 and buffer.episodes[-1][0][0, 0] == 99.0
    inputs, targets = windows(buffer, 5, shift=1)
    assert len(inputs) == buffer.transitions
    for window in np.concatenate([inputs, targets], axis=1):
        assert len(np.unique(window[:, 0])) == 1, "a window mixes two episodes"


def test_buffer_windows_repeat_the_first_observation_at_episode_start():
    buffer = EpisodeBuffer()
    obs = np.arange(7, dtype=float)[:, None]
    buffer.add(obs, np.zeros((6, 1)))
    inputs, targets = windows(buffer, 5, shift=1)
    np.testing.assert_array_equal(inputs[0, :, 0], [0, 0, 0, 0, 0])
    np.testing.assert_array_equal(inputs[2, :, 0], [0, 0, 0, 1, 2])
    np.testing.assert_array_equal(inputs[5, :, 0], [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(targets[5, :, 0], [2, 3, 4, 5, 6])
    o_idx, a_idx, mask = buffer.sequence_index(4)
    o, nxt = buffer.all_observations()[o_idx], buffer.all_observations()[o_idx + 1]
    assert o.shape == (2, 4, 1) and a_idx.shape == (2, 4) and mask.sum() == 6
    np.testing.assert_array_equal(nxt[mask][:, 0], o[mask][:, 0] + 1)


def test_buffer_state_round_trip():
    buffer = filled_buffer(oscillator_episodes(3, 10, seed=0))
    buffer.freeze_capacity()
    other = EpisodeBuffer()
    other.load_state_dict(buffer.state_dict())
    assert other.capacity == buffer.capacity
    for (o1, a1), (o2, a2) in zip(buffer.episodes, other.episodes):
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(a1, a2)


def test_buffer_state_is_a_snapshot_and_the_stack_follows_every_change():
    """The stacked arrays are kept until the buffer changes: a state taken before an add keeps
    the old data, and what is stacked after an add or a load is the buffer's data then."""
    episodes = oscillator_episodes(4, 10, seed=0)
    buffer = filled_buffer(episodes[:3])
    before = buffer.state_dict()
    kept = {k: v.copy() for k, v in before.items()}
    buffer.add(*episodes[3])
    after = buffer.state_dict()
    for k, v in kept.items():
        np.testing.assert_array_equal(before[k], v)
    np.testing.assert_array_equal(after["obs"], np.concatenate([o for o, _ in episodes]).astype(np.float32))
    assert not after["obs"].flags.writeable  # shared until the next change: nobody may write it
    buffer.load_state_dict(before)
    np.testing.assert_array_equal(buffer.concatenated()[0], kept["obs"])
    np.testing.assert_array_equal(buffer.all_observations(), kept["obs"])


def test_extractor_state_round_trip_continues_identically():
    buffer = filled_buffer(oscillator_episodes(3, 30, seed=0))
    a = extractor("StS", seed=1)
    a.fit(buffer, 1, None, np.random.default_rng(0))
    b = extractor("StS", seed=2)
    b.load_state_dict(a.state_dict())
    a.fit(buffer, 1, None, np.random.default_rng(5))
    b.fit(buffer, 1, None, np.random.default_rng(5))
    for k, v in a.export().arrays.items():
        np.testing.assert_array_equal(v, b.export().arrays[k])


@pytest.mark.parametrize("training", ["torch", "numpy"])
def test_an_extractor_state_is_a_snapshot_that_training_leaves_alone(training):
    """A trainer keeps a generation's state in memory until run.checkpoint_s has passed: the
    weights and Adam's moments in it must not move with the training that follows."""
    buffer = filled_buffer(oscillator_episodes(3, 30, seed=0))
    ex = extractor("StS", seed=1, training=training)
    ex.fit(buffer, 1, None, np.random.default_rng(0))
    state = ex.state_dict()
    kept = {k: np.array(v, copy=True) for k, v in state.items()}
    ex.fit(buffer, 1, None, np.random.default_rng(1))
    assert not np.array_equal(ex.state_dict()["model.encoder.weight_ih_l0"], kept["model.encoder.weight_ih_l0"])
    for k, v in kept.items():
        np.testing.assert_array_equal(state[k], v, err_msg=k)


def test_rollout_workers_do_not_import_torch():
    import subprocess
    import sys

    code = "import sys, evofeat.rollout.backends, evofeat.agent; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_conditions_parse_once_and_every_kind_has_an_extractor_and_a_kernel():
    from evofeat.config import CONDITIONS, KINDS, Condition
    from evofeat.features.extractors import EXTRACTORS
    from evofeat.nets.feature_kernels import KERNELS

    assert Condition.parse("StS*") == Condition("StS", True) and Condition.parse("StS*").slug == "StS-star"
    assert [Condition.parse(c).name for c in CONDITIONS] == list(CONDITIONS)
    assert not Condition.parse("EtE").uses_extractor and Condition.parse("AE").uses_extractor
    assert Condition.parse("sts") == Condition("StS") and Condition.parse("ae-fm*").name == "AE-FM*"  # any case
    for bad in ("EtE*", "StS**", "ete*", ""):
        with pytest.raises(ValueError, match="unknown condition"):
            Condition.parse(bad)
    extractor_kinds = [k for k in KINDS if k != "EtE"]
    assert sorted(EXTRACTORS) == sorted(extractor_kinds) == sorted(KERNELS)


def _trained_twice(kind, training, buffer, **settings):
    """300 updates in two training phases (the second resumes Adam's moments and step count),
    with the loss of every epoch."""
    ex = extractor(kind, training=training, **settings)
    seen = []
    rng = np.random.default_rng(5)
    ex.fit(buffer, epochs=100, max_updates=200, rng=rng, on_epoch=lambda e, u, loss: seen.append(loss))
    ex.fit(buffer, epochs=100, max_updates=100, rng=rng, on_epoch=lambda e, u, loss: seen.append(loss))
    return ex, seen


@pytest.mark.parametrize(
    ("kind", "training", "batch_size"),
    [
        ("StS", "numpy", 50), ("FStS", "numpy", 50), ("AE-FM", "numpy-aefm", 50), ("AE-FM", "numpy-aefm", 250),
        pytest.param("AE-FM", "numba-aefm", 50, marks=NEEDS_NUMBA), pytest.param("AE-FM", "numba-aefm", 250, marks=NEEDS_NUMBA),
        pytest.param("StS", "numba", 50, marks=NEEDS_NUMBA), pytest.param("FStS", "numba", 50, marks=NEEDS_NUMBA),
        pytest.param("StS", "numba", 37, marks=NEEDS_NUMBA),
    ],
)
def test_numpy_updates_follow_the_torch_reference_over_hundreds_of_updates(kind, training, batch_size):
    """The numpy updates against torch autograd and Adam: the same minibatches, losses and
    weights within float32 rounding after 300 updates. AE-FM's chunks are uneven (60-step
    episodes in 50-step chunks), so its mask is exercised too; at batch_size 250 an update has 5
    chunks, and an epoch's last one fewer."""
    buffer = filled_buffer(oscillator_episodes(12, 60, seed=0))
    (fast, fast_losses), (reference, reference_losses) = (
        _trained_twice(kind, t, buffer, batch_size=batch_size) for t in (training, "torch")
    )
    assert len(fast_losses) == len(reference_losses) > 5
    np.testing.assert_allclose(fast_losses, reference_losses, rtol=1e-5)
    fast_state, reference_state = fast.state_dict(), reference.state_dict()
    assert fast_state.keys() == reference_state.keys()
    for key in fast_state:
        np.testing.assert_allclose(fast_state[key], reference_state[key], rtol=1e-4, atol=2e-6, err_msg=key)
    assert float(fast_state["adam.0.step"]) == 300.0
    for key, value in fast.export().arrays.items():
        np.testing.assert_allclose(value, reference.export().arrays[key], rtol=1e-4, atol=2e-6, err_msg=key)


@pytest.mark.parametrize(
    ("kind", "training", "same_as"),
    [
        ("AE-FM", "numpy", "torch"), ("StS", "numpy-aefm", "numpy"), pytest.param("FStS", "numba-aefm", "numpy", marks=NEEDS_NUMBA),
        pytest.param("AE-FM", "numba", "numba-aefm", marks=NEEDS_NUMBA),
    ],
)
def test_a_training_value_keeps_the_numbers_it_had(kind, training, same_as):
    """A config.toml computes what it computed when it was written: "numpy" still trains AE-FM
    with torch, and "numpy-aefm" trains StS as "numpy" does, bit for bit ("numba-aefm" too: it
    compiles AE-FM's update alone; "numba" compiles AE-FM's update as "numba-aefm" does)."""
    buffer = filled_buffer(oscillator_episodes(4, 60, seed=0))
    (a, a_losses), (b, b_losses) = (_trained_twice(kind, t, buffer) for t in (training, same_as))
    assert a_losses == b_losses
    for key, value in a.state_dict().items():
        np.testing.assert_array_equal(value, b.state_dict()[key], err_msg=key)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("kind", ["AE", "AE-FM", "StS", "FStS"])
def test_cuda_training_follows_the_cpu_reference(kind):
    """features.device = cuda trains with torch on the GPU: the same minibatches as the CPU torch
    reference, weights within float32 rounding (GPU kernels sum in other orders) after 100 updates."""
    buffer = filled_buffer(oscillator_episodes(12, 60, seed=0))
    trained = {}
    for device in ("cpu", "cuda"):
        ex = extractor(kind, training="torch", device=device)
        ex.fit(buffer, epochs=10, max_updates=100, rng=np.random.default_rng(5))
        trained[device] = ex.export().arrays
    for key, value in trained["cpu"].items():
        np.testing.assert_allclose(trained["cuda"][key], value, rtol=1e-3, atol=1e-4, err_msg=key)


@NEEDS_NUMBA
@pytest.mark.parametrize(
    ("kind", "compiled", "numpy_training", "weight"),
    [("AE-FM", "numba-aefm", "numpy-aefm", "fm_w"), ("StS", "numba", "numpy", "enc_w"), ("FStS", "numba", "numpy", "enc_w")],
)
def test_a_compiled_update_repeats_itself_and_is_not_numpys(kind, compiled, numpy_training, weight):
    """A compiled update is deterministic within its path (the same 300 updates twice give the
    same bits, across two training phases) and is another path than numpy's (its sums run in
    another order, its tanh is another), held to torch by
    test_numpy_updates_follow_the_torch_reference_over_hundreds_of_updates."""
    buffer = filled_buffer(oscillator_episodes(6, 60, seed=1))
    (a, a_losses), (b, b_losses) = (_trained_twice(kind, compiled, buffer) for _ in range(2))
    (numpy_trained, _) = _trained_twice(kind, numpy_training, buffer)
    assert a_losses == b_losses
    for key, value in a.state_dict().items():
        np.testing.assert_array_equal(value, b.state_dict()[key], err_msg=key)
    assert not np.array_equal(a.export().arrays[weight], numpy_trained.export().arrays[weight])


@NEEDS_NUMBA
def test_the_compiled_adam_step_is_flat_adams_bit_for_bit():
    """adam_compiled.CompiledAdam (the compiled updates' optimiser) against FlatAdam over 300
    steps of gradients from 1e-6 to 10 in scale: the same weights and moments, bit for bit, from
    a torch Adam state already under way; so the compiled updates keep the numbers they had."""
    from evofeat.features.adam_compiled import CompiledAdam
    from evofeat.features.models import SequenceToSequence
    from evofeat.features.sequence_update import FlatAdam

    def made(cls):
        torch.manual_seed(0)
        model = SequenceToSequence(OBS, 16)
        optimizer = torch.optim.Adam(model.parameters(), lr=3e-3, betas=(0.8, 0.95), eps=1e-7)
        model(torch.zeros(2, 5, OBS)).sum().backward()
        optimizer.step()  # moments and a step count to take over
        return cls(model, optimizer)

    flat, compiled = made(FlatAdam), made(CompiledAdam)
    rng = np.random.default_rng(0)
    for _ in range(300):
        grads = (rng.normal(size=flat.grads.size) * 10.0 ** rng.integers(-6, 2)).astype(np.float32)
        flat.grads[:], compiled.grads[:] = grads, grads
        flat.step()
        compiled.step()
    for a, b in ((flat.values, compiled.values), (flat.exp_avg, compiled.exp_avg), (flat.exp_avg_sq, compiled.exp_avg_sq)):
        np.testing.assert_array_equal(a, b)
    assert compiled.step_count == flat.step_count == 301
