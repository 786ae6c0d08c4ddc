"""The training driver: run folder, logs, resume equals uninterrupted, refusals, NaN guard."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from uavpath import cli
from uavpath.experiments import checkpoint, episodes, evaluate, plot, train
from uavpath.experiments.episodes import COMPRESSED_FILE, EPISODES_FILE, OUTCOMES, read_episodes
from uavpath.validate import ConfigError

# Small and fast: E0 (no obstacles), short episodes, tiny networks and buffer.
TINY = dict(
    algo="itd3", scenario="E0", steps=900, episodes=None, chunk=300, checkpoint_every=1,
    progress=False, agent={"learning_starts": 300, "hidden": [32, 32], "replay": {"capacity": 2048}},
    env={"max_steps": 60},
)


def tiny(**changes) -> train.RunConfig:
    return train.RunConfig(**{**TINY, **changes})


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """900 steps in one go."""
    return train.run(tiny(), out=tmp_path_factory.mktemp("runs") / "straight")


def leaves(run_dir):
    tree, meta = checkpoint.load(run_dir / checkpoint.CHECKPOINT_FILE)
    return [np.asarray(x) for x in jax.tree.leaves(tree)], meta


def test_run_folder_contents(straight):
    manifest = json.loads((straight / "run.json").read_text())
    assert manifest["seed"] == 0 and manifest["config"]["algo"] == "itd3"
    assert manifest["versions"]["jax"] == jax.__version__
    ep = read_episodes(straight)
    assert len(ep["episode"]) > 5 and set(ep["outcome"]) <= set(OUTCOMES)
    assert np.all(np.diff(ep["env_step"]) >= 0)
    metrics = [json.loads(line) for line in (straight / "metrics.jsonl").read_text().splitlines()]
    assert [m["env_step"] for m in metrics] == [300, 600, 900]
    assert metrics[0]["critic_loss"] is None and np.isfinite(metrics[-1]["critic_loss"])
    assert any((straight / "tb").iterdir())
    _, meta = leaves(straight)
    assert meta["env_step"] == 900 and meta["episodes_logged"] == len(ep["episode"])


def tensorboard_events(path):
    """The events of one TensorBoard file (TFRecord framing: length, crc, data, crc)."""
    import struct

    from tensorboardX.proto import event_pb2

    data, i, events = path.read_bytes(), 0, []
    while i < len(data):
        (n,) = struct.unpack("<Q", data[i : i + 8])
        events.append(event_pb2.Event.FromString(data[i + 12 : i + 12 + n]))
        i += 12 + n + 4
    return events


def test_resume_equals_uninterrupted(straight, tmp_path):
    first = train.run(tiny(steps=600), out=tmp_path / "split")
    # A finished run keeps its log compressed, and nothing else
    assert (first / COMPRESSED_FILE).is_file() and not (first / EPISODES_FILE).exists()
    half = read_episodes(first)
    assert len(half["episode"]) and half["env_step"][-1] <= 600
    # A log with rows the checkpoint does not know (a crash after more logging): the resume
    # drops them, from the compressed form too.
    episodes.decompress_log(first)
    with open(first / EPISODES_FILE, "a") as f:
        f.write("999,99999,1.0,1,success\n")
    episodes.compress_log(first)
    command = ["uavpath", "train", "--resume", "RUN", "--steps", "900"]
    train.run(tiny(steps=900), resume=first, command=command)
    # run.json now holds the budget the run was trained to, and the resume's own record
    manifest = json.loads((first / "run.json").read_text())
    assert manifest["config"]["steps"] == 900
    assert manifest["config"] == json.loads((straight / "run.json").read_text())["config"]
    (resumed,) = manifest["resumes"]
    assert resumed["env_step"] == 600 and resumed["changed"] == {"steps": [600, 900]}
    assert resumed["command"][-1] == "900" and resumed["versions"]["jax"] == jax.__version__
    assert manifest["command"] != resumed["command"]  # the start's record is kept
    assert evaluate.load_run(first)[0].steps == 900
    # TensorBoard hides what the first process logged at or after the resume step
    resumed_file = sorted((first / "tb").iterdir(), key=lambda p: p.stat().st_mtime_ns)[-1]
    starts = [e for e in tensorboard_events(resumed_file) if e.HasField("session_log")]
    assert [(e.session_log.status, e.step) for e in starts] == [(1, 600)]  # START, purge from 600
    a, meta_a = leaves(first)
    b, meta_b = leaves(straight)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    # the same episodes as 2N straight, compressed to the same bytes (folder names differ)
    assert not (first / EPISODES_FILE).exists()
    assert (first / COMPRESSED_FILE).read_bytes() == (straight / COMPRESSED_FILE).read_bytes()
    assert episodes.read_log(first) == episodes.read_log(straight)
    assert meta_a["episodes_logged"] == meta_b["episodes_logged"]


def test_resume_refuses_changed_config(straight):
    from uavpath.experiments.rundir import RunDirError

    with pytest.raises(RunDirError, match="agent.hidden"):
        train.run(tiny(agent={**TINY["agent"], "hidden": [16, 16]}), resume=straight)


def test_corrupt_checkpoint_is_refused(straight, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(straight, copy)
    path = copy / checkpoint.CHECKPOINT_FILE
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(checkpoint.CheckpointError):
        train.run(tiny(steps=1200), resume=copy)


def test_missing_checkpoint_is_refused(straight, tmp_path):
    import shutil

    copy = tmp_path / "nockpt"
    shutil.copytree(straight, copy)
    (copy / checkpoint.CHECKPOINT_FILE).unlink()
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        train.run(tiny(steps=1200), resume=copy)


def test_divergence_stops_with_the_step(tmp_path):
    # A learning rate this large drives the critic to inf within a few hundred updates.
    cfg = tiny(agent={**TINY["agent"], "critic_lr": 1e12, "actor_lr": 1e12}, steps=3000)
    with pytest.raises(train.TrainingDiverged, match=r"between env steps \d+ and \d+"):
        train.run(cfg, out=tmp_path / "nan")


def test_run_config_validation(tmp_path):
    with pytest.raises(ConfigError, match="'algo'"):
        tiny(algo="a2c")
    with pytest.raises(ConfigError, match="'agent.tua'"):
        tiny(agent={"tua": 0.1})
    with pytest.raises(ConfigError, match="'env.lidar_rnage'"):
        tiny(env={"lidar_rnage": 3.0})
    bad = tmp_path / "bad.toml"
    bad.write_text("[run]\nalgo = 'td3'\nepisodez = 3\n")
    with pytest.raises(ConfigError, match="run.episodez") as err:
        train.RunConfig.from_toml(bad)
    assert str(bad) in str(err.value)


def test_a_toml_budget_of_steps_is_not_cut_by_the_default_episode_count(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text("[run]\nalgo = 'td3'\nsteps = 5000\n")
    cfg = train.RunConfig.from_toml(path)
    assert (cfg.steps, cfg.episodes) == (5000, None)
    path.write_text("[run]\nsteps = 5000\nepisodes = 7\n")  # both given: whichever comes first
    assert (train.RunConfig.from_toml(path).steps, train.RunConfig.from_toml(path).episodes) == (5000, 7)
    assert train.RunConfig.from_toml(path, episodes=9, steps=None).episodes == 9  # the CLI's --episodes


def test_plot_and_cli(straight, tmp_path, capsys):
    out = plot.plot_run(straight, tmp_path / "curves.png")
    assert out.stat().st_size > 10_000
    assert cli.main(["plot", str(straight), "--out", str(tmp_path / "c2.png")]) == 0
    with pytest.raises(SystemExit) as exit_:
        cli.main(["train", "--algo", "a2c"])
    assert exit_.value.code == 2
    assert cli.main(["train", "--config", str(tmp_path / "missing.toml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_success_blocks_and_moving_average():
    outcomes = np.array(["success"] * 30 + ["collision"] * 70 + ["success"] * 100 + ["timeout"] * 5)
    ends, rates = plot.success_per_block(outcomes)
    np.testing.assert_array_equal(ends, [100, 200])
    np.testing.assert_allclose(rates, [0.3, 1.0])
    np.testing.assert_allclose(plot.moving_average(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1, 2, 4, 6])
    # The success panel: both full blocks, then the 5 episodes after them.
    assert plot.success_bars(outcomes) == [(0, 100, 0.3), (100, 100, 1.0), (200, 5, 0.0)]
    # A run shorter than one block still gets a bar (it used to leave the panel blank).
    assert plot.success_bars(outcomes[:40]) == [(0, 40, 0.75)]


def test_summarize_by_hand():
    from uavpath.experiments import evaluate

    acc = {
        "return": np.array([10.0, -5.0, 1.0, 2.0]),
        "length": np.array([40, 10, 1000, 60]),
        "travelled": np.array([500.0, 80.0, 30.0, 520.0]),
        "min_clearance": np.array([3.0, 0.0, 20.0, 5.0]),
        "success": np.array([True, False, False, True]),
        "collision": np.array([False, True, False, False]),
        "out_of_bounds": np.array([False, False, False, False]),
        "timeout": np.array([False, False, True, False]),
    }
    r = evaluate.summarize(acc)
    assert (r["AR"], r["LR"], r["CR"], r["SR"]) == (2.0, 25.0, 25.0, 50.0)
    assert r["mean_path_length"] == 510.0 and r["mean_steps_to_goal"] == 50.0
    assert r["mean_min_clearance"] == 7.0
    acc["out_of_bounds"] = np.array([False, False, True, False])  # a crash into the band floor
    acc["timeout"] = np.array([False, False, False, False])
    r = evaluate.summarize(acc)
    assert (r["LR"], r["CR"], r["out_of_bounds_rate"], r["collision_rate"]) == (0.0, 50.0, 25.0, 25.0)


def test_evaluate_run_and_cli(straight, tmp_path, capsys):
    from uavpath.experiments import evaluate

    results = evaluate.evaluate_run(straight, ["E0", "E2"], episodes=16)
    for r in results["scenarios"].values():
        assert r["episodes"] == 16
        assert r["LR"] + r["CR"] + r["SR"] == pytest.approx(100.0)
    assert results["scenarios"]["E0"]["mean_min_clearance"] is None  # no obstacles
    again = evaluate.evaluate_run(straight, ["E2"], episodes=16)
    assert again["scenarios"]["E2"] == results["scenarios"]["E2"]  # held-out seeds are fixed
    out = tmp_path / "eval.json"
    assert cli.main(["evaluate", str(straight), "--scenarios", "E1", "--episodes", "8",
                     "--json", str(out)]) == 0
    assert "| E1 |" in capsys.readouterr().out
    assert json.loads(out.read_text())["scenarios"]["E1"]["episodes"] == 8


@pytest.mark.slow
def test_killed_training_resumes_from_its_last_checkpoint(tmp_path):
    """SIGKILL mid-run loses at most the chunks since the last checkpoint; resume completes."""
    import signal
    import subprocess
    import sys
    import time

    config = tmp_path / "tiny.toml"
    config.write_text(
        "[run]\nchunk = 200\ncheckpoint_every = 1\n"
        "[agent]\nlearning_starts = 200\nhidden = [16, 16]\n[agent.replay]\ncapacity = 1024\n"
        "[env]\nmax_steps = 50\n"
    )
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "uavpath.cli", "train", "--algo", "td3", "--scenario", "E0",
           "--steps", "100000", "--config", str(config), "--out", str(run), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline:
        lines = (run / "metrics.jsonl").read_text().splitlines() if (run / "metrics.jsonl").exists() else []
        if len(lines) >= 3 and (run / checkpoint.CHECKPOINT_FILE).exists():
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    _, meta = checkpoint.load(run / checkpoint.CHECKPOINT_FILE)
    assert meta["env_step"] >= 400
    target = meta["env_step"] + 400
    done = subprocess.run([sys.executable, "-m", "uavpath.cli", "train", "--resume", str(run),
                           "--steps", str(target), "--no-progress"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    _, meta = checkpoint.load(run / checkpoint.CHECKPOINT_FILE)
    assert meta["env_step"] == target
    logged = read_episodes(run)
    assert len(logged["episode"]) == meta["episodes_logged"]
    np.testing.assert_array_equal(logged["episode"], np.arange(len(logged["episode"])))
    steps = [json.loads(x)["env_step"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(200, target + 1, 200))  # no duplicated or missing chunk


def test_snapshots_of_greedy_episodes(tmp_path):
    run = train.run(tiny(steps=600, snapshot_every=4), out=tmp_path / "snap")
    pictures = sorted((run / "snapshots").glob("episode_*.png"))
    n_episodes = len(read_episodes(run)["episode"])
    assert len(pictures) == n_episodes // 4 and pictures[0].name == "episode_000004.png"


def test_show_and_render_a_trained_policy(straight, tmp_path, capsys):
    png, gif = tmp_path / "traj.png", tmp_path / "ep.gif"
    assert cli.main(["show", str(straight), "--scenario", "E2", "--steps", "40", "--out", str(png)]) == 0
    assert cli.main(["render", str(straight), "--max-steps", "3", "--gif", str(gif)]) == 0
    out = capsys.readouterr().out
    assert "itd3" in out and png.stat().st_size > 10_000 and gif.stat().st_size > 10_000
    assert cli.main(["show", "E1", "--scenario", "E2"]) == 2  # --scenario needs a run folder


@pytest.mark.slow
def test_a_repeated_scenario_weights_the_mixture():
    """``E0,E5,E5`` with 6 environments: one group of 2 E0 and one of 4 E5, in list order, so a
    name's share of the environments (and of the replay buffer) is its share of the list."""
    env = train.make_env(tiny(scenario="E0,E5,E5", n_envs=6))
    obs, states = env.batched_reset()(jax.random.split(jax.random.key(0), 6), env.params)
    assert obs.shape[0] == 6 and len(states) == 2
    obstacles = [np.shape(x) for group in states for x in jax.tree.leaves(group)
                 if np.ndim(x) == 3 and np.shape(x)[-1] == 2]
    assert (2, 0, 2) in obstacles and (4, 10, 2) in obstacles  # 2 empty E0 worlds, 4 of E5
    assert {shape[0] for shape in obstacles} == {2, 4}
    with pytest.raises(ConfigError, match="n_envs must be a multiple of 3"):
        tiny(scenario="E0,E5,E5", n_envs=4)


