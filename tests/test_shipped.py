"""The best agent shipped in the package: ship and load round trip, refusals of damaged or
mismatched files, a fixed episode of the shipped actor, and `--policy best` / `export best`."""

from __future__ import annotations

import copy
import hashlib
import json
import re
from pathlib import Path

import jax
import numpy as np
import pytest
from test_export import make_run, needs_extra, numpy_ppo_actor

from uavpath import cli
from uavpath.agents import learners, sac
from uavpath.experiments import evaluate, export, shipped
from uavpath.world import env as core
from uavpath.world import render


def fake_evaluation(algo: str = "td3", env_steps: int = 1234) -> dict:
    row = {"episodes": 10, "SR": 90.0, "CR": 10.0, "LR": 0.0, "AR": 40.0, "collision_rate": 10.0}
    return {"algo": algo, "env_steps_trained": env_steps, "eval_seed": 1_000_000, "shield": False,
            "scenarios": {"E1": row, "E6": row}}


@pytest.fixture(scope="module")
def shipped_dir(tmp_path_factory):
    base = tmp_path_factory.mktemp("ship")
    run = make_run(base / "run", "td3", env={"lidar_rate": True})
    manifest = shipped.ship(run, fake_evaluation(), "research/presets/td3-mixture.toml",
                            out_dir=base / "best")
    return run, base / "best", manifest


def test_ship_then_load_gives_the_runs_greedy_action(shipped_dir):
    run, folder, manifest = shipped_dir
    best = shipped.load(folder)
    assert best.env == {"lidar_rate": True} and manifest["obs_size"] == 50
    assert manifest["evaluation"]["scenarios"]["E6"] == {"episodes": 10, "SR": 90.0, "CR": 10.0, "LR": 0.0,
                                                         "AR": 40.0}
    assert manifest["config"]["scenario"] == "E0" and manifest["command"] == ["test_export"]
    cfg, agent_cfg, agent, _ = evaluate.load_run(run)
    obs = np.random.default_rng(0).uniform(-1, 1, (64, 50)).astype(np.float32)
    want = learners.of(agent_cfg).module.act(agent, obs, None, explore=False)
    np.testing.assert_array_equal(np.asarray(best.actor(obs)), np.asarray(want))
    assert core.obs_size(best.make_params("E3")) == 50


def test_a_sac_run_ships_its_greedy_mean_action(tmp_path):
    run = make_run(tmp_path / "sac", "sac", env={"lidar_rate": True})
    shipped.ship(run, fake_evaluation("sac"), "p", out_dir=tmp_path / "best")
    best = shipped.load(tmp_path / "best")
    assert best.manifest["algo"] == "sac"
    _, agent_cfg, agent, _ = evaluate.load_run(run)
    obs = np.random.default_rng(1).uniform(-1, 1, (64, 50)).astype(np.float32)
    want = learners.of(agent_cfg).module.act(agent, obs, jax.random.PRNGKey(0), explore=False)
    np.testing.assert_array_equal(np.asarray(best.actor(obs)), np.asarray(want))
    np.testing.assert_allclose(np.asarray(want), np.tanh(sac.gaussian_params(agent.actor, obs)[0]), atol=1e-6)
    # SAC's last layer (μ and log σ) under a td3 manifest is refused, not flown.
    manifest = json.loads((tmp_path / "best" / shipped.MANIFEST).read_text())
    manifest["algo"] = "td3"
    (tmp_path / "best" / shipped.MANIFEST).write_text(json.dumps(shipped.seal(manifest)))
    with pytest.raises(shipped.ShippedError, match=r"expected float32 \(16, 4\)"):
        shipped.load(tmp_path / "best")


