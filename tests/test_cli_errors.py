"""Bad input at the command line: every case exits 0 or 2 with one line naming the file,
field or option, never a traceback (issue 15's probes, kept).

Each case runs ``uavpath.cli.main`` in this process (argparse errors arrive as SystemExit).
Nothing here trains beyond the one tiny run the run-folder cases share, so every train case
must be refused before training starts.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from uavpath import cli
from uavpath.experiments import checkpoint, episodes, train
from uavpath.experiments.episodes import COMPRESSED_FILE, EPISODES_FILE

TINY = dict(
    algo="td3", scenario="E0", steps=300, episodes=None, chunk=150, checkpoint_every=1,
    progress=False, agent={"learning_starts": 150, "hidden": [16, 16], "replay": {"capacity": 512}},
    env={"max_steps": 30},
)
ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "benchmarks" / "smoke.toml"


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A folder of good and bad inputs: a trained run and its damaged copies, files, folders."""
    base = tmp_path_factory.mktemp("inputs")
    run = train.run(train.RunConfig(**TINY), out=base / "run")
    (base / "empty").mkdir()
    (base / "afile").write_text("not a folder\n")
    (base / "binary.toml").write_bytes(b"\x00\xff\xfe\x89PNG\r\n\x1a\n" * 10)
    (base / "latin1.toml").write_bytes('name = "caf\xe9"\n'.encode("latin-1"))

    def copy(name, change):
        dst = base / name
        shutil.copytree(run, dst)
        change(dst)
        return dst

    copy("garbage-manifest", lambda d: (d / "run.json").write_text("{not json"))
    copy("list-manifest", lambda d: (d / "run.json").write_text("[1, 2]"))
    copy("unknown-key", lambda d: _edit_manifest(d, lambda m: m["config"].update(colour="red")))
    copy("bad-value", lambda d: _edit_manifest(d, lambda m: m["config"].update(chunk="many")))
    copy("no-checkpoint", lambda d: (d / checkpoint.CHECKPOINT_FILE).unlink())
    copy("garbage-checkpoint", lambda d: (d / checkpoint.CHECKPOINT_FILE).write_bytes(b"PK\x03\x04junk"))

    def plain(d):  # the log of a run stopped before its end (a finished one keeps episodes.csv.gz)
        episodes.decompress_log(d)
        return d / EPISODES_FILE

    copy("garbage-episodes", lambda d: plain(d).write_bytes(b"\xff\xfe garbage\n1,2\n"))
    copy("garbage-episodes-gz", lambda d: (d / COMPRESSED_FILE).write_bytes(b"\x1f\x8b\x08 garbage"))
    for name, file in (("manifest-folder", "run.json"), ("episodes-folder", EPISODES_FILE),
                       ("metrics-folder", "metrics.jsonl")):
        copy(name, lambda d, file=file: ((d / file).unlink(missing_ok=True), (d / file).mkdir()))
    results = base / "results"
    results.mkdir()
    (results / "benchmark.json").write_text("{garbage")
    (base / "results-folder" / "benchmark.json").mkdir(parents=True)
    return base


def _edit_manifest(run_dir: Path, change) -> None:
    manifest = json.loads((run_dir / "run.json").read_text())
    change(manifest)
    (run_dir / "run.json").write_text(json.dumps(manifest))


def toml(base: Path, name: str, text: str) -> str:
    path = base / name
    path.write_text(textwrap.dedent(text))
    return str(path)


TINY_TOML = """
[run]
chunk = 150
[agent]
learning_starts = 150
hidden = [16, 16]
[agent.replay]
capacity = 512
[env]
max_steps = 30
"""
SCENARIO = """
name = "probe"
[[obstacles]]
kind = "cylinder"
count = 2
radius = 10.0
height = 60.0
"""

