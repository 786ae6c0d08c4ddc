"""Proximal Policy Optimization (Schulman et al. 2017), continuous actions, jitted end to end.

The layout of CleanRL's ``ppo_continuous_action.py`` and PureJaxRL's
``ppo_continuous_action.py``: one :func:`update` is a whole PPO iteration, and
:func:`train_chunk` is a ``lax.scan`` of them, one jitted program with the environment inside:

1. rollout: ``num_steps`` (T) steps of the ``n_envs`` (N) auto-resetting environments
   (``lax.scan``); at each step the running observation statistics absorb the new
   observations (:func:`update_stats`), the policy sees them normalised
   (:func:`normalize`), samples ``u ~ N(μ(x), σ²)`` and the environment flies ``clip(u, −1, 1)``;
2. generalised advantage estimation (Schulman et al. 2016; :func:`gae`) over the (T, N)
   batch. A truncated episode is bootstrapped from the value of its true last observation
   (``info["final_obs"]``), a terminated one is not;
3. ``update_epochs`` passes over the T·N samples in ``num_minibatches`` shuffled
   minibatches: Adam (ε = 1e−5) on the clipped surrogate (:func:`policy_loss`, advantages
   normalised per minibatch) plus ``vf_coef`` × the clipped value loss (:func:`value_loss`)
   minus ``ent_coef`` × the Gaussian's entropy, gradients clipped to a global norm of
   ``max_grad_norm``.

The policy is a diagonal Gaussian with a state-independent ``log σ`` (CleanRL), the actor and
critic separate tanh MLPs, orthogonally initialised (weights ×√2 in hidden layers, ×0.01 on
the actor's output, ×1 on the critic's; zero biases). The greedy action is ``clip(μ(x), −1, 1)``
(:func:`act`), ``x`` the observation normalised with the statistics the train state carries,
so the exported actor needs nothing but the train state.

An asymmetric critic (Pinto et al. 2018, "Asymmetric Actor Critic for Image-Based Robot
Learning"): where the environment has privileged state (``env.privileged_size > 0``, the
world's ``[env] critic_obstacles = K``), V reads ``[x, p]``, the normalised observation and the
raw privileged rows ``p`` of the same state (:func:`critic_input`; a truncated episode's
bootstrap uses its true last state's rows, ``info["privileged"]``), while the actor, and so
:func:`act` and every export, still reads ``x`` alone.

DAgger (Ross et al. 2011), with ``distill_steps = N`` and a ``teacher`` (a ppo train state whose
actor reads the observation followed by the environment's privileged rows, e.g. a run trained
with ``obs_obstacles = K`` beside a student with ``critic_obstacles = K``): for the first N env
steps the student flies its own sampled actions (the states it visits are those PPO will start
from, recoveries from its own mistakes included), the teacher labels every visited state
inside the rollout with its greedy action ``a* = clip(μ_T(x_T), −1, 1)``, and the epochs
minimise :func:`distill_loss` (the actor's mean regressed onto ``a*``, ``log σ`` onto the
teacher's, the critic's value loss as in PPO, so that PPO starts with a fitted critic) instead
of the PPO loss; later iterations are plain PPO, fine-tuning the distilled actor.

With several JAX devices (:func:`uavpath.world.cpu.use_cores`) :func:`train_chunk` splits the
environments evenly over them (``shard_map``): every device collects and learns from its share,
gradients and observation statistics are averaged across devices (``pmean``), so the
parameters stay replicated. The result then differs from one device's by the per-device
advantage normalisation and float rounding; a run resumes bit-identically on the same count.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
from dataclasses import dataclass, field
from typing import Any, Generic, NamedTuple, TypeVar

import jax
import jax.numpy as jnp
import optax

from uavpath.agents import learners, networks, onpolicy
from uavpath.agents.functional import FunctionalEnv
from uavpath.validate import check_int

Array = jax.Array
OBS_CLIP = 10.0  # normalised observations are clipped to [−10, 10] (SB3's VecNormalize)
NORM_EPS = 1e-8  # x̂ = (x − mean) / √(var + ε)
# the config a TrainState carries: PPOConfig here, ppo_gru's PPOGRUConfig there
ConfigT = TypeVar("ConfigT", bound=onpolicy.OnPolicyConfig)


@dataclass(frozen=True)
class PPOConfig(onpolicy.OnPolicyConfig):
    """:class:`~uavpath.agents.onpolicy.OnPolicyConfig` and DAgger's ``distill_steps``;
    ``num_steps · n_envs`` samples make an iteration's minibatches."""

    # DAgger first: for this many env steps the actor regresses onto a teacher's actions on the
    # states it visits ([run] teacher), then PPO fine-tunes it. [0, 2^31 - 1]; 0: none.
    distill_steps: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_int(self.distill_steps, "distill_steps", 0, 2**31 - 1)


