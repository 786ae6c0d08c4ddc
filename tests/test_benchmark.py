"""`uavpath benchmark`: the smoke benchmark end to end, locally and on Ray; resume; bad files."""

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from uavpath import cli
from uavpath.experiments import benchmark
from uavpath.experiments.episodes import read_episodes
from uavpath.validate import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "benchmarks" / "smoke.toml"
PAPER = ROOT / "benchmarks" / "paper.toml"


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """The smoke benchmark, run once in this process (workers=1)."""
    out = tmp_path_factory.mktemp("bench") / "smoke"
    bench = benchmark.BenchmarkConfig.from_toml(SMOKE)
    seen = []
    states = benchmark.run(bench, out, workers=1, on_done=lambda o, d, t: seen.append((o, d, t)))
    return bench, out, states, seen


@pytest.mark.slow
def test_smoke_benchmark_runs_every_trial(smoke):
    bench, out, states, seen = smoke
    ids = [t.id for t in bench.trials()]
    assert states == {i: "done" for i in ids}
    assert [d for _, d, _ in seen] == [1, 2, 3, 4] and all(t == 4 for *_, t in seen)
    manifest = json.loads((out / "benchmark.json").read_text())
    assert manifest["config"]["algos"] == ["itd3", "td3"] and "jax" in manifest["versions"]
    for trial in bench.trials():
        r = json.loads((out / "trials" / trial.id / "result.json").read_text())
        assert (r["algo"], r["seed"], r["train_scenario"]) == (trial.algo, trial.seed, "E0")
        assert r["env_steps"] == 600  # steps budget reached exactly (chunk 150 divides it)
        assert set(r["eval"]) == {"E0", "E5"} and set(r["q_bias"]) == {"E0", "E5"}
        for s in r["eval"].values():
            assert s["episodes"] == 16
            assert s["SR"] + s["CR"] + s["LR"] == pytest.approx(100.0)
        assert [p["env_step"] for p in r["curve"]] == [300, 600]
        assert r["curve"][0]["train_wall_s"] < r["curve"][1]["train_wall_s"] == r["train_wall_s"]
        # The curve is the run's validation (every 2 chunks of 150), not a pause for a test.
        run_dir = out / "trials" / trial.id / "run"
        log = [json.loads(line) for line in (run_dir / "validation.jsonl").read_text().splitlines()]
        assert [p["SR"] for p in r["curve"]] == [row["SR"]["E0"] for row in log]
        assert not (out / "trials" / trial.id / "curve.jsonl").exists()
        metrics = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
        assert [m["env_step"] for m in metrics] == [150, 300, 450, 600]  # one run, chunk by chunk
        walls = np.cumsum([150 / m["env_steps_per_s"] for m in metrics])
        assert [p["train_wall_s"] for p in r["curve"]] == pytest.approx([walls[1], walls[3]])
        ends = read_episodes(run_dir)["env_step"]
        assert [p["episode"] for p in r["curve"]] == [int(np.sum(ends <= 300)), len(ends)]
        for name in r["figures"].values():
            assert (out / "trials" / trial.id / name).is_file()
    # The straight-line policy flew the training and evaluation scenarios beside the trials.
    goal = json.loads((out / "baselines" / "goal.json").read_text())
    assert goal["algo"] == "goal" and set(goal["scenarios"]) == {"E0", "E5"}
    assert all(s["episodes"] == 16 for s in goal["scenarios"].values())


def test_rerun_skips_finished_trials_and_resumes_unfinished(smoke):
    bench, out, _, _ = smoke
    trial = bench.trials()[0]
    tdir = out / "trials" / trial.id
    before = json.loads((tdir / "result.json").read_text())
    stamps = {t.id: (out / "trials" / t.id / "result.json").stat().st_mtime_ns for t in bench.trials()}
    # an evaluation that died: training is complete, result.json missing
    (tdir / "result.json").unlink()
    seen = []
    states = benchmark.run(bench, out, workers=1, on_done=lambda o, d, t: seen.append(o["trial"]))
    assert seen == [trial.id] and set(states.values()) == {"done"}
    after = json.loads((tdir / "result.json").read_text())
    assert after["env_steps"] == before["env_steps"] and after["curve"] == before["curve"]  # not retrained
    assert after["eval"] == before["eval"]  # held-out evaluation seeds are fixed
    for t in bench.trials()[1:]:
        assert (out / "trials" / t.id / "result.json").stat().st_mtime_ns == stamps[t.id]


