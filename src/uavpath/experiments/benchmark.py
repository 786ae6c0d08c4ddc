"""The paper's experiment as one command: algorithms × seeds, trained, tested, recorded.

``uavpath benchmark FILE.toml --out RESULTS_DIR [--workers N | --ray-address ADDR]``

A benchmark file names the algorithms, the training scenario, the evaluation scenarios,
the seeds and the budgets (:class:`BenchmarkConfig`). Every (algorithm, seed) pair is a
*trial*, an independent task that

1. trains with one call of :func:`uavpath.experiments.train.run` into ``trials/<id>/run/``
   (checkpointed, resumable); with ``curve_every`` the run validates its greedy policy every
   ``curve_every`` env steps on ``curve_episodes`` validation worlds of the training scenario
   (:mod:`uavpath.experiments.validation`), and those rows, with the training wall time of
   the chunks before each, are the success-rate curve that gives "time to a good policy";
2. evaluates the final policy (the last weights) on every evaluation scenario
   (:func:`uavpath.experiments.evaluate.evaluate_run`, with the critic's value bias);
3. draws one successful greedy episode per ``trajectory_scenarios`` entry (Fig. 11);
4. writes ``trials/<id>/result.json`` atomically, or ``error.json`` if anything failed.

Trials run in child processes on this machine, a fresh one per trial (vmapping seeds in one
process measured no faster than one seed per process, see ``docs/benchmark.md``), or as Ray
tasks on an existing cluster with ``--ray-address``. Rerunning skips trials that have
``result.json`` and resumes interrupted ones from their checkpoints; failed trials are
retried. ``uavpath report RESULTS_DIR`` turns the folder into ``report.md`` / ``report.html``.

The benchmark file and its trials are :mod:`uavpath.experiments.trials`'s (re-exported here). This
file reads: :func:`run_trial`, the local and Ray runners, and the results folder's record
(``benchmark.json``, the scripted baselines).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from uavpath import files
from uavpath.experiments import rundir
from uavpath.experiments.trials import (  # noqa: F401  (re-exported: a benchmark's parts)
    BASELINES_DIR,
    BENCHMARK_FILE,
    CORES_ENV,
    ERROR_FILE,
    MAX_CURVE_CHUNKS,
    MAX_CURVE_EPISODES,
    MAX_EPISODES,
    MAX_SEEDS,
    PAPER_SUCCESS_RATE,
    RESULT_FILE,
    TRIALS_DIR,
    BenchmarkConfig,
    Trial,
    benchmark_file,
    format_trial_id,
    parse_trial_id,
    status,
    trial_dir,
)
from uavpath.validate import (
    ConfigError,
)

# --------------------------------------------------------------------------- one trial, run


def run_trial(bench_dict: dict[str, Any], algo: str, seed: int, results_dir: str) -> dict[str, Any]:
    """Run one trial to completion (resuming it if it was interrupted); never raises.

    Takes plain data so that it can be shipped to a worker process or a Ray task. Returns
    ``{"trial", "status", "wall_s"}`` and, on failure, ``"error"``.
    """
    t0 = time.perf_counter()
    bench = BenchmarkConfig.from_plain(bench_dict)
    trial = Trial(bench, algo, seed)
    out = trial_dir(results_dir, trial.id)
    out.mkdir(parents=True, exist_ok=True)
    (out / ERROR_FILE).unlink(missing_ok=True)  # a rerun retries a failed trial
    try:
        result = _train_and_test(trial, out)
        files.atomic_write_text(out / RESULT_FILE, json.dumps(result, indent=2) + "\n")
        return {"trial": trial.id, "status": "done", "wall_s": time.perf_counter() - t0}
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001 - a failed trial must not stop the others
        error = {
            "trial": trial.id, "algo": algo, "train_scenario": bench.train_scenario, "seed": seed,
            "status": "failed", "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
        }
        files.atomic_write_text(out / ERROR_FILE, json.dumps(error, indent=2) + "\n")
        return {"trial": trial.id, "status": "failed", "wall_s": time.perf_counter() - t0,
                "error": error["error"]}


def _train_and_test(trial: Trial, out: Path) -> dict[str, Any]:
    from uavpath.experiments import checkpoint, evaluate, train

    bench = trial.bench
    run_dir = out / "run"
    if run_dir.exists() and checkpoint.latest(run_dir) is None:
        shutil.rmtree(run_dir)  # killed before its first checkpoint: nothing to resume
    resumed = run_dir.exists()
    t = _env_step(run_dir)
    if t is None or not _finished(trial, run_dir, t):
        until = _reached_threshold(bench) if bench.stop_at_threshold else None
        folder = {"out": run_dir} if t is None else {"resume": run_dir}
        train.run(trial.run_config(), command=sys.argv, until=until, **folder)  # type: ignore[arg-type]  # why: folder is out or resume, never preset; SIGINT/SIGTERM: Interrupted
    start = time.perf_counter()
    results = evaluate.evaluate_run(run_dir, list(bench.eval_scenarios), bench.eval_episodes, q_bias=True,
                                    which="last")
    figures = _trajectories(trial, run_dir, out)
    curve = _curve(trial, run_dir)
    return {
        "trial": trial.id, "algo": trial.algo, "train_scenario": bench.train_scenario, "seed": trial.seed,
        "status": "done", "env_steps": _env_step(run_dir), "episodes": train.summary(run_dir)["episodes"],
        "train_wall_s": train_wall(run_dir)[-1][1], "resumed": resumed,
        "eval_wall_s": time.perf_counter() - start,
        "eval": results["scenarios"], "q_bias": results["q_bias"], "eval_seed": results["eval_seed"],
        "curve": curve, "figures": figures, "cores": _cores(),
    }


def _env_step(run_dir: Path) -> int | None:
    """Env steps of the run's checkpoint, or None if the run has not started."""
    from uavpath.experiments import checkpoint

    path = checkpoint.latest(run_dir)
    return None if path is None else int(checkpoint.metadata(path)["env_step"])


