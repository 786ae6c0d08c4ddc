"""Fly many episodes of a policy at once and total them: the machinery of every test.

:func:`rollout` runs the episodes of one scenario together, up to ``BATCH`` at a time
(:func:`rollout_episodes`), in one jitted loop (finished episodes are frozen, not reset) that
stops as soon as every episode has ended. Episode ``i`` of a key has the same reset key however
many episodes run and however they are batched. :func:`oracle_episodes` flies the same episodes
with the planning oracle, or with the ``seen`` planner that knows only what its LIDAR has hit
(:mod:`uavpath.baselines.seen`), one at a time (:func:`oracle_flight`, which also gives each
step's transition). :func:`summarize` turns
per-episode totals into the paper's AR (mean episode return), LR (% of episodes that neither
reached the goal nor crashed: timeouts), CR (% crashed: collisions plus leaving the flight band, as the paper
has no separate outcome for the latter) and SR (% reached the goal), and beside them the
out-of-bounds rate on its own, the mean path length and steps to the goal of successful
episodes, and the mean over episodes of the minimum obstacle clearance.

Optionally (``q_bias=True``) the critic's value bias: the mean over visited states of
``Q(s_t, π(s_t)) − G_t``, with ``Q`` the estimate the algorithm's target uses (min, mean,
single critic; SAC's soft Q) and ``G_t = Σ_k γ^k r_{t+k}`` the discounted return actually
collected until the episode ended. Positive is overestimation. Episodes cut by the time limit
have truncated returns (biasing ``G`` low near their end); greedy evaluation rarely times out.
``Σ_t G_t`` is accumulated online as ``Σ_k r_k (1 − γ^{k+1}) / (1 − γ)`` (``k`` the step
index within the episode), so no trajectory is stored.

Users: :mod:`uavpath.experiments.evaluate` (held-out test worlds) and
:mod:`uavpath.experiments.validation` (validation worlds during training).
"""

from __future__ import annotations

import functools
import zlib
from dataclasses import dataclass, field
from typing import Any, TypedDict

import jax
import jax.numpy as jnp
import numpy as np

from uavpath import baselines
from uavpath.agents import learners
from uavpath.baselines import seen
from uavpath.world import env as core
from uavpath.world import lidar

BATCH = 2048  # episodes per jitted rollout: bounds memory for any episode count
MAX_EPISODES = 10**7  # per scenario and call: about 0.8 GB of keys and totals (memory_estimate)
CHUNK = 25  # steps between checks whether every episode has ended


