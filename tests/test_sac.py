"""SAC: squashed-Gaussian log-density, temperature direction, target, update shapes."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavpath.agents import sac
from uavpath.agents.replay import Transition
from uavpath.validate import ConfigError

OBS, ACT, B = 3, 2, 64


def batch(seed=0):
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(seed), 3)
    return Transition(
        obs=jax.random.normal(k1, (B, OBS)),
        action=jax.random.uniform(k2, (B, ACT), minval=-1, maxval=1),
        reward=jnp.ones(B),
        next_obs=jax.random.normal(k3, (B, OBS)),
        terminated=jnp.zeros(B, bool),
    )


def test_squashed_log_prob_against_numeric_density():
    mean = np.array([0.3, -1.2])
    log_std = np.array([-0.5, 0.4])
    u = np.array([[0.1, -2.0], [1.5, 0.7], [-0.8, 3.0]])
    got = np.asarray(sac.squashed_log_prob(jnp.asarray(mean), jnp.asarray(log_std), jnp.asarray(u)))
    # Reference in float64: Gaussian density of u, divided by a finite-difference d tanh/du.
    std = np.exp(log_std)
    gauss = -0.5 * ((u - mean) / std) ** 2 - np.log(std * np.sqrt(2 * np.pi))
    h = 1e-6
    jac = (np.tanh(u + h) - np.tanh(u - h)) / (2 * h)
    np.testing.assert_allclose(got, np.sum(gauss - np.log(jac), axis=-1), rtol=1e-4)


def test_squashed_density_integrates_to_one():
    a = jnp.linspace(-1 + 1e-6, 1 - 1e-6, 200_001)
    u = jnp.arctanh(a)[:, None]
    p = jnp.exp(sac.squashed_log_prob(jnp.array([0.4]), jnp.array([-0.3]), u))
    assert float(jnp.trapezoid(p, a)) == pytest.approx(1.0, abs=1e-3)


def state_with_log_std(raw, config=None):
    """A SAC state whose policy has zero mean and pre-squash log σ ``raw`` everywhere."""
    config = config or sac.SACConfig(hidden=(16,))
    state = sac.init(jax.random.PRNGKey(0), config, OBS, ACT)
    actor = jax.tree.map(jnp.zeros_like, state.actor)
    actor[-1]["b"] = jnp.concatenate([jnp.zeros(ACT), jnp.full(ACT, raw)])
    return dataclasses.replace(state, actor=actor)


@pytest.mark.parametrize(("raw", "direction"), [(-10.0, +1), (0.46, -1)])
def test_temperature_moves_towards_target_entropy(raw, direction):
    """Entropy below H̄ = −2 (σ ≈ e⁻⁵) raises α; σ ≈ 1 (entropy > H̄) lowers it."""
    state = state_with_log_std(raw)
    _, log_prob = sac.sample_action(state.actor, batch().obs, jax.random.PRNGKey(1))
    entropy = -float(jnp.mean(log_prob))
    assert (entropy < -ACT) == (direction > 0)
    new, metrics, _ = jax.jit(sac.update)(state, batch(), jnp.ones(B))
    assert np.sign(float(new.log_alpha - state.log_alpha)) == direction
    assert float(metrics["alpha"]) == pytest.approx(1.0)  # reported before the step


def test_alpha_loss_gradient_sign():
    grad = jax.grad(sac.alpha_loss)(jnp.zeros(()), jnp.array([1.0, 3.0]), jnp.asarray(-1.0))
    assert float(grad) == pytest.approx(-1.0)  # −mean(log π + H̄) = −(2 − 1)


def test_td_target_is_soft_min():
    state = state_with_log_std(-10.0)  # near-deterministic: a' ≈ tanh(0) = 0
    critic = jax.tree.map(jnp.zeros_like, state.critic_target)
    critic[-1]["b"] = jnp.array([[2.0], [-1.0]])
    state = dataclasses.replace(state, critic_target=critic, log_alpha=jnp.log(0.5))
    b = batch()
    key = jax.random.PRNGKey(3)
    _, next_log_prob = sac.sample_action(state.actor, b.next_obs, key)
    y = sac.td_target(state, b, key)
    np.testing.assert_allclose(y, 1.0 + 0.99 * (-1.0 - 0.5 * next_log_prob), rtol=1e-5)
    y_term = sac.td_target(state, b._replace(terminated=jnp.ones(B, bool)), key)
    np.testing.assert_allclose(y_term, 1.0)
    discount = jnp.linspace(0.5, 0.9, B)  # an n-step batch bootstraps with its own γ^m
    y_n = sac.td_target(state, b._replace(discount=discount), key)
    np.testing.assert_allclose(y_n, 1.0 + discount * (-1.0 - 0.5 * next_log_prob), rtol=1e-5)


def test_act_and_update_shapes():
    state = sac.init(jax.random.PRNGKey(0), sac.SACConfig(hidden=(16,)), OBS, ACT)
    obs = batch().obs
    a = sac.act(state, obs, jax.random.PRNGKey(0), explore=True)
    assert a.shape == (B, ACT) and float(jnp.max(jnp.abs(a))) <= 1.0
    greedy = sac.act(state, obs, jax.random.PRNGKey(0), explore=False)
    np.testing.assert_array_equal(greedy, sac.act(state, obs, jax.random.PRNGKey(9), explore=False))
    assert float(state.target_entropy) == -ACT
    new, metrics, td_abs = jax.jit(sac.update)(state, batch(), jnp.ones(B))
    assert td_abs.shape == (B,) and int(new.step) == 1
    assert set(metrics) == {"critic_loss", "actor_loss", "q_mean", "alpha", "entropy"}
    assert all(np.isfinite(float(v)) for v in metrics.values())


def test_config_validation():
    for field, value in [("tau", 2.0), ("alpha_lr", 0.0), ("batch_size", 0), ("hidden", ()),
                         ("tau", float("nan"))]:
        with pytest.raises(ConfigError, match=f"field '{field}'"):
            sac.SACConfig(**{field: value})
    assert sac.SACConfig(replay="rank").replay.kind == "rank"