def test_failed_trial_is_recorded_does_not_stop_others_and_is_retried(tmp_path, monkeypatch):
    bench = benchmark.BenchmarkConfig.from_toml(SMOKE)
    bench = benchmark.BenchmarkConfig(**{**bench.to_dict(), "algos": ("td3",), "steps": 300,
                                         "curve_every": 0, "trajectory_scenarios": ()})
    real = benchmark._train_and_test

    def flaky(trial, out):
        if trial.seed == 0:
            raise RuntimeError("simulated crash")
        return real(trial, out)

    monkeypatch.setattr(benchmark, "_train_and_test", flaky)
    states = benchmark.run(bench, tmp_path, workers=1)
    assert states == {"td3-E0-s0": "failed", "td3-E0-s1": "done"}
    error = json.loads((tmp_path / "trials" / "td3-E0-s0" / "error.json").read_text())
    assert error["error"] == "RuntimeError: simulated crash" and "Traceback" in error["traceback"]
    monkeypatch.setattr(benchmark, "_train_and_test", real)
    assert benchmark.run(bench, tmp_path, workers=1) == {"td3-E0-s0": "done", "td3-E0-s1": "done"}
    assert not (tmp_path / "trials" / "td3-E0-s0" / "error.json").exists()


def test_a_results_folder_of_another_benchmark_is_refused(smoke):
    bench, out, _, _ = smoke
    other = benchmark.BenchmarkConfig(**{**bench.to_dict(), "eval_episodes": 17})
    with pytest.raises(ConfigError, match="eval_episodes"):
        benchmark.run(other, out, workers=1)


def test_a_folder_written_before_a_field_existed_holds_its_default(smoke, tmp_path):
    bench, out, _, _ = smoke
    old = tmp_path / "old"
    shutil.copytree(out, old)
    record = json.loads((old / "benchmark.json").read_text())
    del record["config"]["baselines"]  # as benchmark.json files written before the field
    (old / "benchmark.json").write_text(json.dumps(record))
    assert benchmark.prepare(bench, old) == old
    changed = benchmark.BenchmarkConfig(**{**bench.to_dict(), "baselines": ()})
    with pytest.raises(ConfigError, match="baselines"):
        benchmark.prepare(changed, old)


def _small_smoke(tmp_path) -> Path:
    """The smoke benchmark cut to one algorithm and scenario: each worker compiles once."""
    text = SMOKE.read_text().replace('["itd3", "td3"]', '["td3"]').replace('["E0", "E5"]', '["E0"]')
    text = text.replace("curve_every = 300", "curve_every = 0")
    text = text.replace("chunk = 150", "chunk = 150\nbaselines = []")
    assert text != SMOKE.read_text()
    small = tmp_path / "small.toml"
    small.write_text(text)
    return small


@pytest.mark.slow
def test_local_workers_run_each_trial_in_a_child_process(tmp_path):
    bench = benchmark.BenchmarkConfig.from_toml(_small_smoke(tmp_path))
    out = tmp_path / "results"
    seen = []
    states = benchmark.run(bench, out, workers=2, on_done=lambda o, d, t: seen.append(o))
    assert states == {"td3-E0-s0": "done", "td3-E0-s1": "done"}
    assert sorted(o["trial"] for o in seen) == ["td3-E0-s0", "td3-E0-s1"]
    assert all(o["wall_s"] > 0 for o in seen)
    for t in bench.trials():
        assert (out / "trials" / t.id / "worker.log").is_file()
    assert any((out / ".jax-cache").iterdir())  # the children share compiled programs
    groups = benchmark.core_groups(2)
    if groups[0] is not None:  # each child ran pinned to its own share of the cores
        cores = [frozenset(json.loads((out / "trials" / t.id / "result.json").read_text())["cores"])
                 for t in bench.trials()]
        assert sorted(cores, key=min) == sorted(groups, key=min)


