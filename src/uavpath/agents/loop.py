"""Training driver: one face for every learner, and the off-policy learners' jitted loop.

:func:`init_carry` and :func:`train_chunk` hand a config to its learner's own functions
(:mod:`uavpath.agents.learners`: ``ppo`` and ``ppo_gru`` bring their jitted iterations); the
off-policy learners (the TD3 family, SAC) register :func:`init_offpolicy` and
:func:`train_offpolicy`, a jitted ``lax.scan`` over environment steps with the env inside.

Per off-policy step (all ``n_envs`` environments advance together under ``vmap``):

1. act: uniform random in ``[−1, 1]`` for the first ``config.learning_starts`` environment
   steps, the exploring policy after;
2. auto-resetting env step;
3. store ``(obs, action, reward, obs, terminated)``: truncation bootstraps from
   the true last observation, termination does not;
4. from the step the policy takes over: sample → update → priority write-back,
   ``config.gradient_steps`` times (default one gradient update per vectorised step). Sample
   and write-back run at every step, the write-back masked before learning starts, so that
   only the update needs a ``lax.cond``. With ``config.n_step > 1`` each sampled transition
   is extended to an n-step return from the rows after it (:func:`replay.n_step`).

The whole training run is the :class:`Carry` pytree (agent parameters, optimiser states,
replay data with priorities, env states, keys, counters), ready to checkpoint.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from uavpath.agents import learners
from uavpath.agents import replay as replay_lib
from uavpath.agents.functional import FunctionalEnv

Array = jax.Array
Config = learners.Config
# Every learner's per-step records of a chunk, (steps, n_envs) each, beside its own metrics
STEP_RECORDS = ("reward", "terminated", "truncated", "episode_return", "episode_length")


class Carry(NamedTuple):
    agent: Any  # td3.TrainState | sac.TrainState
    replay: replay_lib.ReplayState
    env_state: Any  # leaves (n_envs, ...)
    obs: Array  # (n_envs, obs_size)
    key: Array
    t: Array  # () int32: environment steps taken, summed over environments
    episode_return: Array  # (n_envs,) running return of the current episodes
    episode_length: Array  # (n_envs,) int32


@functools.partial(jax.jit, static_argnames=("config", "n_envs"))
def init_carry(env: FunctionalEnv, config: Config, seed: int, n_envs: int = 1) -> Any:
    """A fresh run of ``config``'s learner (:func:`uavpath.agents.learners.of`) on ``n_envs``
    freshly reset environments, in one jitted call (eagerly, the vmapped reset alone dispatched
    thousands of operations one by one): its whole state, ready to train and checkpoint."""
    return learners.of(config).init_carry(env, config, seed, n_envs)


@functools.partial(jax.jit, static_argnames=("config", "steps", "info_keys"))
def train_chunk(
    env: FunctionalEnv, config: Config, carry: Any, steps: int, info_keys: tuple[str, ...] = (),
    teacher: Any = None,
) -> tuple[Any, dict[str, Array]]:
    """``steps`` vectorised environment steps of ``config``'s learner, as one jitted program;
    ``config``, ``steps`` and ``info_keys`` are static, ``env.params`` traced.

    Returns the new carry and the records, leading axis ``steps``: :data:`STEP_RECORDS`
    ``(steps, n_envs)`` (``episode_return`` NaN unless an episode ended at that step,
    ``episode_length`` 0 unless it ended), the ``info_keys`` entries of the env's info
    ``(steps, n_envs)`` and the learner's metrics (one row per step off-policy, NaN before
    learning starts; one per iteration for an on-policy learner). ``teacher`` labels a
    distilling learner's states (``Learner.distils``)."""
    return learners.of(config).train_chunk(env, config, carry, steps, info_keys, teacher)


def init_offpolicy(env: FunctionalEnv, config: Config, seed: int, n_envs: int = 1) -> Carry:
    """An off-policy learner's fresh :class:`Carry`: its agent (``module.init``), an empty
    replay and ``n_envs`` freshly reset environments (traced inside :func:`init_carry`)."""
    if env.privileged_size:
        raise ValueError(f"{type(config).__name__}: an off-policy critic reads no privileged state "
                         f"(this environment has {env.privileged_size} values of it)")
    k_agent, k_env, k_loop = jax.random.split(jax.random.PRNGKey(seed), 3)
    agent = learners.of(config).module.init(k_agent, config, env.obs_size, env.action_size)
    obs, env_state = env.batched_reset()(jax.random.split(k_env, n_envs), env.params)
    example = replay_lib.Transition(
        obs=obs[0],
        action=jnp.zeros(env.action_size, jnp.float32),
        reward=jnp.zeros((), jnp.float32),
        next_obs=obs[0],
        terminated=jnp.zeros((), bool),
    )
    return Carry(
        agent=agent,
        replay=replay_lib.make(config.replay).init(example),
        env_state=env_state,
        obs=obs,
        key=k_loop,
        t=jnp.zeros((), jnp.int32),
        episode_return=jnp.zeros(n_envs, jnp.float32),
        episode_length=jnp.zeros(n_envs, jnp.int32),
    )


