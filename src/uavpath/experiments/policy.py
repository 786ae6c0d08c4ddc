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

Errors are one line each, as the command line's: a source that is not a run folder (or
``"best"``) raises a :class:`~uavpath.validate.UserError` naming it, and an observation of the
wrong size, or one holding NaN or infinity, given to ``numpy`` or ``step``, a
:class:`PolicyError` (a ``ValueError``) with the expected shape. ``jax`` checks the size only:
it is traced, so a NaN observation gives a NaN action there, as any jitted function would.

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
from uavpath.validate import UserError, short_repr
from uavpath.world import env as core


class PolicyError(UserError, ValueError):
    """A source :func:`load` cannot read as a policy, or an observation a policy cannot fly on
    (of another size, or not finite); the message says what was expected."""


class Policy(NamedTuple):
    """A greedy policy and the environment options its observation needs (``obs_size`` values)."""

    jax: Callable[[jax.Array], jax.Array]  # obs (..., obs_size) -> action (..., 4): jit, vmap, grad it
    numpy: Callable[[np.ndarray], np.ndarray]  # the same, numpy float32 in and out
    env: dict[str, Any]  # EnvConfig overrides (e.g. lidar_rate): make_params(scenario, **env)
    recurrent: bool  # True: jax and numpy raise TypeError, fly by step
    init_state: Callable[[int], np.ndarray]  # n -> the state of n episodes at their first step (n, S)
    step: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]  # (state, obs (n, ...)) ->
    # (state', action (n, 4)), numpy, jitted inside
    obs_size: int  # the observation's last axis


@jax.jit
def _act(policy: Any, obs: jax.Array) -> jax.Array:
    return policy(obs)


@jax.jit
def _step(policy: Any, state: jax.Array, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    return policy.step(state, obs) if getattr(policy, "recurrent", False) else (state, policy(obs))


def load(source: str | Path) -> Policy:
    """The greedy policy of run folder ``source``, or of the shipped agent for ``"best"`` (a run
    folder named ``best`` is ``Path("best")`` or ``"./best"``). A source of another type, an
    empty one, or a missing or foreign folder is a :class:`~uavpath.validate.UserError` naming
    it (:class:`PolicyError` for the first two)."""
    if not isinstance(source, (str, Path)):
        raise PolicyError(f"load_policy: source must be a run folder (str or pathlib.Path) or \"best\", "
                          f"got {type(source).__name__} {short_repr(source)}")
    if isinstance(source, str) and not source:
        raise PolicyError('load_policy: source is empty; give a run folder or "best" (the current '
                          'folder is ".")')
    act: Any  # a rollout policy: the shipped Actor or a run's Greedy (recurrent ones have init_state)
    if isinstance(source, str) and source == "best":
        best = shipped.load()
        act, env, size = best.actor, dict(best.env), int(best.manifest["obs_size"])
    else:
        cfg, agent_cfg, agent, _ = evaluate.load_run(source)
        act, env = rollout.Greedy(agent_cfg, agent), dict(cfg.env)
        size = core.obs_size(core.make_params(cfg.scenarios[0], **cfg.env))
    recurrent = getattr(act, "recurrent", False)

    def checked(obs: Any, finite: bool = True) -> Any:
        """``obs`` if its last axis has ``size`` values (and, with ``finite``, no NaN or inf)."""
        shape = np.shape(obs)
        if not shape or shape[-1] != size:
            raise PolicyError(f"an observation of this policy has {size} values, shape (..., {size}) "
                              f"(env options {env}), got shape {tuple(shape)}")
        if finite and not np.all(np.isfinite(obs)):
            raise PolicyError(f"the observation holds NaN or infinite values (shape {tuple(shape)}); a "
                              "policy acts on finite observations")
        return obs

    f32 = lambda a: np.asarray(a, np.float32)  # noqa: E731
    return Policy(
        lambda obs: act(checked(obs, finite=False)),
        lambda obs: np.asarray(_act(act, checked(f32(obs)))), env, recurrent,
        lambda n: np.asarray(act.init_state(n)) if recurrent else np.zeros((n, 0), np.float32),
        lambda state, obs: jax.device_get(_step(act, f32(state), checked(f32(obs)))),
        size,
    )
