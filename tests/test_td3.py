"""TD3 family: targets (eq. 5, 16, DDPG), smoothing, bootstrapping, PER loss, policy delay, loop."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavpath.agents import PRESETS, functional, loop, networks, td3
from uavpath.agents.replay import ReplayConfig, Transition
from uavpath.validate import ConfigError

OBS, ACT, B = 3, 2, 5
GAMMA = 0.9


def constant_critics(params, values):
    """Critic ensemble params whose i-th member outputs ``values[i]`` everywhere."""
    values = jnp.asarray(values, jnp.float32)
    params = jax.tree.map(jnp.zeros_like, params)
    params[-1]["b"] = values[:, None]
    return params


def batch(terminated=False, seed=0):
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(seed), 3)
    return Transition(
        obs=jax.random.normal(k1, (B, OBS)),
        action=jax.random.uniform(k2, (B, ACT), minval=-1, maxval=1),
        reward=jnp.arange(B, dtype=jnp.float32),
        next_obs=jax.random.normal(k3, (B, OBS)),
        terminated=jnp.full((B,), terminated),
    )


_init = jax.jit(td3.init, static_argnums=(1, 2, 3))
_td_target = jax.jit(td3.td_target)


def state_with_target_critics(values, **changes):
    config = td3.TD3Config(gamma=GAMMA, n_critics=len(values), hidden=(8,), **changes)
    state = _init(jax.random.PRNGKey(0), config, OBS, ACT)
    return dataclasses.replace(state, critic_target=constant_critics(state.critic_target, values))


@pytest.mark.parametrize(
    ("target", "values", "reduced"),
    [
        ("min", [2.0, -1.0], -1.0),
        ("mean", [2.0, -1.0], 0.5),
        ("min", [3.0], 3.0),
        ("mean", [3.0], 3.0),
    ],
)
def test_td_target_reductions(target, values, reduced):
    state = state_with_target_critics(values, target=target)
    y = _td_target(state, batch(), jax.random.PRNGKey(1))
    np.testing.assert_allclose(y, np.arange(B) + GAMMA * reduced, rtol=1e-6)


def test_terminated_transitions_do_not_bootstrap():
    state = state_with_target_critics([2.0, 4.0])
    b = batch()
    b = b._replace(terminated=jnp.array([True, False, True, False, False]))
    y = _td_target(state, b, jax.random.PRNGKey(1))
    np.testing.assert_allclose(y, [0.0, 1 + GAMMA * 2, 2.0, 3 + GAMMA * 2, 4 + GAMMA * 2], rtol=1e-6)


def test_target_policy_smoothing_is_clipped():
    config = td3.TD3Config(policy_noise=10.0, noise_clip=0.5, hidden=(8,))
    state = _init(jax.random.PRNGKey(0), config, OBS, ACT)
    zero_actor = jax.tree.map(jnp.zeros_like, state.actor_target)
    next_obs = jnp.ones((4000, OBS))
    a = td3.target_action(
        dataclasses.replace(state, actor_target=zero_actor), next_obs, jax.random.PRNGKey(2)
    )
    assert float(jnp.max(jnp.abs(a))) == pytest.approx(0.5)  # π' = 0, noise clipped at ±c
    assert float(jnp.mean(jnp.abs(a) == 0.5)) > 0.9  # σ̃ = 10: nearly always at the clip
    # π' = tanh(5) ≈ 1: the noisy action is clipped to the action bounds.
    high = [dict(layer) for layer in zero_actor]
    high[-1]["b"] = jnp.full(ACT, 5.0)
    a = td3.target_action(dataclasses.replace(state, actor_target=high), next_obs, jax.random.PRNGKey(2))
    assert float(jnp.max(a)) == 1.0 and float(jnp.min(a)) == pytest.approx(np.tanh(5.0) - 0.5, rel=1e-5)
    # DDPG: no smoothing, the target action is π'(s') itself.
    ddpg = td3.init(jax.random.PRNGKey(0), dataclasses.replace(PRESETS["ddpg"], hidden=(8,)), OBS, ACT)
    a = td3.target_action(ddpg, next_obs[:3], jax.random.PRNGKey(2))
    np.testing.assert_array_equal(a, networks.actor_apply(ddpg.actor_target, next_obs[:3]))


def test_weighted_critic_loss_and_priorities():
    critic = constant_critics(networks.critic_init(jax.random.PRNGKey(0), 2, OBS, ACT, (8,)), [1.0, 3.0])
    b = batch()
    y = jnp.array([2.0, 0.0, 1.0, 5.0, 3.0])
    w = jnp.array([1.0, 0.5, 0.0, 0.25, 1.0])
    loss, (td_abs, q_mean) = networks.critic_loss(critic, b.obs, b.action, y, w)
    d1, d2 = np.asarray(y) - 1.0, np.asarray(y) - 3.0
    assert float(loss) == pytest.approx(np.mean(np.asarray(w) * (d1**2 + d2**2)))
    np.testing.assert_allclose(td_abs, np.maximum(np.abs(d1), np.abs(d2)))
    assert float(q_mean) == pytest.approx(2.0)


def _changed(a, b):
    pairs = zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    return any(bool(jnp.any(x != y)) for x, y in pairs)


@pytest.mark.parametrize(("preset", "delay"), [("td3", 2), ("ddpg", 1)])
def test_policy_delay(preset, delay):
    config = dataclasses.replace(PRESETS[preset], hidden=(8,), policy_delay=delay)
    state = _init(jax.random.PRNGKey(0), config, OBS, ACT)
    update = jax.jit(td3.update)
    for i in range(1, 5):
        new, metrics, td_abs = update(state, batch(seed=i), jnp.ones(B))
        assert _changed(state.critic, new.critic)
        actor_step = i % delay == 0
        assert _changed(state.actor, new.actor) == actor_step
        assert _changed(state.actor_target, new.actor_target) == actor_step
        assert _changed(state.critic_target, new.critic_target) == actor_step
        assert bool(jnp.isnan(metrics["actor_loss"])) != actor_step
        assert td_abs.shape == (B,) and np.isfinite(float(metrics["critic_loss"]))
        state = new


def test_soft_update_is_eq8():
    target, online = {"w": jnp.zeros(3)}, {"w": jnp.ones(3)}
    np.testing.assert_allclose(networks.soft_update(target, online, 0.01)["w"], 0.01)


def test_act_bounds_and_noise():
    state = td3.init(jax.random.PRNGKey(0), td3.TD3Config(hidden=(8,), exploration_noise=5.0), OBS, ACT)
    obs = jnp.ones((100, OBS))
    greedy = td3.act(state, obs, jax.random.PRNGKey(1), explore=False)
    np.testing.assert_array_equal(greedy, networks.actor_apply(state.actor, obs))
    noisy = td3.act(state, obs, jax.random.PRNGKey(1), explore=True)
    assert float(jnp.max(jnp.abs(noisy))) == 1.0 and _changed(greedy, noisy)


def test_presets_and_validation():
    assert PRESETS["ddpg"].n_critics == 1 and PRESETS["ddpg"].policy_delay == 1
    assert PRESETS["ddpg"].policy_noise == 0.0
    assert PRESETS["itd3"].target == "mean" and PRESETS["itd3"].replay.kind == "prioritized"
    assert PRESETS["td3-per"].target == "min" and PRESETS["td3-per"].replay.kind == "prioritized"
    assert PRESETS["td3-mean"].target == "mean" and PRESETS["td3-mean"].replay.kind == "uniform"
    td3_cfg = PRESETS["td3"]
    assert (td3_cfg.tau, td3_cfg.gamma, td3_cfg.batch_size, td3_cfg.replay.capacity) == (
        0.01,
        0.99,
        128,
        2**17,
    )
    for field, value in [
        ("target", "max"),
        ("tau", 0.0),
        ("n_critics", 0),
        ("policy_delay", 1.5),
        ("gamma", 1.1),
        ("actor_lr", -1.0),
        ("hidden", (0,)),
        ("hidden", 64),
        ("noise_clip", -0.1),
        ("gradient_steps", 0),
        ("gradient_steps", 65),
        ("n_step", 0),
        ("n_step", 2.5),
        ("layer_norm", "yes"),
    ]:
        with pytest.raises(ConfigError, match=f"field '{field}'"):
            td3.TD3Config(**{field: value})
    with pytest.raises(ConfigError, match="replay.kind"):
        td3.TD3Config(replay="best")


def test_loop_stores_final_obs_and_terminated_only():
    """Truncation stores the true last obs and terminated=False; termination stores True."""
    pendulum = pytest.importorskip("gymnasium.envs.phys2d.pendulum", reason="needs flax")

    class StopWhenFast(pendulum.PendulumFunctional):
        """Pendulum that terminates once |θ̇| exceeds 1 (so both episode ends occur)."""

        def terminal(self, state, rng, params=None):
            return jnp.abs(state[1]) > 1.0

    env = functional.from_gymnasium_funcenv(StopWhenFast(), max_episode_steps=4)
    config = td3.TD3Config(hidden=(8,), learning_starts=10**6, replay=ReplayConfig(capacity=64))
    carry = loop.init_carry(env, config, seed=0, n_envs=2)
    carry, rec = loop.train_chunk(env, config, carry, 30)
    data = jax.tree.map(np.asarray, carry.replay.data)
    term, trunc = np.asarray(rec["terminated"]).ravel(), np.asarray(rec["truncated"]).ravel()
    assert term.any() and trunc.any()
    np.testing.assert_array_equal(data.terminated[:60], term)
    # Slots are (step, env) row-major; the obs stored next for the same env is slot + 2.
    follows = np.all(data.next_obs[:58] == data.obs[2:60], axis=1)
    done = (term | trunc)[:58]
    assert np.all(follows[~done])  # mid-episode: next_obs is the next obs
    assert not np.any(follows[done])  # episode end: next_obs is final_obs, not the reset obs
    lengths = np.asarray(rec["episode_length"]).ravel()
    assert np.all(lengths[trunc] == 4) and np.all(lengths[term] <= 4)
    assert np.all(np.isnan(np.asarray(rec["critic_loss"])))  # before learning_starts


@pytest.mark.slow
def test_vmapped_seeds_follow_their_single_runs_and_keep_real_branches():
    cfg = dataclasses.replace(
        PRESETS["itd3"], learning_starts=32, hidden=(16, 16), replay=ReplayConfig("prioritized", 256)
    )
    env = functional.uavpath_env("E0")
    seeds = [3, 5]
    carry = loop.init_seeds(env, cfg, seeds)
    assert carry.t.shape == () and carry.agent.step.shape == ()  # shared counters stay unbatched
    out, records = loop.train_chunk_seeds(env, cfg, carry, 48)
    assert records["reward"].shape == (48, 2, 1)
    for i, seed in enumerate(seeds):
        alone, alone_records = loop.train_chunk(env, cfg, loop.init_carry(env, cfg, seed), 48)
        # 16 updates: equal up to float reassociation in the batched matmuls
        for a, b in zip(jax.tree.leaves(alone.agent.actor), jax.tree.leaves(out.agent.actor), strict=True):
            np.testing.assert_allclose(a, b[i], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(alone_records["reward"], records["reward"][:, i], rtol=1e-4, atol=1e-4)
    # warm-up and policy delay must stay `cond`s (a batched predicate would turn them into selects)
    jaxpr = str(jax.make_jaxpr(lambda c: loop.train_chunk_seeds(env, cfg, c, 2))(carry))
    assert jaxpr.count("cond[") >= 2


def test_layer_norm_critics_match_torch():
    """``layer_norm=True`` critics against PyTorch's Linear → LayerNorm(no affine) → ReLU stack."""
    torch = pytest.importorskip("torch")
    config = td3.TD3Config(hidden=(16, 8), layer_norm=True, n_critics=2)
    state = _init(jax.random.PRNGKey(1), config, OBS, ACT)
    b = batch(seed=2)
    ours = np.asarray(td3.q_value(state, b.obs, b.action))
    x = torch.tensor(np.concatenate([b.obs, b.action], axis=1), dtype=torch.float64)
    qs = []
    for i in range(2):
        h = x
        layers = [{k: torch.tensor(np.asarray(v[i]), dtype=torch.float64) for k, v in layer.items()}
                  for layer in state.critic]
        for layer in layers[:-1]:
            pre = h @ layer["w"] + layer["b"]
            h = torch.relu(torch.nn.functional.layer_norm(pre, (pre.shape[1],), eps=1e-5))
        qs.append((h @ layers[-1]["w"] + layers[-1]["b"])[:, 0].numpy())
    np.testing.assert_allclose(ours, np.minimum(*qs), rtol=1e-5, atol=1e-5)
    plain = td3.q_value(dataclasses.replace(state, config=dataclasses.replace(config, layer_norm=False)),
                        b.obs, b.action)
    assert not np.allclose(ours, plain)  # the option reaches the critics
    _, metrics, td_abs = jax.jit(td3.update)(state, b, jnp.ones(B))
    assert np.isfinite(float(metrics["critic_loss"])) and np.all(np.isfinite(td_abs))