def train_offpolicy(
    env: FunctionalEnv, config: Config, carry: Carry, steps: int, info_keys: tuple[str, ...] = (),
    teacher: Any = None,
) -> tuple[Carry, dict[str, Array]]:
    """``steps`` vectorised environment steps of an off-policy learner with learning, as one
    ``lax.scan`` (traced inside :func:`train_chunk`): its metrics are ``(steps,)``, NaN before
    learning starts."""
    if teacher is not None:
        raise ValueError("only ppo distils a teacher (agent.distill_steps)")
    algo = learners.of(config).module
    rb = replay_lib.make(config.replay)
    n_envs = carry.obs.shape[0]
    env_step = env.batched_step()

    # Sampling and the priority write-back run at every step (``where=learning`` makes the
    # write-back a no-op while waiting): only the update sits in the ``lax.cond``, because a
    # buffer inside it made XLA:CPU copy the sum tree twice per step.
    batch_shapes, _, weight_shapes = jax.eval_shape(
        lambda buffer, key: rb.sample(buffer, key, config.batch_size), carry.replay, carry.key
    )
    metric_shapes = jax.eval_shape(algo.update, carry.agent, batch_shapes, weight_shapes)[1]

    def wait(agent, batch, weights):
        del batch
        nan_metrics = jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), metric_shapes)
        return agent, nan_metrics, jnp.zeros_like(weights)

    def one_step(c: Carry, _):
        key, k_rand, k_act, k_env, k_learn = jax.random.split(c.key, 5)
        random_action = jax.random.uniform(k_rand, (n_envs, env.action_size), minval=-1.0, maxval=1.0)
        action = jnp.where(
            c.t < config.learning_starts,
            random_action,
            algo.act(c.agent, c.obs, k_act, explore=True),
        )
        obs, env_state, reward, terminated, truncated, info = env_step(
            jax.random.split(k_env, n_envs), c.env_state, action, env.params
        )
        buffer = rb.add(
            c.replay,
            replay_lib.Transition(c.obs, action, reward, info["final_obs"], terminated),
        )
        learning = c.t >= config.learning_starts
        agent, learned = c.agent, []
        # Unrolled rather than scanned: a buffer carried through a loop body is copied by
        # XLA:CPU, and gradient_steps is small.
        n = config.gradient_steps
        for k in [k_learn] if n == 1 else jax.random.split(k_learn, n):
            batch, idx, weights = rb.sample(buffer, k, config.batch_size)
            if config.n_step > 1:
                batch = replay_lib.n_step(buffer, batch, idx, config.n_step, config.gamma, n_envs)
            agent, metrics, td_abs = jax.lax.cond(learning, algo.update, wait, agent, batch, weights)
            buffer = rb.update(buffer, idx, td_abs, learning)
            learned.append(metrics)
        if len(learned) > 1:  # the step's record: the mean over its updates (NaN-skipping the actor's)
            metrics = jax.tree.map(lambda *m: jnp.nanmean(jnp.stack(m)), *learned)
        done = terminated | truncated
        ep_return = c.episode_return + reward
        ep_length = c.episode_length + 1
        record = {
            "reward": reward,
            "terminated": terminated,
            "truncated": truncated,
            "episode_return": jnp.where(done, ep_return, jnp.nan),
            "episode_length": jnp.where(done, ep_length, 0),
            **{k: info[k] for k in info_keys},
            **metrics,
        }
        c = Carry(
            agent=agent,
            replay=buffer,
            env_state=env_state,
            obs=obs,
            key=key,
            t=c.t + n_envs,
            episode_return=jnp.where(done, 0.0, ep_return),
            episode_length=jnp.where(done, 0, ep_length),
        )
        return c, record

    return jax.lax.scan(one_step, carry, length=steps)


def seed_axes(config: Config, carry: Any) -> Any:
    """``vmap`` axes of a carry of ``config``'s learner holding independent seeds: 0, except
    the shared counters.

    The step counters (``t``, the learner's ``step``, an off-policy replay's
    ``pos``/``size``/``added``) advance identically for every seed, so they stay unbatched
    (``None``). That keeps the ``lax.cond`` of the warm-up, of the policy delay and of DAgger's
    phase a real branch under ``vmap``; with batched predicates ``vmap`` turns each into a
    ``select`` that runs both sides every step.
    """
    axes = jax.tree.map(lambda _: 0, carry)
    shared = {"t": None, "agent": dataclasses.replace(axes.agent, step=None)}
    if not learners.of(config).on_policy:  # an on-policy carry has no replay
        shared["replay"] = axes.replay._replace(pos=None, size=None, added=None)
    return axes._replace(**shared)


