"""A learner in one file: DDPG with a linear actor, the worked example of docs/add-a-learner.md.

Importing this module registers it; then ``uavpath.experiments.train.run(RunConfig(algo=
"linear-ddpg", ...))`` trains it, ``evaluate_run`` tests it, ``--resume`` resumes it and
``export`` writes its ONNX graph, with no other file changed (tests/test_add_a_learner.py).

The actor is ``π(s) = tanh(W s + b)``: one layer, so its weights can be read as "which
observation pushes which action". The critic, the replay and the update are DDPG's (Lillicrap
et al. 2016): ``y = r + γ (1 − terminated) Q'(s', π'(s'))``, a critic step on the importance
weighted squared TD error, an actor step along ``∇_a Q(s, a)|_{a=π(s)}``, Polyak targets.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import optax

from uavpath.agents import learners, loop, networks
from uavpath.agents.replay import ReplayConfig, Transition, bootstrap_discount, normalize_learner_config

Array = jax.Array


# 1. The config: frozen, validated when made. The off-policy driver (loop.train_offpolicy)
#    reads replay, learning_starts, batch_size, gradient_steps, n_step and gamma.
@dataclass(frozen=True)
class LinearDDPGConfig:
    tau: float = 0.01
    gamma: float = 0.99
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    batch_size: int = 128
    exploration_noise: float = 0.1  # std of the Gaussian added to π(s) when exploring
    learning_starts: int = 10_000  # uniform random actions, and no updates, before this step
    gradient_steps: int = 1
    n_step: int = 1
    layer_norm: bool = False  # of the critic's hidden layers
    hidden: tuple[int, ...] = (256, 256)  # the critic's; the actor has none
    replay: ReplayConfig = ReplayConfig()

    def __post_init__(self) -> None:
        normalize_learner_config(self, positive=("actor_lr", "critic_lr", "exploration_noise"))


# 2. The agent's state: a pytree, its config static.
@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class TrainState:
    actor: dict[str, Array]  # w (obs_size, action_size), b (action_size,)
    critic: networks.Params  # leaves (1, ...): one critic
    actor_target: dict[str, Array]
    critic_target: networks.Params
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    config: LinearDDPGConfig = field(metadata={"static": True})


def init(key: Array, config: LinearDDPGConfig, obs_size: int, action_size: int) -> TrainState:
    """A zero actor (every action 0), a fresh critic, targets equal to them."""
    actor = {"w": jnp.zeros((obs_size, action_size)), "b": jnp.zeros(action_size)}
    critic = networks.critic_init(key, 1, obs_size, action_size, config.hidden)
    return TrainState(actor, critic, actor, critic, optax.adam(config.actor_lr).init(actor),
                      optax.adam(config.critic_lr).init(critic), config)


def policy(actor: dict[str, Array], obs: Array) -> Array:
    """π(s) = tanh(W s + b): ``obs (..., obs_size) -> (..., action_size)``."""
    return jnp.tanh(obs @ actor["w"] + actor["b"])


# 3. Acting: the greedy action, and the exploring one (``explore`` is static).
def act(state: TrainState, obs: Array, key: Array | None, explore: bool) -> Array:
    action = policy(state.actor, obs)
    if not explore:
        return action
    noise = state.config.exploration_noise * jax.random.normal(key, action.shape)
    return jnp.clip(action + noise, -1.0, 1.0)


def q_value(state: TrainState, obs: Array, action: Array) -> Array:
    """Q(s, a) of the one critic: ``(B,)`` (evaluation's Q-value bias)."""
    return networks.critic_apply(state.critic, obs, action, state.config.layer_norm)[0]


# 4. One update on a replayed batch with importance weights; returns |δ| for prioritised replay.
def update(state: TrainState, batch: Transition,
           weights: Array) -> tuple[TrainState, dict[str, Array], Array]:
    cfg = state.config
    q_next = networks.critic_apply(state.critic_target, batch.next_obs,
                                   policy(state.actor_target, batch.next_obs), cfg.layer_norm)[0]
    live = 1.0 - batch.terminated.astype(jnp.float32)
    y = jax.lax.stop_gradient(batch.reward + bootstrap_discount(batch, cfg.gamma) * live * q_next)
    (critic_loss, (td_abs, q_mean)), grads = jax.value_and_grad(networks.critic_loss, has_aux=True)(
        state.critic, batch.obs, batch.action, y, weights, cfg.layer_norm)
    critic, critic_opt = networks.optimizer_step(optax.adam(cfg.critic_lr), grads, state.critic_opt,
                                                 state.critic)

    def actor_loss(actor):
        return -jnp.mean(networks.critic_apply(critic, batch.obs, policy(actor, batch.obs), cfg.layer_norm))

    loss, grads = jax.value_and_grad(actor_loss)(state.actor)
    actor, actor_opt = networks.optimizer_step(optax.adam(cfg.actor_lr), grads, state.actor_opt, state.actor)
    state = dataclasses.replace(
        state, actor=actor, critic=critic, actor_opt=actor_opt, critic_opt=critic_opt,
        actor_target=networks.soft_update(state.actor_target, actor, cfg.tau),
        critic_target=networks.soft_update(state.critic_target, critic, cfg.tau))
    return state, {"critic_loss": critic_loss, "actor_loss": loss, "q_mean": q_mean}, td_abs


# 5. The entry in the table: the config class, the off-policy driver's two functions, what it
#    can do, and its preset name (`--algo linear-ddpg`).
learners.register(learners.Learner(
    "linear-ddpg", LinearDDPGConfig, sys.modules[__name__], loop.init_offpolicy, loop.train_offpolicy,
    q_value=True, ships=False, presets={"linear-ddpg": LinearDDPGConfig()}))
