"""The training presets shipped in the package: `uavpath presets` and `uavpath train --preset`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uavpath import cli
from uavpath.agents import PRESETS as ALGOS
from uavpath.experiments import presets, shipped, train
from uavpath.validate import ConfigError

REPO = Path(__file__).resolve().parents[1]
PAPER = ("ddpg", "td3", "sac", "itd3", "td3-per", "td3-mean")  # benchmarks/paper.toml's algos


def test_presets_lists_every_preset_in_one_line_each(capsys):
    assert cli.main(["presets"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == presets.names()
    assert lines[0].startswith("ppo-dagger ") and "recommended" in lines[0]
    assert set(PAPER) <= set(presets.names()) <= {*ALGOS, *presets.RECIPES}
    assert presets.RECOMMENDED in presets.RECIPES and set(presets.RECIPES) <= set(presets.names())


@pytest.mark.parametrize("name", sorted(set(presets.names()) - set(presets.RECIPES)))
def test_a_paper_preset_is_its_algorithm_under_the_paper_protocol(name):
    """Section V-C and Table 1: trained on E1 for 2000 episodes with the learner preset's constants."""
    cfg = train.RunConfig.from_toml(presets.path(name))
    assert cfg == train.RunConfig(algo=name, scenario="E1", episodes=2000)
    assert cfg.agent_config() == ALGOS[name]


RECIPE_KEYS = ("algo", "scenario", "steps", "episodes", "n_envs", "chunk", "validate_every",
               "validate_episodes", "agent", "env")


def test_the_recommended_preset_is_the_recipe_of_the_shipped_agent():
    """What the shipped agent's manifest recorded of its run, but the teacher: the run named a
    folder of this repository, the preset leaves it to --teacher."""
    cfg = train.RunConfig.from_toml(presets.path(presets.RECOMMENDED), teacher="runs/teacher")
    recorded = json.loads((shipped.DIR / shipped.MANIFEST).read_text())
    for key in RECIPE_KEYS:
        assert cfg.to_dict()[key] == recorded["config"][key], key
    assert recorded["config"]["teacher"] == "results/best/ppo-teacher-s1"


def test_the_teacher_preset_is_the_recipe_of_the_shipped_agents_teacher():
    """results/best/ppo-teacher-s1 (committed beside its weights) was trained from it."""
    teacher_run = REPO / "results" / "best" / "ppo-teacher-s1" / "run.json"
    if not teacher_run.is_file():
        pytest.skip("not a checkout of the repository (results/ is not in the package)")
    recorded = json.loads(teacher_run.read_text())["config"]
    cfg = train.RunConfig.from_toml(presets.path("ppo-teacher"))
    for key in RECIPE_KEYS:
        assert cfg.to_dict()[key] == recorded[key], key


def test_the_recommended_preset_without_a_teacher_says_how_to_get_one(capsys):
    assert cli.main(["train", "--preset", presets.RECOMMENDED, "--steps", "1000"]) == 2
    assert "--preset ppo-teacher" in capsys.readouterr().err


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