def test_a_mixture_of_scenarios_trains_resumes_and_evaluates(tmp_path):
    from uavpath.experiments import evaluate

    mixed = dict(scenario="E0,E5", n_envs=2, steps=600, chunk=150)
    with pytest.raises(ConfigError, match="n_envs must be a multiple of 2"):
        tiny(**{**mixed, "n_envs": 3})
    first = train.run(tiny(**{**mixed, "steps": 300}), out=tmp_path / "mix")
    train.run(tiny(**mixed), resume=first)  # resumes the tuple of per-scenario env states
    whole = train.run(tiny(**mixed), out=tmp_path / "whole")
    a, _ = leaves(first)
    b, _ = leaves(whole)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    shapes = sorted(np.shape(x) for x in a if np.ndim(x) == 3 and np.shape(x)[-1] == 2)
    assert (1, 0, 2) in shapes and (1, 10, 2) in shapes  # obstacle_xy of the E0 and the E5 group
    assert len(read_episodes(first)) > 0
    results = evaluate.evaluate_run(first, ["E5"], episodes=4)  # loads through the mixture's template
    assert results["trained_on"] == "E0,E5" and results["scenarios"]["E5"]["episodes"] == 4


def test_the_best_agent_presets_are_valid_run_configs():
    """Every research preset is a valid run config, but those that use a setting pruned in
    schema 2 (records of the commit resume_checks.REMOVED_AFTER, which runs them)."""
    import tomllib
    from pathlib import Path

    from uavpath.experiments import resume_checks

    presets = sorted((Path(__file__).parents[1] / "research" / "presets").glob("*.toml"))
    assert len(presets) >= 10
    for path in presets:
        tables = tomllib.loads(path.read_text())
        used = {*tables.get("run", {}), *(f"{t}.{k}" for t in ("agent", "env") for k in tables.get(t, {}))}
        if used & set(resume_checks.REMOVED):
            continue
        cfg = train.RunConfig.from_toml(path)
        assert cfg.steps and cfg.n_envs % len(cfg.scenarios) == 0, path.name


