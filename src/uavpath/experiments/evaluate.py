"""Test a trained policy the way section V-D does: deterministic actions, many episodes.

``uavpath evaluate RUN_DIR --scenarios E1,...,E8 --episodes 2000 [--json out.json]``

``uavpath evaluate --policy goal|reactive|oracle ... [--seed S]`` tests a baseline of
:mod:`uavpath.world.policies` the same way, on the worlds of a run of seed ``S``
(:func:`evaluate_policy`): the jittable ones in the same rollout as a learner, the oracle one
episode at a time on the same reset keys (:func:`oracle_episodes`).

The episodes of a scenario run together, up to ``BATCH`` at a time, in one jitted loop
(finished episodes are frozen, not reset) that stops as soon as every episode has ended, on
held-out seeds: layouts, starts and goals are drawn from keys that training never uses.
Episode ``i`` of a scenario has the same key however many episodes run and however they are
batched. Per scenario:

* the paper's AR (mean episode return), LR (% of episodes that neither reached the goal nor
  crashed: timeouts), CR (% crashed: collisions plus leaving the flight band, as the paper
  has no separate outcome for the latter) and SR (% reached the goal);
* beside them the out-of-bounds rate on its own, the mean path length and steps to the goal
  of successful episodes, and the mean over episodes of the minimum obstacle clearance;
* optionally the critic's value bias (``q_bias=True``): the mean over visited states of
  ``Q(s_t, π(s_t)) − G_t``, with ``Q`` the estimate the algorithm's target uses (min, mean,
  single critic; SAC's soft Q) and ``G_t = Σ_k γ^k r_{t+k}`` the discounted return actually
  collected until the episode ended. Positive is overestimation. Episodes cut by the time limit
  have truncated returns (biasing ``G`` low near their end); greedy evaluation rarely times out.
  ``Σ_t G_t`` is accumulated online as ``Σ_k r_k (1 − γ^{k+1}) / (1 − γ)`` (``k`` the step
  index within the episode), so no trajectory is stored.
"""

from __future__ import annotations

import contextlib
import functools
import json
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from uavpath import files
from uavpath.agents import loop
from uavpath.experiments import checkpoint, rundir
from uavpath.experiments.train import RunConfig, make_env
from uavpath.world import env as core
from uavpath.world import policies

EVAL_SEED_OFFSET = 1_000_000  # evaluation keys never coincide with training keys
BATCH = 2048  # episodes per jitted rollout: bounds memory for any episode count
CHUNK = 25  # steps between checks whether every episode has ended


