"""``uavpath.load_policy``: the greedy policy of a run folder or of the shipped agent, jittable
and on numpy arrays, checked against a numpy forward pass of the stored weights."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from test_export import make_run, numpy_ppo_actor

import uavpath
from uavpath.experiments import evaluate, shipped
from uavpath.validate import UserError
from uavpath.world import env as core


def numpy_mlp(layers, obs: np.ndarray) -> np.ndarray:
    """ReLU hidden layers, linear output, in float64: the reference forward pass."""
    x = obs.astype(np.float64)
    for i, layer in enumerate(layers):
        x = x @ np.asarray(layer["w"], np.float64) + np.asarray(layer["b"], np.float64)
        if i < len(layers) - 1:
            x = np.maximum(x, 0.0)
    return x


def observations(params, n: int, seed: int = 0) -> np.ndarray:
    low, high = core.observation_bounds(params)
    return np.random.default_rng(seed).uniform(low, high, (n, low.size)).astype(np.float32)


def test_the_shipped_agent_flies_the_clipped_mean_of_its_normalised_observation():
    policy = uavpath.load_policy("best")
    best = shipped.load()
    assert best.manifest["algo"] == "ppo"
    assert policy.env == best.env == {"lidar_rate": True, "obs_position": True}
    obs = observations(core.make_params("E6", **policy.env), 64)
    with np.load(shipped.DIR / shipped.WEIGHTS) as npz:
        n = sum(k.endswith(".w") for k in npz.files)  # beside the layers: obs_mean, obs_var
        layers = [{"w": npz[f"layer{i}.w"], "b": npz[f"layer{i}.b"]} for i in range(n)]
        want = numpy_ppo_actor(layers, npz["obs_mean"], npz["obs_var"], obs)
    got = np.asarray(jax.jit(policy.jax)(obs))
    np.testing.assert_allclose(got, want, atol=1e-5)
    # jit of policy.jax folds the weights in as constants, policy.numpy takes them as
    # arguments: XLA may round the normalisation a float32 ulp apart (6e-7 measured).
    np.testing.assert_allclose(policy.numpy(obs), got, atol=2e-6)
    one = jax.vmap(policy.jax)(obs[:8, None, :])[:, 0]  # batched over a leading axis too
    np.testing.assert_allclose(np.asarray(one), got[:8], atol=1e-6)
    assert policy.numpy(obs[0]).shape == (4,) and policy.numpy(obs).dtype == np.float32


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_a_run_folder_flies_the_greedy_policy_evaluate_flies(tmp_path, algo):
    run = make_run(tmp_path / algo, algo, env={"lidar_rate": True})
    policy = uavpath.load_policy(run)
    assert policy.env == {"lidar_rate": True}
    obs = observations(core.make_params("E1", lidar_rate=True), 32)
    _, _, agent, _ = evaluate.load_run(run)
    out = numpy_mlp(agent.actor, obs)
    want = np.tanh(out[:, :4]) if algo == "sac" else np.tanh(out)  # TD3: tanh output layer
    np.testing.assert_allclose(policy.numpy(obs), want, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(jax.jit(policy.jax)(obs)), policy.numpy(obs))


def test_a_missing_run_folder_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="not a run folder"):
        uavpath.load_policy(tmp_path / "nothing")