def batch_error(config: PPOConfig, n_envs: int) -> str | None:
    """Why ``n_envs`` environments cannot train with ``config`` (None if they can)."""
    samples = config.num_steps * n_envs
    if samples % config.num_minibatches:
        works = config.num_minibatches // math.gcd(config.num_steps, config.num_minibatches)
        return (f"num_steps · n_envs = {config.num_steps} · {n_envs} = {samples} samples do not split into "
                f"{config.num_minibatches} equal minibatches: n_envs must be a multiple of {works} "
                "(ppo learns from many worlds at once: its presets step 1024 or more)")
    return None


# ---------------------------------------------------------------------------------------
# Running observation statistics
# ---------------------------------------------------------------------------------------
class RunningStats(NamedTuple):
    """Mean and (population) variance of every observation value seen so far, and how many."""

    mean: Array  # (obs_size,)
    var: Array  # (obs_size,)
    count: Array  # type: ignore[assignment]  # why: a NamedTuple field may shadow tuple.count; () float32


def init_stats(obs_size: int) -> RunningStats:
    """No observations yet: the first batch sets mean and variance outright."""
    return RunningStats(jnp.zeros(obs_size), jnp.ones(obs_size), jnp.zeros(()))


def update_stats(stats: RunningStats, batch: Array, axis_name: str | None = None) -> RunningStats:
    """Fold ``batch (B, obs_size)`` into ``stats``: the parallel form of Welford's update
    (Chan et al. 1979), ``δ = x̄_B − x̄``, ``n' = n + B``, ``x̄' = x̄ + δ B / n'``,
    ``M₂' = var·n + var_B·B + δ² n B / n'``, ``var' = M₂' / n'``. With ``axis_name`` the batch
    is the union of every device's (each the same size)."""
    n_b = jnp.asarray(batch.shape[0], jnp.float32)
    mean_b, sq_b = jnp.mean(batch, axis=0), jnp.mean(jnp.square(batch), axis=0)
    if axis_name is not None:
        mean_b, sq_b = jax.lax.pmean((mean_b, sq_b), axis_name)
        n_b = n_b * jax.lax.psum(1, axis_name)
    var_b = jnp.maximum(sq_b - jnp.square(mean_b), 0.0)
    total = stats.count + n_b
    delta = mean_b - stats.mean
    mean = stats.mean + delta * n_b / total
    m2 = stats.var * stats.count + var_b * n_b + jnp.square(delta) * stats.count * n_b / total
    return RunningStats(mean, m2 / total, total)


def normalize(stats: RunningStats, obs: Array) -> Array:
    """``clip((obs − mean) / √(var + 1e−8), −10, 10)``: ``(..., obs_size) → (..., obs_size)``."""
    return jnp.clip((obs - stats.mean) * jax.lax.rsqrt(stats.var + NORM_EPS), -OBS_CLIP, OBS_CLIP)


# ---------------------------------------------------------------------------------------
# Networks
# ---------------------------------------------------------------------------------------
def orthogonal_mlp_init(key: Array, sizes: tuple[int, ...], out_scale: float) -> networks.Params:
    """Layers ``sizes[0] → … → sizes[-1]`` for :func:`networks.mlp_apply`: orthogonal weights
    with gain √2 (hidden) and ``out_scale`` (output), zero biases (CleanRL's ``layer_init``)."""
    keys = jax.random.split(key, len(sizes) - 1)
    gains = [math.sqrt(2.0)] * (len(sizes) - 2) + [out_scale]
    return [
        {"w": jax.nn.initializers.orthogonal(g)(k, (a, b)), "b": jnp.zeros(b)}
        for k, a, b, g in zip(keys, sizes[:-1], sizes[1:], gains, strict=True)
    ]


