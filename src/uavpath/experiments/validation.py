"""Model selection on validation worlds: keep the actor that flies best greedily.

A run with ``validate_every = K`` (chunks) flies its greedy policy every K chunks on
``validate_episodes`` held-out worlds of each training scenario and keeps the actor with the
highest mean success rate in ``selected.npz`` (:data:`SELECTED_FILE`; ``best.npz`` in run
folders of schema 1), as Stable-Baselines3's ``EvalCallback`` keeps ``best_model.zip``. Why:
the last weights of a run need not be its best greedy policy (an exploring policy can succeed
where its deterministic mean stalls short of the goal), and the paper's test is greedy.

The validation worlds are drawn from ``seed + VALIDATION_SEED_OFFSET``: neither training
(``seed``) nor testing (``seed + EVAL_SEED_OFFSET``, :mod:`uavpath.experiments.evaluate`) ever
uses them, so selecting on them does not touch the test. Each validation appends one row to
``validation.jsonl`` (:data:`VALIDATION_FILE`): env step, SR and mean return per scenario,
their means, and whether it is the new best.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from uavpath import files
from uavpath.experiments import checkpoint, resume_checks, rollout
from uavpath.experiments.rundir import RunFile
from uavpath.world import env as core

VALIDATION_SEED_OFFSET = 2_000_000  # not training's seed, not the test's seed + 1 000 000
SELECTED_FILE = RunFile.SELECTED
SCHEMA1_FILE = RunFile.SELECTED_SCHEMA1  # its name in run folders of schema 1 (rundir.SCHEMA)
VALIDATION_FILE = RunFile.VALIDATION


def validate(agent_cfg, agent, scenarios: list[str], env: dict[str, Any], seed: int,
             episodes: int, env_step: int) -> dict[str, Any]:
    """One validation row: the greedy policy of ``agent`` on ``episodes`` validation worlds of
    each distinct scenario (the same worlds at every call of a run). ``score`` is ``[mean SR, mean AR]``
    over the scenarios, compared lexicographically."""
    row: dict[str, Any] = {"env_step": env_step, "SR": {}, "AR": {}}
    for name in dict.fromkeys(scenarios):  # a name repeated to weight training counts once here
        params = core.make_params(name, **env)
        key = rollout.scenario_key(seed + VALIDATION_SEED_OFFSET, name)
        figures = rollout.summarize(rollout.rollout_episodes(rollout.Greedy(agent_cfg, agent), params, key,
                                                             episodes))
        row["SR"][name] = figures["SR"]
        row["AR"][name] = round(figures["AR"], 6)
    row["score"] = [float(np.mean(list(row["SR"].values()))),
                    round(float(np.mean(list(row["AR"].values()))), 6)]
    return row


def best_index(rows: list[dict[str, Any]]) -> int | None:
    """The index of the best row (highest ``score``; the earliest of equals), ``None`` if none."""
    if not rows:
        return None
    return max(range(len(rows)), key=lambda i: (rows[i]["score"], -i))


def write_log(run_dir: Path, rows: list[dict[str, Any]]) -> None:
    """``validation.jsonl`` holding exactly ``rows`` (rewritten atomically), each marked
    ``best`` if it was the best so far when it was made."""
    lines, best = [], None
    for i, row in enumerate(rows):
        new_best = best is None or row["score"] > rows[best]["score"]
        best = i if new_best else best
        lines.append(json.dumps({**row, "best": new_best}) + "\n")
    files.atomic_write_text(run_dir / VALIDATION_FILE, "".join(lines))


def save_selected(run_dir: Path, agent, row: dict[str, Any], config: dict[str, Any]) -> None:
    """Write the agent of validation ``row`` to ``selected.npz`` (atomically)."""
    checkpoint.save(run_dir / SELECTED_FILE, agent, {"validation": row, "config": config})


def selected_path(run_dir: str | Path) -> Path:
    """The model-selected weights of ``run_dir``: ``selected.npz``, or ``best.npz`` where only
    that exists (a run folder of schema 1, perhaps resumed since without a new best)."""
    path = Path(run_dir) / SELECTED_FILE
    old = Path(run_dir) / SCHEMA1_FILE
    return old if not path.is_file() and old.is_file() else path


def load_selected(run_dir: str | Path, like: Any, config: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """``(agent, metadata)`` of :func:`selected_path`, checked against the template ``like`` (the
    run's agent, shapes only) and the run's ``config``; a ``checkpoint.CheckpointError`` if
    missing, corrupt or another run's."""
    path = selected_path(run_dir)
    agent, meta = checkpoint.load(path, like=like)
    if not isinstance(meta.get("validation"), dict) or not isinstance(meta.get("config"), dict):
        raise checkpoint.CheckpointError(f"{path}: its metadata holds no validation row and config; "
                                         "it was not written by uavpath train")
    resume_checks.refuse_foreign(path, meta["config"], config)
    return agent, meta


def has_selected(run_dir: str | Path) -> bool:
    return selected_path(run_dir).is_file()

