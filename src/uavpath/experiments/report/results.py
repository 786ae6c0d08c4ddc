"""A benchmark results folder, read: ``benchmark.json`` and one :class:`Trial` per trial folder.

:func:`load` parses what ``uavpath benchmark`` wrote (:mod:`uavpath.experiments.benchmark`:
``trials/<id>/`` holding ``result.json`` or ``error.json``). The measures that both the
sections and the claims read from a trial are here too: :func:`learning_curve`,
:func:`trial_bias` and :func:`sr_matrices`. An unreadable file makes its trial
``unfinished`` with the reason, never an exception.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uavpath import files
from uavpath.experiments import evaluate, paper
from uavpath.experiments.benchmark import (
    BASELINES_DIR,
    BENCHMARK_FILE,
    TRIALS_DIR,
    format_trial_id,
    parse_trial_id,
)
from uavpath.experiments.report.text import algo_name


class ReportError(RuntimeError):
    """The folder is not a benchmark results folder; the message names it."""


@dataclass
class Trial:
    """One trial folder. ``status``: ``done``, ``failed``, ``unfinished`` or ``not started``."""

    id: str
    algo: str
    seed: int | None
    status: str
    path: Path
    result: dict[str, Any] | None = None
    error: str | None = None

    def eval_value(self, scenario: str, key: str) -> float | None:
        """``result["eval"][scenario][key]`` as a finite float, or None if absent or null."""
        value = ((self.result or {}).get("eval") or {}).get(scenario, {}).get(key)
        return finite(value)


@dataclass
class Results:
    """A parsed results folder: ``benchmark.json`` and its trials."""

    dir: Path
    bench: dict[str, Any]
    trials: list[Trial]
    baselines: dict[str, dict[str, Any]] = field(default_factory=dict)  # policy -> evaluate JSON

    def baseline_sr(self, policy: str, scenario: str) -> float | None:
        """SR (%) of the scripted ``policy`` on ``scenario`` from ``baselines/``, or None."""
        return finite(((self.baselines.get(policy) or {}).get("scenarios") or {}).get(scenario, {}).get("SR"))

    @property
    def config(self) -> dict[str, Any]:
        return self.bench.get("config") or {}

    @property
    def algos(self) -> list[str]:
        """The paper's algorithms in the order of its tables, then the others as configured or found."""
        names = list(self.config.get("algos") or [])
        names += sorted({t.algo for t in self.trials} - set(names))
        return [a for a in paper.ALGOS if a in names] + [a for a in names if a not in paper.ALGOS]

    def done(self, algo: str) -> list[Trial]:
        """The finished trials of ``algo``, by seed."""
        found = [t for t in self.trials if t.algo == algo and t.status == "done"]
        return sorted(found, key=lambda t: (t.seed is None, t.seed or 0, t.id))

    @property
    def algos_done(self) -> list[str]:
        """Algorithms with at least one finished trial."""
        return [a for a in self.algos if self.done(a)]

    @property
    def scenarios(self) -> list[str]:
        """Evaluation scenarios some finished trial has results for, configured order first."""
        seen = {s for t in self.trials if t.status == "done" for s in (t.result.get("eval") or {})}  # type: ignore[union-attr]  # why: a done trial has its result
        listed = [s for s in (self.config.get("eval_scenarios") or []) if s in seen]
        return listed + sorted(seen - set(listed), key=scenario_key)

    def values(self, algo: str, scenario: str, key: str) -> np.ndarray:
        """``key`` of ``scenario`` over the finished trials of ``algo`` that have it: ``(runs,)``."""
        return per_trial(self.done(algo), lambda t: t.eval_value(scenario, key))

    def why_missing(self, algo: str) -> str:
        """Why ``algo`` has no results: not configured, or configured without a finished trial."""
        if algo in self.algos:
            return f"no finished trial of {algo_name(algo)}"
        return f"algorithm {algo} not in this benchmark"


