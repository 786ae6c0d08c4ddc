"""ppo and ppo-gru with their environments split over two CPU devices (``shard_map``), in a
fresh process that asks XLA for two devices: each learner trains, a DAgger chunk replicates
its teacher, the carry stays split and the step records come back whole."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

SCRIPT = """
import json
from uavpath.world import cpu
cpu.use_cores(2)
import dataclasses, jax, numpy as np
from uavpath.agents import functional, onpolicy, ppo, ppo_gru

env = functional.uavpath_env("E1", max_steps=20, critic_obstacles=2)
out = {"devices": onpolicy.device_count(8)}
config = ppo.PPOConfig(num_steps=4, num_minibatches=2, update_epochs=1, hidden=(8,))
teacher = ppo.init(jax.random.PRNGKey(1), config, env.obs_size + env.privileged_size, env.action_size)
dagger = dataclasses.replace(config, distill_steps=32)
for name, cfg, t in (("ppo", config, None), ("dagger", dagger, teacher)):
    carry = ppo.init_carry(env, cfg, 0, 8)
    carry, rec = ppo.train_chunk(env, cfg, carry, 8, teacher=t)
    out[name] = {"t": int(carry.t), "reward": list(rec["reward"].shape),
                 "obs_devices": len(carry.obs.devices()),
                 "finite": bool(np.isfinite(rec["value_loss"]).all()),
                 "distill": [bool(np.isfinite(d)) for d in rec["distill_loss"]] if t is not None else None}
plain = functional.uavpath_env("E1", max_steps=20)
gcfg = ppo_gru.PPOGRUConfig(num_steps=4, num_minibatches=2, update_epochs=1, hidden=(8,), gru_size=4)
carry = ppo_gru.init_carry(plain, gcfg, 0, 8)
carry, rec = ppo_gru.train_chunk(plain, gcfg, carry, 8)
out["gru"] = {"t": int(carry.t), "reward": list(rec["reward"].shape), "hidden": list(carry.hidden.shape),
              "finite": bool(np.isfinite(rec["value_loss"]).all())}
print(json.dumps(out))
"""


@pytest.mark.slow
def test_ppo_dagger_and_ppo_gru_train_split_over_two_devices():
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600,
                          check=True)
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["devices"] == 2
    for name in ("ppo", "dagger"):  # 2 iterations of 4 steps x 8 envs; records (steps, envs)
        assert out[name]["t"] == 64 and out[name]["reward"] == [8, 8] and out[name]["finite"]
        assert out[name]["obs_devices"] == 2  # the carry's env axis stays split
    assert out["dagger"]["distill"] == [True, False]  # DAgger below distill_steps = 32, then PPO
    assert out["gru"] == {"t": 64, "reward": [8, 8], "hidden": [8, 4], "finite": True}