def init_seeds(env: FunctionalEnv, config: Config, seeds: Sequence[int], n_envs: int = 1) -> Any:
    """Independent runs stacked on a leading seed axis, in the layout of :func:`seed_axes`.

    Seed ``i`` of the result equals ``init_carry(env, config, seeds[i], n_envs)``.
    """
    stacked = jax.vmap(lambda s: init_carry(env, config, s, n_envs))(jnp.asarray(seeds))
    axes = seed_axes(config, stacked)
    return jax.tree.map(lambda x, a: x if a == 0 else x[0], stacked, axes)


@functools.partial(jax.jit, static_argnames=("config", "steps", "info_keys"))
def train_chunk_seeds(
    env: FunctionalEnv, config: Config, carry: Any, steps: int, info_keys: tuple[str, ...] = ()
) -> tuple[Any, dict[str, Array]]:
    """:func:`train_chunk` for the seeds of an :func:`init_seeds` carry, vmapped in one program,
    for any learner.

    Records gain a seed axis after the step axis: ``(steps, n_seeds, ...)``. Each seed follows
    the trajectory it would follow alone (up to the reassociation of batched matmuls).
    """
    axes = seed_axes(config, carry)
    chunk = jax.vmap(
        lambda c: train_chunk(env, config, c, steps, info_keys), in_axes=(axes,), out_axes=(axes, 1)
    )
    return chunk(carry)


def finished_episodes(
    records: dict[str, np.ndarray], t0: int, n_envs: int, info_keys: Sequence[str] = ()
) -> dict[str, np.ndarray]:
    """The episodes that ended during one chunk, from its records (numpy, :func:`train_chunk`'s layout).

    ``t0`` is the carry's ``t`` before the chunk. In order of ending (step, then environment):
    ``episode_return``, ``episode_length``, ``episode_end`` (the environment step count at
    which it ended) and each ``info_keys`` value at its last step, each ``(episodes,)``.
    """
    step_idx, env_idx = np.nonzero(records["terminated"] | records["truncated"])
    return {
        "episode_return": records["episode_return"][step_idx, env_idx],
        "episode_length": records["episode_length"][step_idx, env_idx],
        "episode_end": t0 + (step_idx + 1) * n_envs,
        **{k: records[k][step_idx, env_idx] for k in info_keys},
    }


def train(
    env: FunctionalEnv,
    config: Config,
    total_steps: int,
    seed: int = 0,
    chunk: int = 1000,
    n_envs: int = 1,
    info_keys: Sequence[str] = (),
    carry: Carry | None = None,
    callback: Callable[[Carry, dict[str, np.ndarray]], None] | None = None,
) -> tuple[Carry, dict[str, np.ndarray]]:
    """Run ``ceil(total_steps / (chunk · n_envs))`` jitted chunks and collect finished episodes.

    ``carry`` resumes a run (``seed`` is then ignored); ``callback(carry, records)`` is called
    after every chunk with that chunk's records as numpy arrays. Returns the final carry and
    a history: for every finished episode, in order, the columns of :func:`finished_episodes`;
    plus ``metrics_step`` and the per-chunk NaN-mean of every learner metric
    (``critic_loss``, …), one value per chunk.
    """
    if carry is None:
        carry = init_carry(env, config, seed, n_envs)
    n_envs = carry.obs.shape[0]
    episodes: dict[str, list[np.ndarray]] = {}
    metrics: dict[str, list[float]] = {}
    for _ in range(math.ceil(total_steps / (chunk * n_envs))):
        t0 = int(carry.t)
        carry, records = train_chunk(env, config, carry, chunk, tuple(info_keys))
        records = jax.tree.map(np.asarray, records)
        if callback is not None:
            callback(carry, records)
        for k, v in finished_episodes(records, t0, n_envs, info_keys).items():
            episodes.setdefault(k, []).append(v)
        metrics.setdefault("metrics_step", []).append(int(carry.t))
        for k in records.keys() - {*STEP_RECORDS, *info_keys}:
            col = records[k]
            metrics.setdefault(k, []).append(float(np.nanmean(col)) if np.isfinite(col).any() else np.nan)
    history = {k: np.concatenate(v) for k, v in episodes.items()}
    history.update({k: np.asarray(v) for k, v in metrics.items()})
    return carry, history
