"""Resume, checkpoints and run folders under bad input (issue 15): nothing is changed before a
resume has checked everything it reads, a foreign checkpoint is refused, one writer per
folder, a run stopped before its first checkpoint restarts, Ctrl+C at start-up is kept."""

from __future__ import annotations

import io
import json
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import zipfile

import numpy as np
import pytest

from uavpath import cli
from uavpath.experiments import benchmark, checkpoint, episodes, rundir, train
from uavpath.validate import ConfigError, check_memory

TINY = dict(
    algo="td3", scenario="E0", steps=300, episodes=None, chunk=150, checkpoint_every=1,
    progress=False, agent={"learning_starts": 150, "hidden": [16, 16], "replay": {"capacity": 512}},
    env={"max_steps": 30},
)
TINY_TOML = textwrap.dedent("""
    [run]
    chunk = 150
    checkpoint_every = 1
    [agent]
    learning_starts = 150
    hidden = [16, 16]
    [agent.replay]
    capacity = 512
    [env]
    max_steps = 30
""")


def tiny(**changes) -> train.RunConfig:
    return train.RunConfig(**{**TINY, **changes})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return train.run(tiny(), out=tmp_path_factory.mktemp("safety") / "run")


@pytest.fixture
def copy(run, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(run, dst)
    return dst


def snapshot(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


# --------------------------------------------------------------------------- resume checks


def _plain(d):
    """The plain log of a run stopped before its end (a finished one keeps it compressed)."""
    episodes.decompress_log(d)
    return d / episodes.EPISODES_FILE


def _bad_episode_row(d, compress=False):
    lines = _plain(d).read_bytes().splitlines(keepends=True)
    lines[2] = b"garbage,row\r\n"
    _plain(d).write_bytes(b"".join(lines))
    if compress:
        episodes.compress_log(d)


def _cut_episodes(d):
    lines = _plain(d).read_bytes().splitlines(keepends=True)
    _plain(d).write_bytes(b"".join(lines[:3]))


def _cut_gzip(d):
    packed = d / episodes.COMPRESSED_FILE
    packed.write_bytes(packed.read_bytes()[:-20])


def _bad_metrics(d):
    lines = (d / "metrics.jsonl").read_bytes().splitlines(keepends=True)
    (d / "metrics.jsonl").write_bytes(b"\x00\xffnot json\n" + b"".join(lines[1:]))


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (_bad_episode_row, r"episodes.csv:3: not the row of episode 1"),
        (lambda d: _bad_episode_row(d, compress=True), r"episodes.csv.gz:3: not the row of episode 1"),
        (lambda d: _plain(d).write_bytes(b"\xff\xfe\x00binary\n"), "episodes.csv:1: not the header"),
        (_cut_episodes, "holds 2 episodes but the checkpoint counts"),
        (_cut_gzip, "episodes.csv.gz: not a complete gzip file"),
        (_bad_metrics, "metrics.jsonl:1: not a metrics record"),
        (lambda d: (d / "metrics.jsonl").write_bytes(b""), "holds 0 records but the checkpoint counts 2"),
    ],
    ids=["episode-row", "episode-row-gz", "episodes-binary", "episodes-cut", "episodes-gz-cut",
         "metrics-garbage", "metrics-empty"],
)
def test_a_resume_with_damaged_logs_changes_nothing(copy, damage, message):
    damage(copy)
    before = snapshot(copy)
    with pytest.raises(rundir.RunDirError, match=message):
        train.run(tiny(steps=450), resume=copy)
    assert snapshot(copy) == before  # checkpoint.npz, the episode log, metrics.jsonl, run.json


@pytest.mark.parametrize(
    ("change", "key"),
    [({"seed": 1}, "seed"), ({"algo": "td3-mean"}, "algo"),
     ({"agent": {**TINY["agent"], "learning_starts": 10}}, "agent.learning_starts")],
)
def test_a_checkpoint_of_another_run_with_the_same_shapes_is_refused(copy, change, key):
    # A checkpoint of another seed, preset or config: same arrays and shapes, another run.
    from uavpath.agents import loop

    cfg = tiny()
    template = loop.init_carry(train.make_env(cfg), cfg.agent_config(), cfg.seed, cfg.n_envs)
    path = copy / checkpoint.CHECKPOINT_FILE
    tree, meta = checkpoint.load(path, like=template)
    checkpoint.save(path, tree, {**meta, "config": {**meta["config"], **change}})
    before = snapshot(copy)
    with pytest.raises(checkpoint.CheckpointError, match=f"written by another run.*{key}: checkpoint"):
        train.run(tiny(steps=450), resume=copy)
    assert snapshot(copy) == before


