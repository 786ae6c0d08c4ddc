"""Fixed-capacity circular replay buffers as pytrees: uniform, proportional PER, rank-based PER.

Each constructor returns a :class:`Replay`, a named tuple of pure functions in the style of
``optax.GradientTransformation``::

    rb = replay.prioritized(capacity=2**17)
    state = rb.init(example_transition)        # example without a batch axis
    state = rb.add(state, transitions)         # leaves with a leading batch axis (n, ...)
    batch, idx, weights = rb.sample(state, key, 128)
    state = rb.update(state, idx, td_abs)      # new priorities |δ| + ε (no-op for uniform)
    state = rb.update(state, idx, td_abs, where=learning)  # unchanged where ``learning`` is False

All four are jittable (``batch_size`` is static). ``where`` (a traced bool allowed) lets a
training loop write back at every step instead of putting the buffer inside a ``lax.cond``,
which made XLA:CPU copy the sum tree twice per step. The buffer stores
``(obs, action, reward, next_obs, terminated)``; only ``terminated`` stops bootstrapping, so a
time-limit truncation is stored with ``terminated=False`` and its true last observation.

Prioritised experience replay follows Schaul et al. (2016) and the paper's eq. 9–12:

* priorities ``p_i = |δ_i| + ε`` (eq. 9 gives δ); a new transition gets the running maximum
  of all priorities seen so far (Algorithm 1, "set the priority P_t = max_{i<t} P_i"), 1 at
  the start;
* proportional: ``P(i) = p_i^α / Σ_k p_k^α`` (eq. 10), sampled i.i.d. (not stratified) by
  descending a sum tree of ``p^α`` stored as a flat array (O(log C) per draw and per
  priority write, against O(C) per sample for the exact ``cumsum(p^α)`` + ``searchsorted``);
* rank-based: ``p_i = 1 / rank(i)`` with ranks by ``|δ|`` descending (eq. 11), computed
  exactly with an ``argsort`` over the buffer at every ``sample`` (O(C log C) per sample, so
  meant for accelerators or small buffers);
* importance weights ``w_j = (N · P(j))^-β`` (eq. 12, N the number of stored transitions),
  divided by the largest weight of the sampled batch so that ``w ≤ 1``;
* β grows linearly from ``beta`` to 1 over ``beta_steps`` transitions *added* to the buffer
  (i.e. environment steps), so ``sample`` stays read-only.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from uavpath.agents.networks import check_hidden
from uavpath.validate import ConfigError, check_bool, check_int, check_number, short_repr

Array = jax.Array
KINDS = ("uniform", "prioritized", "rank")
MAX_INT32 = 2**31 - 1  # buffer positions, sizes and counters are int32
MAX_BATCH = 2**20
MAX_GRADIENT_STEPS = 64
MAX_N_STEP = 64


class Transition(NamedTuple):
    """One transition, or a batch of them along a leading axis."""

    obs: Array  # (..., obs_size)
    action: Array  # (..., action_size)
    reward: Array  # (...,)
    next_obs: Array  # (..., obs_size): the true next observation, also at episode ends
    terminated: Array  # (...,) bool: no bootstrapping from next_obs
    # (...,) the factor of the bootstrapped value: γ^m for an m-step return (n_step), None
    # (never stored) for a one-step transition, whose learner uses its config's γ.
    discount: Array | None = None


def bootstrap_discount(batch: Transition, gamma: float) -> Array | float:
    """The factor of a target's bootstrapped value: ``batch.discount`` (γ^m of an m-step
    return, :func:`n_step`) where the batch has one, else the one-step ``gamma``."""
    return gamma if batch.discount is None else batch.discount


class ReplayState(NamedTuple):
    data: Transition  # leaves (capacity, ...)
    pos: Array  # () int32: next slot to write
    size: Array  # () int32: filled slots N
    added: Array  # () int32: transitions ever added (drives β)
    priority: Array  # (capacity,) p_i = |δ_i| + ε; shape (0,) for uniform replay
    tree: Array  # (2·L,) sum tree of p_i^α, L = capacity rounded up to 2^k; (0,) unless proportional
    max_priority: Array  # () running max of p_i, given to new transitions


class Replay(NamedTuple):
    """The four pure functions of a buffer (see the module docstring)."""

    init: Callable[[Transition], ReplayState]
    add: Callable[[ReplayState, Transition], ReplayState]
    sample: Callable[[ReplayState, Array, int], tuple[Transition, Array, Array]]
    update: Callable[..., ReplayState]  # (state, idx, td_abs, where=True) -> state


@dataclass(frozen=True)
class ReplayConfig:
    """Which buffer and its PER constants (Schaul et al.'s proportional values by default)."""

    kind: str = "uniform"  # "uniform" | "prioritized" (eq. 10) | "rank" (eq. 11)
    capacity: int = 2**17  # Table 1
    alpha: float = 0.6
    beta: float = 0.4
    beta_steps: int = 100_000
    eps: float = 1e-6

    def __post_init__(self) -> None:
        # Ranges: capacity [1, 2^31 - 1] and beta_steps [1, 2^31 - 1] (int32 counters), alpha
        # and beta [0, 1], eps (0, 1]. Whether the buffer fits in memory is checked where the
        # transition size is known (uavpath.experiments.train.RunConfig).
        if not isinstance(self.kind, str) or self.kind not in KINDS:
            raise ConfigError("replay.kind", f"must be one of {KINDS}, got {short_repr(self.kind)}")
        check_int(self.capacity, "replay.capacity", 1, MAX_INT32)
        check_number(self.alpha, "replay.alpha", 0.0, 1.0)
        check_number(self.beta, "replay.beta", 0.0, 1.0)
        check_int(self.beta_steps, "replay.beta_steps", 1, MAX_INT32)
        check_number(self.eps, "replay.eps", 0.0, 1.0, open_low=True)



def normalize_learner_config(config: Any, positive: tuple[str, ...]) -> None:
    """Coerce and check the fields TD3Config and SACConfig share (call from __post_init__).

    Turns ``replay="prioritized"`` into a :class:`ReplayConfig` and a ``hidden`` list into a
    tuple, then validates ``batch_size``, ``learning_starts``, ``gradient_steps``, ``n_step``,
    ``tau``, ``gamma``, ``layer_norm``, ``hidden``, ``replay`` and every field in ``positive``
    (learning rates and the like).
    """
    # Ranges: batch_size [1, 2^20]; learning_starts [0, 2^31 - 1] env steps; gradient_steps
    # [1, 64] per vector step; n_step [1, 64]; tau (0, 1]; gamma [0, 1]; layer_norm a bool; the
    # ``positive`` fields finite and > 0; hidden 1 to 16 layers of 1 to 2^16 units. Whether
    # networks, batches and buffer fit in memory is checked where the observation size is known
    # (uavpath.experiments.train.RunConfig).
    if isinstance(config.replay, str):
        object.__setattr__(config, "replay", ReplayConfig(kind=config.replay))
    if isinstance(config.hidden, list):
        object.__setattr__(config, "hidden", tuple(config.hidden))
    check_int(config.batch_size, "batch_size", 1, MAX_BATCH)
    check_int(config.learning_starts, "learning_starts", 0, MAX_INT32)
    check_int(config.gradient_steps, "gradient_steps", 1, MAX_GRADIENT_STEPS)
    check_int(config.n_step, "n_step", 1, MAX_N_STEP)
    check_bool(config.layer_norm, "layer_norm")
    check_number(config.tau, "tau", 0.0, 1.0, open_low=True)
    check_number(config.gamma, "gamma", 0.0, 1.0)
    for name in positive:
        check_number(getattr(config, name), name, 0.0, math.inf, open_low=True)
    check_hidden(config.hidden)
    if not isinstance(config.replay, ReplayConfig):
        raise ConfigError("replay", f"must be a ReplayConfig or a kind, got {short_repr(config.replay)}")


def make(config: ReplayConfig) -> Replay:
    """The buffer a :class:`ReplayConfig` describes."""
    if config.kind == "uniform":
        return uniform(config.capacity)
    per = dataclasses.asdict(config)
    del per["kind"]
    return prioritized(**per) if config.kind == "prioritized" else rank_based(**per)


# ---------------------------------------------------------------------------------------
# Shared storage
# ---------------------------------------------------------------------------------------
def _init(example: Transition, capacity: int, n_priority: int, n_tree: int) -> ReplayState:
    data = jax.tree.map(lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example)
    zero = jnp.zeros((), jnp.int32)
    return ReplayState(
        data=data,
        pos=zero,
        size=zero,
        added=zero,
        priority=jnp.zeros((n_priority,), jnp.float32),
        tree=jnp.zeros((n_tree,), jnp.float32),
        max_priority=jnp.ones((), jnp.float32),
    )


def _write(state: ReplayState, batch: Transition) -> tuple[ReplayState, Array]:
    """Write ``n`` transitions at the cursor, overwriting the oldest; returns their slots (n,)."""
    capacity = _capacity(state)
    n = jax.tree.leaves(batch)[0].shape[0]
    idx = (state.pos + jnp.arange(n)) % capacity
    data = jax.tree.map(lambda buf, x: buf.at[idx].set(x.astype(buf.dtype)), state.data, batch)
    state = state._replace(
        data=data,
        pos=(state.pos + n) % capacity,
        size=jnp.minimum(state.size + n, capacity),
        added=state.added + n,
    )
    return state, idx


def _capacity(state: ReplayState) -> int:
    return jax.tree.leaves(state.data)[0].shape[0]


def _gather(state: ReplayState, idx: Array) -> Transition:
    return jax.tree.map(lambda buf: buf[idx], state.data)


def _beta(state: ReplayState, beta: float, beta_steps: int) -> Array:
    """β of eq. 12, linear from ``beta`` to 1 over ``beta_steps`` added transitions."""
    return optax.linear_schedule(beta, 1.0, beta_steps)(state.added)


def _importance_weights(prob: Array, size: Array, beta: Array) -> Array:
    """``(N · P(j))^-β`` (eq. 12) for the sampled ``prob`` (B,), divided by the batch max."""
    w = (size * prob) ** (-beta)
    return w / jnp.max(w)


def _new_priority(td_abs: Array, eps: float) -> Array:
    return jnp.abs(td_abs).astype(jnp.float32) + eps


def n_step(
    state: ReplayState, batch: Transition, idx: Array, n: int, gamma: float, stride: int
) -> Transition:
    """The uncorrected n-step transitions that start at the sampled slots ``idx`` (B,).

    ``batch`` is what ``sample`` returned for ``idx``. A training loop that adds one row per
    environment at every vector step writes the same environment's next step ``stride`` (its
    number of environments) slots later, ring wrap included; so the m-th next step of slot i is
    slot ``(i + m·stride) mod capacity``. Each transition is extended while that row exists
    (it was written after slot i), the episode goes on (the row's observation is exactly the
    previous row's ``next_obs``, which an episode's end, terminated or truncated, breaks by
    resetting) and no step so far terminated, up to ``n`` steps:

        reward = Σ_{k<m} γ^k r_k,   next_obs = s'_{m-1},   terminated = terminated_{m-1},
        discount = γ^m

    so a learner's target is ``reward + discount · (1 − terminated) · Q'(next_obs, ·)``.
    Near the write cursor and at episode ends m < n: a shorter return, still a valid target.
    "Uncorrected": the later rewards come from the behaviour policy that collected them, the
    usual n-step TD3/DDPG (D4PG, Rainbow) bias, small for short n and a slowly moving policy.

    Args:
      state: the buffer; batch: its sampled transitions (leaves (B, ...)); idx: their slots;
      n: the longest return (static); gamma: the discount; stride: the number of environments.
    """
    capacity = _capacity(state)
    newer = (state.pos - 1 - idx) % capacity  # rows written after slot i
    reward, next_obs, terminated = batch.reward, batch.next_obs, batch.terminated
    alive = ~terminated
    m = jnp.ones(idx.shape, jnp.int32)
    for k in range(1, n):
        j = (idx + k * stride) % capacity
        go = alive & (k * stride <= newer) & jnp.all(state.data.obs[j] == next_obs, axis=-1)
        reward = reward + jnp.where(go, gamma**k * state.data.reward[j], 0.0)
        next_obs = jnp.where(go[:, None], state.data.next_obs[j], next_obs)
        terminated = jnp.where(go, state.data.terminated[j], terminated)
        m = m + go
        alive = go & ~terminated
    return batch._replace(reward=reward, next_obs=next_obs, terminated=terminated,
                          discount=jnp.asarray(gamma, jnp.float32) ** m)


# ---------------------------------------------------------------------------------------
# Uniform
# ---------------------------------------------------------------------------------------
def uniform(capacity: int = 2**17) -> Replay:
    """Uniform sampling with replacement over the filled part; weights are all 1."""

    def init(example: Transition) -> ReplayState:
        return _init(example, capacity, 0, 0)

    def add(state: ReplayState, batch: Transition) -> ReplayState:
        return _write(state, batch)[0]

    def sample(state: ReplayState, key: Array, batch_size: int):
        idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
        return _gather(state, idx), idx, jnp.ones((batch_size,), jnp.float32)

    def update(state: ReplayState, idx: Array, td_abs: Array, where: Array | bool = True) -> ReplayState:
        del idx, td_abs, where
        return state

    return Replay(init, add, sample, update)


# ---------------------------------------------------------------------------------------
# Proportional PER (eq. 10) on a sum tree
# ---------------------------------------------------------------------------------------
def _leaves(capacity: int) -> int:
    return 1 << max(capacity - 1, 0).bit_length()


BLOCK_BITS = 4  # levels a tree walk crosses per step: 16 nodes read at once (fastest measured here)


def tree_set(tree: Array, idx: Array, values: Array) -> Array:
    """Set leaves ``idx`` (n,) of a flat sum tree to ``values`` (n,) and refresh their ancestors.

    Node 1 is the root, node ``k`` has children ``2k`` and ``2k+1``, leaf ``i`` is node
    ``L + i`` with ``L = len(tree) // 2`` a power of two. Duplicate indices are allowed (one
    value wins, and the sums stay consistent with the leaves).

    The refresh climbs :data:`BLOCK_BITS` levels per step: it reads the 16 nodes under each
    ancestor ``a`` four levels up and rewrites the 15 sums between them and ``a``, pairwise as a
    binary refresh would (so the tree is bit-identical to one refreshed level by level). On a
    CPU each step costs a few fixed-size operations, so 5 steps instead of 17 levels for 2^17
    leaves made sample + write-back 2.2x faster here (``benchmarks/learner_profile.py``).
    """
    n_leaves = tree.shape[0] // 2
    node = n_leaves + idx
    tree = tree.at[node].set(values)
    level = n_leaves.bit_length() - 1  # depth of ``node``
    while level > 0:
        k = min(BLOCK_BITS, level)
        ancestor = node >> k
        first = ancestor << k  # the 2^k nodes under ``ancestor``, k levels down, are contiguous
        sums = tree[first[:, None] + jnp.arange(1 << k)]
        nodes, new = [], []
        for _ in range(k):
            sums = sums[:, 0::2] + sums[:, 1::2]
            first = first >> 1
            nodes.append(first[:, None] + jnp.arange(sums.shape[1]))
            new.append(sums)
        tree = tree.at[jnp.concatenate(nodes, 1).ravel()].set(jnp.concatenate(new, 1).ravel())
        node, level = ancestor, level - k
    return tree


def tree_find(tree: Array, mass: Array) -> Array:
    """Leaf index (n,) whose prefix-sum interval holds each ``mass`` (n,) in ``[0, tree[1])``.

    The descent crosses :data:`BLOCK_BITS` levels per step: it reads the 16 descendants four
    levels down and picks the first whose running sum exceeds ``mass``. A subtree that sums to
    0 is never entered, so float rounding cannot pick an empty slot (a ``mass`` that rounding
    puts past a block's end goes to its last non-empty node).
    """
    n_leaves = tree.shape[0] // 2
    depth = n_leaves.bit_length() - 1
    node = jnp.ones_like(mass, dtype=jnp.int32)
    level = 0
    while level < depth:
        k = min(BLOCK_BITS, depth - level)
        width = 1 << k
        below = tree[(node << k)[:, None] + jnp.arange(width)]  # (n, width)
        running = jnp.cumsum(below, axis=1)
        j = jnp.sum(running <= mass[:, None], axis=1)  # the first with running sum > mass
        last = width - 1 - jnp.argmax((below > 0)[:, ::-1], axis=1)
        j = jnp.where(j >= width, last, j)
        mass = mass - jnp.take_along_axis(running - below, j[:, None], axis=1)[:, 0]
        node = (node << k) + j
        level += k
    return node - n_leaves


def prioritized(
    capacity: int = 2**17,
    alpha: float = 0.6,
    beta: float = 0.4,
    beta_steps: int = 100_000,
    eps: float = 1e-6,
) -> Replay:
    """Proportional prioritised replay: ``P(i) = p_i^α / Σ p^α`` (eq. 10), i.i.d. draws."""
    n_leaves = _leaves(capacity)

    def init(example: Transition) -> ReplayState:
        return _init(example, capacity, capacity, 2 * n_leaves)

    def add(state: ReplayState, batch: Transition) -> ReplayState:
        state, idx = _write(state, batch)
        p = jnp.full(idx.shape, state.max_priority)
        return state._replace(
            priority=state.priority.at[idx].set(p), tree=tree_set(state.tree, idx, p**alpha)
        )

    def sample(state: ReplayState, key: Array, batch_size: int):
        total = state.tree[1]
        idx = tree_find(state.tree, jax.random.uniform(key, (batch_size,)) * total)
        prob = state.tree[n_leaves + idx] / total
        w = _importance_weights(prob, state.size, _beta(state, beta, beta_steps))
        return _gather(state, idx), idx, w

    def update(state: ReplayState, idx: Array, td_abs: Array, where: Array | bool = True) -> ReplayState:
        p = _new_priority(td_abs, eps)
        return state._replace(
            priority=state.priority.at[idx].set(jnp.where(where, p, state.priority[idx])),
            tree=tree_set(state.tree, idx, jnp.where(where, p**alpha, state.tree[n_leaves + idx])),
            max_priority=jnp.where(where, jnp.maximum(state.max_priority, jnp.max(p)), state.max_priority),
        )

    return Replay(init, add, sample, update)


# ---------------------------------------------------------------------------------------
# Rank-based PER (eq. 11), exact
# ---------------------------------------------------------------------------------------
def rank_based(
    capacity: int = 2**17,
    alpha: float = 0.6,
    beta: float = 0.4,
    beta_steps: int = 100_000,
    eps: float = 1e-6,
) -> Replay:
    """Rank-based prioritised replay: ``p_i = 1/rank(i)`` (eq. 11), ``P ∝ p^α``.

    Ranks are recomputed exactly at every ``sample`` by sorting the stored ``|δ| + ε``
    (ties, such as fresh transitions sharing the max priority, keep slot order).
    """

    def init(example: Transition) -> ReplayState:
        return _init(example, capacity, capacity, 0)

    def add(state: ReplayState, batch: Transition) -> ReplayState:
        state, idx = _write(state, batch)
        return state._replace(priority=state.priority.at[idx].set(state.max_priority))

    def sample(state: ReplayState, key: Array, batch_size: int):
        filled = jnp.arange(capacity) < state.size
        order = jnp.argsort(jnp.where(filled, -state.priority, jnp.inf), stable=True)
        mass = jnp.where(filled, jnp.arange(1, capacity + 1, dtype=jnp.float32) ** (-alpha), 0.0)
        cdf = jnp.cumsum(mass)
        # side="right" skips zero-mass (empty) ranks; the clip guards u·total rounding to total.
        rank0 = jnp.searchsorted(cdf, jax.random.uniform(key, (batch_size,)) * cdf[-1], side="right")
        rank0 = jnp.minimum(rank0, state.size - 1)
        w = _importance_weights(mass[rank0] / cdf[-1], state.size, _beta(state, beta, beta_steps))
        idx = order[rank0]
        return _gather(state, idx), idx, w

    def update(state: ReplayState, idx: Array, td_abs: Array, where: Array | bool = True) -> ReplayState:
        p = _new_priority(td_abs, eps)
        return state._replace(
            priority=state.priority.at[idx].set(jnp.where(where, p, state.priority[idx])),
            max_priority=jnp.where(where, jnp.maximum(state.max_priority, jnp.max(p)), state.max_priority),
        )

    return Replay(init, add, sample, update)
