"""`uavpath train --algo ppo-gru` end to end on a tiny run: the run folder, bit-identical resume,
and the carried hidden state in `evaluate`, `render`, `load_policy`'s Gymnasium loop and the
ONNX export (state in, state out), each against a step-by-step loop of the JAX policy."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import gymnasium
import jax
import numpy as np
import pytest
import test_files_links
import test_ppo_run
from test_ppo_run import leaves

import uavpath
from uavpath import cli
from uavpath.agents import ppo
from uavpath.experiments import checkpoint, episodes, evaluate, export, rollout, train, validation
from uavpath.validate import UserError
from uavpath.world import env as core
from uavpath.world import render

ROOT = Path(__file__).resolve().parents[1]
# test_ppo_run's tiny ppo run with a GRU of 8 units after a 16-wide encoder.
TINY = {**test_ppo_run.TINY, "algo": "ppo-gru",
        "agent": {**test_ppo_run.TINY["agent"], "hidden": [16], "gru_size": 8}}
KEY = jax.random.PRNGKey(0)  # the dynamics ignore it
MISSING = [m for m in ("onnx", "onnxruntime", "jax2onnx") if importlib.util.find_spec(m) is None]


def tiny(**changes) -> train.RunConfig:
    return train.RunConfig(**{**TINY, **changes})


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """480 env steps (three chunks of two iterations) in one go."""
    return train.run(tiny(), out=tmp_path_factory.mktemp("runs") / "straight")


def test_the_run_folder_holds_a_recurrent_agent(straight):
    metrics = [json.loads(line) for line in (straight / "metrics.jsonl").read_text().splitlines()]
    assert [m["env_step"] for m in metrics] == [160, 320, 480]
    assert all(np.isfinite(m[k]) for m in metrics for k in ("policy_loss", "value_loss", "approx_kl"))
    rows = [json.loads(line) for line in (straight / validation.VALIDATION_FILE).read_text().splitlines()]
    assert [r["env_step"] for r in rows] == [320, 480]
    _, agent_cfg, agent, meta = evaluate.load_run(straight)
    assert meta["checkpoint"] == "selected" and isinstance(agent, ppo.TrainState)
    assert agent.params["gru"]["uh"].shape == (8, 8) and rollout.Greedy(agent_cfg, agent).recurrent
    test_files_links.only_owned(straight)


def test_resume_equals_uninterrupted(straight, tmp_path):
    first = train.run(tiny(steps=160), out=tmp_path / "split")
    train.run(tiny(steps=480), resume=first)
    a, _ = leaves(first / checkpoint.CHECKPOINT_FILE)
    b, _ = leaves(straight / checkpoint.CHECKPOINT_FILE)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    log = episodes.COMPRESSED_FILE  # a finished run's, byte for byte
    assert (first / log).read_bytes() == (straight / log).read_bytes()


def fly(step, state, params, reset_key):
    """One episode in a Python loop: ``step(state, obs (1, n)) -> (state, action (1, 4))``;
    its return and the UAV's positions."""
    obs, env_state = jax.jit(core.reset)(reset_key, params)
    core_step = jax.jit(core.step)
    total, positions = 0.0, [np.asarray(env_state.pos)]
    for _ in range(int(params.max_steps)):
        state, action = step(state, np.asarray(obs)[None])
        obs, env_state, reward, term, trunc, _ = core_step(KEY, env_state, action[0], params)
        total += float(reward)
        positions.append(np.asarray(env_state.pos))
        if term or trunc:
            break
    return total, np.stack(positions)


