"""benchmarks/ppo_throughput.py's peer: uavpath's functional env as a gymnax ``Environment`` and
rejax's PPO on it. Needs the ``bench`` extra (gymnax, rejax); skipped without it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import jax
import numpy as np
import pytest

from uavpath.agents import functional
from uavpath.agents.ppo import PPOConfig

pytest.importorskip("gymnax", reason="needs the bench extra")
SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "ppo_throughput.py"


def bench():
    spec = importlib.util.spec_from_file_location("ppo_throughput", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_adapter_ends_every_episode_at_the_time_limit_and_resets_it():
    fenv = functional.uavpath_env("E1", max_steps=5)
    env, n = bench().gymnax_env(fenv), 8
    assert env.observation_space(env.default_params).shape == (fenv.obs_size,)
    space = env.action_space(env.default_params)
    assert space.shape == (4,) and (space.low, space.high) == (-1.0, 1.0)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(0), n),
                                                        env.default_params)
    assert obs.shape == (n, fenv.obs_size)
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    ended = np.zeros(n, bool)
    for t in range(5):
        actions = jax.random.uniform(jax.random.PRNGKey(100 + t), (n, 4), minval=-1.0, maxval=1.0)
        obs, state, reward, done, info = step(jax.random.split(jax.random.PRNGKey(t + 1), n), state,
                                              actions, env.default_params)
        assert obs.shape == (n, fenv.obs_size) and reward.shape == done.shape == (n,) and info == {}
        ended |= np.asarray(done)
        # a finished episode restarts at once: its state is a fresh one (time 0)
        np.testing.assert_array_equal(np.asarray(state.time) == 0, np.asarray(done))
    assert ended.all()  # the 5th step truncates every episode not ended before: done = terminated | truncated


def test_rejax_ppo_trains_at_the_preset_settings_with_either_step():
    pytest.importorskip("rejax", reason="needs the bench extra")
    module, fenv = bench(), functional.uavpath_env("E1")
    agent = PPOConfig(num_steps=4, num_minibatches=2, update_epochs=1, hidden=(8, 8))
    out = []
    for vector in (False, True):
        algo = module.rejax_ppo(fenv, agent, 4, vector)
        assert (algo.num_steps, algo.num_epochs, algo.clip_eps, algo.ent_coef) == (4, 1, 0.2, 0.0)
        before = algo.init_state(jax.random.PRNGKey(0))
        ts = jax.jit(algo.train_iteration)(before)
        assert int(ts.global_step) == 16  # 4 envs × 4 steps
        assert float(ts.obs_rms_state.count) == pytest.approx(1e-4 + 16)  # normalisation is on
        old, new = jax.tree.leaves(before.actor_ts.params), jax.tree.leaves(ts.actor_ts.params)
        assert any(not np.allclose(a, b) for a, b in zip(old, new, strict=True))
        out.append(new)
    # uavpath's batched step makes the same transitions as the vmapped one: the same update.
    for a, b in zip(*out, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
