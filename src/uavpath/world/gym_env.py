"""Gymnasium faces of the functional core: ``gymnasium.Env`` and a ``vmap``-backed ``VectorEnv``.

Numpy in, numpy out. ``import uavpath`` registers ``uavpath/E0-v0`` … ``uavpath/E8-v0``::

    env = gymnasium.make("uavpath/E5-v0", render_mode="rgb_array")
    envs = gymnasium.make_vec("uavpath/E5-v0", num_envs=1024)   # one jitted vmap, not 1024 objects

Any keyword of :class:`uavpath.world.config.EnvConfig` can be passed to ``make`` (``reward="progress"``).
The single environment keeps its state on the JAX side as one flat array and brings back one
packed array per step, so a step costs one jitted call and one transfer. Both adapters wait
for every result at once, so creating one switches JAX:CPU to synchronous dispatch if JAX
has not started yet and ``JAX_CPU_ENABLE_ASYNC_DISPATCH`` is unset
(:func:`uavpath.world.cpu.prefer_synchronous_dispatch`): it is process-wide and changes no result.
Creating one also turns on JAX's persistent compilation cache (:mod:`uavpath.world.compile_cache`),
so a second process skips the compilation of reset and step.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space
from jax.flatten_util import ravel_pytree

from uavpath.world import compile_cache, cpu, sharding
from uavpath.world import env as core
from uavpath.world.scenario import Scenario

_OUTCOMES = ("success", "collision", "out_of_bounds", "timeout")
_TERMS = ("step", "angle", "obstacle", "distance")
_EXTRAS = ("distance_to_goal", "clearance", "travelled")
# Packed step output: obs (obs_size: 36; 50 with lidar_rate; 53 with obs_position too) | reward,
# terminated, truncated | outcomes | terms | extras | pos.
_N_SCALARS = 3 + len(_OUTCOMES) + len(_TERMS) + len(_EXTRAS)


def _spaces(params: core.EnvParams) -> tuple[spaces.Box, spaces.Box]:
    low, high = core.observation_bounds(params)
    obs_space = spaces.Box(low, high, (core.obs_size(params),), np.float32)
    act_space = spaces.Box(-1.0, 1.0, (core.ACTION_SIZE,), np.float32)
    return obs_space, act_space


def _pack(obs, reward, terminated, truncated, info, pos) -> jax.Array:
    scalars = [reward, terminated, truncated]
    scalars += [info[k] for k in _OUTCOMES] + [info["reward_terms"][k] for k in _TERMS]
    scalars += [info[k] for k in _EXTRAS]
    packed = jnp.stack([jnp.asarray(x, jnp.float32) for x in scalars], axis=-1)
    return jnp.concatenate([obs, packed, pos], axis=-1)


def _unpack_info(row: list[float]) -> dict[str, Any]:
    """Info dict from the scalar part of a packed row (after obs, reward, flags) as a list."""
    i = 3
    info: dict[str, Any] = {k: row[i + j] > 0.5 for j, k in enumerate(_OUTCOMES)}
    i += len(_OUTCOMES)
    info["reward_terms"] = dict(zip(_TERMS, row[i : i + len(_TERMS)], strict=True))
    i += len(_TERMS)
    info.update(zip(_EXTRAS, row[i : i + len(_EXTRAS)], strict=True))
    return info


def check_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` as float32 of ``shape``; NaN, inf or a wrong shape raise ValueError."""
    a = np.asarray(action, dtype=np.float32)
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {a.shape}")
    # A sum of Python floats (float64) cannot overflow from float32 values: inf or NaN only
    # where an action is. Faster than np.isfinite for one action.
    if a.size <= 16 and math.isfinite(sum(a.ravel().tolist())):
        return a
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {a.tolist()}")
    return a


