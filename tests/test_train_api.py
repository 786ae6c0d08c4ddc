"""``uavpath.train``, the Python face of ``uavpath train``: from a preset, a TOML file or a
RunConfig, with overrides, resumed; the same run as the command's, and its one-line errors."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

import uavpath
from uavpath.experiments import checkpoint, config
from uavpath.validate import ConfigError, UserError

TINY = dict(scenario="E0", steps=600, chunk=300, checkpoint_every=1, progress=False, env={"max_steps": 60},
            agent={"learning_starts": 300, "hidden": [32, 32], "replay": {"capacity": 2048}})


def leaves(run_dir):
    tree, _ = checkpoint.load(run_dir / checkpoint.CHECKPOINT_FILE)
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


@pytest.mark.slow
def test_a_preset_with_overrides_is_the_commands_run(tmp_path):
    run = uavpath.train("td3", out=tmp_path / "api", seed=3, **TINY)
    manifest = json.loads((run / "run.json").read_text())
    assert manifest["preset"] == "td3" and manifest["seed"] == 3 and manifest["config"]["steps"] == 600
    assert manifest["config"]["episodes"] is None  # steps replaced the preset's 2000 episodes
    # the same run from a TOML file of the same tables
    toml = tmp_path / "tiny.toml"
    toml.write_text('[run]\nscenario = "E0"\nchunk = 300\ncheckpoint_every = 1\n[env]\nmax_steps = 60\n'
                    '[agent]\nlearning_starts = 300\nhidden = [32, 32]\nreplay = { capacity = 2048 }\n')
    from_toml = uavpath.train(toml, out=tmp_path / "toml", algo="td3", seed=3, steps=600, progress=False)
    assert all(np.array_equal(a, b) for a, b in zip(leaves(run), leaves(from_toml), strict=True))


def test_a_run_config_and_a_resume(tmp_path):
    cfg = config.RunConfig(algo="td3", **{**TINY, "steps": 300})
    half = uavpath.train(cfg, out=tmp_path / "half")
    assert uavpath.train(resume=half, steps=600) == half
    straight = uavpath.train(cfg, out=tmp_path / "straight", steps=600)
    assert all(np.array_equal(a, b) for a, b in zip(leaves(half), leaves(straight), strict=True))
    assert uavpath.load_policy(straight).numpy(np.zeros((2, 36), np.float32)).shape == (2, 4)


@pytest.mark.parametrize(("call", "message"), [
    (lambda tmp: uavpath.train("no-such-preset"), "unknown preset 'no-such-preset'"),
    (lambda tmp: uavpath.train(3), "must be a preset name, a TOML file or a RunConfig, got int"),
    (lambda tmp: uavpath.train("td3", chunk=0), "chunk"),
    (lambda tmp: uavpath.train("td3", colour="red"), "colour"),
    (lambda tmp: uavpath.train(tmp / "missing.toml"), "missing.toml"),
    (lambda tmp: uavpath.train(resume=tmp), "run.json"),
    (lambda tmp: uavpath.train("td3", resume=tmp), "give no recipe"),
])
def test_what_the_user_can_fix_is_one_line_before_any_training(tmp_path, call, message):
    with pytest.raises(UserError) as info:
        call(tmp_path)
    assert message in str(info.value) and "\n" not in str(info.value)
    assert not any(tmp_path.iterdir())  # nothing written


def test_the_errors_are_the_commands(tmp_path):
    with pytest.raises(ConfigError, match="chunk"):
        uavpath.train("td3", chunk=0)
