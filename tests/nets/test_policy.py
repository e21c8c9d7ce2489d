import numpy as np

from evofeat.nets import MLPPolicy, RunningNormalizer
from evofeat.nets.normalizer import normalize


def single_forward(policy, params, x):
    i, h, o = policy.n_inputs, policy.hidden, policy.n_outputs
    w1 = params[: i * h].reshape(i, h)
    b1 = params[i * h : i * h + h]
    w2 = params[i * h + h : i * h + h + h * o].reshape(h, o)
    b2 = params[i * h + h + h * o :]
    return np.tanh(x @ w1 + b1) @ w2 + b2


def test_batched_forward_equals_separate_forwards():
    policy = MLPPolicy(22, 6, 64)
    rng = np.random.default_rng(0)
    params = rng.normal(size=(7, policy.n_params))
    x = rng.normal(size=(7, 22))
    batched = policy.forward(params, x)
    for k in range(7):
        np.testing.assert_allclose(batched[k], single_forward(policy, params[k], x[k]), rtol=1e-12, atol=1e-12)
        # a row's output must not depend on the batch it is computed in (worker-count independence)
        np.testing.assert_array_equal(batched[k], policy.forward(params[k : k + 1], x[k : k + 1])[0])


def test_norm_c_initialisation():
    policy = MLPPolicy(10, 3, 64)
    params = policy.initial_params(np.random.default_rng(0))
    w1, b1, w2, b2 = (a[0] for a in policy.layers(params[None]))
    np.testing.assert_allclose(np.linalg.norm(w1, axis=0), 1.0)
    np.testing.assert_allclose(np.linalg.norm(w2, axis=0), 0.01)
    assert not b1.any() and not b2.any()
    assert params.size == 10 * 64 + 64 + 64 * 3 + 3


def test_normalizer_statistics_floor_and_clip():
    rng = np.random.default_rng(0)
    data = rng.normal([1.0, -2.0, 3.0], [2.0, 0.5, 0.01], size=(500, 3))
    norm = RunningNormalizer(3)
    for chunk in np.array_split(data, 4):
        norm.update(chunk.sum(0), (chunk**2).sum(0), len(chunk))
    np.testing.assert_allclose(norm.mean, data.mean(0))
    var = data.var(0)
    np.testing.assert_allclose(norm.std, np.sqrt(np.maximum(var, 0.01)))
    assert norm.std[2] == 0.1  # variance 1e-4 floored at 0.01
    mean, inv_std = norm.transform_arrays()
    x = np.array([[1.0 + 20.0, -2.0, 3.0 + 0.05]])
    np.testing.assert_allclose(normalize(x, mean, inv_std), np.clip((x - mean) / norm.std, -5, 5))
    assert normalize(x, mean, inv_std)[0, 0] == 5.0


def test_empty_normalizer_is_identity_with_clip():
    norm = RunningNormalizer(2)
    mean, inv_std = norm.transform_arrays()
    np.testing.assert_array_equal(normalize(np.array([[0.3, 9.0]]), mean, inv_std), [[0.3, 5.0]])