SHORT = ["--chunk", "1", "--steps", "2", "--no-progress"]  # were a bad config accepted, a short run
# (id, argv given the inputs folder b, expected exit status, text the message must contain)
CASES = [
    # --- run folders: evaluate, plot, show, render, train --resume
    ("evaluate-missing", lambda b: ["evaluate", f"{b}/nonexistent"], 2, "nonexistent: no such folder"),
    ("evaluate-file", lambda b: ["evaluate", f"{b}/afile"], 2, "afile: a regular file"),
    ("evaluate-no-manifest", lambda b: ["evaluate", f"{b}/empty"], 2, "no run.json"),
    ("evaluate-garbage-manifest", lambda b: ["evaluate", f"{b}/garbage-manifest"], 2, "run.json"),
    ("evaluate-list-manifest", lambda b: ["evaluate", f"{b}/list-manifest"], 2, "run.json"),
    ("evaluate-unknown-config-key", lambda b: ["evaluate", f"{b}/unknown-key"], 2, "'colour'"),
    ("evaluate-bad-config-value", lambda b: ["evaluate", f"{b}/bad-value"], 2, "'chunk'"),
    ("evaluate-no-checkpoint", lambda b: ["evaluate", f"{b}/no-checkpoint", "--scenarios", "E0"], 2,
     "no checkpoint"),
    ("evaluate-garbage-checkpoint",
     lambda b: ["evaluate", f"{b}/garbage-checkpoint", "--scenarios", "E0"], 2, "checkpoint.npz"),
    ("evaluate-no-scenarios", lambda b: ["evaluate", f"{b}/run", "--scenarios", ""], 2, "--scenarios"),
    ("evaluate-comma-scenarios", lambda b: ["evaluate", f"{b}/run", "--scenarios", " , "], 2,
     "--scenarios"),
    ("evaluate-unknown-scenario", lambda b: ["evaluate", f"{b}/run", "--scenarios", "E99"], 2, "'E99'"),
    ("evaluate-json-missing-folder",
     lambda b: ["evaluate", f"{b}/run", "--scenarios", "E0", "--json", f"{b}/nodir/e.json"], 2, "--json"),
    ("evaluate-json-onto-folder",
     lambda b: ["evaluate", f"{b}/run", "--scenarios", "E0", "--json", f"{b}/empty"], 2, "--json"),
    ("evaluate-huge-seed", lambda b: ["evaluate", f"{b}/run", "--seed", "99999999999999999999"], 2,
     "--seed"),
    ("evaluate-negative-seed", lambda b: ["evaluate", f"{b}/run", "--seed", "-1"], 2, "--seed"),
    ("evaluate-manifest-is-a-folder", lambda b: ["evaluate", f"{b}/manifest-folder"], 2, "run.json"),
    ("train-resume-manifest-is-a-folder", lambda b: ["train", "--resume", f"{b}/manifest-folder"], 2,
     "run.json"),
    ("train-resume-episodes-is-a-folder",
     lambda b: ["train", "--resume", f"{b}/episodes-folder", "--steps", "450"], 2, "episodes.csv"),
    ("train-resume-metrics-is-a-folder",
     lambda b: ["train", "--resume", f"{b}/metrics-folder", "--steps", "450"], 2, "metrics.jsonl"),
    ("plot-episodes-is-a-folder", lambda b: ["plot", f"{b}/episodes-folder", "--out", f"{b}/p.png"], 2,
     "episodes.csv"),
    ("plot-missing", lambda b: ["plot", f"{b}/nonexistent"], 2, "no such folder"),
    ("plot-no-manifest", lambda b: ["plot", f"{b}/empty"], 2, "no run.json"),
    ("plot-garbage-episodes", lambda b: ["plot", f"{b}/garbage-episodes", "--out", f"{b}/p.png"], 2,
     "episodes.csv is not readable"),
    ("plot-garbage-episodes-gz", lambda b: ["plot", f"{b}/garbage-episodes-gz", "--out", f"{b}/p.png"], 2,
     "episodes.csv.gz: not a complete gzip file"),
    ("train-resume-garbage-episodes-gz",
     lambda b: ["train", "--resume", f"{b}/garbage-episodes-gz", "--steps", "450"], 2,
     "episodes.csv.gz: not a complete gzip file"),
    ("plot-out-missing-folder", lambda b: ["plot", f"{b}/run", "--out", f"{b}/nodir/p.png"], 2, "--out"),
    ("show-folder-without-manifest", lambda b: ["show", f"{b}/empty"], 2, "no run.json"),
    ("show-garbage-manifest", lambda b: ["show", f"{b}/garbage-manifest"], 2, "run.json"),
    ("show-out-missing-folder", lambda b: ["show", "E0", "--out", f"{b}/nodir/w.png"], 2, "--out"),
    ("show-out-onto-folder", lambda b: ["show", "E0", "--out", f"{b}/empty"], 2, "--out"),
    ("show-out-under-a-file", lambda b: ["show", "E0", "--out", f"{b}/afile/w.png"], 2, "--out"),
    ("show-huge-seed", lambda b: ["show", "E0", "--seed", "99999999999999999999"], 2, "--seed"),
    ("show-huge-size", lambda b: ["show", "E0", "--size", "100000x100000"], 2, "--size"),
    ("show-nan-elevation", lambda b: ["show", "E0", "--elev", "nan"], 2, "--elev"),
    ("render-gif-missing-folder", lambda b: ["render", "E0", "--gif", f"{b}/nodir/e.gif"], 2, "--gif"),
    ("render-fps-nan", lambda b: ["render", "E0", "--fps", "nan"], 2, "--fps"),
    ("render-fps-inf", lambda b: ["render", "E0", "--fps", "inf"], 2, "--fps"),
    ("render-fps-zero", lambda b: ["render", "E0", "--fps", "0"], 2, "--fps"),
    ("render-run-no-checkpoint", lambda b: ["render", f"{b}/no-checkpoint", "--gif", f"{b}/e.gif"], 2,
     "no checkpoint"),
    # --- scenario files
    ("scenario-missing-file", lambda b: ["show", f"{b}/nope.toml"], 2, "no such file"),
    ("scenario-binary-file", lambda b: ["show", f"{b}/binary.toml"], 2, "binary.toml"),
    ("scenario-not-utf8", lambda b: ["show", f"{b}/latin1.toml"], 2, "not UTF-8"),
    ("scenario-huge-substeps",
     lambda b: ["render", toml(b, "sub.toml", SCENARIO + "[env]\nsubsteps = 100000\n")], 2,
     "env.substeps"),
    ("scenario-huge-dt", lambda b: ["show", toml(b, "dt.toml", SCENARIO + "[env]\ncontrol_dt = 1e9\n")],
     2, "env.control_dt"),
    ("scenario-huge-lidar",
     lambda b: ["show", toml(b, "lidar.toml", SCENARIO + "[env]\nlidar_range = 1e12\n")], 2,
     "env.lidar_range"),
    ("scenario-huge-goal",
     lambda b: ["show", toml(b, "goal.toml", SCENARIO + "[env]\ngoal_radius = 1e6\n")], 2,
     "env.goal_radius"),
    ("scenario-huge-uav",
     lambda b: ["show", toml(b, "uav.toml", SCENARIO + "[env]\nuav_radius = 1e6\n")], 2, "env.uav_radius"),
    ("scenario-goal-is-start",
     lambda b: ["show", toml(b, "same.toml", SCENARIO + "[env]\ngoal_region = [[10.0, 50.0], "
                                "[10.0, 50.0], [30.0, 70.0]]\n")], 2, "env.goal_region"),
    ("scenario-env-as-string", lambda b: ["show", toml(b, "envs.toml", 'env = "x"\n' + SCENARIO)], 2,
     "'env'"),
    ("scenario-huge-int", lambda b: ["show", toml(b, "bigint.toml", SCENARIO + "[env]\nmass = "
                                                    + "9" * 400 + "\n")], 2, "env.mass"),
    # --- train
    ("train-huge-seed", lambda b: ["train", "--seed", "99999999999999999999"], 2, "--seed"),
    ("train-resume-missing", lambda b: ["train", "--resume", f"{b}/nonexistent"], 2, "no such folder"),
    ("train-resume-non-run", lambda b: ["train", "--resume", f"{b}/empty"], 2, "no run.json"),
    ("train-resume-garbage-manifest", lambda b: ["train", "--resume", f"{b}/garbage-manifest"], 2,
     "run.json"),
    ("train-resume-with-config",
     lambda b: ["train", "--resume", f"{b}/run", "--config", toml(b, "t.toml", TINY_TOML)], 2, "--config"),
    ("train-resume-with-out", lambda b: ["train", "--resume", f"{b}/run", "--out", f"{b}/x"], 2, "--out"),
    ("train-out-is-a-file", lambda b: ["train", "--out", f"{b}/afile"], 2, "--out"),
    ("train-out-under-a-file", lambda b: ["train", "--out", f"{b}/afile/run"], 2, "--out"),
    ("train-out-is-a-run", lambda b: ["train", "--out", f"{b}/run"], 2, "--resume"),
    ("train-out-not-empty", lambda b: ["train", "--out", f"{b}/results"], 2, "not empty"),
    ("train-config-folder", lambda b: ["train", "--config", f"{b}/empty"], 2, "is a folder"),
    ("train-config-missing", lambda b: ["train", "--config", f"{b}/nope.toml"], 2, "no such file"),
    ("train-config-binary", lambda b: ["train", "--config", f"{b}/binary.toml"], 2, "binary.toml"),
    ("train-config-agent-number", lambda b: ["train", "--config", toml(b, "a.toml", "agent = 5\n")], 2,
     "'agent'"),
    ("train-config-env-string", lambda b: ["train", "--config", toml(b, "e.toml", 'env = "x"\n')], 2,
     "'env'"),
    ("train-config-run-number", lambda b: ["train", "--config", toml(b, "r.toml", "run = 3\n")], 2,
     "'run'"),
    ("train-config-run-array", lambda b: ["train", "--config", toml(b, "ra.toml", "[[run]]\nchunk = 1\n")],
     2, "'run'"),
    ("train-config-unknown-replay-key",
     lambda b: ["train", "--config", toml(b, "rk.toml", "[agent.replay]\nbogus = 1\n")], 2,
     "agent.replay.bogus"),
    ("train-config-deep-nesting",
     lambda b: ["train", "--config", toml(b, "deep.toml", "x = " + "[" * 5000 + "]" * 5000 + "\n")], 2,
     "deep.toml"),
    ("train-config-deep-tables",
     lambda b: ["train", "--config", toml(b, "deept.toml", "[agent" + ".a" * 3000 + "]\n")], 2,
     "deept.toml"),
    ("train-actor-lr-inf", lambda b: ["train", "--config", toml(b, "lr.toml", "[agent]\nactor_lr = inf\n")],
     2, "agent.actor_lr"),
    ("train-policy-noise-inf",
     lambda b: ["train", "--config", toml(b, "pn.toml", "[agent]\npolicy_noise = inf\n")], 2,
     "agent.policy_noise"),
    ("train-exploration-noise-inf",
     lambda b: ["train", "--config", toml(b, "en.toml", "[agent]\nexploration_noise = inf\n")], 2,
     "agent.exploration_noise"),
    ("train-huge-batch",
     lambda b: ["train", "--config", toml(b, "bs.toml", "[agent]\nbatch_size = 100000000\n")], 2,
     "agent.batch_size"),
    ("train-huge-hidden",
     lambda b: ["train", "--config", toml(b, "h.toml", "[agent]\nhidden = [65536, 65536, 65536]\n")], 2,
     "memory"),
    ("train-huge-capacity",
     lambda b: ["train", "--config", toml(b, "cap.toml", "[agent.replay]\ncapacity = 2147483647\n")], 2,
     "agent.replay.capacity"),
    ("train-huge-steps", lambda b: ["train", "--steps", "99999999999999"], 2, "'steps'"),
    ("train-unknown-scenario", lambda b: ["train", "--scenario", "E99"], 2, "'E99'"),
    # --- benchmark and report
    ("benchmark-missing-file", lambda b: ["benchmark", f"{b}/nope.toml", "--out", f"{b}/r1"], 2,
     "no such file"),
    ("benchmark-out-is-a-file", lambda b: ["benchmark", str(SMOKE), "--out", f"{b}/afile"], 2, "--out"),
    ("benchmark-garbage-record", lambda b: ["benchmark", str(SMOKE), "--out", f"{b}/results"], 2,
     "benchmark.json"),
    ("benchmark-table-as-number",
     lambda b: ["benchmark", toml(b, "b1.toml", "benchmark = 1\n"), "--out", f"{b}/r2"], 2, "'benchmark'"),
    ("benchmark-huge-seed-count",
     lambda b: ["benchmark", toml(b, "b2.toml", '[benchmark]\nname = "x"\nalgos = ["td3"]\n'
                                  "seeds = 1000000000000\n"), "--out", f"{b}/r3"], 2, "seeds"),
    ("benchmark-seeds-float",
     lambda b: ["benchmark", toml(b, "b3.toml", '[benchmark]\nname = "x"\nalgos = ["td3"]\nseeds = 1e12\n'),
                "--out", f"{b}/r4"], 2, "seeds"),
    ("benchmark-record-is-a-folder",
     lambda b: ["benchmark", str(SMOKE), "--out", f"{b}/results-folder"], 2, "benchmark.json"),
    ("report-record-is-a-folder", lambda b: ["report", f"{b}/results-folder"], 2, "benchmark.json"),
    ("report-missing", lambda b: ["report", f"{b}/nonexistent"], 2, "nonexistent"),
    ("report-file", lambda b: ["report", f"{b}/afile"], 2, "afile"),
    # --- issue 33: unbounded work, confusing errors
    ("evaluate-episodes-out-of-memory",
     lambda b: ["evaluate", "--policy", "goal", "--scenarios", "E0", "--episodes", "1000000000000"], 2,
     "--episodes"),
    ("evaluate-episodes-beyond-int64",
     lambda b: ["evaluate", "--policy", "goal", "--scenarios", "E0", "--episodes", "9" * 23], 2,
     "--episodes"),
    ("evaluate-episodes-for-days",
     lambda b: ["evaluate", "--policy", "goal", "--scenarios", "E0", "--episodes", "100000000"], 2,
     "at most 10000000"),
    ("evaluate-empty-scenario-name",
     lambda b: ["evaluate", "--policy", "goal", "--scenarios", "E0,,E2", "--episodes", "2"], 2, "empty name"),
    ("evaluate-trailing-comma",
     lambda b: ["evaluate", "--policy", "goal", "--scenarios", "E0,E2,", "--episodes", "2"], 2, "empty name"),
    ("train-empty-scenario-name", lambda b: ["train", "--scenario", "E1,,E8"], 2, "empty name"),
    ("train-trailing-comma", lambda b: ["train", "--scenario", "E1,E8,", "--n-envs", "3"], 2, "empty name"),
    ("train-only-commas", lambda b: ["train", "--scenario", ",,"], 2, "empty name"),
    ("train-mixture-of-observation-sizes",
     lambda b: ["train", "--scenario", "E1," + toml(b, "rates.toml", SCENARIO + "[env]\nlidar_rate = true\n"),
                "--n-envs", "2", *SHORT], 2, "observations of one size"),
    ("train-config-run-agent-number",
     lambda b: ["train", "--config", toml(b, "ra5.toml", "[run]\nagent = 5\n"), *SHORT], 2, "'run.agent'"),
    ("train-config-run-env-table",
     lambda b: ["train", "--config", toml(b, "re.toml", "[run.env]\nlidar_rate = true\n"), *SHORT], 2,
     "'run.env'"),
    ("train-steps-below-one-chunk",
     lambda b: ["train", "--scenario", "E1, E8", "--n-envs", "2", "--steps", "100"], 2,
     "less than one chunk of 2000 env steps"),
    ("scenario-tiny-radius",
     lambda b: ["show", toml(b, "thin.toml", SCENARIO.replace("radius = 10.0", "radius = 1e-300"))], 2,
     "at least 0.1 m"),
    ("scenario-tiny-box",
     lambda b: ["show", toml(b, "thinbox.toml", 'name = "x"\n[[obstacles]]\nkind = "box"\n'
                                                "size = [10.0, 0.001, 20.0]\n")], 2, "at least 0.1 m"),
    # --- valid input still works
    ("scenarios", lambda b: ["scenarios"], 0, ""),
    ("show-good-scenario-file",
     lambda b: ["show", toml(b, "good.toml", SCENARIO), "--out", f"{b}/good.png", "--size", "64x64"], 0, ""),
]