def episode_keys(key: jax.Array, n_episodes: int) -> tuple[jax.Array, jax.Array]:
    """``(reset keys (n_episodes, 2), action key)`` of the episodes evaluated with ``key``."""
    k_reset, k_act = jax.random.split(key)
    return jax.random.split(k_reset, n_episodes), k_act


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Greedy:
    """A learner's deterministic policy π(s) (``explore=False``) as a rollout policy, with the
    critic estimate its target uses (:func:`rollout`'s ``q_bias``).

    A recurrent learner's (:mod:`uavpath.agents.ppo_gru`) has memory: it acts by :meth:`step`
    from :meth:`init_state` at each episode's start. Every policy has both, a feed-forward one
    with a state of size 0, so that one loop flies either."""

    config: Any = field(metadata={"static": True})
    agent: Any

    @property
    def recurrent(self) -> bool:
        """Whether the policy carries a hidden state from step to step."""
        return learners.of(self.config).recurrent

    def __call__(self, obs: jax.Array) -> jax.Array:
        """``obs (E, 36) -> action (E, 4)``; greedy acting draws no noise, so needs no key."""
        if self.recurrent:
            raise TypeError("a recurrent policy acts by step(state, obs), from init_state(n)")
        return learners.of(self.config).module.act(self.agent, obs, None, explore=False)

    def init_state(self, n: int) -> jax.Array:
        """The state of ``n`` episodes at their first step: ``(n, gru_size)`` zeros, ``(n, 0)``
        without memory."""
        algo = learners.of(self.config).module
        return algo.init_hidden(self.config, n) if self.recurrent else jnp.zeros((n, 0))

    def step(self, state: jax.Array, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(state (E, S), obs (E, 36)) -> (state', action (E, 4))``."""
        if self.recurrent:
            return learners.of(self.config).module.act(self.agent, state, obs, None, explore=False)
        return state, self(obs)

    def q_value(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        return learners.of(self.config).module.q_value(self.agent, obs, action)


@functools.partial(jax.jit, static_argnames="config")
def greedy_action(config, agent, obs: jax.Array) -> jax.Array:
    """The deterministic policy's action for one observation (36,)."""
    return learners.of(config).module.act(agent, obs[None], jax.random.PRNGKey(0), explore=False)[0]


def greedy_policy(agent_cfg, agent):
    """A ``render.rollout`` policy ``(obs, rng) -> action`` flying the trained agent; a
    ``render.Recurrent`` one for a recurrent agent (its memory reset at each episode's start)."""
    greedy = Greedy(agent_cfg, agent)
    if greedy.recurrent:
        from uavpath.world import render

        return render.jitted(greedy)
    return lambda obs, rng: np.asarray(greedy_action(agent_cfg, agent, obs))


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
    learner or a jittable baseline of :mod:`uavpath.baselines`; a recurrent :class:`Greedy`
    flies by ``step``, from ``init_state`` at every episode's first step.
    Steps in chunks of ``CHUNK`` and stops after the chunk in which the last episode ended
    (at most ``max_steps`` steps: the time limit ends every episode): finished episodes are
    frozen, so the totals equal those of a scan over all ``max_steps`` steps.
    With ``q_bias`` (a :class:`Greedy` policy only), also ``q_sum`` (Σ_t Q(s_t, π(s_t))) and
    ``return_sum`` (Σ_t G_t).
    """
    obs, states = jax.vmap(core.reset, in_axes=(0, None))(reset_keys, params)
    v_step = jax.vmap(core.step, in_axes=(None, 0, 0, None))

    recurrent = getattr(policy, "recurrent", False)

    def body(carry, _):
        obs, states, memory, acc = carry
        if recurrent:
            memory, action = policy.step(memory, obs)
        else:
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
        return (keep(obs2, obs), jax.tree.map(keep, states2, states), memory, new), None

    def chunk(carry):
        inner, steps = carry
        return jax.lax.scan(body, inner, length=CHUNK)[0], steps + CHUNK

    def running(carry):
        (*_, acc), steps = carry
        return (steps < params.max_steps) & ~jnp.all(acc["done"])

    n = reset_keys.shape[0]
    memory = policy.init_state(n) if recurrent else None  # an ended episode's is never read again
    (*_, acc), _ = jax.lax.while_loop(running, chunk, ((obs, states, memory, _totals(n, q_bias)), 0))
    return acc


def memory_estimate(n_episodes: int) -> int:
    """Rough bytes :func:`rollout_episodes` holds for ``n_episodes`` besides one batch: the reset
    keys (8 B each) and the per-episode totals (at most 36 B each), twice while they are joined."""
    return n_episodes * (8 + 2 * 36)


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
              params: core.EnvParams) -> tuple[jax.Array, core.EnvState, jax.Array, jax.Array, dict]:
    """One step of one episode and its totals ``acc`` (each (1,)), as :func:`rollout` adds them:
    ``(next_obs, state, reward, terminated, acc)``."""
    obs, state, reward, term, trunc, info = core.step(k_act, state, action, params)
    one = lambda x: jnp.asarray(x)[None]  # noqa: E731
    acc = _add_step(acc, one(reward), one(term), one(trunc), jax.tree.map(one, info))
    return obs, state, reward, term, acc


_reset_one = jax.jit(core.reset)
_hits_one = jax.jit(lidar.hit_obstacle)
PLANNERS = ("oracle", "seen")  # the baselines that plan, flown one episode at a time


def oracle_flight(params: core.EnvParams, host: core.EnvParams, reset_key: jax.Array, k_act: jax.Array,
                  planner: str = "oracle"):
    """One episode flown by a planner of :data:`PLANNERS`, tracking its plan step by step
    (:func:`uavpath.baselines.track`). ``oracle`` plans once, from the reset state,
    knowing every obstacle (:func:`uavpath.baselines.plan`); ``seen`` plans around the
    obstacles its LIDAR has hit, at the reset and again after each step that adds one
    (:mod:`uavpath.baselines.seen`). ``host`` is ``params`` as numpy (the planner and controller
    read it often). Yields, per step, ``(obs, action, reward, next_obs, terminated, acc)``,
    ``acc`` the episode's totals so far (each (1,)) as :func:`rollout` gives them; the last
    step is the one that ends the episode."""
    if planner not in PLANNERS:
        raise ValueError(f"unknown planner {planner!r}: use one of {', '.join(PLANNERS)}")
    obs, state = _reset_one(reset_key, params)
    now = jax.device_get(state)
    if planner == "seen":
        memory = seen.start(host, now, jax.device_get(_hits_one(state, params)))
        plan = memory.plan
    else:
        plan = baselines.plan(host, now)
    acc = _totals(1, False)
    while not bool(acc["done"][0]):
        action = baselines.track(plan, now, host, face=planner == "seen")
        next_obs, state, reward, term, acc = _step_one(state, action, acc, k_act, params)
        yield obs, action, reward, next_obs, term, acc
        obs, now = next_obs, jax.device_get(state)
        if planner == "seen" and not bool(acc["done"][0]):
            memory = seen.remember(memory, host, now, jax.device_get(_hits_one(state, params)))
            plan = memory.plan


def oracle_episodes(params: core.EnvParams, key: jax.Array, n_episodes: int,
                    on_batch=None, planner: str = "oracle") -> dict[str, np.ndarray]:
    """The episodes of :func:`rollout_episodes` (the same reset keys) flown by ``planner``
    (:func:`oracle_flight`), one at a time. Per-episode totals as :func:`rollout` gives them;
    ``on_batch(done)`` after each episode."""
    reset_keys, k_act = episode_keys(key, n_episodes)
    host = jax.device_get(params)
    parts = []
    for i in range(n_episodes):
        *_, last_step = oracle_flight(params, host, reset_keys[i], k_act, planner)
        parts.append(jax.device_get(last_step[-1]))  # the episode's totals after its last step
        if on_batch is not None:
            on_batch(i + 1)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


class Summary(TypedDict):
    """What :func:`summarize` returns: rates in percent; ``None`` where no episode measures it."""

    episodes: int
    AR: float
    LR: float
    CR: float
    SR: float
    collision_rate: float
    out_of_bounds_rate: float
    mean_path_length: float | None
    mean_steps_to_goal: float | None
    mean_min_clearance: float | None


def summarize(acc: dict[str, np.ndarray]) -> Summary:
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


def scenario_key(eval_seed: int, name: str) -> jax.Array:
    """The key of scenario ``name``'s episodes for the base seed ``eval_seed``: it depends on the
    name, not on which other scenarios are flown with it (tests use the run's seed + 1 000 000,
    validation the seed + 2 000 000)."""
    return jax.random.fold_in(jax.random.PRNGKey(eval_seed), zlib.crc32(name.encode()))

