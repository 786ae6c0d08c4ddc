"""Training env-steps/s of ppo at 256, 1024 and 4096 envs beside sac-small's, in one run.

    nice python benchmarks/ppo_throughput.py [--envs 256,1024,4096] [--devices 1,2] [--chunks 5]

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
* ``ppo (uavpath train)``: ``preset_rate.py``'s measurement of ``ppo.toml`` itself (its mixture,
  1056 envs, one device, logs written), ``--cli-steps`` env steps.

Every figure is the median over its chunks, printed with its ratio to sac-small's and the load
average when it was measured (another process on a core slows every figure).
"""

from __future__ import annotations

import argparse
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

    from uavpath.agents import ppo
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
    print(json.dumps({"rates": rates, "env_steps": int(carry.t), "devices": ppo.device_count(envs),
                      "load": load()}))


def ppo_rate(envs: int, devices: int, chunks: int, scenario: str) -> dict:
    out = subprocess.run([sys.executable, __file__, "--worker", str(envs), str(devices), "--chunks",
                          str(chunks), "--scenario", scenario], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", default="256,1024,4096")
    ap.add_argument("--devices", default="1,2")
    ap.add_argument("--chunks", type=int, default=5)
    ap.add_argument("--scenario", default="E8")
    ap.add_argument("--sac-steps", type=int, default=44_000)
    ap.add_argument("--cli-steps", type=int, default=4 * 320 * 1056)
    ap.add_argument("--worker", nargs=2, type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(*args.worker, args.chunks, args.scenario)
        return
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
            r = ppo_rate(envs, devices, args.chunks, args.scenario)
            median = statistics.median(r["rates"])
            print(f"ppo {args.scenario} {envs:5d} envs, {r['devices']} device(s): {median:,.0f} env steps/s "
                  f"= {median / sac:.1f}x sac-small (median of {len(r['rates'])} chunks, {r['env_steps']} "
                  f"env steps; load average before {before}, after {r['load']})", flush=True)
    with tempfile.TemporaryDirectory() as work:
        before = load()
        cli = statistics.median(rates(PPO, args.cli_steps, Path(work)))
    print(f"ppo (uavpath train, ppo.toml, 1056 envs, 1 device): {cli:,.0f} env steps/s = {cli / sac:.1f}x "
          f"sac-small over {args.cli_steps} env steps (load average before: {before})", flush=True)


if __name__ == "__main__":
    main()
