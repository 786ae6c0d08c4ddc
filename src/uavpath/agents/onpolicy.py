"""The on-policy skeleton that :mod:`~uavpath.agents.ppo` and :mod:`~uavpath.agents.ppo_gru`
share: their common config, the keys of an iteration, a fresh carry's environments, a rollout
step's records (:class:`Step`, :func:`step_record`), the update epochs of shuffled minibatches
(:func:`epochs`), and a chunk of whole iterations split over the local devices with its step
records flattened. Each learner brings only its network, its rollout and its minibatch split.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import Mesh, PartitionSpec

from uavpath.agents import networks
from uavpath.agents.functional import FunctionalEnv
from uavpath.agents.loop import STEP_RECORDS
from uavpath.agents.networks import check_hidden
from uavpath.validate import check_bool, check_int, check_number

Array = jax.Array
AXIS = "envs"  # the device axis of a split chunk


@dataclass(frozen=True)
class OnPolicyConfig:
    """The hyper-parameters ppo and its recurrent sibling (:mod:`uavpath.agents.ppo_gru`) share;
    CleanRL's names. A chunk of training is a whole number of iterations, each ``num_steps``
    vectorised steps, whose samples split into ``num_minibatches`` equal minibatches (checked
    where ``n_envs`` is known: ``batch_error``)."""

    num_steps: int = 50  # T: vectorised env steps per rollout (divides the default chunk, 1000)
    num_minibatches: int = 32  # equal minibatches each epoch splits the T · N samples into
    update_epochs: int = 4  # passes over each rollout's samples
    learning_rate: float = 3e-4  # Adam's, for the actor and the critic
    gamma: float = 0.99  # discount factor
    gae_lambda: float = 0.95  # λ of GAE (Schulman et al. 2016)
    clip_coef: float = 0.2  # ε of the surrogate (and of the value clip)
    clip_vloss: bool = True  # clip the value loss around the rollout's values, as the surrogate
    ent_coef: float = 0.0  # weight of the entropy bonus
    vf_coef: float = 0.5  # weight of the value loss
    max_grad_norm: float = 0.5  # global norm the gradients are clipped to
    reward_scale: float = 1.0  # the learner sees reward_scale · r (logs keep r)
    hidden: tuple[int, ...] = (64, 64)  # widths of the actor's and the critic's tanh layers

    def __post_init__(self) -> None:
        # Ranges: num_steps [1, 2^16]; num_minibatches [1, 2^20]; update_epochs [1, 1000];
        # learning_rate, max_grad_norm and reward_scale finite and > 0; gamma, gae_lambda [0, 1];
        # clip_coef (0, 10]; ent_coef, vf_coef [0, 1000]; hidden as the other learners'.
        if isinstance(self.hidden, list):
            object.__setattr__(self, "hidden", tuple(self.hidden))
        check_int(self.num_steps, "num_steps", 1, 2**16)
        check_int(self.num_minibatches, "num_minibatches", 1, 2**20)
        check_int(self.update_epochs, "update_epochs", 1, 1000)
        for name in ("learning_rate", "max_grad_norm", "reward_scale"):
            check_number(getattr(self, name), name, 0.0, math.inf, open_low=True)
        check_number(self.gamma, "gamma", 0.0, 1.0)
        check_number(self.gae_lambda, "gae_lambda", 0.0, 1.0)
        check_number(self.clip_coef, "clip_coef", 0.0, 10.0, open_low=True)
        check_number(self.ent_coef, "ent_coef", 0.0, 1000.0)
        check_number(self.vf_coef, "vf_coef", 0.0, 1000.0)
        check_bool(self.clip_vloss, "clip_vloss")
        check_hidden(self.hidden)


class Step(NamedTuple):
    """What one rollout step leaves for the update, each ``(N, ...)``."""

    x: Array  # the network's input: the normalised observation
    privileged: Array | None  # the critic's privileged rows (None without them)
    label: Array | None  # the teacher's greedy action (None without a teacher)
    u: Array  # the unclipped Gaussian sample
    log_prob: Array
    value: Array  # V of the state the step started in
    value_next: Array  # V of the state it ended in (an ended episode's true last one)
    reward: Array  # scaled
    terminated: Array
    done: Array


def step_record(reward: Array, terminated: Array, truncated: Array, info: dict[str, Array],
                info_keys: tuple[str, ...], episode_return: Array,
                episode_length: Array) -> tuple[dict[str, Array], Array, Array]:
    """One rollout step's records (:data:`~uavpath.agents.loop.STEP_RECORDS` and the
    ``info_keys`` entries, each ``(N,)``; an episode's return and length only where it ended,
    else NaN and 0) and the running return and length the next step starts from (zeros where
    an episode ended)."""
    done = terminated | truncated
    episode_return, episode_length = episode_return + reward, episode_length + 1
    record = {
        "reward": reward, "terminated": terminated, "truncated": truncated,
        "episode_return": jnp.where(done, episode_return, jnp.nan),
        "episode_length": jnp.where(done, episode_length, 0),
        **{k: info[k] for k in info_keys},
    }
    return record, jnp.where(done, 0.0, episode_return), jnp.where(done, 0, episode_length)


def epochs(grads_of, minibatches, params: Any, opt_state: Any, tx: optax.GradientTransformation,
           key: Array, update_epochs: int, axis_name: str | None) -> tuple[tuple[Any, Any], dict[str, Array]]:
    """``update_epochs`` passes over one rollout's samples: each shuffles them into minibatches
    (``minibatches(key)``, a pytree whose leading axis is the minibatches: the learner's split)
    and takes one optimiser step per minibatch with ``grads_of(params, minibatch) -> (grads,
    metrics)``, the gradients and metrics averaged over the devices under ``shard_map``
    (``axis_name``). Returns the new ``(params, opt_state)`` and the metrics
    ``(update_epochs, minibatches)``."""

    def minibatch_step(state, mb):
        params, opt_state = state
        grads, metrics = grads_of(params, mb)
        if axis_name is not None:
            grads, metrics = jax.lax.pmean((grads, metrics), axis_name)
        params, opt_state = networks.optimizer_step(tx, grads, opt_state, params)
        return (params, opt_state), metrics

    def epoch(state, k):
        return jax.lax.scan(minibatch_step, state, minibatches(k))

    return jax.lax.scan(epoch, (params, opt_state), jax.random.split(key, update_epochs))


def iteration_keys(key: Array, axis_name: str | None) -> tuple[Array, Array, Array]:
    """``(next carry key, rollout key, epochs key)`` split from a carry's ``key``; under
    ``shard_map`` (``axis_name``) each device folds in its index, so that every device draws
    its own environments' noise and its own shuffles."""
    key, k_roll, k_epochs = jax.random.split(key, 3)
    if axis_name is not None:
        k_roll = jax.random.fold_in(k_roll, jax.lax.axis_index(axis_name))
        k_epochs = jax.random.fold_in(k_epochs, jax.lax.axis_index(axis_name))
    return key, k_roll, k_epochs


def fresh_envs(env: FunctionalEnv, seed: int, n_envs: int) -> tuple[Array, dict[str, Any]]:
    """The agent's init key and a fresh carry's other fields: ``n_envs`` freshly reset
    environments (``env_state``, ``obs``), the loop's ``key``, ``t = 0`` and zero episode returns
    and lengths. The keys are split from ``PRNGKey(seed)`` as ``(agent, envs, loop)``."""
    k_agent, k_env, k_loop = jax.random.split(jax.random.PRNGKey(seed), 3)
    obs, env_state = env.batched_reset()(jax.random.split(k_env, n_envs), env.params)
    return k_agent, {"env_state": env_state, "obs": obs, "key": k_loop, "t": jnp.zeros((), jnp.int32),
                     "episode_return": jnp.zeros(n_envs, jnp.float32),
                     "episode_length": jnp.zeros(n_envs, jnp.int32)}


def device_count(n_envs: int) -> int:
    """How many devices a chunk of ``n_envs`` environments is split over: the most local
    devices that divide ``n_envs`` evenly."""
    return max(d for d in range(1, jax.local_device_count() + 1) if n_envs % d == 0)


def check_chunk(algo: str, config: OnPolicyConfig, steps: int, n_envs: int, batch_error) -> int:
    """How many devices a chunk of ``steps`` env steps of ``n_envs`` environments splits over
    (:func:`device_count`), after checking that it is whole iterations and that ``batch_error``
    (the learner's: ``(config, n) → reason or None``) accepts both ``n_envs`` and each device's
    share; a ``ValueError`` that names ``algo`` otherwise."""
    if steps % config.num_steps:
        raise ValueError(f"a {algo} chunk is whole iterations: steps must be a multiple of num_steps "
                         f"{config.num_steps}, got {steps}")
    devices = device_count(n_envs)
    for n, where in ((n_envs, ""), (n_envs // devices, f" (each of {devices} devices' share)")):
        if (why := batch_error(config, n)) is not None:
            raise ValueError(why + where)
    return devices


def flatten_steps(records: dict[str, Array], info_keys: tuple[str, ...]) -> dict[str, Array]:
    """A chunk's records with the step records' (iterations, T, N) axes merged into (steps, N);
    the per-iteration losses keep theirs."""
    step_keys = (*STEP_RECORDS, *info_keys)
    return {k: v.reshape(-1, *v.shape[2:]) if k in step_keys else v for k, v in records.items()}


def split_over_devices(one, carry, extra: tuple, info_keys: tuple[str, ...], devices: int):
    """``one(carry, *extra, axis_name=AXIS)`` over ``devices`` devices with ``shard_map``: the
    carry's env-axis leaves and the step records split, the carry's ``agent``, ``key`` and ``t``
    and every ``extra`` argument replicated. Shared by :mod:`ppo` and :mod:`ppo_gru`."""
    env_axis, whole = PartitionSpec(AXIS), PartitionSpec()
    carry_spec = type(carry)(*(
        jax.tree.map(lambda _, s=whole if name in ("agent", "key", "t") else env_axis: s, leaf)
        for name, leaf in zip(type(carry)._fields, carry, strict=True)))
    records = jax.eval_shape(one, carry, *extra)[1]
    step_keys = (*STEP_RECORDS, *info_keys)
    record_spec = {k: PartitionSpec(None, AXIS) if k in step_keys else whole for k in records}
    mesh = Mesh(np.asarray(jax.local_devices()[:devices]), (AXIS,))
    extra_spec = tuple(jax.tree.map(lambda _: whole, e) for e in extra)
    # check_vma off: the env's inner scans start from constant carries (see world.sharding).
    return jax.shard_map(lambda c, *e: one(c, *e, axis_name=AXIS), mesh=mesh,
                         in_specs=(carry_spec, *extra_spec), out_specs=(carry_spec, record_spec),
                         check_vma=False)