def init_params(key: Array, config: PPOConfig, obs_size: int, action_size: int,
                privileged_size: int = 0) -> dict[str, Any]:
    """``{"actor": MLP obs → hidden → action, "critic": MLP obs + privileged → hidden → 1,
    "log_std": (A,) zeros}``."""
    k_actor, k_critic = jax.random.split(key)
    return {
        "actor": orthogonal_mlp_init(k_actor, (obs_size, *config.hidden, action_size), 0.01),
        "critic": orthogonal_mlp_init(k_critic, (obs_size + privileged_size, *config.hidden, 1), 1.0),
        "log_std": jnp.zeros(action_size),
    }


def policy_mean(params: dict[str, Any], x: Array) -> Array:
    """μ(x) of normalised observations: ``(..., obs_size) → (..., action_size)``."""
    return networks.mlp_apply(params["actor"], x, jnp.tanh)


def critic_input(x: Array, privileged: Array | None) -> Array:
    """V's input: the normalised observation, then the privileged rows of the same state:
    ``(..., obs_size), (..., P) → (..., obs_size + P)`` (just ``x`` without rows, ``None``)."""
    return x if privileged is None else jnp.concatenate([x, privileged], axis=-1)


def value(params: dict[str, Any], x: Array) -> Array:
    """V of critic inputs (:func:`critic_input`): ``(..., obs_size + P) → (...)``."""
    return networks.mlp_apply(params["critic"], x, jnp.tanh)[..., 0]


def log_prob(mean: Array, log_std: Array, u: Array) -> Array:
    """Diagonal-Gaussian log-density of ``u``: ``(..., A) → (...)``."""
    z = (u - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2.0 * jnp.pi), axis=-1)


def entropy(log_std: Array) -> Array:
    """Entropy of the diagonal Gaussian, ``Σ (log σ + ½ log 2πe)``: ``(A,) → ()``."""
    return jnp.sum(log_std + 0.5 * jnp.log(2.0 * jnp.pi * jnp.e))


# ---------------------------------------------------------------------------------------
# Train state and acting
# ---------------------------------------------------------------------------------------
def optimizer(config: onpolicy.OnPolicyConfig) -> optax.GradientTransformation:
    """Global-norm gradient clipping, then Adam with ε = 1e−5 (CleanRL, PureJaxRL)."""
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm),
                       optax.adam(config.learning_rate, eps=1e-5))


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class TrainState(Generic[ConfigT]):
    """Everything an update changes; ``config`` is static (part of the tree structure)."""

    params: dict[str, Any]  # init_params' layout
    opt_state: optax.OptState
    obs_stats: RunningStats
    step: Array  # () int32: PPO iterations done
    config: ConfigT = field(metadata={"static": True})


def init(key: Array, config: PPOConfig, obs_size: int, action_size: int,
         privileged_size: int = 0) -> TrainState[PPOConfig]:
    """Fresh networks (the critic reading ``privileged_size`` more values), optimiser state and
    observation statistics."""
    params = init_params(key, config, obs_size, action_size, privileged_size)
    return TrainState(params=params, opt_state=optimizer(config).init(params), obs_stats=init_stats(obs_size),
                      step=jnp.zeros((), jnp.int32), config=config)


def act(state: TrainState, obs: Array, key: Array | None, explore: bool) -> Array:
    """``clip(u, −1, 1)`` for ``u ~ N(μ(x), σ²)`` with ``explore`` (a static Python bool), else
    ``clip(μ(x), −1, 1)``; ``x = normalize(obs)``. ``(..., obs_size) → (..., action_size)``."""
    mean = policy_mean(state.params, normalize(state.obs_stats, obs))
    if explore:
        mean = mean + jnp.exp(state.params["log_std"]) * jax.random.normal(key, mean.shape)  # type: ignore[arg-type]  # why: explore comes with a key; normal rejects None
    return jnp.clip(mean, -1.0, 1.0)


# ---------------------------------------------------------------------------------------
# Advantages and losses
# ---------------------------------------------------------------------------------------
def gae(reward: Array, value_now: Array, value_next: Array, terminated: Array, done: Array,
        gamma: float, lam: float) -> tuple[Array, Array]:
    """Generalised advantage estimates and value targets, each ``(T, N)`` like the inputs.

    ``value_next[t]`` is V of the observation step ``t`` led to (the true last one where an
    episode ended there); ``done = terminated | truncated``:

        δ_t = r_t + γ (1 − terminated_t) V(s'_t) − V(s_t)
        A_t = δ_t + γ λ (1 − done_t) A_{t+1},   A_T = 0
        target_t = A_t + V(s_t)
    """
    keep = 1.0 - terminated.astype(jnp.float32)
    cont = 1.0 - done.astype(jnp.float32)
    delta = reward + gamma * keep * value_next - value_now

    def back(next_adv, xs):
        d, c = xs
        adv = d + gamma * lam * c * next_adv
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(delta[0]), (delta, cont), reverse=True)
    return adv, adv + value_now


