"""Recurrent PPO (``ppo-gru``): the GRU cell against numpy, the hidden state reset at episode
ends in the rollout and in the replayed minibatches, and a memory task that no feed-forward
policy can solve (a cue shown only at an episode's first step) learned by the GRU."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavpath.agents import functional, learners, ppo, ppo_gru
from uavpath.validate import ConfigError

CUE_LENGTH = 4


def cue_env(length: int = CUE_LENGTH) -> functional.FunctionalEnv:
    """Episodes of ``length`` steps: the first observation is a cue c = ±1 (equally likely), every
    later one 0; each step's reward is −(a − c)². A memoryless policy sees the same observation
    at steps 1, 2, … whatever the cue, so its action a there is the same for both cues and
    ``−(a − 1)² − (a + 1)² = −2 − 2a² ≤ −2``: its mean return over the two cues is at most
    −(length − 1). A policy that remembers the cue scores 0."""

    def reset(key, params):
        cue = jnp.where(jax.random.bernoulli(key), jnp.float32(1), jnp.float32(-1))
        return cue[None], (cue, jnp.zeros((), jnp.int32))

    def step(key, state, action, params):
        cue, t = state
        reward = -jnp.square(action[0] - cue)
        t = t + 1
        ended = t >= length
        obs0, state0 = reset(key, params)
        obs = jnp.where(ended, obs0, jnp.zeros(1))
        state = jax.tree.map(lambda a, b: jnp.where(ended, a, b), state0, (cue, t))
        return obs, state, reward, ended, jnp.zeros((), bool), {"final_obs": jnp.zeros(1)}

    return functional.FunctionalEnv(params=None, reset=reset, step=step, obs_size=1, action_size=1)


def numpy_gru(p, h, x):
    """Cho et al. (2014), eqs. (5)–(8), in float64 with the gates' weights taken apart."""
    p = {k: np.asarray(v, np.float64) for k, v in p.items()}
    n = h.shape[-1]
    w_r, w_z, w = np.split(p["wx"], 3, axis=1)
    u_r, u_z = np.split(p["wh"], 2, axis=1)
    b_r, b_z, b = np.split(p["b"], 3)
    sigmoid = lambda v: 1.0 / (1.0 + np.exp(-v))  # noqa: E731
    r = sigmoid(x @ w_r + h @ u_r + b_r)
    z = sigmoid(x @ w_z + h @ u_z + b_z)
    candidate = np.tanh(x @ w + (r * h) @ p["uh"] + b)
    assert candidate.shape[-1] == n
    return z * h + (1.0 - z) * candidate


def test_gru_cell_equals_numpy():
    rng = np.random.default_rng(0)
    p = ppo_gru.gru_init(jax.random.PRNGKey(0), 5, 3)
    assert {k: v.shape for k, v in p.items()} == {"wx": (5, 9), "wh": (3, 6), "uh": (3, 3), "b": (9,)}
    p = {k: jnp.asarray(rng.normal(size=v.shape), jnp.float32) for k, v in p.items()}  # biases too
    h, x = rng.normal(size=(7, 3)), rng.normal(size=(7, 5))
    got = ppo_gru.gru_cell(p, jnp.asarray(h, jnp.float32), jnp.asarray(x, jnp.float32))
    np.testing.assert_allclose(got, numpy_gru(p, h, x), rtol=1e-5, atol=1e-6)
    # z = 1 keeps h; z = 0 replaces it by the candidate (here tanh(0) = 0).
    zeros = {"wx": jnp.zeros((5, 9)), "wh": jnp.zeros((3, 6)), "uh": jnp.zeros((3, 3))}
    keep = {**zeros, "b": jnp.r_[jnp.zeros(3), jnp.full(3, 50.0), jnp.zeros(3)]}
    np.testing.assert_allclose(ppo_gru.gru_cell(keep, jnp.asarray(h, jnp.float32), jnp.zeros((7, 5))), h,
                               rtol=1e-5)
    replace = {**keep, "b": jnp.r_[jnp.zeros(3), jnp.full(3, -50.0), jnp.zeros(3)]}
    np.testing.assert_allclose(ppo_gru.gru_cell(replace, jnp.asarray(h, jnp.float32), jnp.zeros((7, 5))), 0.0,
                               atol=1e-6)


def test_unroll_starts_each_episode_from_zeros():
    cfg = ppo_gru.PPOGRUConfig(hidden=(4,), gru_size=3)
    params = ppo_gru.init_params(jax.random.PRNGKey(1), cfg, 2, 1)
    rng = np.random.default_rng(2)
    x = jnp.asarray(rng.normal(size=(5, 1, 2)), jnp.float32)
    h0 = jnp.asarray(rng.normal(size=(1, 3)), jnp.float32)
    first = jnp.asarray([[False], [False], [True], [False], [False]])  # a new episode at step 2
    got = ppo_gru.unroll(params, h0, x, first)
    np.testing.assert_allclose(got[:2], ppo_gru.unroll(params, h0, x[:2], first[:2]), rtol=1e-6)
    np.testing.assert_allclose(got[2:], ppo_gru.unroll(params, jnp.zeros((1, 3)), x[2:], first[2:] & False),
                               rtol=1e-6, atol=1e-7)
    carried_on = ppo_gru.unroll(params, h0, x, first & False)
    assert not np.allclose(carried_on[2:], got[2:], atol=1e-3)