def _finished(trial: Trial, run_dir: Path, t: int) -> bool:
    """Whether the run's checkpoint at env step ``t`` ends its training: the budget is spent
    or, with ``stop_at_threshold``, its last validation reached the threshold."""
    from uavpath.experiments import checkpoint, train

    b = trial.bench
    if b.stop_at_threshold:
        latest = checkpoint.latest(run_dir)
        assert latest is not None, "_finished is asked only of a run with a checkpoint (at env step t)"
        rows = checkpoint.metadata(latest).get("validation") or []
        if _reached_threshold(b)(t, rows):
            return True
    return (b.steps is not None and t >= b.steps) or (
        b.episodes is not None and train.summary(run_dir)["episodes"] >= b.episodes
    )


def _reached_threshold(bench: BenchmarkConfig) -> Callable[[int, list[dict[str, Any]]], bool]:
    """``train.run``'s ``until``: true after a chunk whose validation flew the training scenario
    at ``success_threshold`` or better."""
    def until(env_step: int, rows: list[dict[str, Any]]) -> bool:
        return bool(rows) and rows[-1]["env_step"] == env_step and (
            rows[-1]["SR"][bench.train_scenario] >= bench.success_threshold)

    return until


def _curve(trial: Trial, run_dir: Path) -> list[dict[str, Any]]:
    """The learning curve of a finished run: per validation row, its env step, the episodes
    finished by then, the training wall seconds of the chunks by then (:func:`train_wall`)
    and the greedy SR (%) on the training scenario's validation worlds (the same worlds at
    every point: common random numbers, so the curve's changes come from the policy)."""
    import numpy as np

    from uavpath.experiments import validation
    from uavpath.experiments.episodes import read_episodes

    path = run_dir / validation.VALIDATION_FILE
    rows = files.read_jsonl(path) if path.is_file() else []
    ends = read_episodes(run_dir)["env_step"]
    wall = dict(train_wall(run_dir))
    return [{"env_step": r["env_step"], "episode": int(np.sum(ends <= r["env_step"])),
             "train_wall_s": wall[r["env_step"]], "SR": r["SR"][trial.bench.train_scenario]} for r in rows]


