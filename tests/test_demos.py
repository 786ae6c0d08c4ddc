"""Oracle demonstrations: the environment's own transitions, stored safely, replayed by training."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from uavpath.experiments import demos, rollout, train
from uavpath.validate import ConfigError
from uavpath.world import env as core


@pytest.fixture(scope="module")
def e5():
    """Three oracle episodes of E5 (moving obstacles) with LIDAR rates in the observation."""
    params = core.make_params("E5", lidar_rate=True)
    key = rollout.scenario_key(7, "E5")
    data, summary = demos.oracle_transitions(params, key, 3)
    return params, key, data, summary


def test_oracle_transitions_are_the_environments_own_steps(e5):
    """Replaying the stored actions from the same reset keys through reset/step gives back
    every stored observation, reward, next observation and termination, episode by episode;
    and the summary is the oracle's evaluation of the same episodes."""
    params, key, data, summary = e5
    reset_keys, k_act = rollout.episode_keys(key, 3)
    step = jax.jit(core.step)
    t = 0
    for i in range(3):
        obs, state = core.reset(reset_keys[i], params)
        done = False
        while not done:
            np.testing.assert_array_equal(data.obs[t], obs)
            obs, state, reward, term, trunc, _ = step(k_act, state, data.action[t], params)
            np.testing.assert_array_equal(data.next_obs[t], obs)
            assert data.reward[t] == reward and data.terminated[t] == term
            done, t = bool(term | trunc), t + 1
    assert t == len(data.reward)
    assert data.obs.shape[1] == core.obs_size(params) and np.all(np.abs(data.action) <= 1)
    assert summary == rollout.summarize(rollout.oracle_episodes(params, key, 3))


def test_demonstrations_round_trip_and_a_foreign_or_damaged_file_is_refused(e5, tmp_path):
    _, _, data, _ = e5
    record = {"seed": 5, "episodes": 3, "scenarios": {"E5": {}}, "transitions": len(data.reward)}
    expected = {"seed": 5, "episodes": 3, "scenarios": ["E5"]}
    path = tmp_path / demos.DEMOS_FILE
    demos.save(path, data, record)
    back, rec = demos.load(path, expected, data.obs.shape[1], 4)
    assert rec == record
    for a, b in zip(back, data, strict=False):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(demos.DemosError, match="another run: seed"):
        demos.load(path, {**expected, "seed": 6}, data.obs.shape[1], 4)
    with pytest.raises(demos.DemosError, match="another run: scenarios"):
        demos.load(path, {**expected, "scenarios": ["E6"]}, data.obs.shape[1], 4)
    with pytest.raises(demos.DemosError, match="obs has shape"):
        demos.load(path, expected, data.obs.shape[1] + 1, 4)
    bad = data._replace(reward=np.where(np.arange(len(data.reward)) == 2, np.nan, data.reward))
    demos.save(path, bad, record)
    with pytest.raises(demos.DemosError, match="NaN"):
        demos.load(path, expected, data.obs.shape[1], 4)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(demos.DemosError, match="not a readable demonstrations file"):
        demos.load(path, expected, data.obs.shape[1], 4)


TINY = dict(
    algo="itd3", scenario="E0", steps=600, episodes=None, chunk=150, checkpoint_every=1, progress=False,
    agent={"learning_starts": 150, "hidden": [32, 32], "replay": {"capacity": 2048}},
    env={"max_steps": 60}, demo_episodes=2, demo_ratio=0.25,
)


def tiny(**changes) -> train.RunConfig:
    return train.RunConfig(**{**TINY, **changes})


def test_a_run_plans_its_demonstrations_once_and_resumes_exactly(tmp_path, monkeypatch):
    whole = train.run(tiny(), out=tmp_path / "whole")
    data, record = demos.load(whole / demos.DEMOS_FILE, {"seed": demos.DEMO_SEED_OFFSET, "episodes": 2,
                                                          "scenarios": ["E0"]}, 36, 4)
    assert record["transitions"] == len(data.reward) == 120  # two episodes cut at 60 steps
    first = train.run(tiny(steps=300), out=tmp_path / "split")
    monkeypatch.setattr(demos, "generate", lambda *a: pytest.fail("a resume planned its demonstrations"))
    train.run(tiny(), resume=first)

    def leaves(run):
        return [np.asarray(x) for x in jax.tree.leaves(train.checkpoint.load(run / "checkpoint.npz")[0])]

    assert all(np.array_equal(a, b) for a, b in zip(leaves(first), leaves(whole), strict=True))
    plain = train.run(tiny(demo_episodes=0, demo_ratio=0.0), out=tmp_path / "plain")
    assert not (plain / demos.DEMOS_FILE).exists()
    assert not all(np.array_equal(a, b) for a, b in zip(leaves(plain), leaves(whole), strict=True))


def test_demonstration_settings_are_validated():
    cases = [
        (dict(demo_episodes=0, demo_ratio=0.25), "'demo_episodes'.*need demo_episodes > 0"),
        (dict(demo_ratio=0.0), "'demo_ratio'.*at least one"),
        (dict(demo_ratio=1.0), "'demo_ratio'.*at least one"),
        (dict(demo_episodes=-1), "'demo_episodes'"),
        (dict(demo_scenarios="E9"), "'demo_scenarios'.*unknown scenario"),
        (dict(demo_scenarios="E5", env={"max_steps": 60, "lidar_rate": True}, scenario="E0"), None),
        (dict(agent={**TINY["agent"], "n_step": 3}), "n_step = 1"),
        (dict(demo_scenarios=3), "'demo_scenarios'"),
    ]
    for changes, match in cases:
        if match is None:
            assert tiny(**changes).demo_names == ["E5"]
            continue
        with pytest.raises(ConfigError, match=match):
            tiny(**changes)
    assert tiny(scenario="E0,E5,E5", n_envs=3).demo_names == ["E0", "E5"]
    assert tiny(demo_ratio=0.3).demo_batch == round(0.3 * tiny().agent_config().batch_size)
