"""Evaluation against episodes stepped one by one: totals, early exit, batching, critic bias."""

import dataclasses

import jax
import numpy as np
import pytest

from uavpath.agents import PRESETS, networks, td3
from uavpath.experiments import evaluate, rollout
from uavpath.world import env as core

_step = jax.jit(core.step)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["itd3", "ddpg"])
def test_q_bias_matches_brute_force_discounted_returns(algo):
    cfg = dataclasses.replace(PRESETS[algo], hidden=(16, 16), gamma=0.9)
    agent = td3.init(jax.random.PRNGKey(1), cfg, 36, 4)
    params = core.make_params("E1", max_steps=40)
    key, n = jax.random.PRNGKey(7), 4
    acc = evaluate.rollout_episodes(evaluate.Greedy(cfg, agent), params, key, n, q_bias=True)

    # the same episodes, stepped one by one; G_t by the backward recursion G_t = r_t + γ G_{t+1}
    k_reset, k_act = jax.random.split(key)
    obs, states = jax.vmap(core.reset, in_axes=(0, None))(jax.random.split(k_reset, n), params)
    act_and_q = jax.jit(lambda o: (lambda a: (a, td3.q_value(agent, o[None], a)[0]))(
        td3.act(agent, o[None], k_act, explore=False)))
    q_sum, g_sum, lengths = np.zeros(n), np.zeros(n), np.zeros(n, int)
    for i in range(n):
        o, s = obs[i], jax.tree.map(lambda x, i=i: x[i], states)
        rewards, qs = [], []
        for _ in range(40):
            a, q = act_and_q(o)
            qs.append(float(q))
            o, s, r, term, trunc, _ = _step(k_act, s, a[0], params)
            rewards.append(float(r))
            if term or trunc:
                break
        g, returns = 0.0, []
        for r in reversed(rewards):
            g = r + 0.9 * g
            returns.append(g)
        q_sum[i], g_sum[i], lengths[i] = sum(qs), sum(returns), len(rewards)
    np.testing.assert_array_equal(acc["length"], lengths)
    np.testing.assert_allclose(acc["q_sum"], q_sum, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(acc["return_sum"], g_sum, rtol=1e-4, atol=1e-3)
    summary = evaluate.summarize_q_bias(acc)
    assert summary["states"] == lengths.sum()
    assert summary["bias"] == pytest.approx((q_sum.sum() - g_sum.sum()) / lengths.sum(), rel=1e-4, abs=1e-4)


def test_q_value_reduces_the_critics_as_the_target_does():
    obs, act = np.zeros((3, 36), np.float32), np.zeros((3, 4), np.float32)
    for name, reduce in [("td3", np.min), ("itd3", np.mean)]:
        cfg = dataclasses.replace(PRESETS[name], hidden=(8,))
        agent = td3.init(jax.random.PRNGKey(0), cfg, 36, 4)
        both = np.asarray(networks.critic_apply(agent.critic, obs, act))
        np.testing.assert_allclose(td3.q_value(agent, obs, act), reduce(both, axis=0), rtol=1e-6)


def step_each_episode(cfg, agent, params, key, n):
    """Per-episode totals of ``n`` greedy episodes, each stepped alone until it ends."""
    reset_keys, k_act = evaluate.episode_keys(key, n)
    act = jax.jit(lambda o: td3.act(agent, o[None], k_act, explore=False)[0])
    out = {k: [] for k in ("return", "length", "travelled", "min_clearance", "success", "collision",
                           "out_of_bounds", "timeout")}
    for i in range(n):
        o, s = core.reset(reset_keys[i], params)
        ret, length, travelled, clear, flags = 0.0, 0, 0.0, np.inf, None
        while True:
            o, s, r, term, trunc, info = _step(k_act, s, act(o), params)
            ret, length = ret + float(r), length + 1
            travelled += float(info["travelled"])
            clear = min(clear, float(info["clearance"]))
            if term or trunc:
                flags = {k: bool(info[k]) for k in ("success", "collision", "out_of_bounds", "timeout")}
                break
        for k, v in dict(flags, **{"return": ret, "length": length, "travelled": travelled,
                                   "min_clearance": clear}).items():
            out[k].append(v)
    return {k: np.asarray(v) for k, v in out.items()}


def test_rollout_stops_early_and_equals_episodes_stepped_alone():
    # Episodes that end at different times, all long before the time limit: the loop must
    # stop early (CHUNK steps at a time) and still give every episode's exact totals.
    cfg = dataclasses.replace(PRESETS["td3"], hidden=(16, 16))
    agent = td3.init(jax.random.PRNGKey(3), cfg, 36, 4)
    params = core.make_params("E4", max_steps=400)
    acc = evaluate.rollout_episodes(evaluate.Greedy(cfg, agent), params, jax.random.PRNGKey(5), 4)
    ref = step_each_episode(cfg, agent, params, jax.random.PRNGKey(5), 4)
    assert len(set(ref["length"])) > 1 and ref["length"].max() < 400 - evaluate.CHUNK
    for k, v in ref.items():
        np.testing.assert_allclose(acc[k], v, rtol=2e-5, atol=1e-4, err_msg=k)


def test_batches_give_the_episodes_of_one_rollout(monkeypatch):
    cfg = dataclasses.replace(PRESETS["td3"], hidden=(8,))
    agent = td3.init(jax.random.PRNGKey(0), cfg, 36, 4)
    params = core.make_params("E2", max_steps=60)
    key = jax.random.PRNGKey(11)
    whole = evaluate.rollout_episodes(evaluate.Greedy(cfg, agent), params, key, 7)
    monkeypatch.setattr(rollout, "BATCH", 3)  # batches of 3, 3 and 1 (padded to 3)
    seen = []
    batched = evaluate.rollout_episodes(evaluate.Greedy(cfg, agent), params, key, 7, on_batch=seen.append)
    assert seen == [3, 6, 7]
    for k in whole:
        assert batched[k].shape == (7,)
        if np.issubdtype(np.asarray(whole[k]).dtype, np.floating):
            # The same episodes (outcomes and lengths exact); XLA may vectorise a batch of 3 and
            # one of 7 differently, so float sums and minima can differ in their last bits (the
            # return by 2e-6 relative and min_clearance by 1e-7 on one CPU).
            np.testing.assert_allclose(batched[k], whole[k], rtol=2e-5, atol=1e-4, err_msg=k)
        else:
            np.testing.assert_array_equal(batched[k], whole[k], err_msg=k)