def test_a_run_folder_of_schema_1_still_evaluates_and_resumes(copy, capsys):
    """A run folder of schema 1 (run.json without ``schema``; configs without the ``validate_*``
    keys of ADDED, or with the settings pruned in schema 2 at their "off" value) evaluates and
    resumes through resume_checks.migrate; asking for another value on resume is still refused,
    and a folder whose pruned setting was on is a one-line error naming the commit that runs it."""
    from uavpath.agents import loop
    from uavpath.experiments import resume_checks

    cfg = tiny()
    template = loop.init_carry(train.make_env(cfg), cfg.agent_config(), cfg.seed, cfg.n_envs)
    path = copy / checkpoint.CHECKPOINT_FILE
    tree, meta = checkpoint.load(path, like=template)
    old = {k: v for k, v in meta["config"].items() if k not in resume_checks.ADDED}
    assert len(old) == len(meta["config"]) - len(resume_checks.ADDED) == 12
    old.update(speed_ramp=0, demo_episodes=0, demo_scenarios="", demo_ratio=0.0,
               env={**old["env"], "lidar_rear": False}, agent={**old["agent"], "noise_color": 0.0})
    checkpoint.save(path, tree, {**meta, "config": old})
    manifest = json.loads((copy / "run.json").read_text())
    assert manifest.pop("schema") == rundir.SCHEMA == 2
    (copy / "run.json").write_text(json.dumps({**manifest, "config": old}))
    assert resume_checks.migrate(old) == meta["config"]
    assert cli.main(["evaluate", str(copy), "--scenarios", "E0", "--episodes", "2"]) == 0
    with pytest.raises(checkpoint.CheckpointError, match="validate_every: checkpoint 0, run 3"):
        resume_checks.refuse_foreign(path, old, {**cfg.to_dict(), "validate_every": 3})
    assert train.run(tiny(steps=450), resume=copy) == copy
    resumed = json.loads((copy / "run.json").read_text())
    assert resumed["schema"] == 2 and resumed["config"] == tiny(steps=450).to_dict()
    assert resumed["resumes"][-1]["changed"] == {"steps": [300, 450]}  # not the migrated keys
    capsys.readouterr()
    (copy / "run.json").write_text(json.dumps({**manifest, "config": {**old, "speed_ramp": 100}}))
    assert cli.main(["evaluate", str(copy), "--scenarios", "E0", "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert "speed_ramp" in err and resume_checks.REMOVED_AFTER in err and len(err.strip().splitlines()) == 1
    (copy / "run.json").write_text(json.dumps({**manifest, "schema": 3}))
    assert cli.main(["evaluate", str(copy), "--scenarios", "E0", "--episodes", "2"]) == 2
    assert "schema 3" in capsys.readouterr().err


def test_every_run_setting_added_since_checkpoints_existed_has_its_older_value():
    """A RunConfig field added since 89cbbc8 (the code of the committed paper-budget runs, the
    first fields below) must be in resume_checks.ADDED with its default, or run folders of older
    versions stop loading; a config of this version migrates to itself."""
    import dataclasses

    from uavpath.experiments import resume_checks

    first = {"algo", "scenario", "seed", "episodes", "steps", "n_envs", "chunk", "checkpoint_every",
             "snapshot_every", "progress", "agent", "env"}
    added = {f.name for f in dataclasses.fields(train.RunConfig)} - first
    assert added == set(resume_checks.ADDED)
    defaults = train.RunConfig(**TINY).to_dict()
    assert all(defaults[k] == v for k, v in resume_checks.ADDED.items())
    assert resume_checks.migrate(defaults) == defaults
    removed = {k for k in resume_checks.REMOVED if "." not in k}
    assert not removed & {f.name for f in dataclasses.fields(train.RunConfig)}


def test_every_committed_run_folder_config_still_loads():
    """The run.json of every run folder in the repository's record (results/, research/) builds
    this version's RunConfig, or names the pruned setting it used and the commit that runs it."""
    from pathlib import Path

    from uavpath.experiments import resume_checks

    root = Path(__file__).resolve().parents[1]
    manifests = [p for top in ("results", "research") for p in sorted((root / top).rglob(rundir.MANIFEST))]
    if not manifests:
        pytest.skip("no committed run folders in this checkout")
    loaded = 0
    for path in manifests:
        try:
            train.manifest_config(path.parent)
            loaded += 1
        except ConfigError as exc:
            assert exc.field in resume_checks.REMOVED and resume_checks.REMOVED_AFTER in str(exc), (path, exc)
    assert loaded >= len(manifests) // 2


def test_evaluate_and_render_refuse_a_checkpoint_of_another_run(copy, capsys):
    from uavpath.agents import loop

    cfg = tiny()
    template = loop.init_carry(train.make_env(cfg), cfg.agent_config(), cfg.seed, cfg.n_envs)
    path = copy / checkpoint.CHECKPOINT_FILE
    tree, meta = checkpoint.load(path, like=template)
    checkpoint.save(path, tree, {**meta, "config": {**meta["config"], "seed": 5}})
    for argv in (["evaluate", str(copy), "--scenarios", "E0"], ["render", str(copy)],
                 ["train", "--resume", str(copy), "--steps", "450"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "written by another run" in err and "seed: checkpoint 5" in err


def test_the_checkpoint_header_is_covered_by_the_hash(copy):
    path = copy / checkpoint.CHECKPOINT_FILE

    def change(name, data):
        if name != "__header__.npy":
            return data
        header = json.loads(np.lib.format.read_array(io.BytesIO(data)).tobytes())
        header["metadata"]["config"]["seed"] = 7  # leaves and arrays untouched
        out = io.BytesIO()
        np.lib.format.write_array(out, np.frombuffer(json.dumps(header).encode(), np.uint8))
        return out.getvalue()

    with zipfile.ZipFile(path) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, change(name, data))
    with pytest.raises(checkpoint.CheckpointError, match="SHA-256 checksum mismatch"):
        checkpoint.load(path)


def test_an_old_format_checkpoint_is_a_clear_error(copy):
    assert checkpoint.FORMAT_VERSION == 2
    path = copy / checkpoint.CHECKPOINT_FILE
    with zipfile.ZipFile(path) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    header = json.loads(np.lib.format.read_array(io.BytesIO(members["__header__.npy"])).tobytes())
    header["version"] = 1
    out = io.BytesIO()
    np.lib.format.write_array(out, np.frombuffer(json.dumps(header).encode(), np.uint8))
    members["__header__.npy"] = out.getvalue()
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    with pytest.raises(checkpoint.CheckpointError, match="format version 1; this uavpath reads version 2"):
        checkpoint.load(path)


def test_a_run_stopped_before_its_first_checkpoint_restarts_from_scratch(run, copy, capsys):
    # SIGKILL after the first chunk's logs, before the first save: no checkpoint, one chunk logged.
    _plain(copy)
    (copy / checkpoint.CHECKPOINT_FILE).unlink()
    metrics = (copy / "metrics.jsonl").read_bytes().splitlines(keepends=True)
    (copy / "metrics.jsonl").write_bytes(metrics[0])
    with pytest.raises(rundir.RunDirError, match="--resume"):  # a fresh --out of it points to --resume
        rundir.create(copy, "x")
    train.run(tiny(), resume=copy)
    assert "starting it again from scratch" in capsys.readouterr().err
    packed = episodes.COMPRESSED_FILE
    assert (copy / packed).read_bytes() == (run / packed).read_bytes()
    _, meta = checkpoint.load(copy / checkpoint.CHECKPOINT_FILE)
    assert meta["env_step"] == 300


def test_a_finished_run_that_lost_its_checkpoint_is_not_restarted(copy):
    # Its compressed log says it finished, hence had a final checkpoint (even with few chunks).
    (copy / checkpoint.CHECKPOINT_FILE).unlink()
    before = snapshot(copy)
    with pytest.raises(checkpoint.CheckpointError, match="episodes.csv.gz, the log of a finished run"):
        train.run(tiny(), resume=copy)
    assert snapshot(copy) == before


# --------------------------------------------------------------------------- one writer

HOLDER = textwrap.dedent("""
    import sys, time
    from uavpath.experiments import rundir
    with rundir.lock(sys.argv[1]):
        print("locked", flush=True)
        time.sleep(600)
""")


def test_a_second_writer_is_refused_naming_the_holder(copy, tmp_path, capsys):
    results = tmp_path / "results"
    results.mkdir()
    holders = [
        subprocess.Popen([sys.executable, "-c", HOLDER, str(folder)], stdout=subprocess.PIPE, text=True)
        for folder in (copy, results)
    ]
    try:
        for proc in holders:
            assert proc.stdout.readline().strip() == "locked"
        pid = holders[0].pid
        before = snapshot(copy)
        with pytest.raises(rundir.FolderInUse, match=f"in use by another uavpath process \\(PID {pid}\\)"):
            train.run(tiny(steps=450), resume=copy)
        assert cli.main(["train", "--resume", str(copy), "--steps", "450"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"PID {pid}" in err
        assert snapshot(copy) == before
        with pytest.raises(rundir.FolderInUse, match=f"PID {holders[1].pid}"), benchmark.hold(results):
            pass
    finally:
        for proc in holders:
            proc.send_signal(signal.SIGKILL)  # a crashed holder: the OS releases its lock
            proc.wait()
    with rundir.lock(copy), rundir.lock(copy):  # free again, and re-entrant in one process
        assert (copy / rundir.LOCK_FILE).read_text().strip() == str(__import__("os").getpid())


# --------------------------------------------------------------------------- start-up


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "status", "delay"),
                         [(signal.SIGINT, 130, 0.2), (signal.SIGINT, 130, 0.8), (signal.SIGTERM, 143, 0.8)],
                         ids=["sigint-0.2", "sigint-0.8", "sigterm-0.8"])
def test_ctrl_c_soon_after_start_is_not_lost(tmp_path, signum, status, delay):
    """A signal checkpoints and ends the run with the shell's status for it: 130 after SIGINT,
    143 after SIGTERM (issue 33: it exited 0)."""
    config = tmp_path / "tiny.toml"
    config.write_text(TINY_TOML)
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "uavpath.cli", "train", "--algo", "td3", "--scenario", "E0", "--steps",
         "10000000", "--config", str(config), "--out", str(out), "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.time() + 300
        while not (out / "run.json").exists() and time.time() < deadline and proc.poll() is None:
            time.sleep(0.02)
        time.sleep(delay)
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        proc.kill()
    assert proc.returncode == status, stderr
    assert "interrupted: checkpoint written at env step" in stdout
    assert "Traceback" not in stderr and f"interrupted ({signal.Signals(signum).name}" in stderr
    _, meta = checkpoint.load(out / checkpoint.CHECKPOINT_FILE)
    assert meta["env_step"] < 10000000


def test_a_budget_before_learning_starts_warns_and_the_steps_taken_are_reported(tmp_path, capsys):
    config = tmp_path / "late.toml"
    config.write_text(TINY_TOML.replace("learning_starts = 150", "learning_starts = 1000"))
    out = tmp_path / "run"
    argv = ["train", "--algo", "td3", "--scenario", "E0", "--steps", "250", "--config", str(config),
            "--out", str(out), "--no-progress"]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert "note: training stops between chunks of 150 env steps (chunk x n_envs): the budget of 250 " \
           "runs to 300" in captured.err
    assert "warning: the budget of 250 env steps ends before learning starts" in captured.err
    assert "learning_starts = 1000" in captured.err
    assert f"{out}: " in captured.out and " 300 env steps" in captured.out  # two chunks of 150


# --------------------------------------------------------------------------- sizes


def test_sizes_that_cannot_fit_in_memory_are_refused_with_what_they_need(tmp_path):
    with pytest.raises(ConfigError, match=r"'agent.replay.capacity'.*replay buffer .*GB.*would need about"):
        tiny(agent={**TINY["agent"], "replay": {"capacity": 2**31 - 1}}).check_memory()
    with pytest.raises(ConfigError, match=r"'agent.hidden'.*the networks"):
        train.run(tiny(agent={**TINY["agent"], "hidden": [60000, 60000]}), out=tmp_path / "huge")
    assert not (tmp_path / "huge").exists()  # refused before the run folder was made
    parts = train.memory_estimate(tiny(), tiny().agent_config())
    assert 0 < sum(n for _, n in parts.values()) < 10**8  # the tiny run needs little
    expected = r"'x': a buffer would need about 2.0 kB of memory; this machine has 1.0 kB"
    with pytest.raises(ConfigError, match=expected):
        check_memory(2000, "x", "a buffer", available=1000)



def test_a_run_trained_on_a_larger_machine_is_read_here_but_not_resumed(copy, monkeypatch, capsys):
    """The memory check is training's: a smaller machine evaluates, exports and ships the run."""
    from uavpath import validate

    monkeypatch.setattr(validate, "memory_bytes", lambda: 1000)  # a machine of 1 kB
    cfg, _, agent, meta = train.load_run(copy)
    assert meta["checkpoint"] == "last" and cfg.algo == TINY["algo"]
    with pytest.raises(ConfigError, match="this machine has 1.0 kB"):
        train.run(cfg, resume=copy)
    before = snapshot(copy)
    assert cli.main(["train", "--resume", str(copy), "--steps", "600"]) == 2
    err = capsys.readouterr().err.strip()
    assert "would need about" in err and len(err.splitlines()) == 1 and snapshot(copy) == before


def test_ppo_memory_counts_privileged_rows_teacher_labels_and_the_gru():
    # ppo.toml's 32 x 1056 samples; each of a rollout's two copies (stored, shuffled) grows by
    # 4 x 6 privileged floats with critic_obstacles = 4 and by 4 label floats with a teacher;
    # ppo-gru keeps a 128-float hidden state per sample.
    def parts(preset):
        cfg = train.RunConfig.from_toml(f"research/presets/{preset}.toml")
        return {k: n for k, (_, n) in train.memory_estimate(cfg, cfg.agent_config()).items()}

    ppo, critic, dagger, gru = (parts(p) for p in ("ppo", "ppo-critic", "ppo-dagger", "ppo-gru"))
    samples = 32 * 1056
    assert critic["agent.num_steps"] - ppo["agent.num_steps"] == 2 * samples * 24 * 4
    assert dagger["agent.num_steps"] - critic["agent.num_steps"] == 2 * samples * 4 * 4
    assert gru["agent.num_steps"] - ppo["agent.num_steps"] == samples * 128 * 4
    assert gru["agent.num_minibatches"] - ppo["agent.num_minibatches"] == 3 * samples // 8 * 4 * 128 * 4
    # parameters x 4 (weights, two Adam moments, gradients) x 4 bytes; 53 observation values
    # (paper 36, LIDAR rates 14, position 3): ppo's actor 53-64-64-4 and critic 53-64-64-1 (the
    # critic's first layer reads 24 more values with critic_obstacles = 4); ppo-gru's shared
    # encoder 53-64-64, three GRU blocks of 64 + 128 inputs and a bias to 128, heads 128 -> 4 + 1
    trunk = 53 * 64 + 64 + 64 * 64 + 64
    assert ppo["agent.hidden"] == 16 * (2 * trunk + 64 * 4 + 4 + 64 + 1)
    assert critic["agent.hidden"] - ppo["agent.hidden"] == 16 * 24 * 64
    assert gru["agent.hidden"] == 16 * (trunk + 3 * (64 + 128 + 1) * 128 + 129 * 5)


# --------------------------------------------------------------------------- issue 33


BENCH_TOML = textwrap.dedent("""
    [benchmark]
    name = "long"
    algos = ["td3"]
    train_scenario = "E0"
    eval_scenarios = ["E0"]
    steps = 15000000
    eval_episodes = 2
    trajectory_scenarios = []
    baselines = []
    chunk = 150
    checkpoint_every = 1
    [agent]
    learning_starts = 150
    hidden = [16, 16]
    replay = { capacity = 512 }
    [env]
    max_steps = 30
""")


@pytest.mark.slow
def test_sigterm_ends_a_benchmark_as_it_ends_train(tmp_path):
    """143 after SIGTERM, with the running trial checkpointed (it exited 130, SIGINT's status)."""
    bench = tmp_path / "long.toml"
    bench.write_text(BENCH_TOML)
    out = tmp_path / "results"
    proc = subprocess.Popen([sys.executable, "-m", "uavpath.cli", "benchmark", str(bench), "--out", str(out),
                             "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run = out / "trials" / "td3-E0-s0" / "run"
    try:
        deadline = time.time() + 300
        saved = run / checkpoint.CHECKPOINT_FILE
        while not saved.exists() and time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=240)
    finally:
        proc.kill()
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr and "rerun the same command to resume" in stderr
    assert benchmark.status(out, "td3-E0-s0") == "pending"
    assert 0 < checkpoint.metadata(run / checkpoint.CHECKPOINT_FILE)["env_step"] < 15000000


def test_a_resume_budget_below_the_steps_taken_is_refused(copy, capsys):
    before = snapshot(copy)
    assert cli.main(["train", "--resume", str(copy), "--steps", "150"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "it has taken 300 already; give --steps 300 or more" in err, err
    with pytest.raises(rundir.RunDirError, match="has taken 300"):
        train.run(tiny(steps=150), resume=copy)
    assert snapshot(copy) == before  # run.json keeps its budget of 300


def test_a_budget_below_one_chunk_is_refused(copy, tmp_path):
    """``--steps 100`` with 1000 envs trained a whole chunk, 1 000 000 env steps."""
    with pytest.raises(ConfigError, match=r"'steps': 100 env steps is less than one chunk of 300 env steps "
                                          r"\(chunk 150 x n_envs 2\)"):
        train.run(tiny(steps=100, n_envs=2), out=tmp_path / "new")
    assert not (tmp_path / "new").exists()
    train.run(tiny(steps=400), resume=copy)  # above one chunk: whole chunks, as documented
    assert checkpoint.metadata(copy / checkpoint.CHECKPOINT_FILE)["env_step"] == 450


def _shipped_copy(tmp_path):
    from uavpath.experiments import shipped

    out = tmp_path / "best"
    shutil.copytree(shipped.DIR, out)
    return shipped, out, json.loads((out / shipped.MANIFEST).read_text())


def test_the_shipped_manifest_is_covered_by_its_hash(tmp_path):
    """Editing env.lidar_range made the shipped agent crash in every E1 episode, unnoticed."""
    shipped, out, manifest = _shipped_copy(tmp_path)
    assert shipped.load(out).manifest == manifest
    manifest["env"]["lidar_range"] = 5.0
    (out / shipped.MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(shipped.ShippedError, match="do not match its SHA-256"):
        shipped.load(out)


@pytest.mark.parametrize(
    ("change", "message"),
    [(lambda m: m.update(version=99), "format version 99; this uavpath reads versions 2, 3"),
     (lambda m: m.pop("files"), "lacks the field 'files'"),
     (lambda m: m.pop("env"), "lacks the field 'env'"),
     (lambda m: m.pop("config"), "field 'config'"),
     (lambda m: m.pop("env_steps_trained"), "field 'env_steps_trained'"),
     (lambda m: m.update(obs_size="53"), "field 'obs_size' must be an integer, got str '53'"),
     (lambda m: m["env"].update(colour="red"), "field 'env.colour': unknown key"),
     (lambda m: m.update(files={}), "lacks the field 'files.actor.npz'")],
    ids=["version", "no-files", "no-env", "no-config", "no-steps", "obs-size-str", "unknown-env-key",
         "empty-files"],
)
def test_a_sealed_manifest_with_a_missing_or_unknown_key_is_one_line(tmp_path, capsys, change, message):
    """Even a manifest whose hash was recomputed after the edit is refused, in one line, naming the key."""
    shipped, out, manifest = _shipped_copy(tmp_path)
    change(manifest)
    (out / shipped.MANIFEST).write_text(json.dumps(shipped.seal(manifest)))
    with pytest.raises(shipped.ShippedError, match=message) as caught:
        shipped.load(out)
    assert "\n" not in str(caught.value)
