"""What a training run allocates, estimated before it starts: ``RunConfig.check_memory``
refuses a run that would not fit this machine's memory (:func:`uavpath.validate.check_memory`) and names the
setting to lower."""

from __future__ import annotations

from typing import Any, Protocol

from uavpath.agents import learners, loop
from uavpath.world.env import ACTION_SIZE
from uavpath.world.observation import OBSTACLE_FEATURES, ObsLayout

F32 = 4  # bytes


class RunSize(Protocol):
    """What of a run's :class:`~uavpath.experiments.config.RunConfig` sizes it (that module
    imports this one, so the config is described here, not imported). Read-only: the config
    is a frozen dataclass."""

    @property
    def env(self) -> dict[str, Any]: ...
    @property
    def chunk(self) -> int: ...
    @property
    def n_envs(self) -> int: ...


def memory_estimate(cfg: RunSize, agent: loop.Config) -> dict[str, tuple[str, int]]:
    """Rough bytes a run allocates, by part: ``{field to blame: (what, bytes)}``.

    ``cfg`` is the run's config (its ``env``, ``chunk`` and ``n_envs``: :class:`RunSize`),
    ``agent`` its learner.
    The replay buffer (float32 observations, actions and rewards, a bool per transition, the
    priorities and sum tree of prioritised replay, the argsort of rank-based replay), the
    networks (parameters, targets, two Adam moments and the gradients of the actor and every
    critic), one batch through them
    (activations forward and backward, the target networks' forward), and a chunk's
    per-step records (about 16 float32 values per step and env).
    """
    obs = ObsLayout.from_env(cfg.env).size
    learner = learners.of(agent)
    if learner.on_policy:
        return _ppo_memory(cfg, agent, obs)
    replay = agent.replay
    transition = (2 * obs + ACTION_SIZE + 1) * F32 + 1
    buffer = replay.capacity * transition
    if replay.kind != "uniform":
        buffer += replay.capacity * F32
    if replay.kind == "prioritized":
        buffer += 2 * (1 << max(replay.capacity - 1, 0).bit_length()) * F32
    if replay.kind == "rank":
        buffer += replay.capacity * 16
    n_critics = getattr(agent, "n_critics", 2)
    actor_out = learner.actor_heads * ACTION_SIZE
    actor_params = _params((obs, *agent.hidden, actor_out))
    n_params = actor_params + n_critics * _params((obs + ACTION_SIZE, *agent.hidden, 1))
    networks = 5 * n_params * F32
    batch = 3 * agent.batch_size * (n_critics + 1) * sum(agent.hidden) * F32
    return {
        "agent.replay.capacity": ("the replay buffer", buffer),
        "agent.hidden": ("the networks", networks),
        "agent.batch_size": ("a batch", batch),
        "chunk": ("a chunk's records", _records(cfg)),
    }


def _ppo_memory(cfg: RunSize, agent: loop.Config, obs: int) -> dict[str, tuple[str, int]]:
    """:func:`memory_estimate` of a ppo or ppo-gru run: one iteration's rollout (per sample the
    normalised observation, the critic's privileged rows, a DAgger teacher's label, the action,
    seven scalars and, shuffled, a copy; a ppo-gru run also keeps each sample's hidden state for
    the epochs' replay), the activations of a minibatch forward and backward (a GRU's: its state
    and three gates per sample), the networks (parameters, two Adam moments, gradients) and a
    chunk's records."""
    samples = agent.num_steps * cfg.n_envs
    privileged = OBSTACLE_FEATURES * int(cfg.env.get("critic_obstacles", 0))
    learner = learners.of(agent)
    label = ACTION_SIZE if learner.distils and agent.distill_steps else 0
    gru = agent.gru_size if learner.recurrent else 0
    rollout = 2 * samples * (obs + privileged + label + ACTION_SIZE + 7) * F32 + samples * gru * F32
    minibatch = samples // agent.num_minibatches
    batch = 3 * minibatch * (2 * sum(agent.hidden) + 4 * gru) * F32
    if gru:  # a shared encoder, the GRU's three blocks, linear heads
        n_params = (_params((obs, *agent.hidden)) + 3 * (agent.hidden[-1] + gru + 1) * gru
                    + (gru + 1) * (ACTION_SIZE + 1))
    else:  # separate actor and critic
        n_params = (_params((obs, *agent.hidden, ACTION_SIZE))
                    + _params((obs + privileged, *agent.hidden, 1)))
    return {
        "agent.num_steps": ("a rollout", rollout),
        "agent.hidden": ("the networks", 4 * n_params * F32),
        "agent.num_minibatches": ("a minibatch", batch),
        "chunk": ("a chunk's records", _records(cfg)),
    }


def _params(widths: tuple[int, ...]) -> int:
    """Weights and biases of dense layers of these widths (input first)."""
    return sum(a * b + b for a, b in zip(widths[:-1], widths[1:], strict=True))


def _records(cfg: RunSize) -> int:
    """A chunk's per-step records: about 16 float32 values per step and env."""
    return cfg.chunk * cfg.n_envs * 16 * F32