def episode_keys(key: jax.Array, n_episodes: int) -> tuple[jax.Array, jax.Array]:
    """``(reset keys (n_episodes, 2), action key)`` of the episodes evaluated with ``key``."""
    k_reset, k_act = jax.random.split(key)
    return jax.random.split(k_reset, n_episodes), k_act


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Greedy:
    """A learner's deterministic policy π(s) (``explore=False``) as a rollout policy, with the
    critic estimate its target uses (:func:`rollout`'s ``q_bias``)."""

    config: Any = field(metadata={"static": True})
    agent: Any

    def __call__(self, obs: jax.Array) -> jax.Array:
        """``obs (E, 36) -> action (E, 4)``; greedy acting draws no noise, so needs no key."""
        return loop.algorithm(self.config).act(self.agent, obs, None, explore=False)

    def q_value(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        return loop.algorithm(self.config).q_value(self.agent, obs, action)


def _totals(n_episodes: int, q_bias: bool) -> dict[str, jax.Array]:
    """The per-episode totals of :func:`rollout` before the first step, each (E,)."""
    zeros = jnp.zeros(n_episodes)
    return {
        "return": zeros, "length": jnp.zeros(n_episodes, jnp.int32), "travelled": zeros,
        "min_clearance": jnp.full(n_episodes, jnp.inf), "success": zeros > 1, "collision": zeros > 1,
        "out_of_bounds": zeros > 1, "timeout": zeros > 1, "done": zeros > 1,
        **({"q_sum": zeros, "return_sum": zeros} if q_bias else {}),
    }


def _add_step(acc: dict[str, jax.Array], reward, terminated, truncated, info) -> dict[str, jax.Array]:
    """``acc`` after one step of the episodes that had not ended (later steps of ended ones
    add nothing)."""
    live = ~acc["done"]
    new = dict(acc)
    new["return"] = acc["return"] + jnp.where(live, reward, 0.0)
    new["length"] = acc["length"] + live
    new["travelled"] = acc["travelled"] + jnp.where(live, info["travelled"], 0.0)
    new["min_clearance"] = jnp.where(live, jnp.minimum(acc["min_clearance"], info["clearance"]),
                                     acc["min_clearance"])
    for k in ("success", "collision", "out_of_bounds", "timeout"):
        new[k] = acc[k] | (live & info[k])
    new["done"] = acc["done"] | terminated | truncated
    return new


@functools.partial(jax.jit, static_argnames=("q_bias",))
def rollout(policy, params: core.EnvParams, reset_keys: jax.Array, k_act: jax.Array,
            q_bias: bool = False) -> dict[str, jax.Array]:
    """Episodes of ``policy`` from ``reset_keys`` (E, 2), all at once; per-episode totals, each (E,).

    ``policy`` is a pytree callable ``obs (E, 36) -> action (E, 4)``: a :class:`Greedy`
    learner or a jittable baseline of :mod:`uavpath.world.policies`.
    Steps in chunks of ``CHUNK`` and stops after the chunk in which the last episode ended
    (at most ``max_steps`` steps: the time limit ends every episode): finished episodes are
    frozen, so the totals equal those of a scan over all ``max_steps`` steps.
    With ``q_bias`` (a :class:`Greedy` policy only), also ``q_sum`` (Σ_t Q(s_t, π(s_t))) and
    ``return_sum`` (Σ_t G_t).
    """
    obs, states = jax.vmap(core.reset, in_axes=(0, None))(reset_keys, params)
    v_step = jax.vmap(core.step, in_axes=(None, 0, 0, None))

    def body(carry, _):
        obs, states, acc = carry
        action = policy(obs)
        obs2, states2, reward, term, trunc, info = v_step(k_act, states, action, params)
        live = ~acc["done"]
        new = _add_step(acc, reward, term, trunc, info)
        if q_bias:
            gamma = policy.config.gamma
            q = policy.q_value(obs, action)
            discount_sum = (1.0 - gamma ** (acc["length"] + 1.0)) / (1.0 - gamma)
            new["q_sum"] = acc["q_sum"] + jnp.where(live, q, 0.0)
            new["return_sum"] = acc["return_sum"] + jnp.where(live, reward * discount_sum, 0.0)
        keep = lambda a, b: jnp.where(live.reshape(live.shape + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
        return (keep(obs2, obs), jax.tree.map(keep, states2, states), new), None

    def chunk(carry):
        inner, steps = carry
        return jax.lax.scan(body, inner, length=CHUNK)[0], steps + CHUNK

    def running(carry):
        (_, _, acc), steps = carry
        return (steps < params.max_steps) & ~jnp.all(acc["done"])

    init = _totals(reset_keys.shape[0], q_bias)
    (_, _, acc), _ = jax.lax.while_loop(running, chunk, ((obs, states, init), 0))
    return acc


def rollout_episodes(policy, params: core.EnvParams, key: jax.Array, n_episodes: int,
                     q_bias: bool = False, on_batch=None) -> dict[str, np.ndarray]:
    """``n_episodes`` episodes of ``policy`` (see :func:`rollout`) from ``key`` in batches of at
    most ``BATCH`` (the last one padded, so every batch has one compiled shape); per-episode
    totals as numpy arrays. ``on_batch(done)`` is called after each batch with the episodes
    finished so far."""
    reset_keys, k_act = episode_keys(key, n_episodes)
    size = min(n_episodes, BATCH)
    parts = []
    for start in range(0, n_episodes, size):
        keys = reset_keys[start : start + size]
        if keys.shape[0] < size:
            keys = jnp.concatenate([keys, jnp.broadcast_to(keys[-1:], (size - keys.shape[0], 2))])
        acc = jax.device_get(rollout(policy, params, keys, k_act, q_bias))
        parts.append({k: v[: n_episodes - start] for k, v in acc.items()})
        if on_batch is not None:
            on_batch(min(start + size, n_episodes))
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


@jax.jit
def _step_one(state: core.EnvState, action: jax.Array, acc: dict[str, jax.Array], k_act: jax.Array,
              params: core.EnvParams) -> tuple[core.EnvState, dict[str, jax.Array]]:
    """One step of one episode and its totals ``acc`` (each (1,)), as :func:`rollout` adds them."""
    _, state, reward, term, trunc, info = core.step(k_act, state, action, params)
    one = lambda x: jnp.asarray(x)[None]  # noqa: E731
    return state, _add_step(acc, one(reward), one(term), one(trunc), jax.tree.map(one, info))


_reset_one = jax.jit(core.reset)


def oracle_episodes(params: core.EnvParams, key: jax.Array, n_episodes: int,
                    on_batch=None) -> dict[str, np.ndarray]:
    """The episodes of :func:`rollout_episodes` (the same reset keys) flown by the oracle of
    :mod:`uavpath.world.policies`, one at a time: plan from the reset state, then track the
    plan step by step. Per-episode totals as :func:`rollout` gives them; ``on_batch(done)``
    after each episode."""
    reset_keys, k_act = episode_keys(key, n_episodes)
    host = jax.device_get(params)  # numpy leaves: the planner and controller read them often
    parts = []
    for i in range(n_episodes):
        _, state = _reset_one(reset_keys[i], params)
        plan = policies.plan(host, jax.device_get(state))
        acc = _totals(1, False)
        while not bool(acc["done"][0]):
            action = policies.track(plan, jax.device_get(state), host)
            state, acc = _step_one(state, action, acc, k_act, params)
        parts.append(jax.device_get(acc))
        if on_batch is not None:
            on_batch(i + 1)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def summarize(acc: dict[str, np.ndarray]) -> dict[str, float]:
    """Table 2–3 figures (percentages) and the extra measures from per-episode totals."""
    success = np.asarray(acc["success"])
    crashed = np.asarray(acc["collision"]) | np.asarray(acc["out_of_bounds"])
    n = len(success)
    clear = np.asarray(acc["min_clearance"])
    pct = lambda x: float(100.0 * np.mean(x))  # noqa: E731
    return {
        "episodes": n,
        "AR": float(np.mean(acc["return"])),
        "LR": pct(~success & ~crashed),
        "CR": pct(crashed),
        "SR": pct(success),
        "collision_rate": pct(acc["collision"]),
        "out_of_bounds_rate": pct(acc["out_of_bounds"]),
        "mean_path_length": float(np.mean(acc["travelled"][success])) if success.any() else None,
        "mean_steps_to_goal": float(np.mean(acc["length"][success])) if success.any() else None,
        # inf when a world has no obstacles
        "mean_min_clearance": float(np.mean(clear)) if np.isfinite(clear).all() else None,
    }


def summarize_q_bias(acc: dict[str, np.ndarray]) -> dict[str, float]:
    """Mean critic estimate, mean discounted return and their difference over visited states."""
    states = int(np.sum(acc["length"]))
    q_mean = float(np.sum(acc["q_sum"]) / states)
    return_mean = float(np.sum(acc["return_sum"]) / states)
    return {
        "states": states,
        "q_mean": q_mean,
        "return_mean": return_mean,
        "bias": q_mean - return_mean,
        "normalized_bias": (q_mean - return_mean) / max(abs(return_mean), 1e-8),
    }


def load_run(run_dir: str | Path):
    """``(RunConfig, agent config, agent, checkpoint metadata)`` of a run folder."""
    run_dir = Path(run_dir)
    cfg = RunConfig(**rundir.read_manifest(run_dir)["config"])
    agent_cfg = cfg.agent_config()
    # Only shapes and dtypes: a concrete carry would allocate the replay buffer and reset envs.
    template = jax.eval_shape(lambda: loop.init_carry(make_env(cfg), agent_cfg, cfg.seed, cfg.n_envs))
    path = checkpoint.latest(run_dir)
    if path is None:
        raise checkpoint.CheckpointError(f"{run_dir}: no checkpoint to evaluate")
    carry, meta = checkpoint.load(path, like=template)
    return cfg, agent_cfg, carry.agent, meta


def scenario_key(eval_seed: int, name: str) -> jax.Array:
    """The evaluation key of scenario ``name``: it depends on the name, not on which other
    scenarios are evaluated with it (``eval_seed`` is the run's seed + ``EVAL_SEED_OFFSET``)."""
    return jax.random.fold_in(jax.random.PRNGKey(eval_seed), zlib.crc32(name.encode()))


def evaluate_run(run_dir: str | Path, scenarios: list[str], episodes: int = 2000,
                 seed: int | None = None, q_bias: bool = False, progress: bool = False,
                 shield: bool = False) -> dict[str, Any]:
    """Evaluate the checkpointed policy of ``run_dir`` on each scenario.

    ``results["scenarios"][name]`` holds :func:`summarize`'s figures; with ``q_bias``,
    ``results["q_bias"][name]`` those of :func:`summarize_q_bias`. With ``progress``, a bar
    per scenario on stderr. With ``shield``, the policy flies behind the safety layer
    :func:`uavpath.world.policies.shield` (``results["shield"]`` says so) and no Q-value bias
    is measured (the critic did not choose the shield's actions).
    """
    q_bias = q_bias and not shield
    cfg, agent_cfg, agent, meta = load_run(run_dir)
    base = (cfg.seed if seed is None else seed) + EVAL_SEED_OFFSET
    results: dict[str, Any] = {
        "run": str(run_dir), "algo": cfg.algo, "trained_on": cfg.scenario,
        "env_steps_trained": meta.get("env_step"), "eval_seed": base, "shield": shield, "scenarios": {},
        **({"q_bias": {}} if q_bias else {}),
    }
    for name in scenarios:
        params = core.make_params(name, **cfg.env)
        with progress_bar(name, episodes, progress) as on_batch:
            policy = Greedy(agent_cfg, agent)
            if shield:
                policy = policies.shield(policy, params)
            acc = rollout_episodes(policy, params, scenario_key(base, name), episodes, q_bias, on_batch)
        results["scenarios"][name] = summarize(acc)
        if q_bias:
            results["q_bias"][name] = summarize_q_bias(acc)
    return results


def evaluate_policy(policy: str, scenarios: list[str], episodes: int = 2000, seed: int = 0,
                    progress: bool = False, env: dict[str, Any] | None = None) -> dict[str, Any]:
    """Evaluate the baseline ``policy`` (:data:`uavpath.world.policies.NAMES`) on each
    scenario, on the worlds :func:`evaluate_run` draws for a run of seed ``seed`` (with the
    EnvConfig overrides ``env``, as a run's ``env`` table).

    The results have :func:`evaluate_run`'s layout, with ``algo`` the policy's name and the
    training fields ``None``. ``oracle`` flies its episodes one at a time
    (:func:`oracle_episodes`); the others run batched in :func:`rollout`.
    """
    if policy not in policies.NAMES:
        raise ValueError(f"unknown policy {policy!r}: use one of {', '.join(policies.NAMES)}")
    base = seed + EVAL_SEED_OFFSET
    results: dict[str, Any] = {
        "run": None, "algo": policy, "trained_on": None, "env_steps_trained": None,
        "eval_seed": base, "shield": False, "scenarios": {},
    }
    for name in scenarios:
        params = core.make_params(name, **(env or {}))
        key = scenario_key(base, name)
        with progress_bar(name, episodes, progress) as on_batch:
            if policy == "oracle":
                acc = oracle_episodes(params, key, episodes, on_batch)
            else:
                acc = rollout_episodes(policies.make(policy, params), params, key, episodes,
                                       on_batch=on_batch)
        results["scenarios"][name] = summarize(acc)
    return results


@contextlib.contextmanager
def progress_bar(name: str, episodes: int, show: bool):
    """A callback for :func:`rollout_episodes` that advances a tqdm bar (or does nothing)."""
    if not show:
        yield None
        return
    from tqdm import tqdm

    with tqdm(total=episodes, desc=f"{name} (the first batch compiles)", unit="ep", leave=True) as bar:
        def on_batch(done: int) -> None:
            bar.set_description(name)
            bar.update(done - bar.n)

        yield on_batch


def table(results: dict[str, Any]) -> str:
    """Markdown in the layout of Tables 2–3 (one algorithm's four columns) plus the extras."""
    trained = ("(no training)" if results["trained_on"] is None else
               f"trained on {results['trained_on']} ({results['env_steps_trained']} env steps)")
    lines = [
        f"{results['algo']} {trained}, evaluation seed {results['eval_seed']}",
        "",
        "| Env | AR | LR(%) | CR(%) | SR(%) | OOB(%) | path (m) | steps to goal | min clearance (m) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    fmt = lambda v, d=2: "–" if v is None else f"{v:.{d}f}"  # noqa: E731
    for name, r in results["scenarios"].items():
        lines.append(
            f"| {name} | {r['AR']:.2f} | {r['LR']:.2f} | {r['CR']:.2f} | {r['SR']:.2f} | "
            f"{r['out_of_bounds_rate']:.2f} | {fmt(r['mean_path_length'], 1)} | "
            f"{fmt(r['mean_steps_to_goal'], 1)} | {fmt(r['mean_min_clearance'], 1)} |"
        )
    return "\n".join(lines)


def write_json(path: str | Path, results: dict[str, Any]) -> None:
    files.atomic_write_text(path, json.dumps(results, indent=2) + "\n")