def train_wall(run_dir: Path) -> list[tuple[int, float]]:
    """``(env step, training wall seconds to it)`` after each chunk, from ``metrics.jsonl``'s
    env steps per second: the jitted chunks (the first one's compiling included) and their
    logging, not the set-up, the validations or the checkpoints. A resumed run's chunks
    replayed after its checkpoint count once, as its logs keep them once."""
    from uavpath.experiments.resume_checks import METRICS_FILE

    out, wall, step = [(0, 0.0)], 0.0, 0
    for row in files.read_jsonl(run_dir / METRICS_FILE):
        wall += (row["env_step"] - step) / row["env_steps_per_s"]
        step = row["env_step"]
        out.append((step, wall))
    return out


def _trajectories(trial: Trial, run_dir: Path, out: Path, tries: int = 20) -> dict[str, str]:
    """A picture of the first successful greedy episode (of ``tries``) per trajectory scenario."""
    import jax

    from uavpath.experiments import evaluate, rollout
    from uavpath.world import env, render

    cfg, agent_cfg, agent, _ = evaluate.load_run(run_dir, "last")
    policy = rollout.greedy_policy(agent_cfg, agent)
    figures = {}
    for name in trial.bench.trajectory_scenarios:
        params = env.make_params(name, **cfg.env)
        for i in range(tries):
            key = jax.random.fold_in(jax.random.PRNGKey(evaluate.EVAL_SEED_OFFSET + trial.seed), i)
            episode = render.rollout(params, key, policy, int(params.max_steps))
            if render.outcome(episode) == "success":
                path = out / f"trajectory_{name}.png"
                render.save_picture(path, params, episode.states[-1], trail=episode.trail,
                                    title=f"{trial.algo} (seed {trial.seed}) on {name}: success in "
                                          f"{len(episode.infos)} steps")
                figures[name] = path.name
                break
    return figures


def _cores() -> list[int] | None:
    """The cores this process may run on (a pinned worker's share), where the OS says."""
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None


# --------------------------------------------------------------------------- many trials: here or on Ray


def run(bench: BenchmarkConfig, results_dir: str | Path, workers: int | None = None,
        ray_address: str | None = None, command: Sequence[str] = (),
        on_done: Callable[[dict[str, Any], int, int], None] | None = None) -> dict[str, str]:
    """Run every unfinished trial of ``bench`` into ``results_dir``; ``{trial id: status}``.

    ``workers`` processes on this machine (default: the number of CPUs, at most the number of
    pending trials; 1 runs in this process), or Ray tasks on the cluster at ``ray_address``
    (``"auto"``, ``"host:port"`` or ``"local"`` to start one here); ``results_dir`` must then be
    on storage every node can write. ``on_done(outcome, done, total)`` is called as trials end.
    The results folder is locked meanwhile (:func:`hold`).
    """
    with hold(results_dir):
        results_dir = prepare(bench, results_dir, command)
        for policy in bench.baselines:  # first: a report of a partial run has its reference too
            write_baseline(bench, results_dir, policy)
        return _run_trials(bench, results_dir, workers, ray_address, on_done)


def _run_trials(bench: BenchmarkConfig, results_dir: Path, workers: int | None, ray_address: str | None,
                on_done: Callable[[dict[str, Any], int, int], None] | None) -> dict[str, str]:
    trials = bench.trials()
    pending = [t for t in trials if status(results_dir, t.id) != "done"]
    total = len(trials)
    done = total - len(pending)
    spec = json.loads(json.dumps(bench.to_dict()))
    jobs = [(spec, t.algo, t.seed, str(results_dir)) for t in pending]
    if ray_address is not None:
        outcomes = _run_ray(jobs, ray_address)
    else:
        workers = min(workers or os.cpu_count() or 1, max(len(jobs), 1))
        outcomes = _run_local(jobs, workers)
    for outcome in outcomes:
        done += 1
        if on_done is not None:
            on_done(outcome, done, total)
    return {t.id: status(results_dir, t.id) for t in trials}


