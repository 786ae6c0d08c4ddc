"""The asymmetric critic (`[env] critic_obstacles = K`): the world's privileged rows, the
mixture's, ppo's value function reading them (a hand-computed value loss, a learning test),
the refusals, and an exported actor that has no privileged input."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavpath import cli
from uavpath.agents import functional, loop, ppo, sac
from uavpath.experiments import evaluate, train
from uavpath.validate import ConfigError
from uavpath.world import env
from uavpath.world.config import EnvConfig


def random_states(params, n: int = 16, seed: int = 0) -> env.EnvState:
    """``n`` states in ``params``' shapes, made with numpy (no reset to compile): UAVs and
    obstacles uniform over the world, obstacles moving, every episode at its last step."""
    rng = np.random.default_rng(seed)
    f32 = lambda a: np.asarray(a, np.float32)  # noqa: E731
    m = params.n_obstacles
    return env.EnvState(
        pos=f32(rng.uniform([0, 0, 20], [400, 400, 100], (n, 3))), vel=f32(rng.uniform(-5, 5, (n, 3))),
        yaw=f32(rng.uniform(-np.pi, np.pi, n)), goal=f32(rng.uniform([350, 350, 30], [390, 390, 70], (n, 3))),
        obstacle_xy=f32(rng.uniform(0, 400, (n, m, 2))), obstacle_vel=f32(rng.uniform(-8, 8, (n, m, 2))),
        box_base=np.zeros((n, params.n_boxes), np.float32), time=np.full(n, params.max_steps - 1, np.int32),
        layout_ok=np.ones(n, bool))


@jax.jit
def step_and_rows(params, sensed):
    """One random step of :func:`random_states` and, of the states it ended in, the rows that
    ``privileged`` gives and those that the ``sensed`` params' observation appends."""
    states = random_states(params)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (16, 4), minval=-1, maxval=1)
    out = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(jax.random.PRNGKey(2), 16),
                                                       states, actions, params)
    final = out[1]
    rows = (jax.vmap(env.privileged, in_axes=(0, None))(final, params),
            jax.vmap(lambda s: env.observe(s, sensed)[0][-env.privileged_size(params):])(final))
    return out, rows


