"""Soft Actor-Critic (Haarnoja et al. 2018) with automatic entropy tuning, CleanRL layout.

The paper's SAC baseline. Same API shape and replay options as :mod:`uavpath.agents.td3`:
``init``, ``act``, ``update(state, batch, weights) -> (state, metrics, td_abs)``.
One :func:`update` (every call, Stable-Baselines3 style: no policy delay):

1. ``a' ~ π(·|s')``, ``y = r + γ (1 − terminated) (min_{i=1,2} Q'_i(s', a') − α log π(a'|s'))``;
2. critic step on the importance-weighted squared TD error (shared with TD3, priority
   ``max_i |δ_i|``);
3. actor step on ``mean(α log π(a|s) − min_i Q_i(s, a))``, ``a ~ π(·|s)`` reparameterised;
4. temperature step on ``−mean(log α · (log π(a|s) + H̄))`` with target entropy
   ``H̄ = −action_size`` by default: α rises while the policy's entropy is below H̄;
5. Polyak averaging of the target critics (eq. 8).

The policy is a tanh-squashed diagonal Gaussian; its log-density carries the change-of-
variables correction ``−Σ log(1 − tanh(u)²)``, computed as ``2(log 2 − u − softplus(−2u))``
for stability. ``log σ`` is squashed into ``[−5, 2]`` as in CleanRL.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from uavpath.agents import learners, loop, networks
from uavpath.agents.replay import ReplayConfig, Transition, bootstrap_discount, normalize_learner_config
from uavpath.validate import check_number

Array = jax.Array
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclass(frozen=True)
class SACConfig:
    """Hyper-parameters (Table 1's shared values); ``replay`` accepts a kind string too."""

    tau: float = 0.01
    gamma: float = 0.99
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    alpha_lr: float = 1e-3
    init_alpha: float = 1.0
    target_entropy: float | None = None  # None: −action_size
    batch_size: int = 128
    learning_starts: int = 10_000
    gradient_steps: int = 1  # gradient updates per vector env step (SB3's gradient_steps)
    n_step: int = 1  # n-step returns (replay.n_step), sampled from the buffer's rows
    layer_norm: bool = False  # layer-normalised critic hidden layers (networks.layer_norm)
    hidden: tuple[int, ...] = (256, 256)
    replay: ReplayConfig = ReplayConfig()

    def __post_init__(self) -> None:
        # Ranges: the learning rates and init_alpha finite and > 0; target_entropy None or in
        # [-1000, 1000] nats; the shared fields: see replay.normalize_learner_config.
        normalize_learner_config(self, positive=("actor_lr", "critic_lr", "alpha_lr", "init_alpha"))
        if self.target_entropy is not None:
            check_number(self.target_entropy, "target_entropy", -1000.0, 1000.0)


class Optimizers(NamedTuple):
    """The learner's optax transformations, one per trained part."""

    actor: optax.GradientTransformation
    critic: optax.GradientTransformation
    alpha: optax.GradientTransformation


def optimizers(config: SACConfig) -> Optimizers:
    """The actor's, the critics' and the temperature's optimizers: :func:`init` and
    :func:`update` both take them from here, so that the states they initialise are the
    states they step."""
    return Optimizers(
        actor=optax.adam(config.actor_lr),
        critic=optax.adam(config.critic_lr),
        alpha=optax.adam(config.alpha_lr),
    )


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class TrainState:
    """Everything an update changes; ``config`` is static (part of the tree structure)."""

    actor: networks.Params  # outputs (mean, log σ pre-squash), 2 · action_size
    critic: networks.Params  # leaves (2, ...)
    critic_target: networks.Params
    log_alpha: Array  # ()
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    alpha_opt: optax.OptState
    key: Array  # for the actions sampled inside updates
    step: Array  # () int32: updates done
    target_entropy: Array  # () H̄
    config: SACConfig = field(metadata={"static": True})


def init(key: Array, config: SACConfig, obs_size: int, action_size: int) -> TrainState:
    """Fresh Gaussian actor, twin critics with equal targets, α = ``init_alpha``."""
    k_actor, k_critic, k_state = jax.random.split(key, 3)
    actor = networks.mlp_init(k_actor, (obs_size, *config.hidden, 2 * action_size))
    critic = networks.critic_init(k_critic, 2, obs_size, action_size, config.hidden)
    log_alpha = jnp.log(jnp.asarray(config.init_alpha, jnp.float32))
    entropy = -action_size if config.target_entropy is None else config.target_entropy
    tx = optimizers(config)
    return TrainState(
        actor=actor,
        critic=critic,
        critic_target=critic,
        log_alpha=log_alpha,
        actor_opt=tx.actor.init(actor),
        critic_opt=tx.critic.init(critic),
        alpha_opt=tx.alpha.init(log_alpha),
        key=k_state,
        step=jnp.zeros((), jnp.int32),
        target_entropy=jnp.asarray(entropy, jnp.float32),
        config=config,
    )


def gaussian_params(actor: networks.Params, obs: Array) -> tuple[Array, Array]:
    """Pre-squash mean and log σ ∈ [−5, 2], each ``(..., action_size)``."""
    mean, raw = jnp.split(networks.mlp_apply(actor, obs), 2, axis=-1)
    log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(raw) + 1.0)
    return mean, log_std


