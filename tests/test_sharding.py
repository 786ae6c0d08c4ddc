"""Splitting environments over devices changes no result (run in a 2-device subprocess)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import jax
import pytest

from uavpath.world import cpu, sharding

SCRIPT = textwrap.dedent(
    """
    import jax, numpy as np, pytest
    from uavpath.world import cpu, sharding
    assert cpu.use_cores(2) == 2
    import jax.numpy as jnp
    from uavpath.world import env
    from uavpath.world.gym_env import UAVPathVectorEnv

    params = env.make_params("E6", max_steps=40)
    n = 12

    def rollout(keys, params):
        _, s = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

        def body(s, t):
            k = jax.vmap(lambda k: jax.random.fold_in(k, t))(keys)
            a = jax.vmap(lambda k: jax.random.uniform(k, (4,), minval=-1, maxval=1))(k)
            o, s, r, te, tr, _ = env.vector_autoreset_step(k, s, a, params)
            return s, (o, r, te | tr, s.obstacle_xy)

        _, out = jax.lax.scan(body, s, jnp.arange(60))
        return jax.tree.map(lambda x: jnp.moveaxis(x, 0, 1), out)  # env axis first

    keys = jax.random.split(jax.random.PRNGKey(0), n)
    one = jax.jit(rollout)(keys, params)
    two = jax.jit(sharding.split_envs(rollout, n, replicated=(1,)))(keys, params)
    assert len(two[0].sharding.device_set) == 2
    assert int(np.asarray(one[2]).sum()) > 5  # episodes ended and layouts were resampled
    for a, b in zip(one, two, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-4)

    assert sharding.device_share(12) == 2 and sharding.device_share(7) == 1
    assert sharding.device_share(12, devices=1) == 1
    with pytest.raises(ValueError, match="devices"):
        sharding.device_share(12, devices=3)
    with pytest.raises(RuntimeError, match="already started with 2 CPU"):
        cpu.use_cores(1)
    assert cpu.use_cores(2) == 2  # asking again for what it has is fine

    # The vector env steps the same worlds on 1 and on 2 devices.
    outs = []
    for d in (1, 2):
        venv = UAVPathVectorEnv(8, "E4", devices=d)
        assert venv.devices == d
        obs, _ = venv.reset(seed=3)
        rows = [obs]
        for t in range(30):
            obs, reward, term, trunc, info = venv.step(np.full((8, 4), 0.6, np.float32))
            rows += [obs, reward[:, None], info["final_obs"]]
        outs.append(np.concatenate(rows, axis=1))
    np.testing.assert_allclose(outs[0], outs[1], rtol=1e-5, atol=1e-4)
    print("OK")
    """
)


@pytest.mark.slow
def test_split_envs_equals_one_device():
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("OK"), proc.stderr[-3000:]


DISPATCH = {
    # Creating an adapter before JAX starts makes dispatch synchronous ...
    "fresh": """
        from uavpath.world.gym_env import UAVPathEnv
        UAVPathEnv("E1")
        assert not jax.config.read("jax_cpu_enable_async_dispatch")
        cpu.synchronous_dispatch()  # already so: fine
    """,
    # ... but not once JAX has started ...
    "started": """
        jax.devices()
        from uavpath.world.gym_env import UAVPathVectorEnv
        UAVPathVectorEnv(2, "E1")
        assert jax.config.read("jax_cpu_enable_async_dispatch")
        assert not cpu.prefer_synchronous_dispatch()
        with pytest.raises(RuntimeError, match="already started with asynchronous dispatch"):
            cpu.synchronous_dispatch()
    """,
    # ... nor when the user chose with JAX's own variable.
    "chosen": """
        import os
        os.environ["JAX_CPU_ENABLE_ASYNC_DISPATCH"] = "1"
        from uavpath.world.gym_env import UAVPathVectorEnv
        UAVPathVectorEnv(2, "E1")
        assert jax.config.read("jax_cpu_enable_async_dispatch")
    """,
}


@pytest.mark.parametrize("case", sorted(DISPATCH))
def test_adapters_prefer_synchronous_dispatch(case):
    head = "import jax, pytest\nfrom uavpath.world import cpu\n"
    script = head + textwrap.dedent(DISPATCH[case]) + "print('OK')"
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("OK"), proc.stderr[-3000:]


def test_one_device_is_a_no_op():
    jax.devices()  # the backend runs: its device count is fixed from here on
    have = jax.local_device_count()
    assert cpu.use_cores(have) == have
    fn = lambda x: x  # noqa: E731
    if have == 1:
        assert sharding.split_envs(fn, 8) is fn
        with pytest.raises(RuntimeError, match="already started"):
            cpu.use_cores(have + 1)


@pytest.mark.parametrize("bad", [0, -2, 1.5, True])
def test_use_cores_rejects_bad_counts(bad):
    with pytest.raises(ValueError, match="positive integer"):
        cpu.use_cores(bad)
