"""End-to-end learning: Gymnasium's PendulumFunctional (an env written elsewhere) and uavpath E0.

Small networks and short runs so that CI stays within minutes; a random Pendulum policy
scores about −1200 per 200-step episode.
"""

import dataclasses

import numpy as np
import pytest

from uavpath.agents import PRESETS, functional, loop


def small(preset, capacity, learning_starts):
    config = PRESETS[preset]
    replay = dataclasses.replace(config.replay, capacity=capacity)
    return dataclasses.replace(config, hidden=(64, 64), learning_starts=learning_starts, replay=replay)


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["td3", "itd3", "sac"])
def test_pendulum_learns(preset):
    """10k steps, run as 4000 and a resumed 6000 (the carry is the whole training state)."""
    pendulum = pytest.importorskip("gymnasium.envs.phys2d.pendulum", reason="needs flax")
    env = functional.from_gymnasium_funcenv(pendulum.PendulumFunctional(), max_episode_steps=200)
    config = small(preset, capacity=10_000, learning_starts=1000)
    carry, first = loop.train(env, config, total_steps=4000, seed=0, chunk=1000)
    carry, second = loop.train(env, config, total_steps=6000, chunk=1000, carry=carry)
    assert int(carry.t) == 10_000 and int(carry.replay.size) == 10_000
    np.testing.assert_array_equal(second["episode_end"], 4000 + 200 * np.arange(1, 31))
    returns = np.concatenate([first["episode_return"], second["episode_return"]])
    assert len(returns) == 50 and np.all(second["episode_length"] == 200)
    assert np.mean(returns[:5]) < -800  # random warm-up
    assert np.mean(returns[-5:]) > -400
    assert np.isnan(first["critic_loss"][0]) and np.isfinite(second["critic_loss"]).all()
    priority = np.asarray(carry.replay.priority)
    assert (priority.size > 0 and np.std(priority) > 0) == (config.replay.kind == "prioritized")


def test_uav_e0_returns_rise():
    env = functional.uavpath_env("E0", max_steps=200)
    config = small("td3", capacity=10_000, learning_starts=1000)
    _, history = loop.train(
        env, config, total_steps=5000, seed=0, chunk=1000, info_keys=("success", "collision")
    )
    returns = history["episode_return"]
    assert history["success"].dtype == bool and len(returns) == len(history["episode_end"])
    assert np.mean(returns[-5:]) > np.mean(returns[:10]) + 20.0