def test_a_ppo_run_ships_its_clipped_mean_on_normalised_observations(tmp_path):
    # make_run gives ppo random observation statistics, so a shipped actor that skipped or
    # garbled the normalisation would fly other actions. Its asymmetric critic's option is
    # training only: the shipped actor is flown without it, the manifest's config keeps it.
    run = make_run(tmp_path / "ppo", "ppo", env={"lidar_rate": True, "critic_obstacles": 2})
    shipped.ship(run, fake_evaluation("ppo"), "p", out_dir=tmp_path / "best")
    best = shipped.load(tmp_path / "best")
    assert best.manifest["algo"] == "ppo" and best.manifest["version"] == 3
    assert best.env == {"lidar_rate": True} and best.manifest["config"]["env"]["critic_obstacles"] == 2
    _, agent_cfg, agent, _ = evaluate.load_run(run)
    obs = np.random.default_rng(2).uniform(-1, 1, (64, 50)).astype(np.float32)
    want = learners.of(agent_cfg).module.act(agent, obs, jax.random.PRNGKey(0), explore=False)
    np.testing.assert_array_equal(np.asarray(best.actor(obs)), np.asarray(want))
    reference = numpy_ppo_actor(agent.params["actor"], agent.obs_stats.mean, agent.obs_stats.var, obs)
    np.testing.assert_allclose(np.asarray(want), reference, atol=1e-5)
    # Its statistics missing, of the wrong size or negative: refused, naming the array (the
    # folders' names do not, so the message must).
    need = r"needs {}, finite float32 \(50,\) \({}\)"
    cases = (("obs_mean", None, need.format("obs_mean", "lacks it")),
             ("obs_var", np.zeros(3, np.float32), need.format("obs_var", r"got float32 \(3,\)")),
             ("obs_var", -np.ones(50, np.float32), "obs_var holds negative variances"))
    for i, (name, value, message) in enumerate(cases):
        with np.load(tmp_path / "best" / shipped.WEIGHTS) as npz:
            arrays = dict(npz)
        arrays.pop(name) if value is None else arrays.update({name: value})
        out = tmp_path / f"bad-{i}"
        out.mkdir()
        np.savez(out / shipped.WEIGHTS, **arrays)
        manifest = json.loads((tmp_path / "best" / shipped.MANIFEST).read_text())
        data = (out / shipped.WEIGHTS).read_bytes()
        manifest["files"][shipped.WEIGHTS]["sha256"] = hashlib.sha256(data).hexdigest()
        (out / shipped.MANIFEST).write_text(json.dumps(shipped.seal(manifest)))
        with pytest.raises(shipped.ShippedError, match=message):
            shipped.load(out)
    # A version-2 manifest is of a tanh(MLP) actor: a ppo one claiming it is refused.
    manifest = json.loads((tmp_path / "best" / shipped.MANIFEST).read_text())
    (tmp_path / "best" / shipped.MANIFEST).write_text(json.dumps(shipped.seal({**manifest, "version": 2})))
    with pytest.raises(shipped.ShippedError, match="a ppo actor .* needs format version 3, got 2"):
        shipped.load(tmp_path / "best")


def test_a_recurrent_run_is_not_shipped(tmp_path):
    run = make_run(tmp_path / "gru", "ppo-gru")
    with pytest.raises(shipped.ShippedError, match="recurrent policy.*uavpath export RUN --onnx"):
        shipped.ship(run, fake_evaluation("ppo-gru"), "p", out_dir=tmp_path / "b")
    assert not (tmp_path / "b").exists()


def test_ship_refuses_a_foreign_evaluation(tmp_path):
    run = make_run(tmp_path / "td3", "td3")
    with pytest.raises(shipped.ShippedError, match="env steps"):
        shipped.ship(run, fake_evaluation(env_steps=99), "p", out_dir=tmp_path / "b")
    with pytest.raises(shipped.ShippedError, match="the evaluation is of sac"):
        shipped.ship(run, fake_evaluation("sac"), "p", out_dir=tmp_path / "b")
    assert not (tmp_path / "b").exists()


def _copy(folder, tmp_path):
    out = tmp_path / "copy"
    out.mkdir()
    for name in (shipped.WEIGHTS, shipped.MANIFEST):
        (out / name).write_bytes((folder / name).read_bytes())
    return out


