"""Recurrent PPO: a GRU actor-critic whose hidden state is carried through the rollouts.

The layout of PureJaxRL's ``ppo_rnn.py`` and CleanRL's ``ppo_atari_lstm.py`` on top of
:mod:`uavpath.agents.ppo`, whose observation statistics, GAE, losses, train state and
optimiser it reuses. The network reads the normalised observation ``x``:

    e_t = tanh-MLP(x_t)                       encoder, widths ``hidden``
    h_t = GRU(h_{t−1}, e_t)                   :func:`gru_cell`, ``gru_size`` units
    μ_t = W_μ h_t + b_μ,   V_t = W_V h_t + b_V    linear heads; state-independent log σ

(a trunk shared by actor and critic, as in both references), orthogonally initialised as
:mod:`~uavpath.agents.ppo` does (heads ×0.01 and ×1). ``h`` is zeros at the first step of
every episode. One :func:`update` is a whole iteration:

1. rollout: ``num_steps`` (T) steps of the ``n_envs`` (N) auto-resetting environments as in
   :func:`uavpath.agents.ppo.update`; the carry also holds each environment's hidden state
   (N, ``gru_size``), which the rollout starts from (``h₀``, kept for the epochs), advances at
   every step and sets to zeros where an episode ended;
2. GAE (:func:`uavpath.agents.ppo.gae`); a truncated episode is bootstrapped from
   ``V(GRU(h_t, e(final_obs)))``, its memory run on by one step over its true last observation;
3. ``update_epochs`` passes in which the N environments are shuffled and split into
   ``num_minibatches`` minibatches of whole sequences (PureJaxRL's ``ppo_rnn``: minibatches
   split over environments, not time), each replayed by :func:`unroll` from its stored ``h₀``
   with the rollout's episode starts, then :func:`uavpath.agents.ppo.loss` on the GRU's
   outputs (advantages normalised per minibatch, clipped surrogate and value loss, entropy).

The greedy action is ``clip(μ_t, −1, 1)`` (:func:`act`); acting takes and returns the hidden
state: ``(h, obs) → (h', action)``, ``h`` from :func:`init_hidden` at an episode's start.

With several JAX devices the environments split over them as ppo's do (``shard_map``, each
device's share of whole sequences into its minibatches, gradients and statistics averaged).
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from uavpath.agents import learners, networks, onpolicy, ppo
from uavpath.agents.functional import FunctionalEnv
from uavpath.agents.networks import MAX_WIDTH
from uavpath.validate import check_int

Array = jax.Array
SQRT2 = float(np.sqrt(2.0))


@dataclass(frozen=True)
class PPOGRUConfig(onpolicy.OnPolicyConfig):
    """:class:`~uavpath.agents.onpolicy.OnPolicyConfig`'s fields and ``gru_size``, ppo's sibling
    (DAgger's ``distill_steps`` is feed-forward ppo's own); ``hidden`` are the widths
    of the shared encoder's tanh layers, before the GRU, whose state the linear actor and critic
    heads read. ``n_envs`` must divide into ``num_minibatches`` equal minibatches of whole
    sequences (checked where it is known)."""

    gru_size: int = 128  # units of the GRU (its hidden state's size)

    def __post_init__(self) -> None:
        # Ranges: ppo's; gru_size [1, 2^16].
        super().__post_init__()
        check_int(self.gru_size, "gru_size", 1, MAX_WIDTH)


def batch_error(config: PPOGRUConfig, n_envs: int) -> str | None:
    """Why ``n_envs`` environments cannot train with ``config`` (None if they can)."""
    if n_envs % config.num_minibatches:
        return (f"n_envs = {n_envs} environments do not split into {config.num_minibatches} equal "
                f"minibatches of whole sequences (a recurrent minibatch is a set of environments): n_envs "
                f"must be a multiple of {config.num_minibatches}")
    return None


# ---------------------------------------------------------------------------------------
# The GRU and the network
# ---------------------------------------------------------------------------------------
def gru_init(key: Array, in_size: int, size: int) -> dict[str, Array]:
    """A GRU cell ``in_size → size``: ``wx (in_size, 3·size)`` (the reset gate's, update
    gate's and candidate's input weights side by side), ``wh (size, 2·size)`` (the gates'
    recurrent weights), ``uh (size, size)`` (the candidate's), ``b (3·size,)``. Every block
    orthogonal (gain 1), biases zero."""
    orth = jax.nn.initializers.orthogonal()
    k = jax.random.split(key, 6)
    return {
        "wx": jnp.concatenate([orth(k[i], (in_size, size)) for i in range(3)], axis=1),
        "wh": jnp.concatenate([orth(k[3 + i], (size, size)) for i in range(2)], axis=1),
        "uh": orth(k[5], (size, size)),
        "b": jnp.zeros(3 * size),
    }


def gru_cell(p: dict[str, Array], h: Array, x: Array) -> Array:
    """One step of the gated recurrent unit of Cho et al. (2014), eqs. (5)–(8), with biases:

        r  = σ(x W_r + h U_r + b_r)            reset gate
        z  = σ(x W_z + h U_z + b_z)            update gate
        h̃  = tanh(x W + (r ⊙ h) U + b)         candidate
        h' = z ⊙ h + (1 − z) ⊙ h̃

    ``[W_r W_z W] = wx``, ``[U_r U_z] = wh``, ``U = uh``, ``[b_r b_z b] = b`` (:func:`gru_init`).
    ``h (..., H), x (..., I) → h' (..., H)``.
    """
    return gru_recurrence(p, h, gru_inputs(p, x))


def gru_inputs(p: dict[str, Array], x: Array) -> Array:
    """The part of :func:`gru_cell` that reads only ``x``, ``x [W_r W_z W] + b``: ``(..., I) →
    (..., 3H)``. Computed for a whole sequence at once, outside the recurrence (as cuDNN does)."""
    return x @ p["wx"] + p["b"]


def gru_recurrence(p: dict[str, Array], h: Array, gx: Array) -> Array:
    """The rest of :func:`gru_cell` given ``gx = gru_inputs(p, x)``: ``(..., H), (..., 3H) → (..., H)``."""
    size = h.shape[-1]
    gates = jax.nn.sigmoid(gx[..., : 2 * size] + h @ p["wh"])
    r, z = gates[..., :size], gates[..., size:]
    candidate = jnp.tanh(gx[..., 2 * size :] + (r * h) @ p["uh"])
    return z * h + (1.0 - z) * candidate


def init_params(key: Array, config: PPOGRUConfig, obs_size: int, action_size: int) -> dict[str, Any]:
    """``{"encoder": tanh MLP obs → hidden, "gru": gru_size units, "actor": linear gru_size →
    action, "critic": linear gru_size → 1, "log_std": (A,) zeros}``."""
    k_enc, k_gru, k_actor, k_critic = jax.random.split(key, 4)
    return {
        "encoder": ppo.orthogonal_mlp_init(k_enc, (obs_size, *config.hidden), SQRT2),
        "gru": gru_init(k_gru, config.hidden[-1], config.gru_size),
        "actor": ppo.orthogonal_mlp_init(k_actor, (config.gru_size, action_size), 0.01),
        "critic": ppo.orthogonal_mlp_init(k_critic, (config.gru_size, 1), 1.0),
        "log_std": jnp.zeros(action_size),
    }


def encode(params: dict[str, Any], x: Array) -> Array:
    """The encoder, ``tanh-MLP(x)``: ``(..., obs_size) → (..., hidden[-1])``."""
    return jnp.tanh(networks.mlp_apply(params["encoder"], x, jnp.tanh))


def memory_step(params: dict[str, Any], h: Array, x: Array) -> Array:
    """The hidden state after normalised observation ``x``: ``GRU(h, encode(x))``.
    ``h (..., H), x (..., obs_size) → (..., H)``; the heads read it as
    :func:`uavpath.agents.ppo.policy_mean` and :func:`uavpath.agents.ppo.value` read ``x``."""
    return gru_cell(params["gru"], h, encode(params, x))


def unroll(params: dict[str, Any], h0: Array, x: Array, first: Array) -> Array:
    """The hidden states along sequences: ``h0 (B, H)``, ``x (T, B, obs_size)``, ``first (T, B)``
    (step ``t`` is an episode's first: its state starts from zeros) → ``(T, B, H)``, the state
    after each step, :func:`memory_step` by step. The encoder and the GRU's input half run on all
    T·B observations at once; only the recurrence is scanned."""
    gx = gru_inputs(params["gru"], encode(params, x))

    def one(h, xs):
        gx_t, first_t = xs
        h = gru_recurrence(params["gru"], jnp.where(first_t[:, None], 0.0, h), gx_t)
        return h, h

    return jax.lax.scan(one, h0, (gx, first))[1]


def init_hidden(config: PPOGRUConfig, n: int) -> Array:
    """The hidden state of ``n`` episodes at their first step: zeros ``(n, gru_size)``."""
    return jnp.zeros((n, config.gru_size))


def init(key: Array, config: PPOGRUConfig, obs_size: int, action_size: int) -> ppo.TrainState[PPOGRUConfig]:
    """Fresh networks, optimiser state and observation statistics (ppo's train state)."""
    params = init_params(key, config, obs_size, action_size)
    return ppo.TrainState(params=params, opt_state=ppo.optimizer(config).init(params),
                          obs_stats=ppo.init_stats(obs_size), step=jnp.zeros((), jnp.int32), config=config)


def act(state: ppo.TrainState[PPOGRUConfig], hidden: Array, obs: Array, key: Array | None,
        explore: bool) -> tuple[Array, Array]:
    """``(h', clip(u, −1, 1))``, ``h' = memory_step(h, normalize(obs))`` and ``u ~ N(μ(h'), σ²)``
    with ``explore`` (a static Python bool), else ``u = μ(h')``.
    ``hidden (..., gru_size), obs (..., obs_size) → ((..., gru_size), (..., action_size))``."""
    hidden = memory_step(state.params, hidden, ppo.normalize(state.obs_stats, obs))
    mean = ppo.policy_mean(state.params, hidden)
    if explore:
        mean = mean + jnp.exp(state.params["log_std"]) * jax.random.normal(key, mean.shape)  # type: ignore[arg-type]  # why: explore comes with a key; normal rejects None
    return hidden, jnp.clip(mean, -1.0, 1.0)


# ---------------------------------------------------------------------------------------
# One PPO iteration
# ---------------------------------------------------------------------------------------
class Carry(NamedTuple):
    """The whole training run, ready to checkpoint; env-axis leaves are ``(n_envs, ...)``."""

    agent: ppo.TrainState[PPOGRUConfig]
    env_state: Any
    obs: Array  # (n_envs, obs_size) raw observations
    hidden: Array  # (n_envs, gru_size): the state the next step starts from (zeros at an episode's start)
    key: Array
    t: Array  # () int32: environment steps taken, summed over environments
    episode_return: Array  # (n_envs,)
    episode_length: Array  # (n_envs,) int32


class Sequences(NamedTuple):
    """What the epochs learn from: ``(T, B, ...)`` samples of B environments and their start."""

    h0: Array  # (B, gru_size): the hidden state at the rollout's start
    first: Array  # (T, B): the step is an episode's first (its memory starts from zeros)
    batch: ppo.Batch  # x the normalised observations; the rest as ppo's


def loss(params: dict[str, Any], seq: Sequences, config: PPOGRUConfig) -> tuple[Array, dict[str, Array]]:
    """:func:`uavpath.agents.ppo.loss` of the sequences replayed from their ``h0``: the heads
    read the GRU's states where ppo's networks read the observation."""
    hidden = unroll(params, seq.h0, seq.batch.x, seq.first)
    flat = jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), seq.batch._replace(x=hidden))
    return ppo.loss(params, flat, config)


def update(env: FunctionalEnv, c: Carry, info_keys: tuple[str, ...] = (),
           axis_name: str | None = None) -> tuple[Carry, dict[str, Array]]:
    """One recurrent PPO iteration (rollout, GAE, epochs) of the environments in ``c``; the
    arguments and records of :func:`uavpath.agents.ppo.update`."""
    cfg = c.agent.config
    n_envs = c.obs.shape[0]
    n_total = n_envs if axis_name is None else n_envs * jax.lax.psum(1, axis_name)
    env_step = env.batched_step()
    params = c.agent.params
    key, k_roll, k_epochs = onpolicy.iteration_keys(c.key, axis_name)

    def env_step_fn(carry, k):
        stats, obs, env_state, h, ep_return, ep_length = carry
        k_act, k_env = jax.random.split(k)
        stats = ppo.update_stats(stats, obs, axis_name)
        x = ppo.normalize(stats, obs)
        h = memory_step(params, h, x)
        mean = ppo.policy_mean(params, h)
        u = mean + jnp.exp(params["log_std"]) * jax.random.normal(k_act, mean.shape)
        obs2, env_state, reward, terminated, truncated, info = env_step(
            jax.random.split(k_env, n_envs), env_state, jnp.clip(u, -1.0, 1.0), env.params)
        done = terminated | truncated
        h_final = memory_step(params, h, ppo.normalize(stats, info["final_obs"]))
        v = ppo.value(params, jnp.concatenate([h, h_final]))
        step = onpolicy.Step(x, None, None, u, ppo.log_prob(mean, params["log_std"], u), v[:n_envs],
                             v[n_envs:], cfg.reward_scale * reward, terminated, done)
        record, ep_return, ep_length = onpolicy.step_record(reward, terminated, truncated, info, info_keys,
                                                            ep_return, ep_length)
        carry = (stats, obs2, env_state, jnp.where(done[:, None], 0.0, h), ep_return, ep_length)
        return carry, (step, record)

    start = (c.agent.obs_stats, c.obs, c.env_state, c.hidden, c.episode_return, c.episode_length)
    (stats, obs, env_state, hidden, ep_return, ep_length), (traj, records) = jax.lax.scan(
        env_step_fn, start, jax.random.split(k_roll, cfg.num_steps))
    advantage, target = ppo.gae(traj.reward, traj.value, traj.value_next, traj.terminated, traj.done,
                                cfg.gamma, cfg.gae_lambda)
    # Step t starts an episode where step t − 1 ended one; step 0 starts from c.hidden, already reset.
    first = jnp.concatenate([jnp.zeros((1, n_envs), bool), traj.done[:-1]])
    seqs = Sequences(c.hidden, first, ppo.Batch(traj.x, None, None, traj.u, traj.log_prob, traj.value,
                                                advantage, target))
    mb_envs = n_envs // cfg.num_minibatches  # this device's environments per minibatch

    def minibatches(k):  # whole environments' sequences, shuffled, in num_minibatches equal parts
        order = jax.random.permutation(k, n_envs)

        def split(a, env_axis):  # (..., N, ...) → (M, ..., N / M, ...)
            a = jnp.take(a, order, axis=env_axis)
            a = a.reshape(*a.shape[:env_axis], cfg.num_minibatches, mb_envs, *a.shape[env_axis + 1:])
            return jnp.moveaxis(a, env_axis, 0)

        return Sequences(split(seqs.h0, 0), split(seqs.first, 1),
                         jax.tree.map(lambda a: split(a, 1), seqs.batch))

    (params, opt_state), metrics = onpolicy.epochs(
        lambda p, mb: jax.grad(loss, has_aux=True)(p, mb, cfg), minibatches, params, c.agent.opt_state,
        ppo.optimizer(cfg), k_epochs, cfg.update_epochs, axis_name)
    agent = dataclasses.replace(c.agent, params=params, opt_state=opt_state, obs_stats=stats,
                                step=c.agent.step + 1)
    new = Carry(agent=agent, env_state=env_state, obs=obs, hidden=hidden, key=key,
                t=c.t + cfg.num_steps * n_total, episode_return=ep_return, episode_length=ep_length)
    return new, {**records, **jax.tree.map(jnp.mean, metrics)}


# ---------------------------------------------------------------------------------------
# The training driver's interface (that of uavpath.agents.loop)
# ---------------------------------------------------------------------------------------
@functools.partial(jax.jit, static_argnames=("config", "n_envs"))
def init_carry(env: FunctionalEnv, config: PPOGRUConfig, seed: int, n_envs: int = 1) -> Carry:
    """Fresh agent, zero hidden states and ``n_envs`` freshly reset environments, in one jitted call."""
    k_agent, fields = onpolicy.fresh_envs(env, seed, n_envs)
    return Carry(agent=init(k_agent, config, env.obs_size, env.action_size),
                 hidden=init_hidden(config, n_envs), **fields)


@functools.partial(jax.jit, static_argnames=("config", "steps", "info_keys"))
def train_chunk(env: FunctionalEnv, config: PPOGRUConfig, carry: Carry, steps: int,
                info_keys: tuple[str, ...] = (), teacher: Any = None) -> tuple[Carry, dict[str, Array]]:
    """``steps / num_steps`` iterations as one jitted ``lax.scan``, the environments split over
    the local devices (:func:`uavpath.agents.onpolicy.device_count`); the records of
    :func:`uavpath.agents.ppo.train_chunk`. A ``teacher`` is refused: DAgger is feed-forward ppo's."""
    if teacher is not None:
        raise ValueError("ppo-gru distils no teacher: DAgger is feed-forward ppo's (agent.distill_steps)")
    devices = onpolicy.check_chunk("ppo-gru", config, steps, carry.obs.shape[0], batch_error)
    one = functools.partial(update, env, info_keys=info_keys)
    if devices > 1:
        one = onpolicy.split_over_devices(one, carry, (), info_keys, devices)
    carry, records = jax.lax.scan(lambda c, _: one(c), carry, length=steps // config.num_steps)
    return carry, onpolicy.flatten_steps(records, info_keys)


learners.register(learners.Learner(
    "ppo-gru", PPOGRUConfig, sys.modules[__name__], init_carry, train_chunk, on_policy=True,
    recurrent=True, normalises_obs=True, ships=False, presets={"ppo-gru": PPOGRUConfig()}))
