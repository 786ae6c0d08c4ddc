"""`uavpath train --algo ppo`: the run folder, bit-identical resume, validation, evaluation and
the refusals of configs PPO cannot run. Tiny sizes (E0, short episodes, small networks)."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np
import pytest
import test_files_links

from uavpath import cli
from uavpath.agents import ppo
from uavpath.experiments import checkpoint, episodes, evaluate, train, validation
from uavpath.validate import ConfigError

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(
    algo="ppo", scenario="E0", steps=480, episodes=None, n_envs=4, chunk=40, checkpoint_every=1,
    validate_every=2, validate_episodes=4, progress=False,
    agent={"num_steps": 20, "num_minibatches": 2, "update_epochs": 2, "hidden": [16, 16]},
    env={"max_steps": 30},
)


def tiny(**changes) -> train.RunConfig:
    return train.RunConfig(**{**TINY, **changes})


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """480 env steps (three chunks of two iterations) in one go."""
    return train.run(tiny(), out=tmp_path_factory.mktemp("runs") / "straight")


def leaves(path):
    tree, meta = checkpoint.load(path)
    return [np.asarray(x) for x in jax.tree.leaves(tree)], meta


def test_the_run_folder_holds_ppo_logs_checkpoint_and_selected(straight):
    metrics = [json.loads(line) for line in (straight / "metrics.jsonl").read_text().splitlines()]
    assert [m["env_step"] for m in metrics] == [160, 320, 480]
    assert all(np.isfinite(m[k]) for m in metrics for k in ("policy_loss", "value_loss", "approx_kl"))
    carry, meta = checkpoint.load(straight / checkpoint.CHECKPOINT_FILE)
    assert meta["env_step"] == 480
    assert len(episodes.read_log(straight).splitlines()) > 1 + 4 * 480 // (4 * 30) - 4
    rows = [json.loads(line) for line in (straight / validation.VALIDATION_FILE).read_text().splitlines()]
    assert [r["env_step"] for r in rows] == [320, 480]  # every 2 chunks and at the end
    _, _, agent, meta = evaluate.load_run(straight)
    assert meta["checkpoint"] == "selected" and isinstance(agent, ppo.TrainState)
    assert int(agent.obs_stats.count) > 0  # the normaliser travels with the greedy actor
    test_files_links.only_owned(straight)


def test_resume_equals_uninterrupted(straight, tmp_path):
    first = train.run(tiny(steps=160), out=tmp_path / "split")
    episodes.decompress_log(first)  # as a resume does: a finished run's log is compressed
    with open(first / episodes.EPISODES_FILE, "a") as f:  # logged after the checkpoint: dropped on resume
        f.write("999,99999,1.0,1,success\n")
    train.run(tiny(steps=480), resume=first)
    a, _ = leaves(first / checkpoint.CHECKPOINT_FILE)
    b, _ = leaves(straight / checkpoint.CHECKPOINT_FILE)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    packed = episodes.COMPRESSED_FILE
    assert (first / packed).read_bytes() == (straight / packed).read_bytes()
    # The split run also validated at its end (160); the later rows are the straight run's.
    split_rows = (first / validation.VALIDATION_FILE).read_text().splitlines()
    assert split_rows[1:] == (straight / validation.VALIDATION_FILE).read_text().splitlines()


def test_evaluate_a_ppo_run(straight, tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert cli.main(["evaluate", str(straight), "--scenarios", "E0", "--episodes", "8",
                     "--json", str(out)]) == 0
    results = json.loads(out.read_text())
    assert results["algo"] == "ppo" and results["scenarios"]["E0"]["episodes"] == 8
    assert "q_bias" not in results  # a V critic has no Q-value bias
    assert "| E0 |" in capsys.readouterr().out


@pytest.mark.parametrize("change, field", [
    ({"chunk": 30}, "chunk"),  # not whole iterations of 20 steps
    ({"n_envs": 3, "agent": {**TINY["agent"], "num_minibatches": 7}}, "n_envs"),  # 60 samples
    ({"agent": {**TINY["agent"], "replay": "uniform"}}, "agent.replay"),
])
def test_configs_ppo_cannot_run_are_refused(change, field):
    with pytest.raises(ConfigError, match=field):
        tiny(**change)


def test_the_ppo_preset_is_a_valid_run_config():
    cfg = train.RunConfig.from_toml(ROOT / "research" / "presets" / "ppo.toml")
    assert isinstance(cfg.agent_config(), ppo.PPOConfig)