def policy_loss(new_log_prob: Array, old_log_prob: Array, advantage: Array, clip: float) -> Array:
    """The clipped surrogate ``mean(max(−A r, −A clip(r, 1 − ε, 1 + ε)))``, ``r = exp(log π − log π_old)``
    (eq. 7 of Schulman et al. 2017, negated): ``(B,) → ()``."""
    ratio = jnp.exp(new_log_prob - old_log_prob)
    return jnp.mean(jnp.maximum(-advantage * ratio, -advantage * jnp.clip(ratio, 1.0 - clip, 1.0 + clip)))


def value_loss(new_value: Array, old_value: Array, target: Array, clip: float | None) -> Array:
    """``½ mean((V − target)²)``, with ``clip`` ``½ mean(max((V − target)², (V_clip − target)²))``,
    ``V_clip = V_old + clip(V − V_old, −ε, ε)`` (CleanRL's ``clip_vloss``): ``(B,) → ()``."""
    loss = jnp.square(new_value - target)
    if clip is not None:
        clipped = old_value + jnp.clip(new_value - old_value, -clip, clip)
        loss = jnp.maximum(loss, jnp.square(clipped - target))
    return 0.5 * jnp.mean(loss)


def distill_loss(params: dict[str, Any], x: Array, label: Array, teacher_log_std: Array) -> Array:
    """DAgger's regression: ``mean((μ(x) − a*)²) + mean((log σ − log σ_T)²)``, the first mean
    over samples and action values: ``(B, obs_size), (B, A), (A,) → ()``."""
    return (jnp.mean(jnp.square(policy_mean(params, x) - label))
            + jnp.mean(jnp.square(params["log_std"] - teacher_log_std)))


class Batch(NamedTuple):
    """What the epochs learn from, one row per sample (``(T, N, ...)`` before flattening)."""

    x: Array  # normalised observation
    privileged: Array | None  # the critic's privileged rows (None without them)
    label: Array | None  # the teacher's greedy action (None without a teacher)
    u: Array  # the unclipped Gaussian sample
    log_prob: Array
    value: Array
    advantage: Array
    target: Array


def loss(params: dict[str, Any], mb: Batch,
         config: onpolicy.OnPolicyConfig) -> tuple[Array, dict[str, Array]]:
    """``policy_loss − ent_coef · entropy + vf_coef · value_loss`` on a minibatch, and its parts."""
    new_log_prob = log_prob(policy_mean(params, mb.x), params["log_std"], mb.u)
    adv = (mb.advantage - jnp.mean(mb.advantage)) / (jnp.std(mb.advantage) + 1e-8)
    pg = policy_loss(new_log_prob, mb.log_prob, adv, config.clip_coef)
    vf = value_loss(value(params, critic_input(mb.x, mb.privileged)), mb.value, mb.target,
                    config.clip_coef if config.clip_vloss else None)
    ent = entropy(params["log_std"])
    log_ratio = new_log_prob - mb.log_prob
    metrics = {
        "policy_loss": pg, "value_loss": vf, "entropy": ent,
        "approx_kl": jnp.mean(jnp.expm1(log_ratio) - log_ratio),  # k3 of Schulman's "Approximating KL"
        "clip_fraction": jnp.mean(jnp.abs(jnp.expm1(log_ratio)) > config.clip_coef),
    }
    return pg - config.ent_coef * ent + config.vf_coef * vf, metrics


def dagger_loss(params: dict[str, Any], mb: Batch, config: PPOConfig,
                teacher_log_std: Array) -> tuple[Array, dict[str, Array]]:
    """``distill_loss + vf_coef · value_loss`` on a minibatch, and the metrics of :func:`loss`
    (NaN for those of the surrogate)."""
    assert mb.label is not None, "dagger_loss needs the teacher's labels (mb.label)"
    distill = distill_loss(params, mb.x, mb.label, teacher_log_std)
    vf = value_loss(value(params, critic_input(mb.x, mb.privileged)), mb.value, mb.target,
                    config.clip_coef if config.clip_vloss else None)
    nan = jnp.full((), jnp.nan)
    metrics = {"policy_loss": nan, "value_loss": vf, "entropy": entropy(params["log_std"]),
               "approx_kl": nan, "clip_fraction": nan, "distill_loss": distill}
    return distill + config.vf_coef * vf, metrics


