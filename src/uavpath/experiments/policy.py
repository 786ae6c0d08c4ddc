"""A trained policy to fly from your own code: ``uavpath.load_policy(RUN_DIR | "best")``.

::

    import uavpath
    policy = uavpath.load_policy("best")            # the agent shipped in the package
    params = uavpath.world.env.make_params("E6", **policy.env)   # the options it observes
    action = policy.jax(obs)                        # jittable: obs (..., n) -> action (..., 4)
    action = policy.numpy(np.asarray(obs))          # numpy in, numpy out (jitted inside)

Both faces are the greedy policy that ``uavpath evaluate`` flies: for a run folder its
model-selected weights where it validated, else its last checkpoint
(:func:`uavpath.experiments.evaluate.load_run`); for ``"best"`` the shipped actor
(:mod:`uavpath.experiments.shipped`).

A recurrent policy (``ppo-gru``) has memory, so it has no ``obs -> action`` face: it flies by
``step`` from ``init_state`` at every episode's start, which every policy has (a feed-forward
one with a state of size 0), so that one loop flies any::

    state = policy.init_state(1)                     # at each reset
    state, action = policy.step(state, obs[None])    # numpy (1, S), (1, n) -> (1, S), (1, 4)
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from uavpath.experiments import evaluate, rollout, shipped


class Policy(NamedTuple):
    """A greedy policy and the environment options its observation needs."""

    jax: Callable[[jax.Array], jax.Array]  # obs (..., obs_size) -> action (..., 4): jit, vmap, grad it
    numpy: Callable[[np.ndarray], np.ndarray]  # the same, numpy float32 in and out
    env: dict[str, Any]  # EnvConfig overrides (e.g. lidar_rate): make_params(scenario, **env)
    recurrent: bool  # True: jax and numpy raise TypeError, fly by step
    init_state: Callable[[int], np.ndarray]  # n -> the state of n episodes at their first step (n, S)
    step: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]  # (state, obs (n, ...)) ->
    # (state', action (n, 4)), numpy, jitted inside


@jax.jit
def _act(policy: Any, obs: jax.Array) -> jax.Array:
    return policy(obs)


@jax.jit
def _step(policy: Any, state: jax.Array, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    return policy.step(state, obs) if getattr(policy, "recurrent", False) else (state, policy(obs))


def load(source: str | Path) -> Policy:
    """The greedy policy of run folder ``source``, or of the shipped agent for ``"best"`` (a run
    folder named ``best`` is ``Path("best")`` or ``"./best"``). A missing or foreign folder is
    a :class:`~uavpath.validate.UserError` naming it."""
    if isinstance(source, str) and source == "best":
        best = shipped.load()
        act, env = best.actor, dict(best.env)
    else:
        cfg, agent_cfg, agent, _ = evaluate.load_run(source)
        act, env = rollout.Greedy(agent_cfg, agent), dict(cfg.env)
    recurrent = getattr(act, "recurrent", False)
    f32 = lambda a: np.asarray(a, np.float32)  # noqa: E731
    return Policy(
        lambda obs: act(obs), lambda obs: np.asarray(_act(act, f32(obs))), env, recurrent,
        lambda n: np.asarray(act.init_state(n)) if recurrent else np.zeros((n, 0), np.float32),
        lambda state, obs: jax.device_get(_step(act, f32(state), f32(obs))),
    )
