"""Training env-steps/s of ppo at 256, 1024 and 4096 envs beside sac-small's, in one run.

    nice python benchmarks/ppo_throughput.py [--envs 256,1024,4096] [--devices 1,2] [--chunks 5]
                                             [--peer vmap,batched]

* ``sac-small``: ``research/presets/preset_rate.py``'s measurement, a ``uavpath train`` process on
  ``research/presets/sac-small.toml`` (validation off) for ``--sac-steps`` env steps, the rates
  of its chunks from ``metrics.jsonl`` (the compiling first chunk left out).
* ``ppo``: per (envs, devices) a fresh child process that asks for ``devices`` CPU devices
  (:func:`uavpath.world.cpu.use_cores`; 2 splits the environments over both cores, see
  :mod:`uavpath.agents.ppo`), builds ``research/presets/ppo.toml``'s learner and observation on
  ``--scenario`` (one scenario: a mixture's groups do not split over devices) and times
  ``--chunks`` calls of ``ppo.train_chunk`` (the function ``uavpath train`` runs) of
  ``4096 / envs`` iterations each (131 072 env steps at the preset's 32-step rollouts) after two
  compiling ones.
* ``rejax``: the peer (rejax's jitted PPO, ``pip install uavpath[bench]``; skipped with a note
  where it is not installed), per envs a fresh one-device child process, at ppo's settings taken
  from the same preset (T = 32, 4 epochs, 8 minibatches, 64-64 tanh, Adam 3e-4, clip 0.2,
  gradient norm 0.5, no entropy bonus, observations normalised) on the same functional env,
  wrapped as a gymnax ``Environment`` (:func:`gymnax_env`). Timed like ppo: ``--chunks`` jitted
  ``lax.fori_loop`` s of rejax's ``train_iteration`` (the body of its ``train``, whose periodic
  evaluation is left out), as many iterations as ppo's chunk, after two compiling calls. Two rows:
  ``rejax`` as it runs any gymnax env (``vmap`` of the single-env autoresetting step, which
  samples a fresh layout for every env at every step and keeps the finished ones'), and
  ``rejax, batched step``, a subclass whose ``vmap_step`` is uavpath's batched step, the one
  ppo uses (resets only the finished envs): the learners compared on equal env cost.
* ``ppo (uavpath train)``: ``preset_rate.py``'s measurement of ``ppo.toml`` itself (its mixture,
  1056 envs, one device, logs written), ``--cli-steps`` env steps (0: not measured).

Every figure is the median over its chunks, printed with its ratio to sac-small's and the load
average when it was measured (another process on a core slows every figure).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
PRESETS = HERE.parent / "research" / "presets"
PPO, SAC = PRESETS / "ppo.toml", PRESETS / "sac-small.toml"
CHUNK_ENV_STEPS = 4096 * 32


def load() -> str:
    return "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def worker(envs: int, devices: int, chunks: int, scenario: str) -> None:
    """Print one JSON line: the env-steps/s of ``chunks`` timed ppo chunks."""
    from uavpath.world import cpu

    cpu.use_cores(devices)  # before JAX runs anything
    import jax

    from uavpath.agents import onpolicy, ppo
    from uavpath.experiments import train

    cfg = train.RunConfig.from_toml(PPO, n_envs=envs, scenario=scenario, validate_every=0)
    agent, env = cfg.agent_config(), train.make_env(cfg)
    steps = max(1, CHUNK_ENV_STEPS // (envs * agent.num_steps)) * agent.num_steps
    carry = ppo.init_carry(env, agent, 0, envs)
    for _ in range(2):  # compiles (the second call: for the carry as the first left it, split over devices)
        carry, _ = jax.block_until_ready(ppo.train_chunk(env, agent, carry, steps))
    rates = []
    for _ in range(chunks):
        wall = time.perf_counter()
        carry, records = jax.block_until_ready(ppo.train_chunk(env, agent, carry, steps))
        rates.append(steps * envs / (time.perf_counter() - wall))
    print(json.dumps({"rates": rates, "env_steps": int(carry.t), "devices": onpolicy.device_count(envs),
                      "load": load()}))


def gymnax_env(fenv):
    """A :class:`uavpath.agents.functional.FunctionalEnv` as a gymnax ``Environment``.

    ``step`` is the functional env's own autoresetting step, returned in the 5-tuple that gymnax
    < 1.0 and rejax 0.1 use (``done = terminated | truncated``; rejax bootstraps neither);
    ``default_params`` are the env's params. Actions lie in ``[−1, 1]^A``.
    """
    import jax.numpy as jnp  # noqa: PLC0415
    from gymnax.environments import environment, spaces  # noqa: PLC0415 (the bench extra)

    class UAVPath(environment.Environment):
        @property
        def default_params(self):
            return fenv.params

        def step(self, key, state, action, params=None):
            obs, state, reward, terminated, truncated, _ = fenv.step(key, state, action, params)
            return obs, state, reward, terminated | truncated, {}

        def reset(self, key, params=None):
            return fenv.reset(key, params)

        def observation_space(self, params):
            return spaces.Box(-jnp.inf, jnp.inf, (fenv.obs_size,))

        def action_space(self, params):
            return spaces.Box(-1.0, 1.0, (fenv.action_size,))

    return UAVPath()


def rejax_ppo(fenv, agent, envs: int, vector: bool):
    """rejax's PPO on ``fenv`` at the settings of ``agent`` (a :class:`uavpath.agents.ppo.PPOConfig`).

    ``vector``: step the envs with ``fenv.batched_step()`` instead of rejax's ``vmap`` of the
    single-env step (the same transitions, see tests/test_peer_adapter.py; only the finished envs reset).
    """
    import rejax  # noqa: PLC0415 (the bench extra)

    batched = fenv.batched_step()

    class BatchedPPO(rejax.PPO):
        @property
        def vmap_step(self):
            def step(keys, states, actions, params):
                obs, states, reward, terminated, truncated, _ = batched(keys, states, actions, params)
                return obs, states, reward, terminated | truncated, {}
            return step

    return (BatchedPPO if vector else rejax.PPO).create(
        env=gymnax_env(fenv), env_params=fenv.params, num_envs=envs, num_steps=agent.num_steps,
        num_epochs=agent.update_epochs, num_minibatches=agent.num_minibatches,
        learning_rate=agent.learning_rate, gamma=agent.gamma, gae_lambda=agent.gae_lambda,
        clip_eps=agent.clip_coef, vf_coef=agent.vf_coef, ent_coef=agent.ent_coef,
        max_grad_norm=agent.max_grad_norm, normalize_observations=True, skip_initial_evaluation=True,
        agent_kwargs={"activation": "tanh", "hidden_layer_sizes": agent.hidden})


def peer_worker(envs: int, vector: int, chunks: int, scenario: str) -> None:
    """Print one JSON line: the env-steps/s of ``chunks`` timed rejax PPO chunks."""
    from uavpath.world import cpu

    cpu.use_cores(1)
    import jax

    from uavpath.experiments import train

    cfg = train.RunConfig.from_toml(PPO, n_envs=envs, scenario=scenario, validate_every=0)
    agent = cfg.agent_config()
    algo = rejax_ppo(train.make_env(cfg), agent, envs, bool(vector))
    iterations = max(1, CHUNK_ENV_STEPS // (envs * agent.num_steps))
    chunk = jax.jit(lambda ts: jax.lax.fori_loop(0, iterations, lambda _, ts: algo.train_iteration(ts), ts))
    ts = algo.init_state(jax.random.PRNGKey(0))
    for _ in range(2):
        ts = jax.block_until_ready(chunk(ts))
    rates = []
    for _ in range(chunks):
        wall = time.perf_counter()
        ts = jax.block_until_ready(chunk(ts))
        rates.append(iterations * agent.num_steps * envs / (time.perf_counter() - wall))
    print(json.dumps({"rates": rates, "env_steps": int(ts.global_step), "devices": 1, "load": load()}))


def child_rate(flag: str, envs: int, second: int, chunks: int, scenario: str) -> dict:
    out = subprocess.run([sys.executable, __file__, flag, str(envs), str(second), "--chunks",
                          str(chunks), "--scenario", scenario], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def peer_installed() -> bool:
    return importlib.util.find_spec("rejax") is not None


def report(what: str, r: dict, sac: float, before: str) -> None:
    median = statistics.median(r["rates"])
    print(f"{what}: {median:,.0f} env steps/s = {median / sac:.1f}x sac-small (median of {len(r['rates'])} "
          f"chunks, {r['env_steps']} env steps; load average before {before}, after {r['load']})", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", default="256,1024,4096")
    ap.add_argument("--devices", default="1,2")
    ap.add_argument("--chunks", type=int, default=5)
    ap.add_argument("--scenario", default="E8")
    ap.add_argument("--sac-steps", type=int, default=44_000)
    ap.add_argument("--cli-steps", type=int, default=4 * 320 * 1056)
    ap.add_argument("--peer", default="vmap,batched", help="rejax's rows: vmap, batched, both or none ('')")
    ap.add_argument("--worker", nargs=2, type=int, help=argparse.SUPPRESS)
    ap.add_argument("--peer-worker", nargs=2, type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(*args.worker, args.chunks, args.scenario)
        return
    if args.peer_worker:
        peer_worker(*args.peer_worker, args.chunks, args.scenario)
        return
    peers = [p for p in args.peer.split(",") if p]
    if peers and not peer_installed():
        print("rejax is not installed (pip install 'uavpath[bench]'): no peer rows", flush=True)
        peers = []
    sys.path.insert(0, str(PRESETS))
    from preset_rate import rates  # noqa: PLC0415 (a sibling script, not a package)

    print(f"{os.cpu_count()} cores; python {sys.version.split()[0]}", flush=True)
    with tempfile.TemporaryDirectory() as work:
        before = load()
        sac = statistics.median(rates(SAC, args.sac_steps, Path(work)))
    print(f"sac-small (uavpath train, 11 envs): {sac:,.0f} env steps/s over {args.sac_steps} env steps "
          f"(load average before: {before})", flush=True)
    for envs in (int(n) for n in args.envs.split(",")):
        for devices in (int(d) for d in args.devices.split(",")):
            before = load()
            r = child_rate("--worker", envs, devices, args.chunks, args.scenario)
            report(f"ppo {args.scenario} {envs:5d} envs, {r['devices']} device(s)", r, sac, before)
        for peer in peers:
            before = load()
            r = child_rate("--peer-worker", envs, int(peer == "batched"), args.chunks, args.scenario)
            name = "rejax" + (", batched step" if peer == "batched" else "")
            report(f"{name} {args.scenario} {envs:5d} envs, 1 device(s)", r, sac, before)
    if not args.cli_steps:
        return
    with tempfile.TemporaryDirectory() as work:
        before = load()
        cli = statistics.median(rates(PPO, args.cli_steps, Path(work)))
    print(f"ppo (uavpath train, ppo.toml, 1056 envs, 1 device): {cli:,.0f} env steps/s = {cli / sac:.1f}x "
          f"sac-small over {args.cli_steps} env steps (load average before: {before})", flush=True)


if __name__ == "__main__":
    main()
