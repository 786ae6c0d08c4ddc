"""`uavpath export`: the greedy policy as ONNX equals JAX's, its manifest and the CLI's errors
(the flying loop of docs/evaluation.md runs in tests/test_docs.py).

Run folders are made without training (:func:`random_agent` in a checkpoint), which costs a
checkpoint write instead of a compile; jax2onnx's first export in a process takes seconds
(it imports all its plugins).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import re
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from uavpath import cli
from uavpath.agents import PRESETS, learners, loop, ppo
from uavpath.experiments import checkpoint, evaluate, export, rundir, train
from uavpath.world import env as core

ROOT = Path(__file__).resolve().parents[1]
HIDDEN = [16, 16]
MISSING = [m for m in ("onnx", "onnxruntime", "jax2onnx") if importlib.util.find_spec(m) is None]
needs_extra = pytest.mark.skipif(
    bool(MISSING), reason=f'the export extra is not installed (missing {MISSING}): pip install -e ".[export]"'
)


def random_agent(agent_cfg, seed: int, scale: float = 3.0, obs_size: int = 36, privileged_size: int = 0):
    """An agent in the shapes ``init`` gives, its actor (and averaged actor, if it keeps one)
    uniform in ±scale/√fan_in (three times PyTorch's default, so that the tanh saturates in
    part), the rest zeros: made with numpy, so no JAX program is compiled for it. A ppo critic
    reading ``privileged_size`` more values is wider by as many inputs."""
    extra = (privileged_size,) if privileged_size else ()  # only ppo's init takes it
    template = jax.eval_shape(
        lambda: learners.of(agent_cfg).module.init(jax.random.PRNGKey(0), agent_cfg, obs_size, 4, *extra)
    )
    agent = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), template)
    rng = np.random.default_rng(seed)

    def draw(params):
        return [{k: (scale / np.sqrt(layer["w"].shape[0]) * rng.uniform(-1, 1, v.shape)).astype(np.float32)
                 for k, v in layer.items()} for layer in params]

    if isinstance(agent, ppo.TrainState):  # with observation statistics the graph must fold in
        obs_stats = ppo.RunningStats(rng.normal(0, 1, obs_size).astype(np.float32),
                                     rng.uniform(0.1, 4, obs_size).astype(np.float32), np.float32(100))
        params = {**agent.params, "actor": draw(agent.params["actor"])}
        return dataclasses.replace(agent, params=params, obs_stats=obs_stats)
    if not hasattr(agent, "actor"):  # ppo-gru's shared trunk: left at zeros
        return agent
    return dataclasses.replace(agent, actor=draw(agent.actor))


def make_run(folder: Path, algo: str, env_step: int = 1234, env: dict | None = None,
             agent: dict | None = None) -> Path:
    """A run folder of ``algo`` whose checkpoint holds a :func:`random_agent`, without training;
    ``agent`` adds learner options."""
    learner = {"num_minibatches": 1} if algo.startswith("ppo") else {"replay": {"capacity": 64}}
    cfg = train.RunConfig(algo=algo, scenario="E0", steps=1000, episodes=None, progress=False,
                          agent={"hidden": HIDDEN, **learner, **(agent or {})}, env=env or {})
    agent_cfg = cfg.agent_config()
    run = rundir.create(folder, "")
    rundir.write_manifest(run, cfg.to_dict(), cfg.seed, ["test_export"])
    # Zeros in the checkpoint's shapes (no environment reset), with the agent in them.
    env = train.make_env(cfg)
    template = jax.eval_shape(lambda: loop.init_carry(env, agent_cfg, cfg.seed, 1))
    carry = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), template)
    obs_size = template.obs.shape[-1]
    carry = carry._replace(agent=random_agent(agent_cfg, seed=len(algo), obs_size=obs_size,
                                              privileged_size=env.privileged_size))
    checkpoint.save(run / checkpoint.CHECKPOINT_FILE, carry, {"env_step": env_step, "config": cfg.to_dict()})
    return run


def numpy_ppo_actor(layers, obs_mean, obs_var, obs: np.ndarray) -> np.ndarray:
    """A ppo actor's greedy action in float64, the reference for its JAX and ONNX faces:
    observations normalised by the running statistics and clipped to ±10, tanh hidden layers,
    a linear output clipped to [-1, 1] (its Gaussian's mean)."""
    x = np.clip((obs - obs_mean) / np.sqrt(np.asarray(obs_var, np.float64) + 1e-8), -10, 10)
    for i, layer in enumerate(layers):
        x = x @ np.asarray(layer["w"], np.float64) + np.asarray(layer["b"], np.float64)
        if i < len(layers) - 1:
            x = np.tanh(x)
    return np.clip(x, -1.0, 1.0)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """``{algo: (run_dir, onnx path, manifest)}`` for td3, sac and ppo."""
    base = tmp_path_factory.mktemp("export")
    out = {}
    for algo in ("td3", "sac", "ppo"):
        run = make_run(base / f"run-{algo}", algo)
        path = base / f"{algo}.onnx"
        out[algo] = (run, path, export.export_run(run, path))
    return out


def observations(n: int, seed: int) -> np.ndarray:
    """Random observations, partly outside the observation space (a graph must not care)."""
    rng = np.random.default_rng(seed)
    obs = export.random_observations(core.make_params("E1"), n, seed)
    obs[: n // 4] = rng.normal(0.0, 2.0, (n // 4, obs.shape[1]))
    return obs.astype(np.float32)


@needs_extra
@pytest.mark.parametrize("algo", ["td3", "sac", "ppo"])
def test_onnx_actions_equal_jax_on_1000_observations(exported, algo):
    run, path, _ = exported[algo]
    _, agent_cfg, agent, _ = evaluate.load_run(run)
    algorithm = learners.of(agent_cfg).module
    obs = observations(1000, seed=1)
    want = np.asarray(algorithm.act(agent, obs, jax.random.PRNGKey(5), explore=False))
    got = export.run_onnx(path.read_bytes(), obs)
    assert got.dtype == np.float32 and got.shape == (1000, 4)
    assert np.max(np.abs(got - want)) <= 1e-5
    assert np.mean(np.abs(want) > 0.99) > 0.05  # the scaled actor saturates sometimes
    for n in (1, 7):  # the batch axis is dynamic
        np.testing.assert_allclose(export.run_onnx(path.read_bytes(), obs[:n]), want[:n], atol=1e-5)


@needs_extra
@pytest.mark.parametrize("algo", sorted(set(PRESETS) - {"ppo-gru"}))  # the recurrent one: test_ppo_gru_run
def test_every_preset_exports_its_greedy_action(algo):
    cfg = dataclasses.replace(PRESETS[algo], hidden=(8, 8))
    algorithm = learners.of(cfg).module
    agent = random_agent(cfg, seed=3)
    data = export.onnx_model(export.greedy_function(cfg, agent)).SerializeToString()
    obs = observations(1000, seed=2)
    want = np.asarray(algorithm.act(agent, obs, jax.random.PRNGKey(0), explore=False))
    assert np.max(np.abs(export.run_onnx(data, obs) - want)) <= 1e-5


@needs_extra
@pytest.mark.parametrize("env, size, last", [({"lidar_rate": True}, 50, [36, 50]),
                                             ({"lidar_rate": True, "obs_position": True}, 53, [50, 53]),
                                             ({"obs_position": True}, 39, [36, 39]),
                                             ({"lidar_rate": True, "obs_obstacles": 2}, 62, [50, 62])])
def test_a_policy_with_extra_observations_exports_all_its_inputs(tmp_path, env, size, last):
    run = make_run(tmp_path / "run", "td3", env=env)
    manifest = export.export_run(run, tmp_path / "rates.onnx")  # refuses unless ONNX equals JAX
    assert manifest["input"]["shape"] == ["N", size]
    assert manifest["input"]["layout"][-1]["index"] == last
    assert manifest["check"]["max_abs_difference"] <= export.TOLERANCE


def test_graph_has_the_documented_interface(exported):
    import onnx

    model = onnx.load(exported["td3"][1])
    onnx.checker.check_model(model, full_check=True)
    assert [o.version for o in model.opset_import if o.domain in ("", "ai.onnx")] == [export.OPSET]
    (inp,), (out,) = model.graph.input, model.graph.output
    dims = lambda v: [d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim]  # noqa: E731
    assert (inp.name, dims(inp), inp.type.tensor_type.elem_type) == ("observation", ["N", 36], 1)
    assert (out.name, dims(out), out.type.tensor_type.elem_type) == ("action", ["N", 4], 1)


@needs_extra
def test_manifest_describes_the_file(exported):
    run, path, manifest = exported["sac"]
    on_disk = json.loads(export.manifest_path(path).read_text())
    assert on_disk == json.loads(json.dumps(manifest))
    assert export.manifest_path(path).name == "sac.onnx.json"
    assert on_disk["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert on_disk["bytes"] == path.stat().st_size
    assert (on_disk["algo"], on_disk["env_steps_trained"]) == ("sac", 1234)
    assert on_disk["run_dir"] == str(run.resolve())
    assert on_disk["input"]["name"] == "observation" and on_disk["input"]["shape"] == ["N", 36]
    assert on_disk["output"]["name"] == "action" and on_disk["output"]["shape"] == ["N", 4]
    assert on_disk["input"]["obs_frame"] == "body"
    layout = on_disk["input"]["layout"]
    assert layout[0]["index"][0] == 0 and layout[-1]["index"][1] == 36
    assert all(a["index"][1] == b["index"][0] for a, b in zip(layout, layout[1:], strict=False))
    assert on_disk["opset"] == export.OPSET >= 17
    assert on_disk["check"]["max_abs_difference"] <= 1e-5
    assert on_disk["versions"]["uavpath"] and on_disk["versions"]["onnxruntime"]
    assert not list(path.parent.glob(".*.tmp-*"))  # atomic writes leave no temporary file


@needs_extra
def test_cli_export(exported, tmp_path, capsys):
    run = exported["td3"][0]
    out = tmp_path / "policy.onnx"
    assert cli.main(["export", str(run), "--onnx", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}" in printed and "opset 17" in printed and "1234 env steps" in printed
    manifest = json.loads((tmp_path / "policy.onnx.json").read_text())
    assert manifest["sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_cli_refuses_a_missing_run_dir(tmp_path, capsys):
    missing = tmp_path / "no-such-run"
    assert cli.main(["export", str(missing), "--onnx", str(tmp_path / "p.onnx")]) == 2
    err = _one_line_error(capsys)
    assert err.startswith("uavpath export: error: ") and "no such folder" in err
    assert not (tmp_path / "p.onnx").exists()


def test_cli_refuses_a_folder_that_is_no_run(tmp_path, capsys):
    assert cli.main(["export", str(tmp_path), "--onnx", str(tmp_path / "p.onnx")]) == 2
    assert "run.json" in _one_line_error(capsys)


@needs_extra
def test_cli_refuses_a_run_without_checkpoint(tmp_path, capsys):
    run = make_run(tmp_path / "run", "td3")
    (run / checkpoint.CHECKPOINT_FILE).unlink()
    assert cli.main(["export", str(run), "--onnx", str(tmp_path / "p.onnx")]) == 2
    assert "no checkpoint to export" in _one_line_error(capsys)


def test_cli_refuses_an_output_in_a_missing_folder(tmp_path, capsys):
    run = make_run(tmp_path / "run", "td3")
    assert cli.main(["export", str(run), "--onnx", str(tmp_path / "missing" / "p.onnx")]) == 2
    assert "--onnx" in _one_line_error(capsys)


def test_missing_extra_is_one_line_naming_the_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import onnxruntime raises ImportError
    with pytest.raises(export.ExportError, match=re.escape('pip install -e ".[export]"')):
        export.export_run(tmp_path, tmp_path / "p.onnx")
    (tmp_path / "run.json").write_text("{}")  # past the CLI's run-folder check: the extra is first
    monkeypatch.setattr(cli.common, "run_dir", lambda path, option="RUN_DIR": None)
    assert cli.main(["export", str(tmp_path), "--onnx", str(tmp_path / "p.onnx")]) == 2
    err = _one_line_error(capsys)
    assert "'export' extra (missing: onnxruntime)" in err and 'pip install -e ".[export]"' in err


@needs_extra
def test_tolerance_is_enforced(monkeypatch):
    """A graph whose actions are off is refused (the check is not vacuous)."""
    cfg = dataclasses.replace(PRESETS["td3"], hidden=(8,))
    agent = random_agent(cfg, seed=4)
    data = export.onnx_model(export.greedy_function(cfg, agent)).SerializeToString()
    obs = observations(100, seed=3)
    assert export.check_faithful(data, export.greedy_function(cfg, agent), obs) <= 1e-5
    monkeypatch.setattr(export, "run_onnx", lambda data, o: np.zeros((len(o), 4), np.float32))
    with pytest.raises(export.ExportError, match="differ from JAX"):
        export.check_faithful(data, export.greedy_function(cfg, agent), obs)
