"""The training presets shipped in the package: `uavpath presets` and `uavpath train --preset`."""

from __future__ import annotations

import json

import pytest

from uavpath import cli
from uavpath.agents import PRESETS as ALGOS
from uavpath.experiments import presets, shipped, train
from uavpath.validate import ConfigError

PAPER = ("ddpg", "td3", "sac", "itd3", "td3-per", "td3-mean")  # benchmarks/paper.toml's algos


def test_presets_lists_every_preset_in_one_line_each(capsys):
    assert cli.main(["presets"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == presets.names()
    assert lines[0].startswith("sac-mixture ") and "recommended" in lines[0]
    assert set(PAPER) <= set(presets.names()) <= {*ALGOS, presets.RECOMMENDED}


@pytest.mark.parametrize("name", sorted(set(presets.names()) - {presets.RECOMMENDED}))
def test_a_paper_preset_is_its_algorithm_under_the_paper_protocol(name):
    """Section V-C and Table 1: trained on E1 for 2000 episodes with the learner preset's constants."""
    cfg = train.RunConfig.from_toml(presets.path(name))
    assert cfg == train.RunConfig(algo=name, scenario="E1", episodes=2000)
    assert cfg.agent_config() == ALGOS[name]


def test_the_recommended_preset_is_the_recipe_of_the_shipped_agent():
    """What the shipped agent's manifest recorded of its run, but the budget: its note says it
    was started at 4 000 000 steps and resumed to the preset's 6 500 000."""
    cfg = train.RunConfig.from_toml(presets.path(presets.RECOMMENDED))
    recorded = json.loads((shipped.DIR / shipped.MANIFEST).read_text())
    assert "6500000" in recorded["note"] and cfg.steps == 6_500_000 and cfg.episodes is None
    for key in ("algo", "scenario", "n_envs", "chunk", "validate_every", "validate_episodes", "agent", "env"):
        assert cfg.to_dict()[key] == recorded["config"][key], key


def test_train_preset_runs_it_with_the_command_line_overrides(tmp_path, monkeypatch):
    seen = {}

    def fake_run(cfg, **kwargs):
        seen["cfg"] = cfg
        return tmp_path

    monkeypatch.setattr(train, "run", fake_run)
    monkeypatch.setattr(train, "summary", lambda run_dir: {"env_steps": 10**6, "episodes": 1,
                                                          "success_rate_last_100": 0.0})
    assert cli.main(["train", "--preset", "sac-mixture", "--seed", "3", "--steps", "22000"]) == 0
    want = train.RunConfig.from_toml(presets.path("sac-mixture"), seed=3, steps=22000, episodes=None)
    assert seen["cfg"] == want


def test_an_unknown_preset_or_one_beside_config_is_refused(capsys, tmp_path):
    assert cli.main(["train", "--preset", "fastest"]) == 2
    err = capsys.readouterr().err
    assert "unknown preset 'fastest'" in err and "sac-mixture" in err
    with pytest.raises(SystemExit):
        cli.main(["train", "--preset", "itd3", "--config", str(tmp_path / "x.toml")])
    with pytest.raises(ConfigError, match="unknown preset"):
        presets.path("../cli")
