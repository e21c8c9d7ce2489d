import numpy as np
import pytest

from evofeat.es import OpenAIES, centered_ranks


def test_centered_ranks_formula():
    u = centered_ranks(np.array([3.0, -1.0, 10.0, 0.5]))
    # ascending order: -1 (rank 0), 0.5 (1), 3 (2), 10 (3); u = rank/3 - 0.5
    np.testing.assert_allclose(u, [2 / 3 - 0.5, -0.5, 0.5, 1 / 3 - 0.5])


def test_ask_is_mirrored_and_deterministic():
    es = OpenAIES(np.arange(5.0), sigma=0.1, sample_size=3, seed=7)
    pop = es.ask()
    assert pop.shape == (6, 5)
    eps = np.random.default_rng([7, 1]).standard_normal((3, 5))
    np.testing.assert_allclose(pop[0::2], np.arange(5.0) + 0.1 * eps)
    np.testing.assert_allclose(pop[1::2], np.arange(5.0) - 0.1 * eps)
    np.testing.assert_array_equal(pop, OpenAIES(np.arange(5.0), sigma=0.1, sample_size=3, seed=7).ask())
    assert not np.array_equal(pop, OpenAIES(np.arange(5.0), sigma=0.1, sample_size=3, seed=8).ask())


def test_tell_matches_design_formula_over_generations():
    """DESIGN §2 written out by hand: ranks, mirrored weights, weight decay, Adam with bias correction."""
    n, m, sigma, alpha, c = 4, 3, 0.05, 0.02, 0.005
    b1, b2, eps_adam = 0.9, 0.999, 1e-8
    theta0 = np.array([0.5, -1.0, 2.0, 0.0])
    es = OpenAIES(theta0, sigma=sigma, stepsize=alpha, sample_size=m, weight_decay=c, seed=3)
    theta, mom, vel = theta0.copy(), np.zeros(n), np.zeros(n)
    rng = np.random.default_rng(0)
    for t in range(1, 5):
        pop = es.ask()
        fitness = rng.normal(size=2 * m)
        es.tell(fitness)

        eps = np.random.default_rng([3, t]).standard_normal((m, n))
        lam = 2 * m
        order = np.argsort(fitness)
        rank = np.empty(lam)
        rank[order] = np.arange(lam)
        u = rank / (lam - 1) - 0.5
        g = sum((u[2 * i] - u[2 * i + 1]) * eps[i] for i in range(m)) / lam
        grad = -g + c * theta
        a = alpha * np.sqrt(1 - b2**t) / (1 - b1**t)
        mom = b1 * mom + (1 - b1) * grad
        vel = b2 * vel + (1 - b2) * grad**2
        theta = theta - a * mom / (np.sqrt(vel) + eps_adam)
        np.testing.assert_allclose(pop[0::2], pop[1::2] + 2 * sigma * eps, atol=1e-12)
        np.testing.assert_allclose(es.center, theta, rtol=1e-12, atol=1e-14)
        assert es.generation == t


def test_state_dict_round_trip_continues_identically():
    a = OpenAIES(np.ones(6), sample_size=4, seed=11)
    rng = np.random.default_rng(1)
    for _ in range(3):
        a.ask()
        a.tell(rng.normal(size=8))
    b = OpenAIES(np.zeros(6), sample_size=4, seed=11)
    b.load_state_dict(a.state_dict())
    fitness = rng.normal(size=8)
    np.testing.assert_array_equal(a.ask(), b.ask())
    a.tell(fitness)
    b.tell(fitness)
    np.testing.assert_array_equal(a.center, b.center)
    assert a.generation == b.generation == 4


def test_maximises_negative_squared_distance():
    target = np.array([1.0, -2.0, 0.5, 3.0, -0.7])
    es = OpenAIES(np.zeros(5), sigma=0.1, stepsize=0.05, sample_size=20, weight_decay=0.0, seed=0)
    for _ in range(400):
        pop = es.ask()
        es.tell(-np.sum((pop - target) ** 2, axis=1))
    assert np.linalg.norm(es.center - target) < 0.1


def test_tell_rejects_bad_fitness():
    es = OpenAIES(np.zeros(3), sample_size=2)
    es.ask()
    with pytest.raises(ValueError, match="expected 4"):
        es.tell(np.zeros(3))
    with pytest.raises(ValueError, match="non-finite"):
        es.tell(np.array([0.0, np.nan, 1.0, 2.0]))
