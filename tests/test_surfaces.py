"""The surfaces of issue 44, each a case a hostile probe found: an empty option value, an
abbreviated option, `--onnx .`, a resume that shrinks an episode budget, an option that
overrides a preset silently, ppo's `--n-envs`, a mixture entry's bad TOML, a GIF on a full disk,
`--teacher /dev/zero`, a teacher that never succeeds, the shipped benchmark files, an extra
missing only after hours of trials, `uavpath --version`, and `uavpath.load_policy`'s errors.
Each refusal is one line with status 2, and loses nothing."""

from __future__ import annotations

import contextlib
import errno
import gc
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import test_files_links
from test_files_links import one_line_error, snapshot

import uavpath
from uavpath import cli
from uavpath.experiments import benchmark, policy, presets, train
from uavpath.world import render


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return train.run(train.RunConfig(**test_files_links.TINY), out=tmp_path_factory.mktemp("surf") / "run")


# --------------------------------------------------------------------------- empty values, abbreviations


@pytest.mark.parametrize("argv, option", [
    (["train", "--preset=", "--steps", "300"], "--preset"),
    (["train", "--config=", "--steps", "300"], "--config"),
    (["train", "--resume", ""], "--resume"),
    (["evaluate", "--policy", "goal", "--scenarios", "E0", "--episodes", "2", "--json="], "--json"),
    (["evaluate", ""], "run_dir"),
    (["export", "best", "--onnx="], "--onnx"),
    (["show", "E0", "--out", ""], "--out"),
    (["benchmark", "smoke", "--out", "x", "--report="], "--report"),
])
def test_an_empty_value_is_an_error_naming_the_option(argv, option, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    err = one_line_error(capsys, exit_.value.code)
    assert f"argument {option}: expected a value, got an empty one" in err
    assert list(tmp_path.iterdir()) == []  # nothing written: no run folder, no JSON


def test_an_abbreviated_option_is_not_taken_for_the_whole_one(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["evaluate", "--policy", "goal", "--scenarios", "E0", "--episod=2"])
    assert "unrecognized arguments: --episod" in one_line_error(capsys, exit_.value.code)


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"uavpath {uavpath.__version__}"


@pytest.mark.parametrize("target", [".", "/", "missing/.."])
def test_export_to_a_folder_is_a_clean_error(target, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    err = one_line_error(capsys, cli.main(["export", "best", "--onnx", target]))
    assert "option --onnx" in err


# --------------------------------------------------------------------------- training's surfaces


def test_a_resume_never_shrinks_an_episode_budget(run, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(run, copy)
    done = train.summary(copy)["episodes"]
    assert done > 1
    before = snapshot(copy)
    argv = ["train", "--resume", str(copy), "--episodes", "1", "--no-progress"]
    err = one_line_error(capsys, cli.main(argv))
    assert f"budget of 1 episodes: it has finished {done} already; give --episodes {done} or more" in err
    assert snapshot(copy) == before


@pytest.mark.slow
def test_an_option_that_overrides_a_preset_is_said_and_the_preset_recorded(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["train", "--preset", "td3", "--algo", "sac", "--steps", "300", "--chunk", "300",
                     "--out", str(out), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "note: --algo sac overrides the preset td3's algo = 'td3'" in err
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["preset"] == "td3" and manifest["config"]["algo"] == "sac"
    assert "preset" not in manifest["config"]  # not part of what a resume compares


@pytest.mark.parametrize("algo, works", [("ppo", "a multiple of 16"), ("ppo-gru", "a multiple of 32")])
def test_ppos_refusal_says_which_n_envs_work(algo, works, capsys):
    err = one_line_error(capsys, cli.main(["train", "--algo", algo, "--steps", "100000"]))
    assert f"n_envs must be {works}" in err


def test_a_mixture_entry_with_bad_toml_is_named_with_its_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[world]\nnum_cylinders = 3\n')
    err = one_line_error(capsys, cli.main(["train", "--scenario", f"E1,{bad}", "--n-envs", "2", "--steps",
                                           "2000", "--out", str(tmp_path / "run")]))
    assert f"{bad}: field 'world': unknown key" in err


def test_a_teacher_that_is_a_device_is_named_as_one(tmp_path, capsys):
    device = test_files_links.scratch_null(tmp_path / "null")
    err = one_line_error(capsys, cli.main(["train", "--preset", "ppo-dagger", "--teacher", str(device),
                                           "--steps", "399360", "--out", str(tmp_path / "run")]))
    assert "it is a character device" in err and "it is a file" not in err


def test_a_teacher_that_never_succeeds_is_named_in_a_warning(tmp_path, capsys):
    from uavpath.experiments import teacher

    teacher._warn_if_weak(tmp_path, {"env_step": 40, "SR": {"E0": 0.0, "E5": 10.0}})
    err = capsys.readouterr().err
    assert f"the teacher {tmp_path}" in err and "mean success rate of 5.0 % (E0 0.0, E5 10.0" in err
    teacher._warn_if_weak(tmp_path, {"env_step": 40, "SR": {"E0": 90.0}})
    assert capsys.readouterr().err == ""


def test_a_full_disk_is_one_line_naming_the_gif(tmp_path, monkeypatch, capsys):
    """The disk fills while the GIF is written: one line naming it, and the encoder leaves
    nothing to write into a closed file when it is collected."""

    class FullDisk:
        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    @contextlib.contextmanager
    def full(path, binary=False):
        yield FullDisk()

    unraisable = []
    monkeypatch.setattr(render.files, "atomic_writer", full)
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    gif = tmp_path / "episode.gif"
    err = one_line_error(capsys, cli.main(["render", "E0", "--gif", str(gif), "--max-steps", "3"]))
    gc.collect()
    assert f"{gif}: No space left on device" in err and unraisable == []


# --------------------------------------------------------------------------- benchmarks


def test_the_benchmark_files_ship_in_the_package_and_the_clones_are_links_to_them():
    assert presets.benchmark_names() == ["paper", "smoke"]
    root = Path(__file__).resolve().parents[1]
    for name in presets.benchmark_names():
        assert (root / "benchmarks" / f"{name}.toml").resolve() == presets.benchmark_path(name).resolve()
        assert benchmark.benchmark_file(name) == presets.benchmark_path(name)
    assert benchmark.BenchmarkConfig.from_toml(benchmark.benchmark_file("paper")).name == "paper"


def test_an_unknown_benchmark_names_the_shipped_ones(tmp_path, capsys):
    err = one_line_error(capsys, cli.main(["benchmark", "nosuch", "--out", str(tmp_path / "out")]))
    assert "nosuch" in err and "(paper, smoke)" in err


@pytest.mark.parametrize("argv, extra, module", [
    (["--report"], "report", "rliable"),
    (["--ray-address", "auto"], "ray", "ray"),
])
def test_a_missing_extra_is_refused_before_the_first_trial(argv, extra, module, tmp_path, monkeypatch,
                                                            capsys):
    monkeypatch.setitem(sys.modules, module, None)  # as if not installed
    out = tmp_path / "out"
    err = one_line_error(capsys, cli.main(["benchmark", "smoke", "--out", str(out), *argv]))
    assert f"needs the '{extra}' extra (missing: {module})" in err
    assert f'pip install "uavpath[{extra}]"' in err
    assert not out.exists()  # no trial ran, no folder was made


# --------------------------------------------------------------------------- load_policy


@pytest.mark.parametrize("source, says", [(None, "got NoneType None"), (3, "got int 3"), ("", "is empty")])
def test_load_policy_refuses_what_is_not_a_source(source, says):
    with pytest.raises(policy.PolicyError, match=says):
        uavpath.load_policy(source)
    assert issubclass(policy.PolicyError, ValueError)


def test_a_policy_names_the_observation_it_expects():
    best = uavpath.load_policy("best")
    assert best.obs_size == 53
    for face in (best.numpy, best.jax):
        with pytest.raises(policy.PolicyError, match=r"53 values, shape \(\.\.\., 53\).*got shape \(2, 36\)"):
            face(np.zeros((2, 36), np.float32))
    with pytest.raises(policy.PolicyError, match=r"got shape \(\)"):
        best.numpy(np.float32(0))
    with pytest.raises(policy.PolicyError, match="got shape"):
        best.step(best.init_state(1), np.zeros((1, 36), np.float32))


def test_a_nan_observation_is_refused_by_numpy_and_step_and_propagates_through_jax():
    best = uavpath.load_policy("best")
    nan = np.full((1, 53), np.nan, np.float32)
    with pytest.raises(policy.PolicyError, match="NaN or infinite"):
        best.numpy(nan)
    with pytest.raises(policy.PolicyError, match="NaN or infinite"):
        best.step(best.init_state(1), np.where(np.arange(53) == 7, np.inf, 0).astype(np.float32)[None])
    assert np.isnan(np.asarray(best.jax(nan))).all()  # traced: documented, not checked
    assert np.isfinite(best.numpy(np.zeros((1, 53), np.float32))).all()
