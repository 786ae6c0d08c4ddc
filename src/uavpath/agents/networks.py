"""Plain-JAX networks and the pieces TD3 and SAC share.

Parameters are lists of ``{"w": (fan_in, fan_out), "b": (fan_out,)}`` dicts, so they are
ordinary pytrees (no flax). Every layer is initialised like PyTorch's ``nn.Linear`` default,
which is what CleanRL's and Stable-Baselines3's TD3/SAC use: weights and biases
``~ U(−1/√fan_in, 1/√fan_in)`` (``kaiming_uniform(a=√5)`` for the weights).

Critics are an ensemble of ``n`` independent Q(s, a) MLPs whose parameters are stacked on a
leading axis and evaluated with ``vmap``: ``critic_apply`` returns ``(n, batch)``. With
``layer_norm`` every hidden pre-activation of a critic is layer-normalised (Ba et al., 2016;
without a learned scale and offset, which the next linear layer subsumes), as in the critics
of DroQ (Hiraoka et al., 2022) and RLPD (Ball et al., 2023), where it keeps Q estimates from
diverging when data is scarce or off-policy.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import optax

from uavpath.validate import ConfigError, short_repr

Array = jax.Array
Params = Any  # list[dict[str, Array]] for one MLP; leaves with a leading (n,) axis for critics


def mlp_init(key: Array, sizes: Sequence[int]) -> Params:
    """Layers ``sizes[0] → sizes[1] → … → sizes[-1]`` with PyTorch-default uniform init."""
    params = []
    keys = jax.random.split(key, len(sizes) - 1)
    for k, fan_in, fan_out in zip(keys, sizes[:-1], sizes[1:], strict=True):
        kw, kb = jax.random.split(k)
        bound = 1.0 / jnp.sqrt(fan_in)
        params.append(
            {
                "w": jax.random.uniform(kw, (fan_in, fan_out), minval=-bound, maxval=bound),
                "b": jax.random.uniform(kb, (fan_out,), minval=-bound, maxval=bound),
            }
        )
    return params


LAYER_NORM_EPS = 1e-5  # PyTorch's nn.LayerNorm default
MAX_LAYERS = 16  # of a learner config's hidden widths (check_hidden)
MAX_WIDTH = 2**16


def layer_norm(x: Array) -> Array:
    """``(x − mean) / √(var + ε)`` over the last axis (no learned affine): ``(..., d) → (..., d)``."""
    mean = jnp.mean(x, axis=-1, keepdims=True)
    var = jnp.mean(jnp.square(x - mean), axis=-1, keepdims=True)
    return (x - mean) * jax.lax.rsqrt(var + LAYER_NORM_EPS)


def mlp_apply(params: Params, x: Array, activation: Callable[[Array], Array] = jax.nn.relu,
              normalize: bool = False) -> Array:
    """``(..., sizes[0]) → (..., sizes[-1])``; ``activation`` between layers (after
    :func:`layer_norm` when ``normalize``), linear output."""
    for layer in params[:-1]:
        h = x @ layer["w"] + layer["b"]
        x = activation(layer_norm(h) if normalize else h)
    return x @ params[-1]["w"] + params[-1]["b"]


# ---------------------------------------------------------------------------------------
# Deterministic actor and critic ensemble
# ---------------------------------------------------------------------------------------
def actor_init(key: Array, obs_size: int, action_size: int, hidden: Sequence[int]) -> Params:
    """MLP ``obs → hidden → action`` for :func:`actor_apply`."""
    return mlp_init(key, (obs_size, *hidden, action_size))


def actor_apply(params: Params, obs: Array) -> Array:
    """Deterministic policy π(s) ∈ [−1, 1] (tanh output): ``(..., obs) → (..., action)``."""
    return jnp.tanh(mlp_apply(params, obs))


def critic_init(key: Array, n: int, obs_size: int, action_size: int, hidden: Sequence[int]) -> Params:
    """``n`` independent Q MLPs ``[obs, action] → hidden → 1``, stacked on a leading axis."""
    sizes = (obs_size + action_size, *hidden, 1)
    return jax.vmap(lambda k: mlp_init(k, sizes))(jax.random.split(key, n))


def critic_apply(params: Params, obs: Array, action: Array, layer_norm: bool = False) -> Array:
    """Q_i(s, a) of every critic: ``(B, obs_size), (B, action_size) → (n, B)``; ``layer_norm``
    normalises the hidden pre-activations (a static Python bool)."""
    x = jnp.concatenate([obs, action], axis=-1)
    return jax.vmap(lambda p: mlp_apply(p, x, normalize=layer_norm)[..., 0])(params)


# ---------------------------------------------------------------------------------------
# Shared learner steps
# ---------------------------------------------------------------------------------------
def critic_loss(
    params: Params, obs: Array, action: Array, target: Array, weights: Array, layer_norm: bool = False
) -> tuple[Array, tuple[Array, Array]]:
    """Importance-weighted squared TD error summed over critics (eq. 6 with PER weights).

    ``loss = mean_j w_j Σ_i (y_j − Q_i(s_j, a_j))²``; with ``w = 1`` this is CleanRL's
    ``qf1_loss + qf2_loss``. Returns ``(loss, (td_abs (B,), mean Q ()))`` where ``td_abs`` is
    the priority signal ``max_i |δ_ij|`` (eq. 9) for twin critics; ``layer_norm`` as in
    :func:`critic_apply`.
    """
    q = critic_apply(params, obs, action, layer_norm)  # (n, B)
    delta = target[None] - q
    loss = jnp.mean(weights * jnp.sum(delta**2, axis=0))
    return loss, (jnp.max(jnp.abs(delta), axis=0), jnp.mean(q))


def optimizer_step(
    tx: optax.GradientTransformation, grads: Params, opt_state: Any, params: Params
) -> tuple[Params, Any]:
    """One optax step: ``(new_params, new_opt_state)``."""
    updates, opt_state = tx.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def soft_update(target: Params, online: Params, tau: float) -> Params:
    """Polyak averaging θ' ← τ θ + (1 − τ) θ' (eq. 8)."""
    return optax.incremental_update(online, target, tau)


def check_hidden(hidden: object) -> None:
    """Raise :class:`ConfigError` unless ``hidden`` is a tuple of 1 to 16 layer widths, each an
    integer in [1, 2^16]."""
    if not (isinstance(hidden, tuple) and 1 <= len(hidden) <= MAX_LAYERS and all(
        isinstance(h, int) and not isinstance(h, bool) and 1 <= h <= MAX_WIDTH for h in hidden
    )):
        raise ConfigError(
            "hidden", f"must be 1 to {MAX_LAYERS} layer widths, each an integer in [1, {MAX_WIDTH}], "
            f"got {short_repr(hidden)}",
        )
