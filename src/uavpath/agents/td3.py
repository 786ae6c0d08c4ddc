"""The TD3 family in one learner: DDPG, TD3 and the paper's I-TD3 are configurations.

Section III of the paper and its Algorithm 1, in the CleanRL layout (config, state, act,
update, top to bottom). One update, :func:`update`, is a single jittable function:

1. target action ``ã = clip(π'(s') + clip(ε, −c, c), −1, 1)``, ``ε ~ N(0, σ̃)`` (target
   policy smoothing; σ̃ = 0 for DDPG);
2. target ``y = r + γ (1 − terminated) · reduce_i Q'_i(s', ã)`` with ``reduce`` the minimum
   (eq. 5, TD3) or the average (eq. 16, the paper's average TD3); one critic gives DDPG;
3. critic step on ``mean_j w_j Σ_i (y_j − Q_i(s_j, a_j))²`` (eq. 6), ``w`` the importance
   weights of prioritised replay (eq. 12; all ones for uniform replay);
4. every ``policy_delay``-th update (a step counter and ``lax.cond``): actor step along
   ``∇_a Q_1(s, a)|_{a=π(s)}`` (eq. 7, the actor follows the first critic) and Polyak
   averaging of both target networks (eq. 8).

Priority rule for twin critics: the new priority of a transition is
``max_i |δ_i| + ε`` (eq. 9 for each critic). Both critics are regressed on the same batch,
so a transition is worth replaying as long as *either* critic still fits it badly; the
maximum is also the only rule of the obvious three (max, mean, Q1 only) that never assigns
a low priority to a sample one of the critics gets badly wrong.

Presets (:data:`PRESETS`): ``ddpg``, ``td3``, ``itd3`` (mean target + proportional PER),
``td3-per``, ``td3-mean`` and ``itd3-rank`` (mean target + rank-based PER). All use Table 1's
constants: γ = 0.99, τ = 0.01, learning rates 1e-3, batch 128, buffer 2^17, policy noise 0.2
clipped at 0.5, delay 2.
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
from uavpath.validate import ConfigError, check_int, check_number, short_repr

Array = jax.Array
TARGETS = ("min", "mean")


@dataclass(frozen=True)
class TD3Config:
    """Hyper-parameters; ``replay`` accepts a :class:`ReplayConfig` or just its ``kind``."""

    n_critics: int = 2  # 1 for DDPG
    target: str = "min"  # "min" (eq. 5) or "mean" (eq. 16)
    policy_noise: float = 0.2  # σ̃ of the target policy smoothing (0 disables it)
    noise_clip: float = 0.5
    policy_delay: int = 2  # d: actor and target updates every d-th critic update
    tau: float = 0.01
    gamma: float = 0.99
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    batch_size: int = 128
    exploration_noise: float = 0.1  # std of the Gaussian added to π(s) when exploring
    learning_starts: int = 10_000  # uniform random actions, and no updates, before this step
    gradient_steps: int = 1  # gradient updates per vector env step (SB3's gradient_steps)
    n_step: int = 1  # n-step returns (replay.n_step), sampled from the buffer's rows
    layer_norm: bool = False  # layer-normalised critic hidden layers (networks.layer_norm)
    hidden: tuple[int, ...] = (256, 256)
    replay: ReplayConfig = ReplayConfig()

    def __post_init__(self) -> None:
        normalize_learner_config(self, positive=("actor_lr", "critic_lr"))
        # Ranges: n_critics [1, 16]; policy_noise, noise_clip and exploration_noise [0, 10]
        # (actions lie in [-1, 1]); policy_delay [1, 10 000]; the shared fields: see
        # replay.normalize_learner_config.
        check_int(self.n_critics, "n_critics", 1, 16)
        if self.target not in TARGETS:
            raise ConfigError("target", f"must be one of {TARGETS}, got {short_repr(self.target)}")
        for name in ("policy_noise", "noise_clip", "exploration_noise"):
            check_number(getattr(self, name), name, 0.0, 10.0)
        check_int(self.policy_delay, "policy_delay", 1, 10_000)


PRESETS: dict[str, TD3Config] = {
    "ddpg": TD3Config(n_critics=1, policy_noise=0.0, noise_clip=0.0, policy_delay=1),
    "td3": TD3Config(),
    "itd3": TD3Config(target="mean", replay=ReplayConfig(kind="prioritized")),
    "td3-per": TD3Config(replay=ReplayConfig(kind="prioritized")),
    "td3-mean": TD3Config(target="mean"),
    # Eq. 11 read literally: the paper names rank-based priorities, Algorithm 1 sets P_j ← |δ_j|.
    "itd3-rank": TD3Config(target="mean", replay=ReplayConfig(kind="rank")),
}


class Optimizers(NamedTuple):
    """The learner's optax transformations, one per trained part."""

    actor: optax.GradientTransformation
    critic: optax.GradientTransformation


def optimizers(config: TD3Config) -> Optimizers:
    """The actor's and the critics' optimizers: :func:`init` and :func:`update` both take them
    from here, so that the states they initialise are the states they step."""
    return Optimizers(actor=optax.adam(config.actor_lr), critic=optax.adam(config.critic_lr))


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class TrainState:
    """Everything an update changes; ``config`` is static (part of the tree structure)."""

    actor: networks.Params
    critic: networks.Params  # leaves (n_critics, ...)
    actor_target: networks.Params
    critic_target: networks.Params
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    key: Array  # for the target policy smoothing noise
    step: Array  # () int32: critic updates done
    config: TD3Config = field(metadata={"static": True})