def act_and_store(env, cfg, warm):
    """The first half of one ``loop.train_chunk`` step from carry ``warm``, restated by hand:
    the exploring action, the env step and the buffer write. Returns ``(buffer, k_learn)``, the
    buffer before any update and the key the step's updates draw from."""
    from uavpath.agents import replay as replay_lib

    _, _, k_act, k_env, k_learn = jax.random.split(warm.key, 5)
    action = td3.act(warm.agent, warm.obs, k_act, explore=True)
    n_envs = warm.obs.shape[0]
    _, _, reward, terminated, _, info = env.batched_step()(jax.random.split(k_env, n_envs), warm.env_state,
                                                           action, env.params)
    transition = Transition(warm.obs, action, reward, info["final_obs"], terminated)
    return replay_lib.make(cfg.replay).add(warm.replay, transition), k_learn


@pytest.mark.slow
def test_gradient_steps_make_that_many_updates_per_vector_step():
    """With ``gradient_steps = 2`` a vector step adds its transitions, then samples, updates and
    writes priorities back twice in turn; restated here by hand from the replay and learner."""
    from uavpath.agents import replay as replay_lib

    cfg = dataclasses.replace(PRESETS["itd3"], learning_starts=32, hidden=(16,), gradient_steps=2,
                              batch_size=8, replay=ReplayConfig("prioritized", 256))
    env = functional.uavpath_env("E0")
    warm, _ = loop.train_chunk(env, cfg, loop.init_carry(env, cfg, seed=0, n_envs=2), 16)
    assert int(warm.t) == 32 and int(warm.agent.step) == 0

    after, records = loop.train_chunk(env, cfg, warm, 1)
    rb = replay_lib.make(cfg.replay)
    buffer, k_learn = act_and_store(env, cfg, warm)
    agent = warm.agent
    for k in jax.random.split(k_learn, 2):
        sample, idx, weights = rb.sample(buffer, k, batch_size=8)
        agent, _, td_abs = td3.update(agent, sample, weights)
        buffer = rb.update(buffer, idx, td_abs, True)
    assert int(after.agent.step) == 2
    for ours, ref in zip(jax.tree.leaves((after.agent.critic, after.replay)),
                         jax.tree.leaves((agent.critic, buffer)), strict=True):
        np.testing.assert_allclose(ours, ref, rtol=1e-5, atol=1e-6)
    assert np.isfinite(records["critic_loss"]).all()
    more, _ = loop.train_chunk(env, cfg, after, 5)
    assert int(more.agent.step) == 12


