"""Run folders: creation rules, the manifest, resume checks and crash-safe text files."""

from __future__ import annotations

import json
import os
import platform
import re

import jax
import numpy as np
import pytest

from uavpath import files
from uavpath.experiments import rundir
from uavpath.experiments.rundir import RunDirError

CONFIG = {
    "algo": "itd3",
    "scenario": "E5",
    "total_steps": 100_000,
    "agent": {"actor_lr": 1e-3, "hidden": (256, 256), "replay": {"kind": "per", "alpha": 0.6}},
}


@pytest.fixture
def run(tmp_path):
    run_dir = rundir.create(tmp_path / "run", "itd3-E5")
    rundir.write_manifest(run_dir, CONFIG, seed=3, command=["uavpath", "train", "--seed", "3"])
    return run_dir


def test_default_folder_names_are_unique_and_timestamped(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    first = rundir.create(None, "itd3 E5/x")
    second = rundir.create(None, "itd3 E5/x")
    assert first != second and first.is_dir() and second.is_dir()
    assert re.fullmatch(r"itd3-E5-x-\d{8}T\d{6}Z(-\d+)?", first.name)
    assert first.parent.resolve() == second.parent.resolve() == tmp_path.resolve() / "runs"


def test_explicit_folder_may_exist_empty_but_not_full(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert rundir.create(empty, "x") == empty
    (empty / "metrics.jsonl").write_text("{}\n")
    with pytest.raises(RunDirError, match=f"{empty} already exists and is not empty.*--resume"):
        rundir.create(empty, "x")


def test_resume_needs_a_run_folder(tmp_path, run):
    with pytest.raises(RunDirError, match="cannot resume .*no run.json"):
        rundir.create(tmp_path, "x", resume=True)
    assert rundir.create(run, "x", resume=True) == run


def test_manifest_records_config_seed_command_and_versions(run):
    manifest = json.loads((run / "run.json").read_text())
    assert manifest == rundir.read_manifest(run)
    assert manifest["config"] == json.loads(json.dumps(CONFIG))  # tuples stored as lists
    assert manifest["seed"] == 3
    assert manifest["command"] == ["uavpath", "train", "--seed", "3"]
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", manifest["started"])
    assert manifest["python"] == platform.python_version()
    assert manifest["platform"] == platform.platform()
    assert manifest["host"]
    versions = manifest["versions"]
    assert set(versions) == {"uavpath", "jax", "jaxlib", "numpy", "optax", "gymnasium"}
    assert versions["jax"] == jax.__version__ and versions["numpy"] == np.__version__
    assert manifest["jax_backend"] == jax.default_backend()
    commit = manifest["git"]["commit"]
    assert commit is None or re.fullmatch(r"[0-9a-f]{40}", commit)
    assert sorted(p.name for p in run.iterdir()) == ["run.json"]  # no temp file left


def test_missing_package_version_is_null(monkeypatch):
    real = rundir.importlib.metadata.version

    def version(name):
        if name == "optax":
            raise rundir.importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(rundir.importlib.metadata, "version", version)
    assert rundir.versions()["optax"] is None


def test_git_state_tolerates_missing_git(monkeypatch):
    monkeypatch.setenv("PATH", "")
    assert rundir.git_state() == {"commit": None, "dirty": None}


def test_manifest_refuses_non_json_config(tmp_path):
    with pytest.raises(TypeError, match="JSON-serialisable.*dataclasses.asdict"):
        rundir.write_manifest(tmp_path, {"x": object()}, seed=0, command=[])


def test_read_manifest_errors_name_the_file(tmp_path):
    with pytest.raises(RunDirError, match=f"{tmp_path}.*not a run folder"):
        rundir.read_manifest(tmp_path)
    (tmp_path / "run.json").write_text('{"config": ')
    with pytest.raises(RunDirError, match="run.json: not valid JSON"):
        rundir.read_manifest(tmp_path)
    for text, key in (("[1, 2]", "must hold a JSON object, got list"),
                      ('{"config": {}}', "lacks the field 'seed'"),
                      ('{"config": [], "seed": 0}', "field 'config' must be a JSON object, got list"),
                      ('{"config": {}, "seed": true}', "field 'seed' must be an integer, got bool"),
                      ('{"config": {}, "seed": 0, "resumes": 3}', "field 'resumes' must be a list")):
        (tmp_path / "run.json").write_text(text)
        with pytest.raises(RunDirError, match=f"run.json: {re.escape(key)}"):
            rundir.read_manifest(tmp_path)


def test_check_resume_accepts_same_config(run):
    assert rundir.check_resume(run, CONFIG)["seed"] == 3


def test_check_resume_names_every_differing_key(run):
    changed = {
        **CONFIG,
        "scenario": "E6",
        "agent": {**CONFIG["agent"], "replay": {"kind": "uniform", "alpha": 0.6}},
        "n_envs": 8,
    }
    with pytest.raises(RunDirError) as info:
        rundir.check_resume(run, changed)
    message = str(info.value)
    assert f"cannot resume {run}" in message and "3 key(s)" in message
    assert 'agent.replay.kind: stored "per", requested "uniform"' in message
    assert 'scenario: stored "E5", requested "E6"' in message
    assert "n_envs: stored <absent>, requested 8" in message
    assert "total_steps" not in message and "actor_lr" not in message


def test_check_resume_allows_listed_keys(run):
    more = {**CONFIG, "total_steps": 200_000, "agent": {**CONFIG["agent"], "actor_lr": 3e-4}}
    rundir.check_resume(run, more, may_change=["total_steps", "agent.actor_lr"])
    with pytest.raises(RunDirError, match=r"agent\.actor_lr: stored 0\.001, requested 0\.0003"):
        rundir.check_resume(run, more, may_change=["total_steps"])


def test_atomic_write_text_keeps_old_content_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "notes.txt"
    files.atomic_write_text(path, "old")

    def crash(*args):
        raise OSError("simulated crash")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="simulated"):
        files.atomic_write_text(path, "new")
    monkeypatch.undo()
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
    files.atomic_write_text(path, "new")
    assert path.read_text() == "new"


def test_jsonl_round_trip(tmp_path):
    path = tmp_path / "metrics.jsonl"
    records = [{"step": i, "return": i / 3, "ok": i % 2 == 0} for i in range(5)]
    for record in records:
        files.append_jsonl(path, record)
    assert files.read_jsonl(path) == records
    assert path.read_bytes().count(b"\n") == 5


def test_torn_last_line_is_ignored_and_cut_before_next_append(tmp_path):
    path = tmp_path / "metrics.jsonl"
    files.append_jsonl(path, {"step": 1})
    files.append_jsonl(path, {"step": 2})
    with open(path, "ab") as f:
        f.write(b'{"step": 3, "ret')  # a crash in the middle of a write
    assert files.read_jsonl(path) == [{"step": 1}, {"step": 2}]
    with open(path, "ab") as f:
        f.write(b'urn": 1}')  # complete JSON, but without its newline: not committed
    assert files.read_jsonl(path) == [{"step": 1}, {"step": 2}]
    files.append_jsonl(path, {"step": 3})
    assert files.read_jsonl(path) == [{"step": 1}, {"step": 2}, {"step": 3}]
    assert path.read_text() == '{"step":1}\n{"step":2}\n{"step":3}\n'


def test_torn_only_line_is_cut(tmp_path):
    path = tmp_path / "metrics.jsonl"
    path.write_bytes(b'{"st')
    assert files.read_jsonl(path) == []
    files.append_jsonl(path, {"step": 1})
    assert files.read_jsonl(path) == [{"step": 1}]


def test_corrupt_committed_line_is_an_error(tmp_path):
    path = tmp_path / "metrics.jsonl"
    path.write_bytes(b'{"step": 1}\nnot json\n{"step": 3}\n')
    with pytest.raises(ValueError, match=f"{path}:2: not a JSON record"):
        files.read_jsonl(path)


def test_append_jsonl_is_one_fsynced_write(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd)))
    files.append_jsonl(tmp_path / "m.jsonl", {"a": [1, 2]})
    assert len(synced) == 1
    assert (tmp_path / "m.jsonl").read_bytes() == b'{"a":[1,2]}\n'
