"""Gymnasium faces: registration, env checkers (Gymnasium and Stable-Baselines3), vector env."""

from __future__ import annotations

import math
import re

import gymnasium
import jax
import jax.flatten_util
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import uavpath  # noqa: F401  (registers the environments)
from uavpath.world.gym_env import UAVPathEnv, UAVPathVectorEnv


@pytest.fixture(scope="module")
def e5():
    env = gymnasium.make("uavpath/E5-v0", render_mode="rgb_array")
    yield env
    env.close()


def test_all_scenarios_registered():
    for i in range(9):
        assert f"uavpath/E{i}-v0" in gymnasium.registry


def test_make_with_module_prefix_and_overrides():
    env = gymnasium.make("uavpath:uavpath/E1-v0", reward="paper", lidar_range=80.0)
    assert env.unwrapped.params.reward == "paper"
    assert float(env.unwrapped.params.lidar_range) == 80.0
    assert env.observation_space.shape == (36,) and env.action_space.shape == (4,)


@pytest.mark.slow
def test_gymnasium_env_checker(e5):
    check_env(e5.unwrapped, skip_render_check=False)


def test_gymnasium_env_checker_with_lidar_rates():
    env = gymnasium.make("uavpath/E6-v0", lidar_rate=True)
    assert env.observation_space.shape == (50,)
    check_env(env.unwrapped, skip_render_check=True)


def test_stable_baselines3_env_checker():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = UAVPathEnv("E2")
    sb3_checker.check_env(env, warn=True, skip_render_check=True)


def test_seeded_reset_is_reproducible(e5):
    a, _ = e5.reset(seed=11)
    traj_a = [e5.step(np.full(4, 0.3, np.float32))[0] for _ in range(5)]
    b, _ = e5.reset(seed=11)
    traj_b = [e5.step(np.full(4, 0.3, np.float32))[0] for _ in range(5)]
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(np.stack(traj_a), np.stack(traj_b))
    c, _ = e5.reset(seed=12)
    assert not np.array_equal(a, c)


def test_info_carries_outcome_and_terms(e5):
    e5.reset(seed=0)
    _, reward, terminated, truncated, info = e5.step(e5.action_space.sample())
    for key in ("success", "collision", "out_of_bounds", "timeout"):
        assert isinstance(info[key], bool)
    assert set(info["reward_terms"]) == {"step", "angle", "obstacle", "distance"}
    assert reward == pytest.approx(sum(info["reward_terms"].values()), abs=1e-5)


def test_episode_end_reports_is_success():
    env = UAVPathEnv("E0", max_steps=4)
    env.reset(seed=0)
    for _ in range(4):
        _, _, terminated, truncated, info = env.step(np.zeros(4, np.float32))
    assert truncated and not terminated and info["timeout"] and info["is_success"] is False


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.array([np.nan, 0, 0, 0], np.float32), "finite"),
        (np.array([0, np.inf, 0, 0], np.float32), "finite"),
        (np.zeros(3, np.float32), r"shape \(4,\)"),
        (np.zeros((1, 4), np.float32), r"shape \(4,\)"),
    ],
)
def test_bad_actions_raise_clear_errors(e5, bad, message):
    e5.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        e5.step(bad)


def test_out_of_range_actions_are_clipped():
    env = UAVPathEnv("E0")
    env.reset(seed=3)
    big = env.step(np.array([9.0, -9.0, 9.0, -9.0], np.float32))[0]
    env.reset(seed=3)
    one = env.step(np.array([1.0, -1.0, 1.0, -1.0], np.float32))[0]
    np.testing.assert_allclose(big, one)


def test_step_before_reset_fails():
    with pytest.raises(RuntimeError, match="reset"):
        UAVPathEnv("E0").step(np.zeros(4, np.float32))


def test_rgb_array_render(e5):
    e5.reset(seed=0)
    e5.step(np.zeros(4, np.float32))
    frame = e5.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 10


def test_make_vec_uses_one_vmapped_env():
    envs = gymnasium.make_vec("uavpath/E8-v0", num_envs=16, max_steps=6)
    assert isinstance(envs, UAVPathVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (16, 36) and envs.single_observation_space.contains(obs[0])
    ends = 0
    for _ in range(8):
        obs, reward, term, trunc, infos = envs.step(envs.action_space.sample())
        assert obs.shape == (16, 36) and reward.shape == (16,)
        done = term | trunc
        np.testing.assert_array_equal(infos["_final_obs"], done)
        flags = np.stack([infos[k] for k in ("success", "collision", "out_of_bounds", "timeout")])
        np.testing.assert_array_equal(flags.any(axis=0), done)
        ends += done.sum()
    assert ends >= 16  # every env timed out at least once (max_steps = 6) and was reset
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros((15, 4), np.float32))


@pytest.mark.slow
def test_vector_env_matches_single_env_on_first_episode():
    """Row i of the vector env follows the same dynamics as a single env from the same state."""
    envs = UAVPathVectorEnv(num_envs=3, scenario="E5")
    envs.reset(seed=5)
    single = UAVPathEnv("E5")
    single.reset(seed=0)
    state0 = jax.tree.map(lambda x: x[1], envs._states)
    single._flat = jax.flatten_util.ravel_pytree(state0)[0]
    actions = np.tile(np.array([0.4, -0.2, 0.1, 0.3], np.float32), (3, 1))
    for _ in range(5):
        obs_v, r_v, *_ = envs.step(actions)
        obs_s, r_s, *_ = single.step(actions[1])
        np.testing.assert_allclose(obs_v[1], obs_s, atol=1e-5)
        assert r_v[1] == pytest.approx(r_s, abs=1e-5)


def _largest_buffer(compiled_text: str) -> tuple[int, str]:
    """Bytes and text of the largest array of the entry computation of compiled HLO."""
    entry = compiled_text[compiled_text.index("\nENTRY") :]
    widths = {"f32": 4, "s32": 4, "u32": 4, "pred": 1}
    best = (0, "")
    for line in entry.splitlines()[1:]:
        if " = " not in line:
            continue
        result = line.split(" = ", 1)[1].split("(", 1)[0] if "(" in line else ""
        for dtype, dims in re.findall(r"\b(f32|s32|u32|pred)\[([\d,]*)\]", result):
            size = widths[dtype] * math.prod(int(d) for d in dims.split(",") if d)
            best = max(best, (size, line.strip()[:120]))
    return best


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["E1", "E4", "E5", "E8"])  # static, the most, half and all moving
def test_one_step_keeps_buffers_small(scenario):
    # XLA:CPU runs a program's kernels on the calling thread only while every buffer is at
    # most 512 bytes; beyond, it hands them to its thread pool, and one step costs ~3x more
    # on 2 cores (docs/environment.md, performance notes). The E5-E8 steps once had 600.
    env = UAVPathEnv(scenario)
    env.reset(seed=0)
    text = env._step_flat.lower(env._flat, np.zeros(4, np.float32)).compile().as_text()
    size, line = _largest_buffer(text)
    assert 0 < size <= 512, line