@pytest.mark.slow
def test_n_step_updates_learn_from_the_returns_of_the_rows_after_each_sample():
    """With ``n_step = 3`` a vector step samples, extends each sample to its 3-step return from
    the rows of the same environment ``n_envs`` slots apart, and updates on that; restated here
    by hand. The (step, env) row layout n_step relies on is checked on the buffer itself: where
    an episode goes on, row i + n_envs starts where row i ended."""
    from uavpath.agents import replay as replay_lib

    cfg = dataclasses.replace(PRESETS["td3"], learning_starts=60, hidden=(16,), n_step=3, batch_size=8,
                              replay=ReplayConfig("uniform", 50))
    env = functional.uavpath_env("E0", max_steps=7)
    n_envs = 3
    warm, records = loop.train_chunk(env, cfg, loop.init_carry(env, cfg, seed=0, n_envs=n_envs), 20)
    data = jax.tree.map(np.asarray, warm.replay.data)
    go_on = ~(records["terminated"] | records["truncated"]).ravel()  # row order = (step, env)
    rows = np.arange(60)[-50:]  # the rows the buffer holds, oldest first, at slots row % 50
    cont = [r for r in rows[:-n_envs] if go_on[r]]
    assert len(cont) > 20 and len(cont) < len(rows) - n_envs  # episodes both go on and end
    np.testing.assert_array_equal(data.obs[[(r + n_envs) % 50 for r in cont]],
                                  data.next_obs[[r % 50 for r in cont]])

    after, _ = loop.train_chunk(env, cfg, warm, 1)
    rb = replay_lib.make(cfg.replay)
    buffer, k_learn = act_and_store(env, cfg, warm)
    sample, idx, weights = rb.sample(buffer, k_learn, batch_size=8)
    sample = replay_lib.n_step(buffer, sample, idx, 3, cfg.gamma, n_envs)
    assert np.any(np.asarray(sample.discount) < cfg.gamma**2 + 1e-6)  # some 3-step returns
    agent, _, _ = td3.update(warm.agent, sample, weights)
    for ours, ref in zip(jax.tree.leaves(after.agent.critic), jax.tree.leaves(agent.critic), strict=True):
        np.testing.assert_allclose(ours, ref, rtol=1e-5, atol=1e-6)
    k = jax.random.PRNGKey(1)  # the target uses γ^m, not γ, where the return is longer
    longer = (np.asarray(sample.discount) < cfg.gamma - 1e-6) & ~np.asarray(sample.terminated)
    one_step = sample._replace(discount=None)
    gap = np.asarray(td3.td_target(warm.agent, sample, k) - td3.td_target(warm.agent, one_step, k))
    assert np.all(gap[~longer] == 0) and np.all(np.abs(gap[longer]) > 0)