def _run_local(jobs: list[tuple], workers: int) -> Iterable[dict[str, Any]]:
    """Trials in this process (``workers == 1``) or each in a fresh child process.

    A child per trial, not a process pool: a worker that dies (a segfault in native code, the
    OOM killer) then costs only its own trial, recorded as failed, and never the pool; JAX's
    persistent compilation cache (``RESULTS_DIR/.jax-cache``) spares the children most of the
    recompiling. Each child is pinned to its own share of the cores (:func:`core_groups`).
    """
    if workers == 1:
        for job in jobs:
            yield run_trial(*job)
        return
    running: dict[Any, tuple[tuple, float, frozenset[int] | None]]  # child (a Popen) -> (job, start, cores)
    queue, running, free = list(jobs), {}, core_groups(workers)
    try:
        while queue or running:
            while queue and len(running) < workers:
                job, cores = queue.pop(0), free.pop(0)
                running[_spawn(job, cores)] = (job, time.perf_counter(), cores)
            time.sleep(0.2)
            for proc in [p for p in running if p.poll() is not None]:
                job, start, cores = running.pop(proc)
                free.append(cores)
                yield {**_collect(proc, job), "wall_s": time.perf_counter() - start}
    finally:
        for proc in running:
            proc.terminate()  # SIGTERM: the child's training checkpoints and exits
        for proc in running:
            proc.wait()


def core_groups(workers: int) -> list[frozenset[int] | None]:
    """Disjoint sets of this process's cores, one per worker (``None``: not pinned).

    One trial's update is matmul-bound and gains nothing from a second thread at these sizes,
    while XLA:CPU's intra-op threads of two processes contend for the same cores; pinned, a
    prioritized-replay training step ran 10 % faster here (``benchmarks/learner_profile.py``).
    With more workers than cores, or where affinity cannot be set, nothing is pinned.
    """
    if not hasattr(os, "sched_getaffinity"):
        return [None] * workers
    cores = sorted(os.sched_getaffinity(0))
    if workers > len(cores):
        return [None] * workers
    share = len(cores) // workers
    return [frozenset(cores[i * share:(i + 1) * share]) for i in range(workers)]


def _spawn(job: tuple, cores: frozenset[int] | None = None):
    import subprocess

    spec, algo, seed, results_dir = job
    out = trial_dir(results_dir, Trial(BenchmarkConfig.from_plain(spec), algo, seed).id)
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(Path(results_dir) / rundir.ResultsFile.JAX_CACHE)}
    env.pop(CORES_ENV, None)
    if cores is not None:
        env[CORES_ENV] = ",".join(map(str, sorted(cores)))
    log_fd = files.open_in_place(out / "worker.log", os.O_WRONLY | os.O_APPEND | os.O_CREAT)
    with os.fdopen(log_fd, "ab") as log:
        return subprocess.Popen(
            [sys.executable, "-m", "uavpath.experiments.benchmark",
             json.dumps([spec, algo, seed, results_dir])],
            stdout=log, stderr=subprocess.STDOUT, env=env,
        )


def _collect(proc, job: tuple) -> dict[str, Any]:
    """The outcome of a finished child from the files it left; a crash becomes ``error.json``."""
    import signal

    spec, algo, seed, results_dir = job
    trial = Trial(BenchmarkConfig.from_plain(spec), algo, seed)
    out = trial_dir(results_dir, trial.id)
    state = status(results_dir, trial.id)
    if state == "pending":
        code = proc.returncode
        why = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exited with status {code}"
        error = {"trial": trial.id, "algo": algo, "train_scenario": trial.bench.train_scenario, "seed": seed,
                 "status": "failed", "error": f"worker process {why} (see worker.log)", "traceback": ""}
        files.atomic_write_text(out / ERROR_FILE, json.dumps(error, indent=2) + "\n")
        state = "failed"
    outcome = {"trial": trial.id, "status": state}
    if state == "failed":
        outcome["error"] = files.read_json(out / ERROR_FILE, {"error": str})["error"]
    return outcome


def _run_ray(jobs: list[tuple], address: str) -> Iterable[dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise ImportError('--ray-address needs Ray: pip install "uavpath[ray]"') from None
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=None if address == "local" else address, log_to_driver=False,
                 include_dashboard=False)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_trial)
        pending = [task.remote(*job) for job in jobs]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if started_here:
            ray.shutdown()


# --------------------------------------------------------------------------- the results folder's record


def hold(results_dir: str | Path):
    """Make the results folder if needed and hold its write lock (a context manager; see
    :func:`uavpath.experiments.rundir.lock`): one benchmark process writes to a results folder
    at a time. Re-entrant, so :func:`run` inside it takes it again freely.

    Raises:
      rundir.RunDirError: the path is a file or cannot be made; ``rundir.FolderInUse`` another
        process holds it (the message names its PID).
    """
    results_dir = Path(results_dir)
    if results_dir.exists() and not results_dir.is_dir():
        raise rundir.RunDirError(f"{results_dir} is a file, not a results folder; choose another --out")
    _mkdir(results_dir)
    rundir.check_no_links(results_dir, "results folder")
    return rundir.lock(results_dir, "results folder")


