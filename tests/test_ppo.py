"""PPO: GAE, the clipped losses and the observation statistics against hand-computed values
and numpy, and learning Gymnasium's Pendulum (an environment written elsewhere)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavpath.agents import functional, ppo
from uavpath.validate import ConfigError


def test_gae_by_hand_with_a_termination_and_a_truncation():
    # gamma = lambda = 0.5. Env 0 runs on; env 1 terminates at step 0 (its next value must
    # be ignored) and is truncated at step 1 (bootstrapped from V(final obs) = 4, but its
    # advantage does not reach back past the episode's end).
    reward = jnp.array([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]])
    value_now = jnp.array([[0.5, 2.0], [1.0, 2.0], [1.5, 2.0]])
    value_next = jnp.array([[1.0, 9.0], [1.5, 4.0], [2.0, 3.0]])
    terminated = jnp.array([[False, True], [False, False], [False, False]])
    done = jnp.array([[False, True], [False, True], [False, False]])
    adv, target = ppo.gae(reward, value_now, value_next, terminated, done, 0.5, 0.5)
    # env 0: δ = 1.0, 1.75, 2.5; A2 = 2.5, A1 = 1.75 + .25·2.5, A0 = 1 + .25·A1
    # env 1: δ = 1 − 2, 1 + .5·4 − 2, 1 + .5·3 − 2; every step's A is its own δ but the last
    want = np.array([[1.59375, -1.0], [2.375, 1.0], [2.5, 0.5]])
    np.testing.assert_allclose(adv, want, rtol=1e-6)
    np.testing.assert_allclose(target, want + np.asarray(value_now), rtol=1e-6)


def test_gae_with_lambda_one_is_the_discounted_return_minus_the_value():
    rng = np.random.default_rng(0)
    reward, value_now = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    value_next = np.concatenate([value_now[1:], rng.normal(size=(1, 3))])
    no = np.zeros((6, 3), bool)
    adv, _ = ppo.gae(jnp.asarray(reward), jnp.asarray(value_now), jnp.asarray(value_next), no, no, 0.9, 1.0)
    ret = value_next[-1]
    for t in range(5, -1, -1):
        ret = reward[t] + 0.9 * ret
        np.testing.assert_allclose(adv[t], ret - value_now[t], rtol=1e-5, atol=1e-5)


def test_clipped_surrogate_by_hand():
    ratio = np.array([1.0, 1.5, 0.5, 1.5, 0.5])
    adv = jnp.array([1.0, 1.0, -1.0, -1.0, 1.0])
    got = ppo.policy_loss(jnp.log(jnp.asarray(ratio)), jnp.zeros(5), adv, 0.2)
    # per sample max(−A r, −A clip(r, .8, 1.2)):
    # −1, max(−1.5, −1.2), max(.5, .8), max(1.5, 1.2), max(−.5, −.8)
    np.testing.assert_allclose(got, np.mean([-1.0, -1.2, 0.8, 1.5, -0.5]), rtol=1e-6)


def test_clipped_value_loss_by_hand():
    new, old, target = jnp.array([1.0, 3.0]), jnp.array([0.0, 2.9]), jnp.array([2.0, 0.0])
    # clipped values 0.2 and 3.0: squared errors max(1, 3.24) and max(9, 9)
    np.testing.assert_allclose(ppo.value_loss(new, old, target, 0.2), 0.5 * (3.24 + 9.0) / 2, rtol=1e-6)
    np.testing.assert_allclose(ppo.value_loss(new, old, target, None), 0.5 * (1.0 + 9.0) / 2, rtol=1e-6)


def test_running_statistics_equal_numpys_mean_and_variance():
    rng = np.random.default_rng(1)
    batches = [rng.normal(3.0, 2.0, size=(n, 4)) * [1, 10, 0.1, 0] for n in (1, 7, 64, 5)]
    stats = ppo.init_stats(4)
    for b in batches:
        stats = ppo.update_stats(stats, jnp.asarray(b, jnp.float32))
    every = np.concatenate(batches)
    np.testing.assert_allclose(stats.mean, every.mean(0), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(stats.var, every.var(0), rtol=1e-4, atol=1e-5)
    assert float(stats.count) == len(every)
    x = jnp.asarray(every[:3], jnp.float32)
    want = np.clip((every[:3] - every.mean(0)) / np.sqrt(every.var(0) + 1e-8), -10, 10)
    np.testing.assert_allclose(ppo.normalize(stats, x), want, rtol=1e-4, atol=1e-4)


def test_greedy_action_is_the_clipped_mean_of_the_normalised_observation():
    state = ppo.init(jax.random.PRNGKey(0), ppo.PPOConfig(hidden=(8,)), 3, 2)
    state = dataclasses.replace(state, obs_stats=ppo.RunningStats(jnp.array([1.0, 2.0, 3.0]),
                                                                  jnp.array([4.0, 1.0, 0.25]), jnp.ones(())))
    big = dataclasses.replace(state, params={**state.params, "actor": jax.tree.map(lambda w: 100 * w,
                                                                                   state.params["actor"])})
    obs = jnp.array([[3.0, 2.0, 2.0], [-1.0, 0.0, 4.0]])
    x = (obs - jnp.array([1.0, 2.0, 3.0])) / jnp.sqrt(jnp.array([4.0, 1.0, 0.25]) + 1e-8)
    for s in (state, big):
        want = np.clip(ppo.policy_mean(s.params, x), -1, 1)
        np.testing.assert_allclose(ppo.act(s, obs, None, explore=False), want, rtol=1e-5)
    assert np.abs(ppo.act(big, obs, None, explore=False)).max() == 1.0  # clipped
    sample = ppo.act(state, obs, jax.random.PRNGKey(1), explore=True)
    assert sample.shape == (2, 2) and not np.allclose(sample, ppo.act(state, obs, None, explore=False))


def test_orthogonal_init():
    params = ppo.init_params(jax.random.PRNGKey(0), ppo.PPOConfig(hidden=(16, 16)), 8, 3)
    w = np.asarray(params["actor"][1]["w"])
    np.testing.assert_allclose(w.T @ w, 2.0 * np.eye(16), atol=1e-4)  # gain √2
    np.testing.assert_allclose(np.linalg.norm(params["actor"][2]["w"], axis=0), 0.01, rtol=1e-4)
    assert all(float(jnp.abs(layer["b"]).max()) == 0.0 for layer in params["critic"])


@pytest.mark.parametrize("change, field", [
    ({"num_steps": 0}, "num_steps"), ({"gamma": 1.5}, "gamma"), ({"clip_coef": 0.0}, "clip_coef"),
    ({"learning_rate": float("nan")}, "learning_rate"), ({"hidden": [64, 0]}, "hidden"),
    ({"clip_vloss": 1}, "clip_vloss"),
])
def test_config_is_validated(change, field):
    with pytest.raises(ConfigError, match=field):
        ppo.PPOConfig(**change)


def pendulum_env():
    pendulum = pytest.importorskip("gymnasium.envs.phys2d.pendulum", reason="needs flax")
    return functional.from_gymnasium_funcenv(pendulum.PendulumFunctional(), max_episode_steps=200)


def test_a_chunk_is_whole_iterations_of_whole_minibatches():
    env = pendulum_env()
    config = ppo.PPOConfig(num_steps=8, num_minibatches=3, hidden=(8,))
    carry = ppo.init_carry(env, dataclasses.replace(config, num_minibatches=4), 0, 2)
    with pytest.raises(ValueError, match="multiple of num_steps"):
        ppo.train_chunk(env, config, carry, 12)
    with pytest.raises(ValueError, match="3 equal minibatches"):
        ppo.train_chunk(env, config, carry, 16)


PENDULUM = ppo.PPOConfig(num_steps=64, num_minibatches=4, update_epochs=10, gamma=0.95,
                         learning_rate=1e-3, reward_scale=0.1)
PENDULUM_CHUNKS = 5  # of 20 iterations: 100k steps a seed (16 envs × 64 steps × 100 iterations)


def pendulum_runs(seeds, config=PENDULUM):
    """Train PPO on Pendulum from each of ``seeds`` at once (``jax.vmap``); returns the final
    carry, the last chunk's records and each seed's mean return of the episodes that ended in
    each chunk, shape (seeds, PENDULUM_CHUNKS). Shared with research/benchmarks/pendulum_seeds.py."""
    env = pendulum_env()
    carry = jax.vmap(lambda seed: ppo.init_carry(env, config, seed, 16))(jnp.asarray(seeds))
    chunk = jax.jit(jax.vmap(lambda c: ppo.train_chunk(env, config, c, 20 * 64)))
    means = []
    for _ in range(PENDULUM_CHUNKS):
        carry, records = chunk(carry)
        ended = np.asarray(records["episode_return"]).reshape(len(seeds), -1)
        assert np.isfinite(ended).sum(axis=1).min() >= 16 * (20 * 64 // 200)  # 6 or 7 an env
        means.append(np.nanmean(ended, axis=1))
    return carry, records, np.stack(means, axis=1)


@pytest.mark.slow
def test_pendulum_learns():
    """Five seeds, 100k steps each: a random policy scores about −1200 per episode, a good one
    above −200. Asserted: every seed's first chunk is bad, the median seed's last is good.

    Why five and a median: one seed's last chunk is a property of the CPU's rounding as much as
    of the learner. A one-ulp difference (another vector width, FMA or not) grows into another
    trajectory within a few iterations, and a few seeds in a hundred end below −400 (seed 0 did
    on a 2-core AMD EPYC, −483). research/pendulum-test.md measures the median of five over
    many seed groups and XLA CPU code paths, and checks that it fails for learners that do not learn."""
    seeds = np.arange(5)
    carry, records, means = pendulum_runs(seeds)
    assert np.asarray(carry.t).tolist() == [PENDULUM_CHUNKS * 20 * 64 * 16] * len(seeds)
    assert np.asarray(carry.agent.step).tolist() == [PENDULUM_CHUNKS * 20] * len(seeds)
    assert records["policy_loss"].shape == (len(seeds), 20)
    assert records["reward"].shape == (len(seeds), 20 * 64, 16)
    table = np.round(means).tolist()  # (seed, chunk), for the messages
    assert np.max(means[:, 0]) < -900, table
    assert np.median(means[:, -1]) > -400, table


@pytest.mark.slow
def test_vmapped_seeds_follow_their_single_runs():
    # the loop's seed axis takes a ppo carry too: shared counters unbatched, no replay
    from uavpath.agents import loop

    env = pendulum_env()
    config = ppo.PPOConfig(num_steps=8, num_minibatches=2, update_epochs=2, hidden=(8,))
    carry = loop.init_seeds(env, config, [3, 5], 4)
    assert carry.t.shape == () and carry.agent.step.shape == () and carry.obs.shape == (2, 4, 3)
    out, records = loop.train_chunk_seeds(env, config, carry, 16)
    assert records["reward"].shape == (16, 2, 4) and records["policy_loss"].shape == (2, 2)
    for i, seed in enumerate((3, 5)):
        alone, alone_records = loop.train_chunk(env, config, loop.init_carry(env, config, seed, 4), 16)
        for a, b in zip(jax.tree.leaves(alone.agent.params), jax.tree.leaves(out.agent.params), strict=True):
            np.testing.assert_allclose(a, b[i], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(alone_records["reward"], records["reward"][:, i], rtol=1e-4, atol=1e-4)


def test_the_loops_python_driver_trains_ppo_too():
    # loop.train (chunks, finished episodes, per-chunk metric means) asks the learner table
    from uavpath.agents import loop

    env = pendulum_env()
    config = ppo.PPOConfig(num_steps=50, num_minibatches=2, update_epochs=1, hidden=(8,))
    carry, history = loop.train(env, config, total_steps=800, chunk=100, n_envs=4)
    assert int(carry.t) == 800 and int(carry.agent.step) == 4
    assert len(history["episode_return"]) == 4 and np.all(history["episode_length"] == 200)
    assert history["metrics_step"].tolist() == [400, 800] and np.isfinite(history["policy_loss"]).all()


def two_step_env(end: str) -> functional.FunctionalEnv:
    """Episodes of two steps with reward 0, ended by ``end`` ("truncated" or "terminated")."""

    def reset(key, params):
        return jnp.zeros(1), jnp.zeros((), jnp.int32)

    def step(key, t, action, params):
        t = t + 1
        ended = t >= 2
        flags = (ended, jnp.zeros((), bool)) if end == "terminated" else (jnp.zeros((), bool), ended)
        return (jnp.zeros(1), jnp.where(ended, 0, t), jnp.zeros(()), *flags,
                {"final_obs": jnp.zeros(1)})

    return functional.FunctionalEnv(params=None, reset=reset, step=step, obs_size=1, action_size=1)


@pytest.mark.parametrize("end, want", [("truncated", 0.5 * (0.75**2 + 0.5**2) / 2),
                                       ("terminated", 0.5 * (1.0 + 1.0) / 2)])
def test_a_truncated_episode_is_bootstrapped_and_a_terminated_one_is_not(end, want):
    # V ≡ 1, γ = 0.5, λ = 1, rewards 0, one two-step episode per rollout. Truncated:
    # δ = .5·1 − 1 at both steps, A = (−.75, −.5); terminated: δ₁ = −1, A = (−1, −1). With a
    # learning rate too small to move V, the value loss is ½ mean(A²).
    config = ppo.PPOConfig(num_steps=2, num_minibatches=1, update_epochs=1, gamma=0.5, gae_lambda=1.0,
                           learning_rate=1e-12, hidden=(4,))
    env = two_step_env(end)
    carry = ppo.init_carry(env, config, 0, 3)
    critic = [*carry.agent.params["critic"][:-1], {"w": jnp.zeros((4, 1)), "b": jnp.ones(1)}]
    agent = dataclasses.replace(carry.agent, params={**carry.agent.params, "critic": critic})
    _, records = ppo.train_chunk(env, config, carry._replace(agent=agent), 2)
    np.testing.assert_allclose(records["value_loss"], [want], rtol=1e-5)
    assert np.asarray(records[end]).tolist() == [[False] * 3, [True] * 3]