def squashed_log_prob(mean: Array, log_std: Array, u: Array) -> Array:
    """log π(tanh u) for pre-squash sample ``u``: Gaussian log-density minus Σ log(1 − tanh²u).

    Shapes ``(..., A) → (...)``.
    """
    z = (u - mean) / jnp.exp(log_std)
    gauss = -0.5 * z**2 - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
    log_det = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))  # log(1 − tanh²u)
    return jnp.sum(gauss - log_det, axis=-1)


def sample_action(actor: networks.Params, obs: Array, key: Array) -> tuple[Array, Array]:
    """Reparameterised ``a = tanh(μ + σ ε)``, ``ε ~ N(0, I)`` from ``key``, and its
    log-probability: ``(..., A), (...)``."""
    mean, log_std = gaussian_params(actor, obs)
    eps = jax.random.normal(key, mean.shape)
    u = mean + jnp.exp(log_std) * eps
    return jnp.tanh(u), squashed_log_prob(mean, log_std, u)


def act(state: TrainState, obs: Array, key: Array, explore: bool) -> Array:
    """A sample of π(·|s) with ``explore`` (a static Python bool), else ``tanh(μ(s))``."""
    if explore:
        return sample_action(state.actor, obs, key)[0]
    return jnp.tanh(gaussian_params(state.actor, obs)[0])


def q_value(state: TrainState, obs: Array, action: Array) -> Array:
    """``min_i Q_i(s, a)``, the twin critics' (soft) estimate: ``(B,)``."""
    return jnp.min(networks.critic_apply(state.critic, obs, action, state.config.layer_norm), axis=0)


def td_target(state: TrainState, batch: Transition, key: Array) -> Array:
    """Soft target ``r + γ (1 − terminated)(min_i Q'_i(s', a') − α log π(a'|s'))``: ``(B,)``;
    an n-step batch has its own ``γ^m`` (:func:`replay.n_step`)."""
    next_action, next_log_prob = sample_action(state.actor, batch.next_obs, key)
    q_next = networks.critic_apply(state.critic_target, batch.next_obs, next_action, state.config.layer_norm)
    q_next = jnp.min(q_next, axis=0)
    soft_q = q_next - jnp.exp(state.log_alpha) * next_log_prob
    gamma = bootstrap_discount(batch, state.config.gamma)
    return batch.reward + gamma * (1.0 - batch.terminated.astype(jnp.float32)) * soft_q


def alpha_loss(log_alpha: Array, log_prob: Array, target_entropy: Array) -> Array:
    """``−mean(log α · (log π + H̄))``: its gradient raises α when entropy ``−log π`` < H̄."""
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(log_prob + target_entropy))


def update(
    state: TrainState, batch: Transition, weights: Array
) -> tuple[TrainState, dict[str, Array], Array]:
    """One SAC update on ``batch`` (leaves (B, ...)) with importance ``weights (B,)``.

    Returns ``(state, metrics, td_abs (B,))``; metrics ``critic_loss``, ``actor_loss``,
    ``q_mean``, ``alpha`` (before this update) and ``entropy`` (``−mean log π``).
    """
    cfg = state.config
    tx = optimizers(cfg)
    key, k_target, k_actor = jax.random.split(state.key, 3)
    alpha = jnp.exp(state.log_alpha)

    y = jax.lax.stop_gradient(td_target(state, batch, k_target))
    loss_fn = functools.partial(networks.critic_loss, layer_norm=cfg.layer_norm)
    (critic_loss, (td_abs, q_mean)), grads = jax.value_and_grad(loss_fn, has_aux=True)(
        state.critic, batch.obs, batch.action, y, weights
    )
    critic, critic_opt = networks.optimizer_step(tx.critic, grads, state.critic_opt, state.critic)

    def actor_loss(actor):
        action, log_prob = sample_action(actor, batch.obs, k_actor)
        q = jnp.min(networks.critic_apply(critic, batch.obs, action, cfg.layer_norm), axis=0)
        return jnp.mean(alpha * log_prob - q), log_prob

    (a_loss, log_prob), grads = jax.value_and_grad(actor_loss, has_aux=True)(state.actor)
    actor, actor_opt = networks.optimizer_step(tx.actor, grads, state.actor_opt, state.actor)

    grad = jax.grad(alpha_loss)(state.log_alpha, log_prob, state.target_entropy)
    log_alpha, alpha_opt = networks.optimizer_step(tx.alpha, grad, state.alpha_opt, state.log_alpha)

    state = dataclasses.replace(
        state,
        actor=actor,
        critic=critic,
        critic_target=networks.soft_update(state.critic_target, critic, cfg.tau),
        log_alpha=log_alpha,
        actor_opt=actor_opt,
        critic_opt=critic_opt,
        alpha_opt=alpha_opt,
        key=key,
        step=state.step + 1,
    )
    metrics = {
        "critic_loss": critic_loss,
        "actor_loss": a_loss,
        "q_mean": q_mean,
        "alpha": alpha,
        "entropy": -jnp.mean(log_prob),
    }
    return state, metrics, td_abs


learners.register(learners.Learner(
    "sac", SACConfig, sys.modules[__name__], loop.init_offpolicy, loop.train_offpolicy, q_value=True,
    actor_heads=2, presets={"sac": SACConfig()}))
