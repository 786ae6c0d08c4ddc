"""Test a trained policy the way section V-D does: deterministic actions, many episodes.

``uavpath evaluate RUN_DIR --scenarios E1,...,E8 --episodes 2000 [--json out.json]``

``uavpath evaluate --policy goal|reactive|oracle|seen ... [--seed S]`` tests a baseline of
:mod:`uavpath.baselines` the same way, on the worlds of a run of seed ``S``
(:func:`evaluate_policy`): the jittable ones in the same rollout as a learner, the planners
(``oracle``, and ``seen`` of :mod:`uavpath.baselines.seen`) one episode at a time on the same
reset keys (:func:`oracle_episodes`).

The episodes are flown by :mod:`uavpath.experiments.rollout` on held-out seeds: layouts,
starts and goals are drawn from ``seed + EVAL_SEED_OFFSET``, which neither training nor
validation ever uses. Per scenario, :func:`summarize`'s AR, LR, CR, SR and the extra
measures, and optionally the critic's value bias (:func:`summarize_q_bias`).
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

from uavpath import baselines, files
from uavpath.agents import learners
from uavpath.experiments.config import CHECKPOINTS, load_run, make_env, manifest_config  # noqa: F401

# The rollout machinery, used from here by most callers.
from uavpath.experiments.rollout import (  # noqa: F401
    BATCH,
    CHUNK,
    PLANNERS,
    Greedy,
    episode_keys,
    oracle_episodes,
    rollout,
    rollout_episodes,
    scenario_key,
    summarize,
    summarize_q_bias,
)
from uavpath.validate import UserError
from uavpath.world import env as core

EVAL_SEED_OFFSET = 1_000_000  # evaluation keys never coincide with training keys


def evaluate_run(run_dir: str | Path, scenarios: list[str], episodes: int = 2000,
                 seed: int | None = None, q_bias: bool = False, progress: bool = False,
                 shield: bool = False, which: str = "auto") -> dict[str, Any]:
    """Evaluate the policy of ``run_dir`` (its checkpoint ``which``, see :func:`load_run`) on
    each scenario.

    ``results["scenarios"][name]`` holds :func:`summarize`'s figures; with ``q_bias``,
    ``results["q_bias"][name]`` those of :func:`summarize_q_bias`. With ``progress``, a bar
    per scenario on stderr. With ``shield``, the policy flies behind the safety layer
    :func:`uavpath.baselines.shield` (``results["shield"]`` says so) and no Q-value bias
    is measured (the critic did not choose the shield's actions); a recurrent policy is refused
    with it (a :class:`~uavpath.validate.UserError`).
    """
    cfg, agent_cfg, agent, meta = load_run(run_dir, which)
    if shield and Greedy(agent_cfg, agent).recurrent:
        raise UserError(f"{run_dir}: --shield flies feed-forward policies only, not {cfg.algo}'s "
                        "recurrent one")
    # ppo's critic is V(s), not Q(s, a): it has no value bias of this kind to measure.
    q_bias = q_bias and not shield and learners.of(agent_cfg).q_value
    base = (cfg.seed if seed is None else seed) + EVAL_SEED_OFFSET
    results: dict[str, Any] = {
        "run": str(run_dir), "algo": cfg.algo, "trained_on": cfg.scenario,
        "env_steps_trained": meta.get("env_step"), "checkpoint": meta["checkpoint"], "eval_seed": base,
        "shield": shield, "scenarios": {},
        **({"q_bias": {}} if q_bias else {}),
    }
    for name in scenarios:
        params = core.make_params(name, **cfg.env)
        with progress_bar(name, episodes, progress) as on_batch:
            policy: Greedy | baselines.Shielded = Greedy(agent_cfg, agent)
            if shield:
                policy = baselines.shield(policy, params)
            acc = rollout_episodes(policy, params, scenario_key(base, name), episodes, q_bias, on_batch)
        results["scenarios"][name] = summarize(acc)
        if q_bias:
            results["q_bias"][name] = summarize_q_bias(acc)
    return results


def evaluate_policy(policy: str, scenarios: list[str], episodes: int = 2000, seed: int = 0,
                    progress: bool = False, env: dict[str, Any] | None = None) -> dict[str, Any]:
    """Evaluate the baseline ``policy`` (:data:`uavpath.baselines.NAMES`) on each
    scenario, on the worlds :func:`evaluate_run` draws for a run of seed ``seed`` (with the
    EnvConfig overrides ``env``, as a run's ``env`` table).

    The results have :func:`evaluate_run`'s layout, with ``algo`` the policy's name and the
    training fields ``None``. The planners ``oracle`` and ``seen`` fly their episodes one at a
    time (:func:`oracle_episodes`); the others run batched in :func:`rollout`.
    """
    if policy not in baselines.NAMES:
        raise ValueError(f"unknown policy {policy!r}: use one of {', '.join(baselines.NAMES)}")
    base = seed + EVAL_SEED_OFFSET
    results: dict[str, Any] = {
        "run": None, "algo": policy, "trained_on": None, "env_steps_trained": None, "checkpoint": None,
        "eval_seed": base, "shield": False, "scenarios": {},
    }
    for name in scenarios:
        params = core.make_params(name, **(env or {}))
        key = scenario_key(base, name)
        with progress_bar(name, episodes, progress) as on_batch:
            if policy in PLANNERS:
                acc = oracle_episodes(params, key, episodes, on_batch, policy)
            else:
                acc = rollout_episodes(baselines.make(policy, params), params, key, episodes,
                                       on_batch=on_batch)
        results["scenarios"][name] = summarize(acc)
    return results


@contextlib.contextmanager
def progress_bar(name: str, episodes: int, show: bool):
    """A callback for :func:`rollout_episodes` that advances a tqdm bar (or does nothing)."""
    if not show:
        yield None
        return
    from tqdm import tqdm

    with tqdm(total=episodes, desc=f"{name} (the first batch compiles)", unit="ep", leave=True) as bar:
        def on_batch(done: int) -> None:
            bar.set_description(name)
            bar.update(done - bar.n)

        yield on_batch


def table(results: dict[str, Any]) -> str:
    """Markdown in the layout of Tables 2–3 (one algorithm's four columns) plus the extras."""
    trained = ("(no training)" if results["trained_on"] is None else
               f"trained on {results['trained_on']} ({results['env_steps_trained']} env steps)")
    lines = [
        f"{results['algo']} {trained}, evaluation seed {results['eval_seed']}",
        "",
        "| Env | AR | LR(%) | CR(%) | SR(%) | OOB(%) | path (m) | steps to goal | min clearance (m) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    fmt = lambda v, d=2: "–" if v is None else f"{v:.{d}f}"  # noqa: E731
    for name, r in results["scenarios"].items():
        lines.append(
            f"| {name} | {r['AR']:.2f} | {r['LR']:.2f} | {r['CR']:.2f} | {r['SR']:.2f} | "
            f"{r['out_of_bounds_rate']:.2f} | {fmt(r['mean_path_length'], 1)} | "
            f"{fmt(r['mean_steps_to_goal'], 1)} | {fmt(r['mean_min_clearance'], 1)} |"
        )
    return "\n".join(lines)


# An evaluation's JSON (write_json; eval.json of a run, a benchmark's baselines/), as far as its
# readers need it (uavpath.files.check_shape), and each of its scenarios' figures.
EVAL_SHAPE = {"scenarios": dict, "algo?": str, "eval_seed?": int}
SCENARIO_SHAPE = {"SR": float, "CR?": float, "LR?": float, "AR?": float, "episodes?": int}


def write_json(path: str | Path, results: dict[str, Any]) -> None:
    files.atomic_write_text(path, json.dumps(results, indent=2) + "\n")


def read_json(path: str | Path) -> dict[str, Any]:
    """An evaluation that :func:`write_json` wrote; a file of another shape is a
    :class:`uavpath.files.DamagedFile` naming the file and the key."""
    results = files.read_json(path, EVAL_SHAPE)
    for name, figures in results["scenarios"].items():
        files.check_shape(figures, SCENARIO_SHAPE, path, f"scenarios.{name}")
    return results