def test_greedy_action_is_the_clipped_mean_of_the_gru_state():
    cfg = ppo_gru.PPOGRUConfig(hidden=(4,), gru_size=3)
    agent = ppo_gru.init(jax.random.PRNGKey(0), cfg, 2, 1)
    obs = jnp.array([[3.0, -1.0]])
    h = ppo_gru.init_hidden(cfg, 1)
    h1, a = ppo_gru.act(agent, h, obs, None, explore=False)
    want_h = ppo_gru.memory_step(agent.params, h, ppo.normalize(agent.obs_stats, obs))
    np.testing.assert_allclose(h1, want_h, rtol=1e-6)
    np.testing.assert_allclose(a, np.clip(ppo.policy_mean(agent.params, want_h), -1, 1), rtol=1e-6)
    _, sample = ppo_gru.act(agent, h, obs, jax.random.PRNGKey(1), explore=True)
    assert sample.shape == (1, 1) and not np.allclose(sample, a)


@pytest.mark.parametrize("change, field", [
    ({"gru_size": 0}, "gru_size"), ({"gru_size": True}, "gru_size"), ({"gru_size": 2**17}, "gru_size"),
    ({"num_steps": 0}, "num_steps"), ({"hidden": [8, 0]}, "hidden"),
])
def test_config_is_validated(change, field):
    with pytest.raises(ConfigError, match=field):
        ppo_gru.PPOGRUConfig(**change)


def test_minibatches_are_whole_environments():
    cfg = ppo_gru.PPOGRUConfig(num_steps=4, num_minibatches=4, hidden=(4,), gru_size=2)
    assert ppo_gru.batch_error(cfg, 8) is None
    assert "6 environments do not split into 4" in ppo_gru.batch_error(cfg, 6)  # 24 samples would
    env = cue_env()
    carry = ppo_gru.init_carry(env, cfg, 0, 6)
    with pytest.raises(ValueError, match="whole sequences"):
        ppo_gru.train_chunk(env, cfg, carry, 4)
    # siblings in the learner table: ppo-gru's config is not a ppo config, and takes no distill_steps
    assert learners.of(cfg).module is ppo_gru and learners.of(ppo.PPOConfig()).module is ppo
    assert learners.of(cfg).recurrent and not learners.of(cfg).distils
    assert learners.of(ppo.PPOConfig()).distils
    assert not isinstance(cfg, ppo.PPOConfig) and not hasattr(cfg, "distill_steps")


# Rollouts of 2 steps over 3-step episodes: episodes end inside rollouts and run across them.
SHORT = cue_env(3)  # one env object, so that every test below reuses one compiled chunk
SMALL = ppo_gru.PPOGRUConfig(num_steps=2, num_minibatches=1, update_epochs=1, hidden=(8,), gru_size=4,
                             learning_rate=1e-12)


def test_the_hidden_state_is_reset_where_an_episode_ends():
    """The 6 environments start together: after 2 and 4 steps all are inside an episode (state
    not zero), after 6 all have just ended one (zero states), and so on."""
    carry = ppo_gru.init_carry(SHORT, SMALL, 0, 6)
    for t in range(2, 14, 2):
        carry, records = ppo_gru.train_chunk(SHORT, SMALL, carry, 2)
        ended = t % 3 == 0
        assert bool(np.all(records["terminated"][-1])) == ended
        hidden = np.asarray(carry.hidden)
        assert np.all(hidden == 0.0) if ended else np.all(np.abs(hidden).sum(axis=1) > 1e-3), (t, hidden)


def test_the_epochs_replay_the_rollouts_memory():
    """With the learning rate too small to move anything, the first minibatch's log-probabilities
    are the rollout's: an approximate KL of 0 (an actor head ×100 makes any other memory show).
    The replay must start from the state stored mid-episode and restart from zeros where an
    episode ended inside the rollout."""
    carry = ppo_gru.init_carry(SHORT, SMALL, 0, 6)
    params = {**carry.agent.params, "actor": jax.tree.map(lambda w: 100 * w, carry.agent.params["actor"])}
    carry = carry._replace(agent=dataclasses.replace(carry.agent, params=params))
    for _ in range(6):
        carry, records = ppo_gru.train_chunk(SHORT, SMALL, carry, 2)
        np.testing.assert_allclose(records["approx_kl"], 0.0, atol=1e-6)
        np.testing.assert_allclose(records["clip_fraction"], 0.0)


def test_the_gru_learns_what_no_feed_forward_policy_can():
    """The cue task (:func:`cue_env`): a memoryless policy's greedy return is at most −3; after
    2560 env steps the GRU's is near 0 for both cues."""
    env = cue_env()
    cfg = ppo_gru.PPOGRUConfig(num_steps=16, num_minibatches=2, update_epochs=4, hidden=(16,), gru_size=16,
                               learning_rate=3e-3, gamma=0.9)
    carry, records = ppo_gru.train_chunk(env, cfg, ppo_gru.init_carry(env, cfg, 0, 16), 10 * 16)
    assert int(carry.t) == 2560 and records["policy_loss"].shape == (10,)
    obs = jnp.array([[1.0], [-1.0]])
    h, total = ppo_gru.init_hidden(cfg, 2), np.zeros(2)
    for _ in range(CUE_LENGTH):
        h, action = ppo_gru.act(carry.agent, h, obs, None, explore=False)
        total -= np.square(np.asarray(action[:, 0]) - [1.0, -1.0])
        obs = jnp.zeros((2, 1))
    assert np.all(total > -0.5), total  # a feed-forward policy's mean: <= -3