def test_evaluate_and_load_policy_carry_the_state(straight, tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert cli.main(["evaluate", str(straight), "--scenarios", "E0", "--episodes", "3",
                     "--json", str(out)]) == 0
    assert json.loads(out.read_text())["scenarios"]["E0"]["episodes"] == 3
    assert "| E0 |" in capsys.readouterr().out
    cfg, agent_cfg, agent, _ = evaluate.load_run(straight)
    params = core.make_params("E0", **cfg.env)
    key = rollout.scenario_key(cfg.seed + evaluate.EVAL_SEED_OFFSET, "E0")
    batched = rollout.rollout_episodes(rollout.Greedy(agent_cfg, agent), params, key, 3)
    policy = uavpath.load_policy(straight)
    assert policy.recurrent and policy.init_state(2).shape == (2, 8) and not policy.init_state(2).any()
    with pytest.raises(TypeError, match="step"):
        policy.numpy(np.zeros((1, 36), np.float32))
    reset_keys, _ = rollout.episode_keys(key, 3)
    for i in range(3):  # the Gymnasium-style loop of load_policy flies evaluate's episodes
        total, _ = fly(policy.step, policy.init_state(1), params, reset_keys[i])
        np.testing.assert_allclose(total, batched["return"][i], rtol=1e-4, atol=1e-4)
    # The memory matters: forgetting it at every step flies another episode.
    forgetful = lambda state, obs: policy.step(policy.init_state(1), obs)  # noqa: E731
    assert fly(forgetful, None, params, reset_keys[0])[0] != pytest.approx(batched["return"][0], abs=1e-4)
    with pytest.raises(UserError, match="shield"):
        evaluate.evaluate_run(straight, ["E0"], 2, shield=True)


def test_render_flies_the_recurrent_policy(straight, tmp_path, capsys):
    gif = tmp_path / "e0.gif"
    assert cli.main(["render", str(straight), "--gif", str(gif), "--max-steps", "4",
                     "--size", "160x120"]) == 0
    assert gif.stat().st_size > 0
    cfg, agent_cfg, agent, _ = evaluate.load_run(straight)
    policy = train.greedy_policy(agent_cfg, agent)
    assert isinstance(policy, render.Recurrent)
    params = core.make_params("E0", **cfg.env)
    key = jax.random.PRNGKey(3)
    k_reset = jax.random.split(key, 3)[0]  # render.rollout's reset key
    _, want = fly(uavpath.load_policy(straight).step, np.zeros((1, 8), np.float32), params, k_reset)
    for _ in range(2):  # the second episode starts from a zero state again
        episode = render.rollout(params, key, policy, 6)
        got = np.stack([np.asarray(s.pos) for s in episode.states])
        np.testing.assert_allclose(got, want[: len(got)], atol=1e-4)


@pytest.mark.skipif(bool(MISSING), reason=f"the export extra is not installed (missing {MISSING})")
def test_export_carries_the_state_in_and_out(straight, tmp_path, capsys):
    onnx_path = tmp_path / "gru.onnx"
    assert cli.main(["export", str(straight), "--onnx", str(onnx_path)]) == 0
    assert "hidden (N, 8) -> action (N, 4), next_hidden (N, 8)" in capsys.readouterr().out
    manifest = json.loads(export.manifest_path(onnx_path).read_text())
    assert manifest["state"]["input"] == {"name": "hidden", "shape": ["N", 8], "dtype": "float32"}
    assert manifest["state"]["output"]["name"] == "next_hidden" and manifest["gru_size"] == 8
    assert manifest["check"]["steps"] == export.CHECK_STEPS
    import onnx

    graph = onnx.load(onnx_path).graph
    assert [v.name for v in graph.input] == ["observation", "hidden"]
    assert [v.name for v in graph.output] == ["action", "next_hidden"]
    # A Gymnasium loop flying the graph, its state fed back, takes the JAX policy's actions.
    policy = uavpath.load_policy(straight)
    session = __import__("onnxruntime").InferenceSession(str(onnx_path))
    env = gymnasium.make("uavpath/E0-v0", max_steps=30)
    obs, _ = env.reset(seed=0)
    hidden, state = np.zeros((1, 8), np.float32), policy.init_state(1)
    for _ in range(8):
        action, hidden = session.run(["action", "next_hidden"], {"observation": obs[None], "hidden": hidden})
        state, want = policy.step(state, obs[None])
        np.testing.assert_allclose(action, want, atol=1e-5)
        np.testing.assert_allclose(hidden, state, atol=1e-5)
        obs, _, terminated, truncated, _ = env.step(action[0])
        if terminated or truncated:
            break
    assert np.abs(hidden).max() > 0


def test_the_ppo_gru_preset_is_a_valid_run_config():
    cfg = train.RunConfig.from_toml(ROOT / "research" / "presets" / "ppo-gru.toml")
    base = train.RunConfig.from_toml(ROOT / "research" / "presets" / "ppo.toml")
    assert cfg.algo == "ppo-gru" and cfg.agent_config().gru_size > 0
    assert {k: v for k, v in cfg.agent.items() if k != "gru_size"} == base.agent
    assert (cfg.scenario, cfg.n_envs, cfg.env) == (base.scenario, base.n_envs, base.env)
