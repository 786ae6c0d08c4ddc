"""Demonstrations: transitions flown by the planning oracle, for a learner to replay.

A run with ``demo_episodes = N`` (``RunConfig``) first flies ``N`` oracle episodes
(:func:`uavpath.experiments.rollout.oracle_flight`: space-time A* over the whole map and every
obstacle's motion, tracked through the same dynamics) in each of ``demo_scenarios`` and keeps
every step as a transition ``(obs, action, reward, next_obs, terminated)`` in the observation
the learner sees (its LIDAR, not the oracle's map). The learner then fills a share
``demo_ratio`` of every minibatch with demonstrations drawn uniformly, the rest from its
replay buffer (:func:`uavpath.agents.loop.train_chunk`): the "symmetric sampling" of RLPD
(Ball et al. 2023, "Efficient online reinforcement learning with offline data"), with the
oracle's flights as the offline data. Demonstrations are never overwritten, so the critic
keeps seeing how a crossing through moving obstacles succeeds long after its own buffer has
turned over.

The demonstration worlds are drawn from ``seed + DEMO_SEED_OFFSET``: not training's worlds
(``seed``), not the validation's (``seed + 2 000 000``), not the test's (``seed + 1 000 000``).
They are written to ``demos.npz`` in the run folder (:data:`DEMOS_FILE`) before the first
chunk, so a resumed run reads them instead of planning again, and their cost is part of the
run's wall time.
"""

from __future__ import annotations

import json
import time
import zipfile
from pathlib import Path
from typing import Any

import jax
import numpy as np

from uavpath import files
from uavpath.agents.replay import Transition
from uavpath.experiments import rollout
from uavpath.validate import UserError
from uavpath.world import env as core

DEMO_SEED_OFFSET = 3_000_000  # not training's seed, nor validation's + 2 000 000, nor the test's + 1 000 000
DEMOS_FILE = "demos.npz"
FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


class DemosError(UserError, ValueError):
    """A demonstrations file that is missing a field, damaged, or another run's (the CLI
    reports it in one line, as every :class:`~uavpath.validate.UserError`)."""


def oracle_transitions(params: core.EnvParams, key: jax.Array,
                       n_episodes: int) -> tuple[Transition, dict[str, Any]]:
    """Every step of ``n_episodes`` oracle episodes from ``key`` (the reset keys of
    :func:`rollout.episode_keys`), as one numpy :class:`Transition` with a leading axis of
    steps, and the episodes' summary (:func:`rollout.summarize`: the oracle's SR on them)."""
    reset_keys, k_act = rollout.episode_keys(key, n_episodes)
    host = jax.device_get(params)
    steps: dict[str, list[np.ndarray]] = {k: [] for k in FIELDS}
    totals = []
    for i in range(n_episodes):
        flight = list(rollout.oracle_flight(params, host, reset_keys[i], k_act))
        for *transition, _ in flight:
            for k, v in zip(FIELDS, transition, strict=True):
                steps[k].append(np.asarray(v))
        totals.append(jax.device_get(flight[-1][-1]))  # the episode's totals after its last step
    data = Transition(
        obs=np.stack(steps["obs"]).astype(np.float32),
        action=np.stack(steps["action"]).astype(np.float32),
        reward=np.asarray(steps["reward"], np.float32),
        next_obs=np.stack(steps["next_obs"]).astype(np.float32),
        terminated=np.asarray(steps["terminated"], bool),
    )
    summary = rollout.summarize({k: np.concatenate([t[k] for t in totals]) for k in totals[0]})
    return data, summary


def generate(scenarios: list[str], env: dict[str, Any], seed: int,
             episodes: int) -> tuple[Transition, dict[str, Any]]:
    """The demonstrations of a run: ``episodes`` oracle episodes in each of ``scenarios``
    (with the run's ``env`` overrides, so in its observation layout) on the worlds of
    ``seed + DEMO_SEED_OFFSET``, concatenated in scenario order; and their record
    (per scenario: transitions, the oracle's SR, seconds)."""
    parts, record = [], {"seed": seed + DEMO_SEED_OFFSET, "episodes": episodes, "scenarios": {}}
    for name in scenarios:
        wall = time.perf_counter()
        params = core.make_params(name, **env)
        key = rollout.scenario_key(seed + DEMO_SEED_OFFSET, name)
        data, summary = oracle_transitions(params, key, episodes)
        parts.append(data)
        record["scenarios"][name] = {"transitions": int(data.reward.shape[0]), "SR": summary["SR"],
                                     "CR": summary["CR"], "seconds": round(time.perf_counter() - wall, 1)}
    data = Transition(*(np.concatenate([getattr(p, k) for p in parts]) for k in FIELDS))
    record["transitions"] = int(data.reward.shape[0])
    return data, record


def save(path: str | Path, data: Transition, record: dict[str, Any]) -> None:
    """Write demonstrations and their record to ``path`` (``.npz``) atomically."""
    arrays = {k: np.asarray(getattr(data, k)) for k in FIELDS}
    with files.atomic_writer(path, binary=True) as f:
        np.savez(f, record=np.asarray(json.dumps(record, sort_keys=True)), **arrays)


def load(path: str | Path, expected: dict[str, Any], obs_size: int,
         action_size: int) -> tuple[Transition, dict[str, Any]]:
    """Demonstrations written by :func:`save`, checked: every field present with consistent
    shapes (``obs_size``, ``action_size``), finite, and a record whose seed, episode count and
    scenarios equal ``expected``'s (a file of another run is refused, not used)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            record = json.loads(str(z["record"]))
            arrays = {k: np.asarray(z[k]) for k in FIELDS}
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:  # JSONDecodeError is a ValueError
        raise DemosError(f"{path}: not a readable demonstrations file ({exc}); "
                         "delete it to plan them again") from None
    for key in ("seed", "episodes"):
        if record.get(key) != expected[key]:
            raise DemosError(f"{path} holds the demonstrations of another run: {key} {record.get(key)!r}, "
                             f"the run's {expected[key]!r}")
    if list(record.get("scenarios", {})) != list(expected["scenarios"]):
        raise DemosError(f"{path} holds the demonstrations of another run: scenarios "
                         f"{list(record.get('scenarios', {}))}, the run's {list(expected['scenarios'])}")
    n = arrays["reward"].shape[0]
    shapes = {"obs": (n, obs_size), "action": (n, action_size), "reward": (n,), "next_obs": (n, obs_size),
              "terminated": (n,)}
    for k, shape in shapes.items():
        if arrays[k].shape != shape:
            raise DemosError(f"{path}: {k} has shape {arrays[k].shape}, expected {shape}")
        if k != "terminated" and not np.all(np.isfinite(arrays[k])):
            raise DemosError(f"{path}: {k} holds NaN or infinite values")
    if n == 0 or n != record.get("transitions"):
        raise DemosError(f"{path}: {n} transitions, its record says {record.get('transitions')}")
    data = Transition(**{k: arrays[k].astype(bool if k == "terminated" else np.float32) for k in FIELDS})
    return data, record