@pytest.mark.slow
@pytest.mark.parametrize(("argv", "status", "needle"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_status_2(world, capsys, argv, status, needle):
    try:
        code = cli.main(argv(world))
    except SystemExit as exit_:  # argparse
        code = exit_.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert code == status, err
    if status == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert needle in lines[0], lines[0]


def test_nothing_is_written_when_an_output_check_fails(world, capsys):
    assert cli.main(["train", "--out", f"{world}/afile/run"]) == 2
    assert cli.main(["evaluate", f"{world}/run", "--scenarios", "E0", "--json", f"{world}/nodir/x.json"]) == 2
    assert not (world / "nodir").exists() and (world / "afile").is_file()


def test_the_report_extra_message_names_the_readme_command(monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def no_report(name, *args, **kwargs):
        if name == "uavpath.experiments" and "report" in (args[2] or ()) or name.startswith("rliable"):
            raise ModuleNotFoundError("No module named 'rliable'", name="rliable")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_report)
    assert cli.main(["report", "somewhere"]) == 2
    err = capsys.readouterr().err.strip()
    # the wheel's install, and the clone's
    assert 'pip install "uavpath[report]"' in err and 'pip install -e ".[report]"' in err and "rliable" in err


def test_help_says_the_defaults_and_the_evaluation_seed(capsys):
    for command in ("train", "evaluate"):
        with pytest.raises(SystemExit):
            cli.main([command, "-h"])
    out = " ".join(capsys.readouterr().out.split())
    assert "chunks between checkpoints (default 10)" in out
    assert "S + 1 000 000" in out


def test_train_options_are_the_run_configs_fields_with_its_defaults(capsys, monkeypatch):
    import dataclasses

    from uavpath.cli import training
    from uavpath.experiments import config

    fields = {f.name: f for f in dataclasses.fields(config.RunConfig)}
    monkeypatch.setenv("COLUMNS", "1000")  # argparse wraps no help line
    with pytest.raises(SystemExit):
        cli.main(["train", "-h"])
    out = " ".join(capsys.readouterr().out.split())
    for name, text in training.RUN_OPTIONS.items():  # every option is a field, its default the field's
        default = fields[name].default
        shown = " ".join(text.split()) + ("" if default is None else f" (default {default})")
        assert f"--{name.replace('_', '-')}" in out and shown in out, name
    # a default changed in the dataclass is the one the help says
    monkeypatch.setattr(fields["chunk"], "default", 512)
    with pytest.raises(SystemExit):
        cli.main(["train", "-h"])
    assert "env steps per jitted chunk (default 512)" in " ".join(capsys.readouterr().out.split())
    # and every option reaches the config it names
    seen = {}

    def record(cfg):  # the first use of the config the options made
        seen.update(cfg.to_dict())
        raise SystemExit

    monkeypatch.setattr(config, "planned_steps", record)
    with pytest.raises(SystemExit):
        cli.main(["train", "--algo", "td3", "--scenario", "E2", "--seed", "3", "--n-envs", "2", "--chunk",
                  "50", "--checkpoint-every", "4", "--snapshot-every", "7", "--steps", "900",
                  "--no-progress"])
    assert {k: seen[k] for k in training.RUN_OPTIONS if k != "teacher"} == {
        "algo": "td3", "scenario": "E2", "episodes": None, "steps": 900, "seed": 3, "n_envs": 2, "chunk": 50,
        "checkpoint_every": 4, "snapshot_every": 7}
    assert seen["progress"] is False


def test_the_process_exit_status_is_2_without_a_traceback(tmp_path):
    """One subprocess for what in-process tests cannot see: the real exit status and stderr."""
    proc = subprocess.run([sys.executable, "-m", "uavpath.cli", "evaluate", str(tmp_path / "missing")],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "missing" in proc.stderr


@pytest.mark.skipif(not Path("/sys").is_dir(), reason="needs Linux's read-only /sys")
@pytest.mark.parametrize("argv", [
    ["show", "E0", "--out", "/sys/uavpath-probe.png"],
    ["train", "--out", "/sys/uavpath-probe-run"],
    ["benchmark", str(SMOKE), "--out", "/sys/uavpath-probe-results"],
], ids=["show-out", "train-out", "benchmark-out"])
def test_an_output_in_sys_is_refused_before_any_work(capsys, argv):
    # os.access says "writable" to root there; the check tries a file instead.
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and "/sys is not writable" in err


UNREADABLE = [  # (file made unreadable, argv)
    ("s.toml", lambda b: ["show", toml(b, "s.toml", SCENARIO), "--out", f"{b}/u.png"]),
    ("c.toml", lambda b: ["train", "--config", toml(b, "c.toml", TINY_TOML)]),
    ("b.toml", lambda b: ["benchmark", toml(b, "b.toml", SMOKE.read_text()), "--out", f"{b}/ru"]),
    ("run.json", lambda b: ["evaluate", f"{b}/run", "--scenarios", "E0"]),
    ("run.json", lambda b: ["train", "--resume", f"{b}/run"]),
    ("checkpoint.npz", lambda b: ["evaluate", f"{b}/run", "--scenarios", "E0"]),
    ("episodes.csv.gz", lambda b: ["plot", f"{b}/run", "--out", f"{b}/u.png"]),
    ("episodes.csv", lambda b: ["plot", f"{b}/garbage-episodes", "--out", f"{b}/u.png"]),
]


@pytest.mark.parametrize(("name", "argv"), UNREADABLE, ids=[f"{u[0]}-{i}" for i, u in enumerate(UNREADABLE)])
def test_an_unreadable_file_is_named(world, capsys, monkeypatch, name, argv):
    """Permission denied on one file (simulated: the tests may run as root, who reads anything)."""
    import builtins
    import io

    args = argv(world)
    real_open = io.open

    def guarded(file, *a, **k):
        if isinstance(file, str | os.PathLike) and Path(file).name == name:
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, *a, **k)

    monkeypatch.setattr(io, "open", guarded)
    monkeypatch.setattr(builtins, "open", guarded)
    code = cli.main(args)
    err = capsys.readouterr().err.strip()
    assert code == 2 and "Traceback" not in err, err
    assert len(err.splitlines()) == 1 and name in err, err


def test_a_scenario_of_256_small_cylinders_places_them_in_a_loop_of_fixed_size(tmp_path):
    """``show`` of 256 small cylinders ran past a minute: the placement loop was unrolled, one
    copy per obstacle, and compiling it grew with N². Beyond ``UNROLL_MAX`` obstacles it is a
    ``fori_loop`` (the graph no longer grows with N), which places them exactly where the
    unrolled loop does."""
    import jax
    import numpy as np

    from uavpath.world import catalog, env, layout

    def scenario(count):
        path = toml(tmp_path, f"many{count}.toml", SCENARIO.replace("count = 2", f"count = {count}")
                    .replace("radius = 10.0", "radius = 0.5"))
        return env.make_params(catalog.get(path))

    key = jax.random.PRNGKey(3)
    sizes = []
    for params in (scenario(64), scenario(256)):
        sizes.append(len(jax.make_jaxpr(lambda k, p=params: layout.sample_layout(k, p))(key).eqns))
    assert sizes[0] == sizes[1] < 1000  # unrolled: about 10 more per obstacle
    params = scenario(layout.UNROLL_MAX + 4)
    looped = jax.jit(lambda k: layout.sample_layout(k, params))(key)
    unrolled_max, layout.UNROLL_MAX = layout.UNROLL_MAX, 10**6
    try:
        unrolled = jax.jit(lambda k: layout.sample_layout(k, params))(key)
    finally:
        layout.UNROLL_MAX = unrolled_max
    assert bool(looped[2]) and bool(unrolled[2])
    for a, b in zip(looped, unrolled, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