def test_core_groups_split_the_cores_and_never_overlap(monkeypatch):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2, 3, 4, 5, 6}, raising=False)
    assert benchmark.core_groups(2) == [frozenset({0, 1, 2}), frozenset({3, 4, 5})]
    assert benchmark.core_groups(7) == [frozenset({i}) for i in range(7)]
    assert benchmark.core_groups(8) == [None] * 8  # more workers than cores: nothing pinned


class _DeadProcess:
    returncode = -11  # SIGSEGV


def test_a_worker_that_dies_is_recorded_as_a_failed_trial(tmp_path):
    bench = benchmark.BenchmarkConfig.from_toml(SMOKE)
    (tmp_path / "trials" / "itd3-E0-s0").mkdir(parents=True)
    outcome = benchmark._collect(_DeadProcess(), (bench.to_dict(), "itd3", 0, str(tmp_path)))
    assert outcome == {"trial": "itd3-E0-s0", "status": "failed",
                       "error": "worker process killed by SIGSEGV (see worker.log)"}
    assert benchmark.status(tmp_path, "itd3-E0-s0") == "failed"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_port(port: int, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"ray start exited with {proc.returncode}: {proc.stdout.read()}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.5)
    raise TimeoutError(f"Ray did not open port {port} in {timeout} s")


@pytest.mark.slow
def test_smoke_benchmark_on_a_local_ray_cluster(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    port = _free_port()
    # Ray >= 2.61 requires a token; the cluster and this driver share one through the environment.
    monkeypatch.setenv("RAY_AUTH_MODE", "token")
    monkeypatch.setenv("RAY_AUTH_TOKEN", secrets.token_hex(16))
    temp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # Ray's socket paths must stay short
    # --block keeps the head in the foreground, so that stopping it stops this cluster only
    head = subprocess.Popen(
        [str(Path(sys.executable).with_name("ray")), "start", "--head", "--block", f"--port={port}",
         "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )
    try:
        _wait_for_port(port, head)
        small = _small_smoke(tmp_path)
        out = tmp_path / "results"
        code = cli.main(["benchmark", str(small), "--out", str(out), "--ray-address", f"127.0.0.1:{port}",
                         "--report", str(tmp_path / "report")])
        assert code == 0
        assert "**Trials:** 2 done, 0 failed" in (tmp_path / "report" / "report.md").read_text()
        assert (tmp_path / "report" / "report.html").is_file()
        bench = benchmark.BenchmarkConfig.from_toml(small)
        assert len(bench.trials()) == 2
        for t in bench.trials():
            r = json.loads((out / "trials" / t.id / "result.json").read_text())
            assert r["status"] == "done" and r["env_steps"] == 600
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        head.wait(timeout=120)
        shutil.rmtree(temp, ignore_errors=True)


def test_shipped_benchmark_files_are_valid():
    paper = benchmark.BenchmarkConfig.from_toml(PAPER)
    assert set(paper.algos) == {"ddpg", "td3", "sac", "itd3", "td3-per", "td3-mean"}
    assert paper.seeds == tuple(range(10)) and paper.episodes == 2000 and paper.eval_episodes == 2000
    assert len(paper.trials()) == 60 and paper.eval_scenarios == tuple(f"E{i}" for i in range(1, 9))
    for path in [*(ROOT / "benchmarks").glob("*.toml"), *(ROOT / "research/benchmarks").glob("*.toml")]:
        benchmark.BenchmarkConfig.from_toml(path)


def _write(tmp_path, text):
    path = tmp_path / "b.toml"
    path.write_text(text)
    return path


GOOD = '[benchmark]\nname = "x"\nalgos = ["td3"]\nsteps = 10\n'


@pytest.mark.parametrize(
    ("text", "field"),
    [
        (GOOD + "colour = 1\n", "benchmark.colour"),
        ('[benchmark]\nname = "x"\nalgos = ["td4"]\n', "benchmark.algos"),
        (GOOD + "seeds = [0, -1]\n", "benchmark.seeds"),
        (GOOD + "seeds = [1, 1]\n", "benchmark.seeds"),
        (GOOD + "seeds = 0\n", "benchmark.seeds"),
        (GOOD + 'eval_scenarios = ["E9"]\n', "benchmark.eval_scenarios"),
        (GOOD + 'train_scenario = "E42"\n', "benchmark.train_scenario"),
        (GOOD + "eval_episodes = 0\n", "benchmark.eval_episodes"),
        (GOOD + "success_threshold = 120.0\n", "benchmark.success_threshold"),
        (GOOD + "stop_at_threshold = true\n", "benchmark.stop_at_threshold"),
        (GOOD + "curve_every = 500\n", "benchmark.curve_every"),  # not a multiple of chunk 1000
        (GOOD + "curve_episodes = 100001\n", "benchmark.curve_episodes"),
        (GOOD + 'algos = "td3"\n', None),  # duplicate key: not valid TOML
        ('[benchmark]\nname = "x"\nalgos = "td3"\nsteps = 10\n', "benchmark.algos"),
        (GOOD + "[agent]\nbatch_sise = 3\n", "agent.batch_sise"),
        (GOOD + "[agent.sac]\nbatch_size = 3\n", "agent.sac"),
        (GOOD + "[env]\nlidar_range = -1\n", "env.lidar_range"),
        (GOOD + "[extra]\n", "extra"),
        ('name = "x"\n', "name"),
    ],
)
def test_bad_benchmark_files_name_the_field_and_the_file(tmp_path, text, field):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        benchmark.BenchmarkConfig.from_toml(path)
    assert str(path) in str(info.value)
    if field is not None:
        assert info.value.field == field


def test_per_algorithm_overrides_apply_to_that_algorithm_only(tmp_path):
    path = _write(tmp_path, '[benchmark]\nname = "x"\nalgos = ["td3", "sac"]\nsteps = 10\n'
                            "[agent]\nbatch_size = 64\n[agent.td3]\npolicy_delay = 3\n")
    bench = benchmark.BenchmarkConfig.from_toml(path)
    td3, sac = (t.run_config().agent_config() for t in bench.trials())
    assert td3.policy_delay == 3 and td3.batch_size == 64 and sac.batch_size == 64


def test_cli_reports_bad_benchmark_file(tmp_path, capsys):
    path = _write(tmp_path, GOOD + "colour = 1\n")
    assert cli.main(["benchmark", str(path), "--out", str(tmp_path / "r")]) == cli.EXIT_USAGE
    assert "benchmark.colour" in capsys.readouterr().err


def test_stop_at_threshold_ends_training_at_the_first_curve_point_that_reaches_it(tmp_path):
    bench = benchmark.BenchmarkConfig.from_toml(SMOKE)
    bench = benchmark.BenchmarkConfig(**{**bench.to_dict(), "algos": ("td3",), "seeds": (0,),
                                         "eval_scenarios": ("E0",), "trajectory_scenarios": (),
                                         "success_threshold": 0.0, "stop_at_threshold": True})
    assert benchmark.run(bench, tmp_path, workers=1) == {"td3-E0-s0": "done"}
    r = json.loads((tmp_path / "trials" / "td3-E0-s0" / "result.json").read_text())
    assert r["env_steps"] == 300 and [p["env_step"] for p in r["curve"]] == [300]  # SR >= 0 at once
    # A rerun after the evaluation died knows the threshold ended training: nothing retrained.
    (tmp_path / "trials" / "td3-E0-s0" / "result.json").unlink()
    assert benchmark.run(bench, tmp_path, workers=1) == {"td3-E0-s0": "done"}
    again = json.loads((tmp_path / "trials" / "td3-E0-s0" / "result.json").read_text())
    assert again["env_steps"] == 300 and again["curve"] == r["curve"]
    with pytest.raises(ConfigError, match="curve_every"):
        benchmark.BenchmarkConfig(**{**bench.to_dict(), "curve_every": 0})
