"""A minimal functional-environment description the learners train on.

:class:`FunctionalEnv` bundles pure ``reset`` and auto-resetting ``step`` with their params.
Actions are always in ``[−1, 1]^action_size``; ``step`` returns
``(obs, state, reward, terminated, truncated, info)`` where, for a finished episode, ``obs``
and ``state`` already belong to the next episode and ``info["final_obs"]`` is the true last
observation (needed to bootstrap truncated episodes).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NoReturn

import jax
import jax.numpy as jnp
import numpy as np

from uavpath.world import env as uav_env

Array = jax.Array


def _static() -> Any:
    return field(metadata={"static": True})


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class FunctionalEnv:
    """A pytree whose only leaves are ``params``; the functions and sizes are static.

    So a jitted function taking a ``FunctionalEnv`` compiles once per env *kind* and can be
    called again with other params (or vmapped over them).
    """

    params: Any
    reset: Callable[[Array, Any], tuple[Array, Any]] = _static()  # (key, params) -> (obs, state)
    step: Callable[..., tuple] = _static()  # (key, state, action, params) -> 6-tuple, autoreset
    obs_size: int = _static()
    action_size: int = _static()
    # Optional batched step (keys (N, 2), states, actions (N, A), params) with the semantics of
    # vmap(step); uavpath's resets only the finished environments, far cheaper than vmap.
    vector_step: Callable[..., tuple] | None = field(default=None, metadata={"static": True})
    # Optional batched reset (keys (N, 2), params) -> (obs (N, O), states), as vmap(reset).
    vector_reset: Callable[..., tuple] | None = field(default=None, metadata={"static": True})
    # Privileged state for an asymmetric critic, beside the observation: (state, params) ->
    # (privileged_size,) of the state an observation belongs to. With privileged_size > 0, step's
    # info["privileged"] holds it for the state the step ended in (the true last one where an
    # episode ended, as info["final_obs"]). vector_privileged: the batched one, as vmap(privileged).
    privileged_size: int = field(default=0, metadata={"static": True})
    privileged: Callable[[Any, Any], Array] | None = field(default=None, metadata={"static": True})
    vector_privileged: Callable[[Any, Any], Array] | None = field(default=None, metadata={"static": True})

    def batched_step(self) -> Callable[..., tuple]:
        """The step of N environments at once."""
        return self.vector_step or jax.vmap(self.step, in_axes=(0, 0, 0, None))

    def batched_reset(self) -> Callable[..., tuple]:
        """The reset of N environments at once."""
        return self.vector_reset or jax.vmap(self.reset, in_axes=(0, None))

    def batched_privileged(self) -> Callable[[Any, Any], Array]:
        """The privileged state of N environments at once: ``(states, params) -> (N, privileged_size)``."""
        if not self.privileged_size:
            raise ValueError("this environment has no privileged state (privileged_size 0)")
        return self.vector_privileged or jax.vmap(self.privileged, in_axes=(0, None))  # type: ignore[return-value, type-var]  # why: privileged_size > 0 comes with privileged; vmap rejects None


def uavpath_env(scenario: str = "E1", **env_changes: Any) -> FunctionalEnv:
    """The UAV world of :mod:`uavpath.world.env` for a scenario name/path, with EnvConfig overrides."""
    params = uav_env.make_params(scenario, **env_changes)
    return FunctionalEnv(
        reset=uav_env.reset,
        step=uav_env.autoreset_step,
        vector_step=uav_env.vector_autoreset_step,
        params=params,
        obs_size=uav_env.obs_size(params),
        action_size=uav_env.ACTION_SIZE,
        privileged_size=uav_env.privileged_size(params),
        privileged=uav_env.privileged,
    )


@dataclass(frozen=True)
class _Groups:
    """Batched reset and step of a :func:`mixture`: group ``k`` is ``counts[k]`` environments of
    ``envs[k]``, side by side along the env axis. A frozen dataclass of module-level functions,
    so that equal mixtures compare and hash alike."""

    envs: tuple[FunctionalEnv, ...]  # with their params stripped: only the static parts
    counts: tuple[int, ...]

    def _split(self, x: Any) -> list[Any]:
        n = sum(self.counts)
        if jax.tree.leaves(x)[0].shape[0] != n:
            raise ValueError(f"a mixture of {self.counts} environments needs {n} along the env axis, "
                             f"got {jax.tree.leaves(x)[0].shape[0]}")
        bounds = np.cumsum((0, *self.counts))
        return [jax.tree.map(lambda a, i=i: a[bounds[i]:bounds[i + 1]], x) for i in range(len(self.counts))]

    def reset(self, keys: Array, params: tuple) -> tuple[Array, tuple]:
        out = [e.batched_reset()(k, p) for e, k, p in zip(self.envs, self._split(keys), params, strict=True)]
        return jnp.concatenate([o for o, _ in out]), tuple(s for _, s in out)

    def step(self, keys: Array, states: tuple, actions: Array, params: tuple) -> tuple:
        out = [e.batched_step()(k, s, a, p) for e, k, s, a, p in
               zip(self.envs, self._split(keys), states, self._split(actions), params, strict=True)]
        obs, new_states, reward, terminated, truncated, info = zip(*out, strict=True)
        cat = lambda parts: jax.tree.map(lambda *xs: jnp.concatenate(xs), *parts)  # noqa: E731
        return cat(obs), tuple(new_states), cat(reward), cat(terminated), cat(truncated), cat(info)

    def privileged(self, states: tuple, params: tuple) -> Array:
        return jnp.concatenate([e.batched_privileged()(s, p) for e, s, p in
                                zip(self.envs, states, params, strict=True)])


@dataclass(frozen=True)
class _GroupsCall:
    """``groups.<method>`` as a value: bound methods compare their object by identity, and a
    static field of a jitted argument must compare equal to reuse a compiled program."""

    groups: _Groups
    method: str  # "reset", "step" or "privileged"

    def __call__(self, *args: Any) -> Any:
        return getattr(self.groups, self.method)(*args)


def _batched_only(*args: Any) -> NoReturn:
    raise TypeError("a mixture resets and steps its groups together: use FunctionalEnv.batched_reset() "
                    "and batched_step()")


def mixture(envs: Sequence[FunctionalEnv], counts: Sequence[int]) -> FunctionalEnv:
    """Several environments trained on at once: ``counts[k]`` copies of ``envs[k]``, their
    batches side by side along the env axis (so ``n_envs = sum(counts)``, in group order).

    The environments may differ in shapes (obstacle counts, motion): each group is reset and
    stepped as its own batch, in one jitted program, and their observations, rewards, flags
    and infos are concatenated. They must share the observation and action sizes and the
    info layout, and the privileged state's size (concatenated per group like the
    observations). ``params`` is the tuple of the groups' params; there is no single-env reset,
    step or privileged state, only the batched ones.
    """
    envs, counts = tuple(envs), tuple(int(c) for c in counts)
    if not envs or len(envs) != len(counts) or min(counts) < 1:
        raise ValueError(f"need one count >= 1 per environment: {len(envs)} environments, counts {counts}")
    for e in envs[1:]:
        if (e.obs_size, e.action_size) != (envs[0].obs_size, envs[0].action_size):
            raise ValueError(f"mixed environments must share observation and action sizes: "
                             f"{(envs[0].obs_size, envs[0].action_size)} and {(e.obs_size, e.action_size)}")
        if e.privileged_size != envs[0].privileged_size:
            raise ValueError(f"mixed environments must share the privileged state's size: "
                             f"{envs[0].privileged_size} and {e.privileged_size}")
    groups = _Groups(tuple(dataclasses.replace(e, params=None) for e in envs), counts)
    return FunctionalEnv(
        params=tuple(e.params for e in envs),
        reset=_batched_only,
        step=_batched_only,
        obs_size=envs[0].obs_size,
        action_size=envs[0].action_size,
        vector_step=_GroupsCall(groups, "step"),
        vector_reset=_GroupsCall(groups, "reset"),
        privileged_size=envs[0].privileged_size,
        privileged=_batched_only,
        vector_privileged=_GroupsCall(groups, "privileged"),
    )


def from_gymnasium_funcenv(funcenv: Any, max_episode_steps: int = 200, params: Any = None) -> FunctionalEnv:
    """Wrap a Gymnasium ``FuncEnv`` (e.g. ``PendulumFunctional()``) with a time limit and autoreset.

    The state becomes ``(inner_state, t)``; ``t >= max_episode_steps`` without a terminal state
    is a truncation. Actions in ``[−1, 1]`` are mapped affinely onto the env's Box bounds.
    ``params`` defaults to ``funcenv.default_params``.
    """
    space = funcenv.action_space
    low, high = np.asarray(space.low, np.float32), np.asarray(space.high, np.float32)
    scale, offset = (high - low) / 2.0, (high + low) / 2.0

    def reset(key: Array, params: Any) -> tuple[Array, tuple[Any, Array]]:
        k_init, k_obs = jax.random.split(key)
        inner = funcenv.initial(k_init, params)
        obs = jnp.asarray(funcenv.observation(inner, k_obs, params), jnp.float32)
        return obs, (inner, jnp.zeros((), jnp.int32))

    def step(key: Array, state: tuple[Any, Array], action: Array, params: Any):
        inner, t = state
        k_step, k_reward, k_obs, k_reset = jax.random.split(key, 4)
        a = offset + scale * jnp.clip(action, -1.0, 1.0)
        next_inner = funcenv.transition(inner, a, k_step, params)
        reward = jnp.asarray(funcenv.reward(inner, a, next_inner, k_reward, params), jnp.float32)
        terminated = jnp.asarray(funcenv.terminal(next_inner, k_obs, params), bool)
        t = t + 1
        truncated = (t >= max_episode_steps) & ~terminated
        obs = jnp.asarray(funcenv.observation(next_inner, k_obs, params), jnp.float32)
        obs_reset, state_reset = reset(k_reset, params)
        done = terminated | truncated
        next_state = jax.tree.map(lambda a, b: jnp.where(done, a, b), state_reset, (next_inner, t))
        info = {"final_obs": obs}
        return jnp.where(done, obs_reset, obs), next_state, reward, terminated, truncated, info

    return FunctionalEnv(
        reset=reset,
        step=step,
        params=funcenv.default_params if params is None else params,
        obs_size=int(np.prod(funcenv.observation_space.shape)),
        action_size=int(np.prod(space.shape)),
    )
