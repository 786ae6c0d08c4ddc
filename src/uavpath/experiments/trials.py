"""What a benchmark is: its file (:class:`BenchmarkConfig`), its (algorithm, seed) trials, their
ids and folders, and the state of each in a results folder. Running them is
:mod:`uavpath.experiments.benchmark`'s.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from uavpath.experiments import rundir
from uavpath.validate import (
    MAX_SEED,
    ConfigError,
    check_bool,
    check_int,
    check_number,
    check_table,
    read_toml,
    short_repr,
)

RESULT_FILE = "result.json"
ERROR_FILE = "error.json"
BENCHMARK_FILE = rundir.ResultsFile.RECORD
TRIALS_DIR = rundir.ResultsFile.TRIALS
BASELINES_DIR = rundir.ResultsFile.BASELINES
CORES_ENV = "UAVPATH_WORKER_CORES"  # the cores a worker child pins itself to (core_groups)
PAPER_SUCCESS_RATE = 82.55  # the paper's I-TD3 success rate on E1 (Table 2)
MAX_SEEDS = 10_000  # per benchmark
MAX_EPISODES = 10**7  # greedy test episodes per scenario
MAX_CURVE_EPISODES = 10**5  # per curve point: as RunConfig.validate_episodes
MAX_CURVE_CHUNKS = 10**6  # chunks between curve points: as RunConfig.validate_every


@dataclass(frozen=True)
class BenchmarkConfig:
    """One benchmark: what to train, on what, for how long, and how to test it.

    ``agent`` holds learner overrides for every algorithm; ``agent_per_algo[name]`` overrides
    for one (TOML: ``[agent]`` keys and ``[agent.<algo>]`` tables). ``env`` overrides the
    environment defaults (TOML ``[env]``) for training and evaluation alike.
    """

    name: str
    algos: tuple[str, ...]
    seeds: tuple[int, ...] = (0,)
    train_scenario: str = "E1"
    eval_scenarios: tuple[str, ...] = ("E1", "E2", "E3", "E4", "E5", "E6", "E7", "E8")
    episodes: int | None = 2000  # training budget (whichever of episodes / steps comes first)
    steps: int | None = None
    eval_episodes: int = 2000
    curve_every: int = 0  # env steps between the run's validations (a multiple of chunk); 0: none
    curve_episodes: int = 100  # validation worlds per curve point
    success_threshold: float = PAPER_SUCCESS_RATE  # "time to a good policy" threshold (SR, %)
    stop_at_threshold: bool = False  # end training at the first curve point with SR >= threshold
    trajectory_scenarios: tuple[str, ...] = ("E1", "E5")
    baselines: tuple[str, ...] = ("goal",)  # scripted policies evaluated beside the trials (write_baseline)
    chunk: int = 1000
    checkpoint_every: int = 10  # chunks
    agent: dict[str, Any] = field(default_factory=dict)
    agent_per_algo: dict[str, dict[str, Any]] = field(default_factory=dict)
    env: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Ranges: seeds 1 to 10 000 distinct integers in [0, 2^31 - 1]; episodes and steps as
        # RunConfig's; eval_episodes [1, 10^7]; curve_episodes [1, 10^5]; curve_every [0, 2^31 - 1]
        # env steps, a multiple of chunk; success_threshold [0, 100] %; chunk and checkpoint_every
        # as RunConfig's.
        from uavpath import baselines
        from uavpath.agents import PRESETS
        from uavpath.world import scenario

        if not isinstance(self.name, str) or not self.name:
            raise ConfigError("name", f"must be a non-empty string, got {short_repr(self.name)}")
        for name in ("agent", "agent_per_algo", "env"):
            check_table(getattr(self, name), name)
        for algo, table in self.agent_per_algo.items():
            check_table(table, f"agent.{algo}")
        _check_names(self.algos, "algos", PRESETS)
        for algo in self.agent_per_algo:
            if algo not in self.algos:
                raise ConfigError(f"agent.{algo}", f"overrides an algorithm not in algos {list(self.algos)}")
        if not isinstance(self.seeds, tuple | list | range) or not self.seeds:
            raise ConfigError("seeds", f"name at least one seed, got {short_repr(self.seeds)}")
        if len(self.seeds) > MAX_SEEDS:
            raise ConfigError("seeds", f"at most {MAX_SEEDS} seeds, got {len(self.seeds)}")
        for s in self.seeds:
            check_int(s, "seeds", 0, MAX_SEED)
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError("seeds", f"repeats a seed: {list(self.seeds)}")
        _check_names((self.train_scenario,), "train_scenario", scenario.PRESETS)
        _check_names(self.eval_scenarios, "eval_scenarios", scenario.PRESETS)
        _check_names(self.trajectory_scenarios, "trajectory_scenarios", scenario.PRESETS, empty_ok=True)
        _check_names(self.baselines, "baselines", baselines.NAMES, empty_ok=True)
        if self.episodes is None and self.steps is None:
            raise ConfigError("episodes", "set episodes or steps (the training budget)")
        for name in ("episodes", "steps"):
            if getattr(self, name) is not None:
                check_int(getattr(self, name), name, 1)
        check_int(self.eval_episodes, "eval_episodes", 1, MAX_EPISODES)
        check_int(self.curve_episodes, "curve_episodes", 1, MAX_CURVE_EPISODES)
        for name in ("chunk", "checkpoint_every"):
            check_int(getattr(self, name), name, 1)
        check_int(self.curve_every, "curve_every", 0, MAX_SEED)
        if self.curve_every % self.chunk or self.curve_every // self.chunk > MAX_CURVE_CHUNKS:
            raise ConfigError("curve_every", f"the curve is the run's validation, made between chunks: it "
                              f"must be a multiple of chunk = {self.chunk} env steps, at most "
                              f"{MAX_CURVE_CHUNKS} chunks apart, got {self.curve_every}")
        check_bool(self.stop_at_threshold, "stop_at_threshold")
        if self.stop_at_threshold and not self.curve_every:
            raise ConfigError("stop_at_threshold", "needs a learning curve (curve_every > 0)")
        try:
            check_number(self.success_threshold, "success_threshold", 0.0, 100.0)
        except ConfigError:
            raise ConfigError(
                "success_threshold",
                f"must be a percentage in [0, 100], got {short_repr(self.success_threshold)}",
            ) from None
        for trial in self.trials():
            trial.run_config()  # validates agent and env overrides against every algorithm

    def trials(self) -> list[Trial]:
        """Every (algorithm, seed) pair, seed-major: a benchmark stopped early is balanced."""
        return [Trial(self, algo, seed) for seed in self.seeds for algo in self.algos]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str | None = None) -> BenchmarkConfig:
        """Build from the TOML layout: ``[benchmark]``, ``[agent]`` (+ ``[agent.<algo>]``), ``[env]``."""
        unknown = set(data) - {"benchmark", "agent", "env"}
        if unknown:
            raise ConfigError(sorted(unknown)[0], "unknown table (allowed: benchmark, agent, env)", source)
        if "benchmark" not in data:
            raise ConfigError("benchmark", "missing table [benchmark]", source)
        for table in ("benchmark", "agent", "env"):
            check_table(data.get(table, {}), table, source)
        kwargs = dict(data["benchmark"])
        known = {f.name for f in dataclasses.fields(cls)} - {"agent", "agent_per_algo", "env"}
        for key in kwargs:
            if key not in known:
                raise ConfigError(
                    f"benchmark.{key}", f"unknown key (known: {', '.join(sorted(known))})", source
                )
        if isinstance(kwargs.get("seeds"), int) and not isinstance(kwargs["seeds"], bool):
            if not 1 <= kwargs["seeds"] <= MAX_SEEDS:
                raise ConfigError(
                    "benchmark.seeds",
                    f"a count of seeds must be in [1, {MAX_SEEDS}], got {kwargs['seeds']}",
                    source,
                )
            kwargs["seeds"] = range(kwargs["seeds"])  # `seeds = 10` means seeds 0..9
        for key in ("algos", "seeds", "eval_scenarios", "trajectory_scenarios"):
            if key in kwargs:
                if isinstance(kwargs[key], str) or not isinstance(kwargs[key], Iterable):
                    raise ConfigError(f"benchmark.{key}", "must be a list", source)
                kwargs[key] = tuple(kwargs[key])
        agent = dict(data.get("agent", {}))
        kwargs["agent_per_algo"] = {k: agent.pop(k) for k in list(agent) if isinstance(agent[k], dict)
                                    and k != "replay"}
        kwargs["agent"] = agent
        kwargs["env"] = dict(data.get("env", {}))
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            prefix = "" if exc.field.split(".")[0] in ("agent", "env") else "benchmark."
            raise ConfigError(prefix + exc.field, exc.message, source) from None
        except TypeError as exc:
            raise ConfigError("benchmark", str(exc), source) from None

    @classmethod
    def from_plain(cls, data: dict[str, Any]) -> BenchmarkConfig:
        """The config of a :meth:`to_dict` after a JSON round trip (for a worker process or a
        Ray task, and ``benchmark.json``), which turned its tuples into lists."""
        plain: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**plain)

    @classmethod
    def from_toml(cls, path: str | Path) -> BenchmarkConfig:
        return cls.from_dict(read_toml(path), str(path))


def _check_names(values: Sequence[str], name: str, known: Iterable[str], empty_ok: bool = False) -> None:
    known = list(known)
    if not isinstance(values, tuple | list):
        raise ConfigError(name, f"must be a list of names, got {short_repr(values)}")
    if not values and not empty_ok:
        raise ConfigError(name, "must not be empty")
    for v in values:
        if not isinstance(v, str) or v not in known:
            raise ConfigError(name, f"unknown name {short_repr(v)} (known: {', '.join(known)})")
    if len(set(values)) != len(values):
        raise ConfigError(name, f"repeats a name: {list(values)}")


def benchmark_file(name_or_path: str | Path) -> Path:
    """The benchmark TOML that ``uavpath benchmark NAME_OR_FILE`` reads: a file shipped in the
    package by name (``paper``, ``smoke``: :func:`uavpath.experiments.presets.benchmark_names`)
    unless a file of that name exists here, else the path itself."""
    from uavpath.experiments import presets

    path = Path(name_or_path)
    if path.exists():
        return path
    if str(name_or_path) in presets.benchmark_names():
        return presets.benchmark_path(str(name_or_path))
    raise ConfigError("<file>", f"no such file, nor a benchmark of that name shipped in the package "
                      f"({', '.join(presets.benchmark_names())})", str(name_or_path))


# --------------------------------------------------------------------------- a trial


@dataclass(frozen=True)
class Trial:
    """One (algorithm, seed) pair of a benchmark."""

    bench: BenchmarkConfig
    algo: str
    seed: int

    @property
    def id(self) -> str:
        return format_trial_id(self.algo, self.bench.train_scenario, self.seed)

    def run_config(self):
        """The :class:`uavpath.experiments.train.RunConfig` of this trial: the whole budget, and
        the learning curve as the run's validation (every ``curve_every // chunk`` chunks)."""
        from uavpath.experiments.config import RunConfig

        b = self.bench
        curve = {"validate_every": b.curve_every // b.chunk, "validate_episodes": b.curve_episodes}
        return RunConfig(
            algo=self.algo, scenario=b.train_scenario, seed=self.seed, episodes=b.episodes, steps=b.steps,
            chunk=b.chunk, checkpoint_every=b.checkpoint_every, progress=False,
            agent={**b.agent, **b.agent_per_algo.get(self.algo, {})}, env=dict(b.env),
            **(curve if b.curve_every else {}),
        )


def format_trial_id(algo: str, train_scenario: str, seed: int) -> str:
    """A trial's id, the name of its folder under ``trials/``: ``itd3-E1-s0``."""
    return f"{algo}-{train_scenario}-s{seed}"


_TRIAL_ID = re.compile(r"^(?P<algo>.+)-(?P<scenario>[^-]+)-s(?P<seed>\d+)$")


def parse_trial_id(name: str) -> tuple[str, str, int] | None:
    """``(algo, train_scenario, seed)`` of a :func:`format_trial_id` name; None if it is not one."""
    m = _TRIAL_ID.match(name)
    return (m["algo"], m["scenario"], int(m["seed"])) if m else None


def trial_dir(results_dir: str | Path, trial_id: str) -> Path:
    return Path(results_dir) / TRIALS_DIR / trial_id


def status(results_dir: str | Path, trial_id: str) -> str:
    """``"done"``, ``"failed"`` or ``"pending"`` (not started, or interrupted)."""
    d = trial_dir(results_dir, trial_id)
    if (d / RESULT_FILE).is_file():
        return "done"
    return "failed" if (d / ERROR_FILE).is_file() else "pending"
