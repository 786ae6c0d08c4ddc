"""Baseline policies: valid actions, the goal policy unchanged by its move to JAX, evaluation
like a learner's, the reactive policy's avoidance, the oracle's plans."""

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavpath import baselines, cli
from uavpath.agents import td3
from uavpath.experiments import evaluate, train
from uavpath.world import env as core
from uavpath.world import render
from uavpath.world.scenario import ObstacleGroup, Scenario

E4 = core.make_params("E4")


@functools.cache
def observations(n=200):
    """``n`` observations: half uniform in E4's observation space, half of real E4 resets."""
    low, high = core.observation_bounds(E4)
    rng = np.random.default_rng(0)
    uniform = rng.uniform(low, high, (n // 2, core.OBS_SIZE)).astype(np.float32)
    uniform[:, :14] = rng.random((n // 2, 14)) < 0.5  # hit flags are 0 or 1
    keys = jax.random.split(jax.random.PRNGKey(0), n - n // 2)
    real = jax.jit(jax.vmap(core.reset, in_axes=(0, None)))(keys, E4)[0]
    return np.concatenate([uniform, np.asarray(real)])


@pytest.mark.slow
@pytest.mark.parametrize("name", baselines.JITTABLE)
def test_policies_return_valid_actions_in_batch(name):
    policy = baselines.make(name, E4)
    obs = observations()
    actions = np.asarray(jax.jit(lambda p, o: p(o))(policy, obs))
    assert actions.shape == (len(obs), core.ACTION_SIZE) and actions.dtype == np.float32
    assert np.all(np.isfinite(actions)) and np.all(np.abs(actions) <= 1.0)
    np.testing.assert_allclose(np.asarray(policy(obs[0])), actions[0], rtol=1e-5, atol=1e-6)


def goal_numpy(params):
    """The goal policy as render.py wrote it in numpy before it moved to JAX (the reference)."""
    extent = np.asarray(params.world, np.float64)
    yaw_gain = float(params.yaw_gain)
    body = params.obs_frame == "body"

    def policy(obs):
        right, forward, up = obs[28:31] * extent
        angle = np.arctan2(right, forward) if body else float(obs[34]) * np.pi
        turn = np.clip(angle / yaw_gain, -1.0, 1.0)
        slow = np.clip(np.hypot(right, forward) / 40.0, 0.2, 1.0)
        ahead = max(np.cos(angle), 0.0) ** 2 * slow
        climb = np.clip(up / 10.0, -1.0, 1.0)
        return np.array([ahead, 0.0, climb, turn], np.float32)

    return policy


@pytest.mark.parametrize("frame", ["body", "world"])
def test_goal_policy_in_jax_acts_as_the_numpy_one(frame):
    params = core.make_params("E4", obs_frame=frame)
    obs = observations()  # any 36 numbers will do as input, whichever frame made them
    reference = np.stack([goal_numpy(params)(o) for o in obs])
    batched = np.asarray(baselines.make("goal", params)(jnp.asarray(obs)))
    np.testing.assert_allclose(batched, reference, atol=2e-5)
    numpy_face = render.jitted(baselines.make("goal", params))  # what render and show fly
    np.testing.assert_allclose(np.stack([numpy_face(o, None) for o in obs[:8]]), reference[:8], atol=2e-5)


def test_evaluate_policy_has_the_layout_of_evaluate_run_dir(tmp_path, monkeypatch, capsys):
    out = tmp_path / "goal.json"
    assert cli.main(["evaluate", "--policy", "goal", "--scenarios", "E1", "--episodes", "3",
                     "--seed", "2", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "goal (no training), evaluation seed 1000002" in printed and "| E1 |" in printed
    baseline = json.loads(out.read_text())
    # The same figures for an untrained learner through evaluate_run (a run folder's reader
    # replaced by a fresh agent, to spare the test a training run).
    cfg = train.RunConfig(algo="td3", scenario="E1", seed=2, agent={"hidden": [8]})
    agent = td3.init(jax.random.PRNGKey(0), cfg.agent_config(), core.OBS_SIZE, core.ACTION_SIZE)
    monkeypatch.setattr(evaluate, "load_run", lambda *_: (cfg, cfg.agent_config(), agent,
                                                              {"env_step": 0, "checkpoint": "last"}))
    learner = json.loads(json.dumps(evaluate.evaluate_run("run", ["E1"], episodes=3)))
    assert baseline.keys() == learner.keys()
    assert baseline["scenarios"]["E1"].keys() == learner["scenarios"]["E1"].keys()
    assert baseline["eval_seed"] == learner["eval_seed"] == 2 + evaluate.EVAL_SEED_OFFSET
    assert baseline["algo"] == "goal" and baseline["scenarios"]["E1"]["episodes"] == 3
    assert baseline["run"] is baseline["trained_on"] is baseline["env_steps_trained"] is None


def test_reactive_beats_goal_on_training_worlds():
    # E4 worlds of a training key (never a held-out one): the goal policy flies into what is
    # in the way, the reactive one goes round it.
    key = evaluate.scenario_key(3, "E4")
    sr = {name: evaluate.summarize(evaluate.rollout_episodes(baselines.make(name, E4), E4, key, 48))["SR"]
          for name in ("goal", "reactive")}
    assert sr["reactive"] >= sr["goal"] + 40.0, sr


def _facing_a_pillar(surface_ahead: float, speed: float):
    """An observation of E0-like worlds: one pillar ``surface_ahead`` m ahead, flying at it."""
    sc = Scenario("pillar", (ObstacleGroup("cylinder", 1, (5.0, 100.0)),))
    params = core.make_params(sc, lidar_sees_ground=False)
    _, state = core.reset(jax.random.PRNGKey(0), params)
    state = dataclasses.replace(
        state, pos=jnp.asarray([100.0, 200.0, 50.0]), vel=jnp.asarray([speed, 0.0, 0.0]),
        yaw=jnp.asarray(0.0), goal=jnp.asarray([380.0, 200.0, 50.0]),
        obstacle_xy=jnp.asarray([[100.0 + surface_ahead + 5.0, 200.0]]), obstacle_vel=jnp.zeros((1, 2)),
    )
    return params, core.observe(state, params)[0]


@pytest.mark.slow
def test_shield_hands_over_only_when_contact_is_close_ahead():
    # At 15 m/s the shield acts within 15 · 1.5 + 8 = 30.5 m of free reach.
    for ahead, acts in ((20.0, True), (29.0, True), (33.0, False), (45.0, False)):
        params, obs = _facing_a_pillar(ahead, 15.0)
        goal, reactive = baselines.make("goal", params), baselines.make("reactive", params)
        shielded = baselines.shield(goal, params)
        assert bool(shielded.takes_over(obs)) == acts, ahead
        want = reactive(obs) if acts else goal(obs)
        np.testing.assert_array_equal(np.asarray(shielded(obs)), np.asarray(want))
    params, obs = _facing_a_pillar(20.0, 0.5)  # hovering: nothing to brake for
    assert not bool(baselines.shield(baselines.make("goal", params), params).takes_over(obs))


def test_shield_lets_the_straight_line_policy_go_round_obstacles():
    key = evaluate.scenario_key(3, "E4")  # a training key
    goal = baselines.make("goal", E4)
    sr = {name: evaluate.summarize(evaluate.rollout_episodes(p, E4, key, 48))["SR"]
          for name, p in (("goal", goal), ("shielded", baselines.shield(goal, E4)))}
    assert sr["shielded"] >= sr["goal"] + 30.0, sr


def test_cli_shield_needs_a_learned_policy(capsys):
    assert cli.main(["evaluate", "--policy", "goal", "--shield", "--episodes", "2"]) == 2
    assert "--shield protects a learned policy: give RUN_DIR or --policy best" in capsys.readouterr().err


def flown_points(plan, params, dt=0.05):
    """The plan sampled every ``dt`` seconds: times (S,) and points (S, 3)."""
    t = np.arange(0.0, plan.times[-1] + dt, dt)
    return t, np.stack([np.interp(t, plan.times, plan.points[:, k]) for k in range(3)], axis=-1)


@pytest.mark.slow
@pytest.mark.parametrize("scenario, seed", [("E4", 0), ("E4", 1), ("E8", 0), ("E8", 1)])
def test_oracle_plan_keeps_its_margin_from_every_obstacle(scenario, seed):
    params = core.make_params(scenario)
    _, state = jax.jit(core.reset)(jax.random.PRNGKey(seed), params)
    plan = baselines.plan(jax.device_get(params), jax.device_get(state))
    assert plan.found
    np.testing.assert_allclose(plan.points[0], state.pos, atol=1e-4)
    np.testing.assert_allclose(plan.points[-1], state.goal, atol=1e-4)
    # Brute force: the environment's own 3-D clearance at every sample, obstacles where the
    # environment moves them by then.
    t, points = flown_points(plan, params)

    @jax.jit
    def clearance(t, points):
        xy = core.obstacle_track(state.obstacle_xy, state.obstacle_vel, t, params)[0]
        at = lambda p, o: core.clearance(dataclasses.replace(state, pos=p, obstacle_xy=o), params)  # noqa: E731
        return jax.vmap(at)(points, xy)

    clearance = clearance(jnp.asarray(t, jnp.float32), jnp.asarray(points, jnp.float32))
    assert float(clearance.min()) >= baselines.MARGIN - 1e-3, clearance.min()
    walls = np.minimum(points[:, :2], np.asarray(params.world)[:2] - points[:, :2]).min()
    assert walls >= baselines.MARGIN - 1e-3


def test_oracle_reaches_the_goal_in_a_simple_world():
    params = core.make_params("E2")
    acc = evaluate.oracle_episodes(params, evaluate.scenario_key(0, "E2"), 2)
    assert acc["success"].all(), acc
    assert (acc["min_clearance"] > 0.5).all()