# ---------------------------------------------------------------------------------------
# One PPO iteration
# ---------------------------------------------------------------------------------------
class Carry(NamedTuple):
    """The whole training run, ready to checkpoint; env-axis leaves are ``(n_envs, ...)``."""

    agent: TrainState[PPOConfig]
    env_state: Any
    obs: Array  # (n_envs, obs_size) raw observations
    key: Array
    t: Array  # () int32: environment steps taken, summed over environments
    episode_return: Array  # (n_envs,)
    episode_length: Array  # (n_envs,) int32


def update(env: FunctionalEnv, c: Carry, teacher: TrainState[PPOConfig] | None = None,
           info_keys: tuple[str, ...] = (), axis_name: str | None = None) -> tuple[Carry, dict[str, Array]]:
    """One PPO iteration (rollout, GAE, epochs) of the environments in ``c``; with a
    ``teacher``, a DAgger iteration instead while ``c.t < distill_steps``.

    ``axis_name``: the devices' axis when run under ``shard_map`` (``c``'s env axis is then
    the device's share, its agent and key replicated). Returns the new carry and the records
    of :func:`train_chunk` for these ``num_steps`` steps: step records ``(T, N)`` and the
    iteration's mean losses ``()``.
    """
    cfg = c.agent.config
    n_envs = c.obs.shape[0]
    n_total = n_envs if axis_name is None else n_envs * jax.lax.psum(1, axis_name)
    env_step = env.batched_step()
    params = c.agent.params
    key, k_roll, k_epochs = onpolicy.iteration_keys(c.key, axis_name)

    distilling = c.t < cfg.distill_steps  # this iteration is DAgger's (with a teacher)

    def env_step_fn(carry, k):
        stats, obs, env_state, ep_return, ep_length = carry
        k_act, k_env = jax.random.split(k)
        stats = update_stats(stats, obs, axis_name)
        x = normalize(stats, obs)
        priv = env.batched_privileged()(env_state, env.params) if env.privileged_size else None
        mean = policy_mean(params, x)
        u = mean + jnp.exp(params["log_std"]) * jax.random.normal(k_act, mean.shape)
        obs2, env_state, reward, terminated, truncated, info = env_step(
            jax.random.split(k_env, n_envs), env_state, jnp.clip(u, -1.0, 1.0), env.params)
        done = terminated | truncated
        # V of this state and of the one the step ended in (the true last one of an ended episode).
        priv_next = info["privileged"] if env.privileged_size else None
        v = value(params, jnp.concatenate([critic_input(x, priv),
                                           critic_input(normalize(stats, info["final_obs"]), priv_next)]))
        label = None if teacher is None else jax.lax.cond(  # after distill_steps no loss reads labels
            distilling, lambda: act(teacher, jnp.concatenate([obs, priv], axis=-1), None, False),
            lambda: jnp.zeros_like(mean))
        step = onpolicy.Step(x, priv, label, u, log_prob(mean, params["log_std"], u), v[:n_envs],
                             v[n_envs:], cfg.reward_scale * reward, terminated, done)
        record, ep_return, ep_length = onpolicy.step_record(reward, terminated, truncated, info, info_keys,
                                                            ep_return, ep_length)
        carry = (stats, obs2, env_state, ep_return, ep_length)
        return carry, (step, record)

    start = (c.agent.obs_stats, c.obs, c.env_state, c.episode_return, c.episode_length)
    (stats, obs, env_state, ep_return, ep_length), (traj, records) = jax.lax.scan(
        env_step_fn, start, jax.random.split(k_roll, cfg.num_steps))
    advantage, target = gae(traj.reward, traj.value, traj.value_next, traj.terminated, traj.done,
                            cfg.gamma, cfg.gae_lambda)
    flat = jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]),
                        Batch(traj.x, traj.privileged, traj.label, traj.u, traj.log_prob, traj.value,
                              advantage, target))
    samples = cfg.num_steps * n_envs  # this device's; each device splits its own into minibatches
    mb_size = samples // cfg.num_minibatches

    def grads_of(params, mb):
        if teacher is None:
            return jax.grad(loss, has_aux=True)(params, mb, cfg)

        def ppo_grads(p):  # DAgger where the rollout began before distill_steps, else PPO
            grads, metrics = jax.grad(loss, has_aux=True)(p, mb, cfg)
            return grads, {**metrics, "distill_loss": jnp.full((), jnp.nan)}

        return jax.lax.cond(
            distilling, lambda p: jax.grad(dagger_loss, has_aux=True)(p, mb, cfg, teacher.params["log_std"]),
            ppo_grads, params)

    def minibatches(k):  # the samples shuffled, in num_minibatches equal parts
        order = jax.random.permutation(k, samples)
        return jax.tree.map(lambda a: a[order].reshape(-1, mb_size, *a.shape[1:]), flat)

    (params, opt_state), metrics = onpolicy.epochs(grads_of, minibatches, params, c.agent.opt_state,
                                                   optimizer(cfg), k_epochs, cfg.update_epochs, axis_name)
    agent = dataclasses.replace(c.agent, params=params, opt_state=opt_state, obs_stats=stats,
                                step=c.agent.step + 1)
    new = Carry(agent=agent, env_state=env_state, obs=obs, key=key, t=c.t + cfg.num_steps * n_total,
                episode_return=ep_return, episode_length=ep_length)
    return new, {**records, **jax.tree.map(jnp.mean, metrics)}