def _mkdir(results_dir: Path) -> None:
    try:
        results_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise rundir.RunDirError(
            f"cannot create the results folder {results_dir}: {e.strerror or e}"
        ) from None


def _stored_benchmark(manifest: Path) -> dict[str, Any]:
    """The config a results folder's ``benchmark.json`` records, through the dataclass (so
    that fields added since the folder was made take their defaults); a damaged record is a
    :class:`uavpath.experiments.rundir.RunDirError` naming it."""
    try:
        record = files.read_json(manifest, {"config": dict})
        return json.loads(json.dumps(BenchmarkConfig.from_plain(record["config"]).to_dict()))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError, KeyError, TypeError) as e:
        # ConfigError and json.JSONDecodeError are ValueErrors
        raise rundir.RunDirError(
            f"{manifest} is not a benchmark record written by uavpath ({str(e)[:200]}); "
            "use another --out folder"
        ) from None


def _defaults() -> dict[str, Any]:
    """The default of every :class:`BenchmarkConfig` field that has one, as stored (JSON)."""
    out = {}
    for f in dataclasses.fields(BenchmarkConfig):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return json.loads(json.dumps(out))


def prepare(bench: BenchmarkConfig, results_dir: str | Path, command: Sequence[str] = ()) -> Path:
    """Create the results folder, or check that an existing one holds this same benchmark."""
    results_dir = Path(results_dir)
    manifest = results_dir / BENCHMARK_FILE
    config = json.loads(json.dumps(bench.to_dict()))
    if results_dir.exists() and not results_dir.is_dir():
        raise rundir.RunDirError(f"{results_dir} is a file, not a results folder; choose another --out")
    if manifest.exists():
        # A folder written before a field existed ran with that field's default.
        stored = {**_defaults(), **_stored_benchmark(manifest)}
        if stored != config:
            diff = sorted(k for k in set(stored) | set(config) if stored.get(k) != config.get(k))
            raise ConfigError(
                diff[0], f"{results_dir} holds a different benchmark (differs in: {', '.join(diff)}); "
                "use another --out folder, or the benchmark file it was started with"
            )
        return results_dir
    _mkdir(results_dir)
    record = {"name": bench.name, "config": config, "command": list(command), "machine": _machine(),
              "versions": rundir.versions(), "git": rundir.git_state(), "created": rundir.utc_now()}
    files.atomic_write_text(manifest, json.dumps(record, indent=2) + "\n")
    return results_dir


def _machine() -> dict[str, Any]:
    return {"platform": platform.platform(), "machine": platform.machine(), "cpus": os.cpu_count(),
            "python": platform.python_version()}


def write_baseline(bench: BenchmarkConfig, results_dir: str | Path, policy: str) -> Path:
    """``RESULTS_DIR/baselines/<policy>.json``: the scripted ``policy`` on the benchmark's
    training and evaluation scenarios, ``eval_episodes`` each, with its env overrides, in the
    layout of ``uavpath evaluate --json`` (the report draws the straight-line ``goal``
    policy's SR as a reference). Written before the trials; an existing file is kept."""
    from uavpath.experiments import evaluate

    path = Path(results_dir) / BASELINES_DIR / f"{policy}.json"
    if not path.is_file():
        scenarios = list(dict.fromkeys([bench.train_scenario, *bench.eval_scenarios]))
        results = evaluate.evaluate_policy(policy, scenarios, bench.eval_episodes, env=bench.env)
        path.parent.mkdir(parents=True, exist_ok=True)
        evaluate.write_json(path, results)
    return path


# A child of _run_local: python -m uavpath.experiments.benchmark '[spec, algo, seed, dir]'
if __name__ == "__main__":
    if os.environ.get(CORES_ENV):  # pinned before JAX starts: XLA sizes its thread pool then
        os.sched_setaffinity(0, {int(c) for c in os.environ[CORES_ENV].split(",")})
    print(json.dumps(run_trial(*json.loads(sys.argv[1]))))