class UAVPathEnv(gymnasium.Env):
    """One UAV world as a ``gymnasium.Env``; see :mod:`uavpath.world.env` for the dynamics.

    Args:
      scenario: a preset name (``"E1"`` … ``"E8"``, ``"E0"``), a TOML path or a Scenario.
      render_mode: ``None``, ``"rgb_array"`` or ``"human"`` (a matplotlib 3-D window).
      **env_changes: fields of :class:`uavpath.world.config.EnvConfig` to override.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def __init__(self, scenario: str | Scenario = "E1", render_mode: str | None = None, **env_changes: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        cpu.prefer_synchronous_dispatch()  # before make_params, which may start JAX
        compile_cache.enable()
        self.params = core.make_params(scenario, **env_changes)
        self.observation_space, self.action_space = _spaces(self.params)
        self.render_mode = render_mode
        # The flat layout of the state from its shapes alone: running reset eagerly here
        # would dispatch (and compile) its thousands of operations one by one.
        _, self._unravel = ravel_pytree(core.EnvState.zeros(self.params))
        params, unravel = self.params, self._unravel
        key = jax.random.PRNGKey(0)  # the dynamics are deterministic: step ignores its key

        def reset_flat(stream):  # the split of the episode key stream and the reset in one call
            stream, k = jax.random.split(stream)
            obs, state = core.reset(k, params)
            return stream, ravel_pytree(state)[0], obs, state.pos, state.layout_ok

        def step_flat(flat, action):
            obs, state, reward, term, trunc, info = core.step(key, unravel(flat), action, params)
            return ravel_pytree(state)[0], _pack(obs, reward, term, trunc, info, state.pos)

        self._reset_flat = jax.jit(reset_flat)
        self._step_flat = jax.jit(step_flat)
        self._key: jax.Array | None = None
        self._flat: jax.Array | None = None
        self._trail: list[np.ndarray] = []
        self._figure = None

    @property
    def state(self) -> core.EnvState:
        """The current functional state (JAX arrays)."""
        if self._flat is None:
            raise RuntimeError("call reset() before reading the state")
        return self._unravel(self._flat)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or self._key is None:
            self._key = jax.random.PRNGKey(int(self.np_random.integers(2**31)))
        self._key, self._flat, *out = self._reset_flat(self._key)
        obs, pos, layout_ok = jax.device_get(out)
        self._trail = [pos]
        info = {"layout_ok": bool(layout_ok)}
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action):
        if self._flat is None:
            raise RuntimeError("call reset() before step()")
        a = check_action(action, self.action_space.shape)
        self._flat, packed = self._step_flat(self._flat, a)
        row = np.asarray(packed)
        n = self.observation_space.shape[0]
        obs = row[:n]
        rest = row[n : n + _N_SCALARS].tolist()  # Python floats at once
        info = _unpack_info(rest)
        terminated, truncated = rest[1] > 0.5, rest[2] > 0.5
        if terminated or truncated:
            info["is_success"] = info["success"]  # the key Stable-Baselines3 logs
        self._trail.append(row[n + _N_SCALARS :].copy())
        if self.render_mode == "human":
            self.render()
        return obs, rest[0], terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; nothing to draw")
            return None
        from uavpath.world import render

        trail = np.stack(self._trail) if self._trail else None
        if self.render_mode == "rgb_array":
            return render.render_frame(self.params, self.state, trail=trail)
        self._figure = render.show_human(self.params, self.state, trail=trail, figure=self._figure)
        return None

    def close(self):
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None


class UAVPathVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` UAV worlds stepped by one jitted ``vmap`` (same-step autoreset).

    When an episode ends, the returned observation is already the first of the next
    episode; the true last observation is ``infos["final_obs"]`` (rows flagged by
    ``infos["_final_obs"]``), as in Gymnasium's ``AutoresetMode.SAME_STEP``.

    ``devices``: split the environments over this many JAX devices (default: as many of
    the local devices as divide ``num_envs``). On CPU there is one device unless
    :func:`uavpath.world.cpu.use_cores` ran first; then each core steps its share, about
    2x faster on 2 cores. The results are the same either way.
    """

    metadata = {
        "render_modes": [],
        "autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Scenario = "E1",
        devices: int | None = None,
        **env_changes: Any,
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        env_changes.pop("render_mode", None)
        env_changes.pop("max_episode_steps", None)
        cpu.prefer_synchronous_dispatch()
        compile_cache.enable()
        self.num_envs = num_envs
        self.params = core.make_params(scenario, **env_changes)
        self.single_observation_space, self.single_action_space = _spaces(self.params)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.devices = sharding.device_share(num_envs, devices)

        def step_share(keys, states, actions, params):  # one device's share of the envs
            obs, states, reward, term, trunc, info = core.vector_autoreset_step(keys, states, actions, params)
            return states, _pack(obs, reward, term, trunc, info, states.pos), info["final_obs"]

        split = functools.partial(sharding.split_envs, n_envs=num_envs, devices=self.devices)
        reset_some = split(jax.vmap(core.reset, in_axes=(0, None)), replicated=(1,))
        step_some = split(step_share, replicated=(3,))
        params = self.params

        def step_all(key, states, actions):
            keys = jax.random.split(key, num_envs + 1)
            return keys[0], *step_some(keys[1:], states, actions, params)

        self._reset_all = jax.jit(lambda keys: reset_some(keys, params))
        self._step_all = jax.jit(step_all)
        self._key: jax.Array | None = None
        self._states: core.EnvState | None = None  # batched: (num_envs, ...) leaves

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None or self._key is None:
            rng = np.random.default_rng(seed)
            self._key = jax.random.PRNGKey(int(rng.integers(2**31)))
        self._key, k = jax.random.split(self._key)
        obs, self._states = self._reset_all(jax.random.split(k, self.num_envs))
        return np.asarray(obs), {"layout_ok": np.asarray(self._states.layout_ok)}

    def step(self, actions):
        if self._states is None:
            raise RuntimeError("call reset() before step()")
        a = check_action(actions, self.action_space.shape)
        self._key, self._states, packed, final_obs = self._step_all(self._key, self._states, a)
        rows, final_obs = jax.device_get((packed, final_obs))
        n = self.single_observation_space.shape[0]
        obs = rows[:, :n]
        rest = rows[:, n:]
        reward = rest[:, 0]
        terminated, truncated = rest[:, 1] > 0.5, rest[:, 2] > 0.5
        done = terminated | truncated
        i = 3
        infos: dict[str, Any] = {}
        for k in _OUTCOMES:
            infos[k] = rest[:, i] > 0.5
            i += 1
        for k in _TERMS:
            infos[f"reward_{k}"] = rest[:, i]
            i += 1
        for k in _EXTRAS:
            infos[k] = rest[:, i]
            i += 1
        infos["final_obs"] = final_obs
        infos["_final_obs"] = done
        return obs, reward, terminated, truncated, infos