# ---------------------------------------------------------------------------------------
# The training driver's interface (that of uavpath.agents.loop)
# ---------------------------------------------------------------------------------------
@functools.partial(jax.jit, static_argnames=("config", "n_envs"))
def init_carry(env: FunctionalEnv, config: PPOConfig, seed: int, n_envs: int = 1) -> Carry:
    """Fresh agent and ``n_envs`` freshly reset environments, in one jitted call."""
    k_agent, fields = onpolicy.fresh_envs(env, seed, n_envs)
    return Carry(agent=init(k_agent, config, env.obs_size, env.action_size, env.privileged_size), **fields)


@functools.partial(jax.jit, static_argnames=("config", "steps", "info_keys"))
def train_chunk(env: FunctionalEnv, config: PPOConfig, carry: Carry, steps: int,
                info_keys: tuple[str, ...] = (),
                teacher: TrainState[PPOConfig] | None = None) -> tuple[Carry, dict[str, Array]]:
    """``steps / num_steps`` PPO iterations as one jitted ``lax.scan``, the environments split
    over the local devices (:func:`device_count`).

    ``config``, ``steps`` and ``info_keys`` are static, ``steps`` a multiple of
    ``config.num_steps``. Records, leading axis ``steps`` as in
    :func:`uavpath.agents.loop.train_chunk`: ``reward, terminated, truncated, episode_return
    (NaN unless an episode ended), episode_length (0 unless it ended)`` and the ``info_keys``
    entries ``(steps, n_envs)``; the iterations' ``policy_loss``, ``value_loss``, ``entropy``,
    ``approx_kl`` and ``clip_fraction`` ``(steps / num_steps,)``, and with a ``teacher``
    (needed exactly when ``config.distill_steps > 0``; its actor reads ``obs_size +
    env.privileged_size`` values) ``distill_loss``: NaN where an iteration was not DAgger's,
    as the surrogate's metrics are where it was.
    """
    devices = onpolicy.check_chunk("ppo", config, steps, carry.obs.shape[0], batch_error)
    if (teacher is None) != (config.distill_steps == 0):
        raise ValueError("distill_steps > 0 needs a teacher, and a teacher needs distill_steps > 0")
    reads = None if teacher is None else teacher.params["actor"][0]["w"].shape[0]
    if reads is not None and reads != env.obs_size + env.privileged_size:
        raise ValueError(f"the teacher's actor reads {reads} values, not the observation and privileged "
                         f"rows' {env.obs_size} + {env.privileged_size}")
    extra = () if teacher is None else (teacher,)  # update's arguments after the carry
    one = functools.partial(update, env, info_keys=info_keys)
    if devices > 1:
        one = onpolicy.split_over_devices(one, carry, extra, info_keys, devices)
    carry, records = jax.lax.scan(lambda c, _: one(c, *extra), carry, length=steps // config.num_steps)
    return carry, onpolicy.flatten_steps(records, info_keys)


learners.register(learners.Learner(
    "ppo", PPOConfig, sys.modules[__name__], init_carry, train_chunk, on_policy=True, distils=True,
    teaches=True, privileged_critic=True, normalises_obs=True, presets={"ppo": PPOConfig()}))
