"""DAgger (`[agent] distill_steps`, `[run] teacher`): the distillation loss by hand, a student
that learns its teacher's actions, the refusals, and a tiny `uavpath train --teacher`."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import test_files_links

from uavpath import cli
from uavpath.agents import functional, ppo
from uavpath.experiments import teacher as teachers
from uavpath.experiments import train
from uavpath.validate import ConfigError


def test_the_distillation_loss_by_hand():
    # μ(x) = tanh(x W1 + b1) W2 + b2 with one hidden unit; two samples, two action values.
    params = {"actor": [{"w": jnp.array([[1.0], [2.0]]), "b": jnp.array([0.5])},
                        {"w": jnp.array([[1.0, -2.0]]), "b": jnp.array([0.0, 1.0])}],
              "log_std": jnp.array([0.0, -1.0])}
    x = jnp.array([[0.0, 0.0], [1.0, -1.0]])
    label = jnp.array([[0.5, 0.0], [-1.0, 1.0]])
    h = np.tanh([0.5, 1.0 - 2.0 + 0.5])
    mean = np.stack([h, 1.0 - 2.0 * h], axis=-1)
    want = np.mean((mean - np.asarray(label)) ** 2) + np.mean((np.array([0.0, -1.0]) + 0.5) ** 2)
    got = ppo.distill_loss(params, x, label, jnp.array([-0.5, -0.5]))
    np.testing.assert_allclose(got, want, rtol=1e-6)


def drift_env() -> functional.FunctionalEnv:
    """A point in [−1, 1]² that the action pushes (s' = clip(s + 0.2 a)), 20-step episodes
    from uniform starts, reward −|s|²; the observation is s, the privileged state s²."""

    def reset(key, params):
        s = jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0)
        return s, (s, jnp.zeros((), jnp.int32))

    def rows(state, params):
        return jnp.square(state[0])

    def step(key, state, action, params):
        s, t = state
        s, t = jnp.clip(s + 0.2 * action[:2], -1.0, 1.0), t + 1
        ended = t >= 20
        obs_reset, state_reset = reset(key, params)
        new = jax.tree.map(lambda a, b: jnp.where(ended, a, b), state_reset, (s, t))
        info = {"final_obs": s, "privileged": rows((s, t), params)}
        return (jnp.where(ended, obs_reset, s), new, -jnp.sum(s * s), jnp.zeros((), bool), ended, info)

    return functional.FunctionalEnv(params=None, reset=reset, step=step, obs_size=2, action_size=2,
                                    privileged_size=2, privileged=rows)


def random_teacher(seed: int = 1) -> ppo.TrainState:
    """A ppo agent reading s and s² whose actions span [−1, 1] (output layer ×300), log σ = −1."""
    t = ppo.init(jax.random.PRNGKey(seed), ppo.PPOConfig(hidden=(16,)), 4, 2)
    actor = [t.params["actor"][0], jax.tree.map(lambda w: 300 * w, t.params["actor"][1])]
    return dataclasses.replace(t, params={**t.params, "actor": actor, "log_std": jnp.full(2, -1.0)})


def test_the_student_approaches_its_teachers_actions_then_ppo_takes_over():
    """30 DAgger iterations (3840 steps) bring the student's greedy actions on fresh states to
    a fifth of their first distance from the teacher's, and its log σ to the teacher's; from
    distill_steps on the iterations are PPO's."""
    environment, teacher = drift_env(), random_teacher()
    config = ppo.PPOConfig(num_steps=16, num_minibatches=2, update_epochs=10, learning_rate=1e-2,
                           hidden=(32,), distill_steps=40 * 16 * 8)
    s = jax.random.uniform(jax.random.PRNGKey(9), (512, 2), minval=-1.0, maxval=1.0)
    want = ppo.act(teacher, jnp.concatenate([s, s * s], axis=-1), None, False)

    def error(carry):
        return float(jnp.mean(jnp.square(ppo.act(carry.agent, s, None, False) - want)))

    carry = ppo.init_carry(environment, config, 0, 8)
    # Let the normaliser see the states first, so the first distance is the untrained actor's.
    carry = carry._replace(agent=dataclasses.replace(carry.agent, obs_stats=ppo.update_stats(
        carry.agent.obs_stats, s)))
    before = error(carry)
    carry, first = ppo.train_chunk(environment, config, carry, 30 * 16, teacher=teacher)
    after = error(carry)
    assert np.isfinite(first["distill_loss"]).all() and np.isnan(first["policy_loss"]).all()
    assert first["distill_loss"][-1] < 0.3 * first["distill_loss"][0]
    assert after < 0.2 * before and before > 0.1, (before, after)
    np.testing.assert_allclose(carry.agent.params["log_std"], [-1.0, -1.0], atol=0.15)
    _, second = ppo.train_chunk(environment, config, carry, 20 * 16, teacher=teacher)
    assert np.isfinite(second["distill_loss"][:10]).all() and np.isnan(second["distill_loss"][10:]).all()
    assert np.isnan(second["policy_loss"][:10]).all() and np.isfinite(second["policy_loss"][10:]).all()
    assert np.isfinite(second["value_loss"]).all()  # the critic learns in both phases
    with pytest.raises(ValueError, match="needs a teacher"):
        ppo.train_chunk(environment, config, carry, 16)
    wrong = ppo.init(jax.random.PRNGKey(0), ppo.PPOConfig(hidden=(16,)), 2, 2)
    with pytest.raises(ValueError, match="reads 2 values"):
        ppo.train_chunk(environment, config, carry, 16, teacher=wrong)


RUN = dict(algo="ppo", scenario="E0", steps=80, episodes=None, n_envs=2, chunk=40, progress=False,
           agent={"num_steps": 20, "num_minibatches": 2, "update_epochs": 1, "hidden": [8]})


def run_config(env: dict, **changes) -> train.RunConfig:
    return train.RunConfig(**{**RUN, "env": {"max_steps": 30, **env}, **changes})


def test_a_teacher_and_distill_steps_go_together():
    with pytest.raises(ConfigError, match="teacher.*go together"):
        run_config({"critic_obstacles": 2}, teacher="somewhere")
    with pytest.raises(ConfigError, match="teacher.*go together"):
        run_config({"critic_obstacles": 2}, agent={**RUN["agent"], "distill_steps": 80})
    with pytest.raises(ConfigError, match="teacher.*go together"):
        train.RunConfig(algo="sac", scenario="E0", steps=100, episodes=None, teacher="somewhere")
    with pytest.raises(ConfigError, match="distill_steps"):
        ppo.PPOConfig(distill_steps=-1)


@pytest.mark.parametrize("student, teacher, message", [
    ({}, dict(algo="sac", agent={}, env={"obs_obstacles": 2}), "is a sac run"),
    ({}, dict(env={}), "without \\[env\\] obs_obstacles"),
    ({}, dict(scenario="E1", env={"obs_obstacles": 2}), "trained on E1, the student trains on E0"),
    ({"obs_obstacles": 2}, dict(env={"obs_obstacles": 2}), "obs_obstacles must be 0"),
    ({"critic_obstacles": 3}, dict(env={"obs_obstacles": 2}), "critic_obstacles = 2"),
    ({}, dict(env={"obs_obstacles": 2, "lidar_rate": True}), "differs from the student's in lidar_rate"),
])
def test_a_teacher_that_does_not_fit_is_refused_in_one_line(student, teacher, message):
    s = run_config({"critic_obstacles": 2, **student}, agent={**RUN["agent"], "distill_steps": 80},
                   teacher="t")
    t = run_config(teacher["env"], **{k: v for k, v in teacher.items() if k != "env"})
    with pytest.raises(ConfigError, match=message) as info:
        teachers.check(s, t, "TEACHER")
    assert "\n" not in str(info.value) and "TEACHER" in str(info.value)
    good = run_config({"critic_obstacles": 2}, agent={**RUN["agent"], "distill_steps": 80}, teacher="t")
    assert teachers.check(good, run_config({"obs_obstacles": 2, "critic_obstacles": 1}), "t") == 2


def test_uavpath_train_with_a_teacher(tmp_path, capsys):
    """A teacher (ppo, obs_obstacles = 2) and a student distilled for its first chunk, then
    PPO; teacher.json holds the teacher's SHA-256, and a resume with another teacher is
    refused before anything is written."""
    first = train.run(run_config({"obs_obstacles": 2}), out=tmp_path / "teacher")
    other = train.run(run_config({"obs_obstacles": 2}, seed=1), out=tmp_path / "other")
    config = tmp_path / "student.toml"
    config.write_text('[run]\nalgo = "ppo"\nscenario = "E0"\nsteps = 160\nn_envs = 2\nchunk = 40\n'
                      '[agent]\nnum_steps = 20\nnum_minibatches = 2\nupdate_epochs = 1\nhidden = [8]\n'
                      'distill_steps = 80\n[env]\nmax_steps = 30\ncritic_obstacles = 2\n')
    student = tmp_path / "student"
    assert cli.main(["train", "--config", str(config), "--teacher", str(first), "--out", str(student),
                     "--no-progress"]) == 0
    record = json.loads((student / teachers.TEACHER_FILE).read_text())
    assert record["sha256"] == hashlib.sha256((first / "checkpoint.npz").read_bytes()).hexdigest()
    assert record["run_dir"] == str(first.resolve()) and record["obs_obstacles"] == 2
    test_files_links.only_owned(student)
    rows = [json.loads(line) for line in (student / "metrics.jsonl").read_text().splitlines()]
    assert [r["env_step"] for r in rows] == [80, 160]
    assert rows[0]["distill_loss"] is not None and rows[0]["policy_loss"] is None
    assert rows[1]["distill_loss"] is None and rows[1]["policy_loss"] is not None
    before = {p: p.read_bytes() for p in Path(student).rglob("*") if p.is_file()}
    capsys.readouterr()
    assert cli.main(["train", "--resume", str(student), "--teacher", str(other), "--steps", "240",
                     "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "not those the run was distilled from" in err and len(err.strip().splitlines()) == 1
    assert {p: p.read_bytes() for p in Path(student).rglob("*") if p.is_file()} == before
    record_text = (student / teachers.TEACHER_FILE).read_text()
    for damaged, says in (("[1, 2]", "must hold a JSON object, got list"), ("3", "got int"),
                          ('"text"', "got str"), ('{"run_dir": "x"}', "lacks the field 'file'"),
                          (record_text.replace('"sha256": "', '"sha256": ["'), "not valid JSON"),
                          (json.dumps({**record, "sha256": 5}), "field 'sha256' must be a string")):
        (student / teachers.TEACHER_FILE).write_text(damaged)  # a teacher record damaged by hand
        before = {p: p.read_bytes() for p in Path(student).rglob("*") if p.is_file()}
        assert cli.main(["train", "--resume", str(student), "--teacher", str(first), "--steps", "240",
                         "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert f"{teachers.TEACHER_FILE}: " in err and says in err and len(err.strip().splitlines()) == 1, err
        assert {p: p.read_bytes() for p in Path(student).rglob("*") if p.is_file()} == before
    assert cli.main(["train", "--config", str(config), "--out", str(tmp_path / "no-teacher"),
                     "--no-progress"]) == 2
    assert "go together" in capsys.readouterr().err


def test_the_dagger_presets():
    root = Path(__file__).resolve().parents[1] / "research" / "presets"
    plain, teacher, dagger = (train.RunConfig.from_toml(root / f"{n}.toml")
                              for n in ("ppo", "ppo-teacher", "ppo-dagger"))
    assert teachers.check(dagger, teacher, "T") == 4 and dagger.agent_config().distill_steps > 0
    assert dataclasses.replace(teacher, env=plain.env) == plain


def test_the_dagger_preset_distils_from_the_committed_teacher(monkeypatch):
    # ppo-dagger.toml's default teacher is results/best/ppo-teacher-s1 (its selected.npz is
    # committed): it loads, fits the student's world, and its weights are the recorded ones.
    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)
    student = train.RunConfig.from_toml("research/presets/ppo-dagger.toml")
    assert student.teacher == "results/best/ppo-teacher-s1"
    found = teachers.load(student)
    assert found.record["file"] == "selected.npz" and found.record["obs_obstacles"] == 4
    assert found.record["sha256"].startswith("ae36bf8c")
    recorded = json.loads((root / "results/best/ppo-dagger-s1/teacher.json").read_text())
    assert recorded["sha256"] == found.record["sha256"]
