"""The ``seen`` baseline: the oracle's planner, knowing only the obstacles its LIDAR has hit.

The oracle (:func:`uavpath.baselines.plan` and :func:`~uavpath.baselines.track`)
knows every obstacle from the reset, so its success rate says what a world allows. This
planner plans and tracks exactly as it does, but around the obstacles that at least one LIDAR
ray of the observation (:func:`uavpath.world.lidar.hit_obstacle`) has
returned from so far in the episode. Once hit, an obstacle is known for good: its true shape
and its motion from then on (bounces included), as the oracle knows them. An obstacle never
hit is planned through as empty space. Whenever the known set grows, it plans again from the
current state (position and time); otherwise it keeps its plan. Its success rate estimates
what a LIDAR-only policy with perfect memory, perfect shape and motion estimates and the
oracle's planner could reach.

A memory is a :class:`Memory`; :func:`start` makes it from the reset state, :func:`remember`
updates it after each step, and the action is ``baselines.track(memory.plan, state, params)``.
All numpy.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from uavpath import baselines
from uavpath.world.params import EnvParams, EnvState


class Memory(NamedTuple):
    """What the planner knows: the obstacles hit so far, and its current plan."""

    known: np.ndarray  # (N,) bool: obstacle i has been hit by a ray in this episode
    plan: baselines.Plan  # planned around the known obstacles from the last time they grew
    plans: int  # plans made in this episode (the first one at the reset included)


def _grow(known: np.ndarray, ray_hits: np.ndarray) -> np.ndarray:
    """``known`` with the obstacles of ``ray_hits`` (R,) (``-1``: no obstacle) added."""
    grown = known.copy()
    grown[ray_hits[ray_hits >= 0]] = True
    return grown


def start(params: EnvParams, state: EnvState, ray_hits: np.ndarray) -> Memory:
    """The memory at the reset ``state`` (numpy ``params``), whose rays return from
    ``ray_hits`` (:func:`uavpath.world.lidar.hit_obstacle`): those obstacles known, and a plan around them."""
    known = _grow(np.zeros(np.asarray(state.obstacle_xy).shape[0], bool), np.asarray(ray_hits))
    return Memory(known, baselines.plan(params, state, known), 1)


def remember(memory: Memory, params: EnvParams, state: EnvState, ray_hits: np.ndarray) -> Memory:
    """The memory after a step to ``state``, whose rays return from ``ray_hits``: the same
    one while they add no obstacle to the known ones, else the grown set and a new plan from
    ``state``."""
    known = _grow(memory.known, np.asarray(ray_hits))
    if np.array_equal(known, memory.known):
        return memory
    return Memory(known, baselines.plan(params, state, known), memory.plans + 1)