def test_the_privileged_rows_are_those_obs_obstacles_appends_of_the_final_state():
    """info["privileged"] is the rows of the state the step ended in (before any autoreset:
    ``vector_autoreset_step`` passes ``step``'s info on), the very values ``obs_obstacles = K``
    appends to the observation, and the step is otherwise bit for bit the step without the
    option (E6: 10 obstacles, K = 4)."""
    with_rows = env.make_params("E6", critic_obstacles=4, max_steps=20)
    without = env.make_params("E6", max_steps=20)
    sensed = env.make_params("E6", obs_obstacles=4, max_steps=20)
    assert env.privileged_size(with_rows) == 24 and env.obs_size(with_rows) == env.obs_size(without) == 36
    out, (by_state, appended) = step_and_rows(with_rows, sensed)
    rows = np.asarray(out[5]["privileged"])
    assert rows.shape == (16, 24) and rows[:, 0].all() and rows.std(axis=0)[1:6].min() > 0
    np.testing.assert_array_equal(rows, np.asarray(by_state))
    np.testing.assert_allclose(rows, np.asarray(appended), rtol=0, atol=1e-6)  # fused apart: rounding
    base, _ = step_and_rows(without, sensed)
    assert "privileged" not in base[5]
    for a, b in zip(jax.tree.leaves(out[:5]), jax.tree.leaves(base[:5]), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    info = {key: v for key, v in out[5].items() if key != "privileged"}
    for a, b in zip(jax.tree.leaves(info), jax.tree.leaves(base[5]), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("value", [-1, 33, 1.5, True])
def test_critic_obstacles_is_validated(value):
    with pytest.raises(ConfigError, match="critic_obstacles"):
        EnvConfig(critic_obstacles=value)


def test_only_ppo_takes_the_option():
    run = dict(scenario="E0", steps=1000, episodes=None, progress=False, env={"critic_obstacles": 2})
    for algo in ("sac", "td3", "itd3"):
        with pytest.raises(ConfigError, match="env.critic_obstacles.*asymmetric critic"):
            train.RunConfig(algo=algo, **run)
    assert train.RunConfig(algo="ppo", agent={"num_minibatches": 1}, **run).env["critic_obstacles"] == 2
    with pytest.raises(ValueError, match="reads no privileged state"):
        loop.init_carry(functional.uavpath_env("E0", critic_obstacles=2), sac.SACConfig(), 0, 1)


@pytest.mark.slow
def test_a_mixture_concatenates_its_groups_privileged_rows():
    e1, e8 = (functional.uavpath_env(n, critic_obstacles=6) for n in ("E1", "E8"))
    mix = functional.mixture([e1, e8], [3, 2])
    assert mix.privileged_size == 36 and mix.obs_size == 36
    states = tuple(random_states(p, n) for p, n in zip(mix.params, (3, 2), strict=True))
    got = np.asarray(jax.jit(mix.batched_privileged())(states, mix.params))
    alone = jax.jit(jax.vmap(env.privileged, in_axes=(0, None)))
    want = [np.asarray(alone(s, p)) for s, p in zip(states, mix.params, strict=True)]
    np.testing.assert_array_equal(got, np.concatenate(want))
    assert not want[0][:, 5 * 6:].any() and want[1][:, 5 * 6:].any()  # E1's sixth row is empty, E8's not
    keys = jax.random.split(jax.random.PRNGKey(0), 5)
    step = jax.eval_shape(mix.batched_step(), keys, states, jnp.zeros((5, 4)), mix.params)
    assert step[5]["privileged"].shape == (5, 36)
    with pytest.raises(ValueError, match="privileged state's size"):
        functional.mixture([e1, functional.uavpath_env("E8")], [1, 1])
    with pytest.raises(TypeError, match="batched"):
        mix.privileged(states, mix.params)
    with pytest.raises(ValueError, match="no privileged state"):
        functional.uavpath_env("E1").batched_privileged()
    # ppo trains on it (traced, not compiled), its critic reading 36 + 36 values, its actor 36.
    config = ppo.PPOConfig(num_steps=4, num_minibatches=2, update_epochs=1, hidden=(8,))
    start = jax.eval_shape(lambda: ppo.init_carry(mix, config, 0, 5))
    carry, records = jax.eval_shape(lambda c: ppo.train_chunk(mix, config, c, 4), start)
    assert carry.agent.params["critic"][0]["w"].shape == (72, 8)
    assert carry.agent.params["actor"][0]["w"].shape == (36, 8)
    assert records["value_loss"].shape == (1,)


def counting_env() -> functional.FunctionalEnv:
    """Truncated two-step episodes with reward 0 and observation 0; the state is the step
    count ``t``, the privileged state ``[t]`` (so the final state's, t = 2, is neither the
    state before the step's nor the reset state's)."""

    def reset(key, params):
        return jnp.zeros(1), jnp.zeros((), jnp.int32)

    def rows(t, params):
        return t[None].astype(jnp.float32)

    def step(key, t, action, params):
        t = t + 1
        ended = t >= 2
        info = {"final_obs": jnp.zeros(1), "privileged": rows(t, params)}
        return jnp.zeros(1), jnp.where(ended, 0, t), jnp.zeros(()), jnp.zeros((), bool), ended, info

    return functional.FunctionalEnv(params=None, reset=reset, step=step, obs_size=1, action_size=1,
                                    privileged_size=1, privileged=rows)


def test_the_value_loss_reads_the_true_last_states_rows_by_hand():
    # The critic is made V(x, p) = tanh(p): its hidden unit 0 copies p, its output reads unit 0.
    # γ = 0.5, λ = 1, rewards 0; per rollout one episode t = 0 → 1 → 2 (truncated):
    # δ₀ = .5 V(1) − V(0) = .5 tanh 1, δ₁ = .5 V(2) − V(1) = .5 tanh 2 − tanh 1 (V(2) from the
    # final state's rows: the reset state's would give V = 0 there); A₁ = δ₁, A₀ = δ₀ + .5 A₁.
    # With a learning rate too small to move V, the value loss is ½ mean(A²).
    config = ppo.PPOConfig(num_steps=2, num_minibatches=1, update_epochs=1, gamma=0.5, gae_lambda=1.0,
                           learning_rate=1e-12, hidden=(4,))
    environment = counting_env()
    carry = ppo.init_carry(environment, config, 0, 3)
    first = {"w": jnp.zeros((2, 4)).at[1, 0].set(1.0), "b": jnp.zeros(4)}
    last = {"w": jnp.zeros((4, 1)).at[0, 0].set(1.0), "b": jnp.zeros(1)}
    agent = dataclasses.replace(carry.agent, params={**carry.agent.params, "critic": [first, last]})
    _, records = ppo.train_chunk(environment, config, carry._replace(agent=agent), 2)
    a1 = 0.5 * np.tanh(2.0) - np.tanh(1.0)
    a0 = 0.5 * np.tanh(1.0) + 0.5 * a1
    np.testing.assert_allclose(records["value_loss"], [0.5 * (a0**2 + a1**2) / 2], rtol=1e-5)


def coin_env(privileged: bool) -> functional.FunctionalEnv:
    """Episodes of 4 steps, each paying the same hidden coin h = ±1 drawn at reset; the
    observation is the time t / 4 alone, the privileged state h. The return to go is
    h (1 + γ + …): a critic that reads h can learn it exactly, one that does not cannot."""

    def reset(key, params):
        return jnp.zeros(1), (jnp.where(jax.random.bernoulli(key), 1.0, -1.0), jnp.zeros((), jnp.int32))

    def step(key, state, action, params):
        h, t = state
        t = t + 1
        ended = t >= 4
        obs = (t / 4.0)[None].astype(jnp.float32)
        obs_reset, state_reset = reset(key, params)
        new = jax.tree.map(lambda a, b: jnp.where(ended, a, b), state_reset, (h, t))
        info = {"final_obs": obs, "privileged": h[None]} if privileged else {"final_obs": obs}
        return jnp.where(ended, obs_reset, obs), new, h, ended, jnp.zeros((), bool), info

    extra = dict(privileged_size=1, privileged=lambda s, params: s[0][None]) if privileged else {}
    return functional.FunctionalEnv(params=None, reset=reset, step=step, obs_size=1, action_size=1, **extra)


def test_a_critic_that_reads_the_privileged_state_learns_what_the_observation_hides():
    """6400 steps: the observation-only critic's value loss stays near ½ E[(return to go)²]
    (≈ 3.7), the privileged one's falls far below it."""
    config = ppo.PPOConfig(num_steps=16, num_minibatches=2, update_epochs=4, gamma=0.99, gae_lambda=1.0,
                           learning_rate=3e-3, clip_vloss=False, hidden=(16,))
    loss = {}
    for privileged in (False, True):
        e = coin_env(privileged)
        _, records = ppo.train_chunk(e, config, ppo.init_carry(e, config, 0, 8), 50 * 16)
        loss[privileged] = float(np.mean(records["value_loss"][-10:]))
    assert loss[False] > 2.0 and loss[True] < 0.1 * loss[False], loss


def test_a_critic_run_exports_an_actor_without_privileged_input(tmp_path, capsys):
    """`uavpath train` with `critic_obstacles = 2` (on E0: rows of zeros), then `uavpath export --onnx`: the
    critic read 36 + 12 values, the graph has one input of the 36 sensed ones and the
    manifest names nothing privileged."""
    pytest.importorskip("jax2onnx")
    import onnx

    cfg = train.RunConfig(algo="ppo", scenario="E0", steps=80, episodes=None, n_envs=2, chunk=40,
                          progress=False, agent={"num_steps": 20, "num_minibatches": 2, "update_epochs": 1,
                                                 "hidden": [8]},
                          env={"max_steps": 30, "critic_obstacles": 2})
    run = train.run(cfg, out=tmp_path / "run")
    agent = evaluate.load_run(run)[2]
    assert agent.params["critic"][0]["w"].shape == (48, 8)
    assert agent.params["actor"][0]["w"].shape == (36, 8)
    path = tmp_path / "actor.onnx"
    assert cli.main(["export", str(run), "--onnx", str(path)]) == 0
    (inp,) = onnx.load(path).graph.input
    assert [d.dim_param or d.dim_value for d in inp.type.tensor_type.shape.dim] == ["N", 36]
    manifest = json.loads(path.with_name("actor.onnx.json").read_text())
    assert manifest["input"]["shape"] == ["N", 36] and manifest["input"]["layout"][-1]["index"] == [35, 36]
    described = json.dumps(manifest["input"])
    assert "privileged" not in described and "obstacles" not in described
    capsys.readouterr()


def test_the_critic_preset_is_ppos_with_the_option():
    root = Path(__file__).resolve().parents[1] / "research" / "presets"
    critic, plain = (train.RunConfig.from_toml(root / f"{n}.toml") for n in ("ppo-critic", "ppo"))
    assert critic.env == {**plain.env, "critic_obstacles": 4}
    assert dataclasses.replace(critic, env=plain.env) == plain
