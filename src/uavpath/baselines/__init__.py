"""Baseline policies that learn nothing, and the safety layer: what a learner is measured against.

A room of its own above the world (it reads the world's observation and state) and below the
experiments that fly it (docs/architecture.md). This face re-exports the public names of its
modules, one concept each:

* :mod:`uavpath.baselines.rules`: the two jittable rule policies, read from the observation
  alone: :class:`Goal` (at the goal, avoiding nothing) and :class:`Reactive` (the LIDAR's free
  corridor closest to the goal, constants :data:`REACTIVE`), and :func:`make`, which builds
  one by name (:data:`JITTABLE`);
* :mod:`uavpath.baselines.safety`: the safety layer for any of them or for a learned actor,
  :class:`Shielded` and :func:`shield` (:data:`SHIELD_HORIZON`);
* :mod:`uavpath.baselines.oracle`: the A* oracle, which knows the whole state: :func:`plan`
  (a :class:`Plan`, on a :data:`CELL` grid, :data:`MARGIN` from every obstacle) and
  :func:`track`, numpy and per episode;
* :mod:`uavpath.baselines.seen`: the oracle's planner around only what the LIDAR has hit. It is
  not imported here (it plans through this face's :func:`plan`): ``from uavpath.baselines
  import seen``.

:data:`NAMES` are the baselines ``uavpath evaluate --policy`` flies.
"""

from __future__ import annotations

from uavpath.baselines.oracle import CELL, CRUISE, HORIZON, MARGIN, MAX_EXPANSIONS, Plan, plan, track
from uavpath.baselines.rules import JITTABLE, REACTIVE, Goal, Reactive, make
from uavpath.baselines.safety import SHIELD_HORIZON, Shielded, shield

__all__ = ["CELL", "CRUISE", "HORIZON", "JITTABLE", "MARGIN", "MAX_EXPANSIONS", "NAMES", "REACTIVE",
           "SHIELD_HORIZON", "Goal", "Plan", "Reactive", "Shielded", "make", "plan", "shield", "track"]

NAMES = (*JITTABLE, "oracle", "seen")