def finite(value: Any) -> float | None:
    """``value`` as a finite float, or None (a JSON null, a string, NaN or infinity)."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if np.isfinite(value) else None


def _int_or_none(value: Any) -> int | None:
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def scenario_key(name: str) -> tuple[int, str]:
    """Sort key of scenario names: E1, E2, …, E10 by number, then other names."""
    m = re.fullmatch(r"E(\d+)", name)
    return (int(m.group(1)), name) if m else (10**6, name)


def per_trial(trials: Sequence[Trial], fn: Callable[[Trial], float | None]) -> np.ndarray:
    """``fn`` of each trial, skipping trials where it is None: ``(runs,)`` floats."""
    return np.array([v for v in (fn(t) for t in trials) if v is not None], dtype=np.float64)


# result.json and error.json of a trial, as far as the report reads them (uavpath.files.check_shape)
TRIAL_SHAPES = {"result.json": {"trial?": str, "algo?": str, "seed?": (int, type(None)), "eval?": dict},
                "error.json": {"trial?": str, "algo?": str, "seed?": (int, type(None)), "error?": str}}


def _load_trial(path: Path) -> Trial:
    """Parse one trial folder; an unreadable file makes it ``unfinished`` with the reason."""
    parsed = parse_trial_id(path.name)
    algo, seed = (parsed[0], parsed[2]) if parsed else (path.name, None)
    for name, status in (("result.json", "done"), ("error.json", "failed")):
        file = path / name
        if not file.is_file():
            continue
        try:
            data = files.read_json(file, TRIAL_SHAPES[name])
        except (OSError, UnicodeDecodeError, ValueError) as e:
            return Trial(path.name, algo, seed, "unfinished", path, error=f"{name} unreadable: {e}")
        algo, seed = str(data.get("algo", algo)), _int_or_none(data.get("seed", seed))
        if status == "done":
            data["eval"] = data.get("eval") if isinstance(data.get("eval"), dict) else {}
            return Trial(str(data.get("trial", path.name)), algo, seed, status, path, result=data)
        return Trial(str(data.get("trial", path.name)), algo, seed, status, path,
                     error=str(data.get("error") or "no error message"))
    return Trial(path.name, algo, seed, "unfinished", path)


def load(results_dir: str | Path) -> Results:
    """Read a results folder; trials the configuration expects but no folder holds are ``not started``.

    Raises:
      ReportError: ``benchmark.json`` is missing or unreadable.
    """
    results_dir = Path(results_dir)
    try:
        bench = files.read_json(results_dir / BENCHMARK_FILE, {"config": dict})
    except FileNotFoundError:
        raise ReportError(f"{results_dir} has no {BENCHMARK_FILE}: it is not the output folder of "
                          "`uavpath benchmark`") from None
    except files.DamagedFile as e:  # names the file and the key
        raise ReportError(str(e)) from None
    except OSError as e:
        raise ReportError(f"{results_dir / BENCHMARK_FILE} is not readable: {e.strerror or e}") from None
    trials_dir = results_dir / TRIALS_DIR
    folders = sorted(p for p in trials_dir.iterdir() if p.is_dir() and not p.name.startswith(".")
                     ) if trials_dir.is_dir() else []
    trials = [_load_trial(p) for p in folders]
    config = bench.get("config") or {}
    present = {t.id for t in trials} | {p.name for p in folders}
    for algo in config.get("algos") or []:
        for seed in config.get("seeds") or []:
            tid = format_trial_id(algo, config.get("train_scenario", "E1"), seed)
            if tid not in present:
                trials.append(Trial(tid, algo, seed, "not started", trials_dir / tid))
    return Results(results_dir, bench, trials, _load_baselines(results_dir / BASELINES_DIR))


def _load_baselines(folder: Path) -> dict[str, dict[str, Any]]:
    """``{policy: results}`` of the readable ``<policy>.json`` files under ``folder``."""
    out = {}
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            out[path.stem] = evaluate.read_json(path)
        except (OSError, UnicodeDecodeError, ValueError):
            continue  # an unreadable reference line is left out, never the report
    return out


def learning_curve(t: Trial) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A trial's learning curve as arrays: env steps, training wall seconds, greedy SR (%)."""
    points = [p for p in (t.result or {}).get("curve") or [] if finite(p.get("SR")) is not None
              and finite(p.get("env_step")) is not None]
    get = lambda k: np.array([finite(p.get(k)) if finite(p.get(k)) is not None else np.nan  # noqa: E731
                              for p in points], dtype=np.float64)
    steps, wall, sr = get("env_step"), get("train_wall_s"), get("SR")
    order = np.argsort(steps, kind="stable")
    return steps[order], wall[order], sr[order]


def trial_bias(t: Trial, key: str = "bias") -> float | None:
    """A trial's ``q_bias`` ``key`` averaged over the scenarios that have it, or None."""
    entries = ((t.result or {}).get("q_bias") or {}).values()
    values = [v for v in (finite(e.get(key)) for e in entries if isinstance(e, dict)) if v is not None]
    return float(np.mean(values)) if values else None


def sr_matrices(res: Results) -> tuple[list[str], dict[str, np.ndarray]]:
    """SR as ``(runs, tasks)`` per algorithm over the scenarios every finished trial evaluated."""
    done = [t for a in res.algos_done for t in res.done(a)]
    tasks = [s for s in res.scenarios if all(t.eval_value(s, "SR") is not None for t in done)]
    if not tasks:
        return [], {}
    return tasks, {a: np.array([[t.eval_value(s, "SR") for s in tasks] for t in res.done(a)])
                   for a in res.algos_done}