def test_load_refuses_damaged_or_mismatched_files(shipped_dir, tmp_path):
    _, folder, manifest = shipped_dir
    out = _copy(folder, tmp_path)
    data = bytearray((out / shipped.WEIGHTS).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (out / shipped.WEIGHTS).write_bytes(bytes(data))
    with pytest.raises(shipped.ShippedError, match="does not match the manifest"):
        shipped.load(out)

    # Weights whose hash the manifest vouches for but whose shapes or values are wrong.
    def rewrite(layers, env=None):
        data = shipped._weights_bytes(layers)
        m = copy.deepcopy(manifest)
        m["files"][shipped.WEIGHTS]["sha256"] = __import__("hashlib").sha256(data).hexdigest()
        if env is not None:
            m["env"] = env
        (out / shipped.WEIGHTS).write_bytes(data)
        (out / shipped.MANIFEST).write_text(json.dumps(shipped.seal(m)))

    good = [{k: np.asarray(v) for k, v in layer.items()} for layer in shipped.load(folder).actor.params]
    rewrite(good, env={})  # the env options give 36 values, the manifest says 50
    with pytest.raises(shipped.ShippedError, match="obs_size 50"):
        shipped.load(out)
    rewrite(good[:-1])
    with pytest.raises(shipped.ShippedError, match=r"layer 1 is w"):
        shipped.load(out)
    bad = copy.deepcopy(good)
    bad[0]["b"][3] = np.nan
    rewrite(bad)
    with pytest.raises(shipped.ShippedError, match="NaN"):
        shipped.load(out)
    (out / shipped.MANIFEST).write_text("{not json")
    with pytest.raises(shipped.ShippedError, match="not valid JSON"):
        shipped.load(out)
    (out / shipped.MANIFEST).unlink()
    with pytest.raises(shipped.ShippedError, match="manifest.json is missing"):
        shipped.load(out)


# ---------------------------------------------------------------------------------------
# The policy in the package
# ---------------------------------------------------------------------------------------
def test_the_package_ships_its_best_agent_with_its_evaluation():
    best = shipped.load()
    m = best.manifest
    # The manifest records the research preset's path; packaged as --preset ppo-dagger.
    assert m["name"] == "best" and m["algo"] == "ppo"
    assert m["preset"] == "research/presets/ppo-dagger-e6e8.toml"
    assert m["config"]["scenario"] == "E1,E2,E3,E4,E5,E6,E6,E6,E7,E8,E8,E8,E8"
    # Its critic read the nearest obstacles in training; the actor is flown on the observation.
    assert m["config"]["env"]["critic_obstacles"] == 4
    assert best.env == {"lidar_rate": True, "obs_position": True} and m["obs_size"] == 53
    assert m["hidden"] == [64, 64] and m["env_steps_trained"] == 55_910_400
    assert set(m["evaluation"]["scenarios"]) == {f"E{i}" for i in range(1, 9)}
    assert m["git"]["commit"] and m["command"][1] == "train"


def test_the_shipped_agent_flies_a_fixed_episode_of_e6_to_the_goal():
    """The README's first command: E6, seed 0 (half of the obstacles moving at 20 m/s)."""
    best = shipped.load()
    params = best.make_params("E6")
    episode = render.rollout(params, jax.random.PRNGKey(0), render.jitted(best.actor), int(params.max_steps))
    assert render.outcome(episode) == "success"
    assert len(episode.infos) == FIXED_EPISODE_STEPS


FIXED_EPISODE_STEPS = 68  # the shipped agent's E6 seed-0 episode (exact: same weights, same floats)


def test_cli_evaluates_the_shipped_agent_on_the_baselines_worlds(tmp_path):
    out = tmp_path / "best.json"
    assert cli.main(["evaluate", "--policy", "best", "--scenarios", "E1", "--episodes", "16",
                     "--json", str(out)]) == 0
    results = json.loads(out.read_text())
    assert results["algo"] == "best" and results["eval_seed"] == 1_000_000
    assert results["trained_on"] == shipped.load().manifest["config"]["scenario"]
    assert results["scenarios"]["E1"]["episodes"] == 16


@needs_extra
def test_export_best_writes_the_shipped_actor_as_onnx(tmp_path):
    path = tmp_path / "best.onnx"
    assert cli.main(["export", "best", "--onnx", str(path)]) == 0
    best = shipped.load()
    manifest = json.loads(export.manifest_path(path).read_text())
    assert manifest["shipped"] == "best" and manifest["input"]["shape"] == ["N", 53]
    assert manifest["weights_sha256"] == best.manifest["files"][shipped.WEIGHTS]["sha256"]
    obs = export.random_observations(best.make_params("E1"), 1000, seed=5)
    got = export.run_onnx(path.read_bytes(), obs)
    assert np.max(np.abs(got - np.asarray(best.actor(obs)))) <= 1e-5


@needs_extra
def test_export_of_a_shipped_ppo_actor_folds_in_its_normalisation(tmp_path):
    run = make_run(tmp_path / "ppo", "ppo")
    shipped.ship(run, fake_evaluation("ppo"), "p", out_dir=tmp_path / "best")
    best = shipped.load(tmp_path / "best")
    path = tmp_path / "best.onnx"
    export.export_shipped(best, path)
    obs = export.random_observations(best.make_params("E1"), 1000, seed=6)
    got = export.run_onnx(path.read_bytes(), obs)
    assert np.max(np.abs(got - np.asarray(best.actor(obs)))) <= 1e-5


def readme_loop() -> str:
    """The README's Python block that flies the exported shipped agent."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    (code,) = [c for c in blocks if 'InferenceSession("best.onnx")' in c]
    return code


@needs_extra
def test_readme_loop_flies_the_exported_agent_without_jax(tmp_path, monkeypatch, capsys):
    code = readme_loop()
    best = shipped.load()
    assert len([line for line in code.strip().splitlines() if not line.startswith("#")]) <= 12
    assert all(f"{key}={value!r}" in code for key, value in best.env.items())  # the agent's observation
    assert cli.main(["export", "best", "--onnx", str(tmp_path / "best.onnx")]) == 0
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {"__name__": "readme_loop"})
    assert capsys.readouterr().out.strip().endswith(README_LOOP_OUTCOME)


README_LOOP_OUTCOME = "{'success': True, 'collision': False, 'out_of_bounds': False, 'timeout': False}"
