"""The functional-environment layer the learners train on: a mixture of scenarios."""

import jax
import numpy as np
import pytest

from uavpath.agents import functional


def _batched(env, keys, actions):
    obs, states = jax.jit(env.batched_reset())(keys, env.params)
    out = jax.jit(env.batched_step())(keys, states, actions, env.params)
    return obs, out


@pytest.mark.slow
def test_a_mixture_steps_each_group_exactly_as_alone():
    e1, e8 = functional.uavpath_env("E1"), functional.uavpath_env("E8")
    mix = functional.mixture([e1, e8], [3, 2])
    assert (mix.obs_size, mix.action_size) == (36, 4)
    keys = jax.random.split(jax.random.PRNGKey(0), 5)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (5, 4), minval=-1, maxval=1)
    obs, (obs2, states, reward, term, trunc, info) = _batched(mix, keys, actions)
    alone = [_batched(e1, keys[:3], actions[:3]), _batched(e8, keys[3:], actions[3:])]
    np.testing.assert_array_equal(np.asarray(obs), np.concatenate([np.asarray(a[0]) for a in alone]))
    for i, (got, want) in enumerate(((obs2, 0), (reward, 2), (term, 3), (trunc, 4))):
        want = np.concatenate([np.asarray(a[1][want]) for a in alone])
        np.testing.assert_array_equal(np.asarray(got), want, err_msg=str(i))
    np.testing.assert_array_equal(np.asarray(info["final_obs"]),
                                  np.concatenate([np.asarray(a[1][5]["final_obs"]) for a in alone]))
    assert states[0].obstacle_xy.shape == (3, 5, 2) and states[1].obstacle_xy.shape == (2, 10, 2)


def test_a_mixture_refuses_what_does_not_fit():
    e1 = functional.uavpath_env("E1")
    with pytest.raises(ValueError, match="one count >= 1 per environment"):
        functional.mixture([e1], [0])
    with pytest.raises(ValueError, match="share observation and action sizes"):
        functional.mixture([e1, functional.uavpath_env("E6", lidar_rate=True)], [1, 1])
    mix = functional.mixture([e1, functional.uavpath_env("E2")], [1, 1])
    with pytest.raises(ValueError, match="needs 2 along the env axis, got 3"):
        mix.batched_reset()(jax.random.split(jax.random.PRNGKey(0), 3), mix.params)
    with pytest.raises(TypeError, match="batched_reset"):
        mix.reset(jax.random.PRNGKey(0), mix.params)
    # Equal mixtures have equal static parts (so a jitted function compiles once for both).
    again = functional.mixture([e1, functional.uavpath_env("E2")], [1, 1])
    assert again.vector_step == mix.vector_step and hash(again.vector_reset) == hash(mix.vector_reset)