def init(key: Array, config: TD3Config, obs_size: int, action_size: int) -> TrainState:
    """Fresh networks, targets equal to them (Algorithm 1, lines 1–2), Adam states."""
    k_actor, k_critic, k_state = jax.random.split(key, 3)
    actor = networks.actor_init(k_actor, obs_size, action_size, config.hidden)
    critic = networks.critic_init(k_critic, config.n_critics, obs_size, action_size, config.hidden)
    tx = optimizers(config)
    return TrainState(
        actor=actor,
        critic=critic,
        actor_target=actor,
        critic_target=critic,
        actor_opt=tx.actor.init(actor),
        critic_opt=tx.critic.init(critic),
        key=k_state,
        step=jnp.zeros((), jnp.int32),
        config=config,
    )


def act(state: TrainState, obs: Array, key: Array, explore: bool) -> Array:
    """π(s) plus σ·ε, ``ε ~ N(0, I)`` from ``key``, clipped to [−1, 1], with ``explore``;
    without, π(s). ``obs (..., obs_size)``.

    ``explore`` is a Python bool (static under ``jit``).
    """
    action = networks.actor_apply(state.actor, obs)
    if not explore:
        return action
    eps = jax.random.normal(key, action.shape)
    return jnp.clip(action + state.config.exploration_noise * eps, -1.0, 1.0)


def target_action(state: TrainState, next_obs: Array, key: Array) -> Array:
    """ã = clip(π'(s') + clip(ε, −c, c), −1, 1) with ε ~ N(0, policy_noise): ``(B, A)``."""
    cfg = state.config
    action = networks.actor_apply(state.actor_target, next_obs)
    noise = jnp.clip(cfg.policy_noise * jax.random.normal(key, action.shape), -cfg.noise_clip, cfg.noise_clip)
    return jnp.clip(action + noise, -1.0, 1.0)


def reduce_critics(q: Array, config: TD3Config) -> Array:
    """``reduce_i Q_i`` over the critic axis of ``q (n_critics, B)``: the minimum (eq. 5) or the
    mean (eq. 16) as ``config.target`` says; DDPG's one critic passes through: ``(B,)``."""
    return jnp.min(q, axis=0) if config.target == "min" else jnp.mean(q, axis=0)


def q_value(state: TrainState, obs: Array, action: Array) -> Array:
    """The critics' estimate of Q(s, a), reduced as in the target (min, mean; DDPG's one): ``(B,)``."""
    q = networks.critic_apply(state.critic, obs, action, state.config.layer_norm)
    return reduce_critics(q, state.config)


def td_target(state: TrainState, batch: Transition, key: Array) -> Array:
    """``y = r + γ (1 − terminated) reduce_i Q'_i(s', ã)`` (eq. 5 / eq. 16): ``(B,)``; an
    n-step batch has its own ``γ^m`` (:func:`replay.n_step`)."""
    cfg = state.config
    next_action = target_action(state, batch.next_obs, key)
    q_next = networks.critic_apply(state.critic_target, batch.next_obs, next_action, cfg.layer_norm)
    q_next = reduce_critics(q_next, cfg)
    gamma = bootstrap_discount(batch, cfg.gamma)
    return batch.reward + gamma * (1.0 - batch.terminated.astype(jnp.float32)) * q_next


def _actor_and_targets(state: TrainState, obs: Array) -> tuple[TrainState, Array]:
    """Deterministic policy gradient through Q_1 (eq. 7), then Polyak targets (eq. 8)."""
    cfg = state.config
    q1 = jax.tree.map(lambda x: x[:1], state.critic)

    def actor_loss(actor):
        return -jnp.mean(networks.critic_apply(q1, obs, networks.actor_apply(actor, obs), cfg.layer_norm))

    loss, grads = jax.value_and_grad(actor_loss)(state.actor)
    actor, actor_opt = networks.optimizer_step(optimizers(cfg).actor, grads, state.actor_opt, state.actor)
    state = dataclasses.replace(
        state,
        actor=actor,
        actor_opt=actor_opt,
        actor_target=networks.soft_update(state.actor_target, actor, cfg.tau),
        critic_target=networks.soft_update(state.critic_target, state.critic, cfg.tau),
    )
    return state, loss


def update(
    state: TrainState, batch: Transition, weights: Array
) -> tuple[TrainState, dict[str, Array], Array]:
    """One TD3-family update on ``batch`` (leaves (B, ...)) with importance ``weights (B,)``.

    Returns ``(state, metrics, td_abs (B,))``: metrics ``critic_loss``, ``actor_loss`` (NaN on
    updates without an actor step) and ``q_mean`` (mean Q_i(s, a) over critics and batch);
    ``td_abs = max_i |δ_i|`` are the new priorities before ε.
    """
    cfg = state.config
    key, k_target = jax.random.split(state.key)
    y = jax.lax.stop_gradient(td_target(state, batch, k_target))
    loss_fn = functools.partial(networks.critic_loss, layer_norm=cfg.layer_norm)
    (critic_loss, (td_abs, q_mean)), grads = jax.value_and_grad(loss_fn, has_aux=True)(
        state.critic, batch.obs, batch.action, y, weights
    )
    critic, critic_opt = networks.optimizer_step(
        optimizers(cfg).critic, grads, state.critic_opt, state.critic
    )
    state = dataclasses.replace(state, critic=critic, critic_opt=critic_opt, key=key, step=state.step + 1)
    state, actor_loss = jax.lax.cond(
        state.step % cfg.policy_delay == 0,
        _actor_and_targets,
        lambda s, _: (s, jnp.full((), jnp.nan)),
        state,
        batch.obs,
    )
    metrics = {"critic_loss": critic_loss, "actor_loss": actor_loss, "q_mean": q_mean}
    return state, metrics, td_abs


learners.register(learners.Learner(
    "td3", TD3Config, sys.modules[__name__], loop.init_offpolicy, loop.train_offpolicy, q_value=True,
    presets=PRESETS))
