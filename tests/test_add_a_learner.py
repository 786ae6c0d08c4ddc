"""docs/add-a-learner.md's worked example: a learner that is one file, registered in the learner
table (docs/examples/linear_ddpg.py), trains through ``train.run``, resumes bit for bit,
evaluates with its Q-value bias and exports, with no other file of the package changed."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from uavpath.agents import PRESETS, learners
from uavpath.experiments import checkpoint, config, evaluate, shipped, train

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "linear_ddpg.py"
TINY = dict(algo="linear-ddpg", scenario="E0", steps=600, episodes=None, chunk=150, checkpoint_every=1,
            n_envs=2, progress=False, env={"max_steps": 60},
            agent={"learning_starts": 300, "batch_size": 32, "hidden": [32, 32],
                   "replay": {"capacity": 2048}})


@pytest.fixture(scope="module")
def example():
    """The example's module, imported as a user's script would (it registers itself); the
    table is as it was after the module's tests."""
    table, presets = dict(learners._TABLE), dict(learners.PRESETS)
    spec = importlib.util.spec_from_file_location("linear_ddpg", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules["linear_ddpg"] = module
    spec.loader.exec_module(module)
    yield module
    learners._TABLE.clear()
    learners._TABLE.update(table)
    learners.PRESETS.clear()
    learners.PRESETS.update(presets)
    del sys.modules["linear_ddpg"]


def leaves(run_dir: Path) -> list[np.ndarray]:
    tree, _ = checkpoint.load(run_dir / checkpoint.CHECKPOINT_FILE)
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


def test_the_example_is_a_learner_of_the_table(example):
    entry = learners.of(example.LinearDDPGConfig())
    assert entry.name == "linear-ddpg" and entry.module is example and entry.q_value and not entry.on_policy
    assert isinstance(PRESETS["linear-ddpg"], example.LinearDDPGConfig)  # `--algo linear-ddpg`
    with pytest.raises(ValueError, match="linear-ddpg's already"):  # a preset name is one learner's
        learners.register(learners.Learner("other", dict, example, None, None, presets={"linear-ddpg": {}}))


@pytest.mark.slow
def test_the_example_trains_resumes_evaluates_and_exports(example, tmp_path):
    straight = train.run(config.RunConfig(**TINY), out=tmp_path / "straight")
    half = train.run(config.RunConfig(**{**TINY, "steps": 300}), out=tmp_path / "half")
    train.run(config.RunConfig(**TINY), resume=half)
    assert all(np.array_equal(a, b) for a, b in zip(leaves(straight), leaves(half), strict=True))

    cfg, agent_cfg, agent, _ = config.load_run(straight)
    assert cfg.algo == "linear-ddpg" and isinstance(agent, example.TrainState)
    assert np.abs(np.asarray(agent.actor["w"])).max() > 0  # it learned: the actor left zero
    results = evaluate.evaluate_run(straight, ["E0"], episodes=4, q_bias=True)
    assert results["algo"] == "linear-ddpg" and 0 <= results["scenarios"]["E0"]["SR"] <= 100
    assert results["q_bias"]["E0"]["states"] > 0 and np.isfinite(results["q_bias"]["E0"]["bias"])

    with pytest.raises(shipped.ShippedError, match="linear-ddpg: the shipped format holds MLP actors only"):
        shipped.ship(straight, {}, "linear-ddpg", tmp_path / "shipped")  # ships=False, said why

    pytest.importorskip("onnxruntime")
    pytest.importorskip("jax2onnx")
    import onnxruntime

    from uavpath.experiments import export

    manifest = export.export_run(straight, tmp_path / "p.onnx")
    obs = np.random.default_rng(0).uniform(-1, 1, (3, manifest["input"]["shape"][1])).astype(np.float32)
    session = onnxruntime.InferenceSession(str(tmp_path / "p.onnx"))
    (onnx_action,) = session.run(None, {session.get_inputs()[0].name: obs})
    np.testing.assert_allclose(onnx_action, example.act(agent, obs, None, explore=False), atol=1e-5)
