"""The ``seen`` baseline: the oracle's planner around the obstacles the LIDAR has hit."""

import dataclasses
import json

import jax
import numpy as np
import pytest

from uavpath import baselines, cli
from uavpath.baselines import seen
from uavpath.experiments import evaluate, rollout
from uavpath.world import env as core
from uavpath.world.layout import PARK

E2 = core.make_params("E2")
HOST = jax.device_get(E2)
NO_HITS = np.full(14, -1)


def reset(key=0, params=E2):
    return jax.device_get(jax.jit(core.reset)(jax.random.PRNGKey(key), params)[1])


@pytest.mark.parametrize("scenario", ["E4", "E8"])
def test_with_every_obstacle_seen_it_plans_as_the_oracle(scenario):
    params = jax.device_get(core.make_params(scenario))
    state = reset(1, core.make_params(scenario))
    everything = np.arange(state.obstacle_xy.shape[0])  # 10 obstacles: fewer than the rays
    half = len(everything) // 2
    memory = seen.start(params, state, np.pad(everything[:half], (0, 14 - half), constant_values=-1))
    later = np.pad(everything[half:], (0, 14 - len(everything) + half), constant_values=-1)
    memory = seen.remember(memory, params, state, later)  # the rest: a replan from the same state
    want = baselines.plan(params, state)
    assert memory.known.all() and memory.plans == 2
    np.testing.assert_array_equal(memory.plan.times, want.times)
    np.testing.assert_array_equal(memory.plan.points, want.points)


def blocked_world():
    """An E2 reset with cylinder 0 (15 m across, 100 m tall) halfway between start and goal and
    every other obstacle parked: the straight line runs through it."""
    state = reset()
    xy = np.full_like(state.obstacle_xy, PARK)
    xy[0] = (state.pos[:2] + state.goal[:2]) / 2
    return dataclasses.replace(state, obstacle_xy=xy)


def gap_to_cylinder(plan, centre, n=2000):
    """Least horizontal distance (m) from the plan's path to ``centre``, sampled in time."""
    t = np.linspace(plan.times[0], plan.times[-1], n)
    xy = np.stack([np.interp(t, plan.times, plan.points[:, k]) for k in range(2)], axis=-1)
    return np.hypot(*(xy - centre).T).min()


def test_an_obstacle_no_ray_has_hit_is_flown_through():
    state = blocked_world()
    radius, centre = float(HOST.cyl_radius[0]), state.obstacle_xy[0]
    oracle = baselines.plan(HOST, state)
    assert gap_to_cylinder(oracle, centre) >= radius + baselines.MARGIN - 1e-6  # it matters
    blind = seen.start(HOST, state, NO_HITS)
    assert not blind.known.any()
    assert len(blind.plan.points) == 2 and gap_to_cylinder(blind.plan, centre) < radius  # straight
    hit = NO_HITS.copy()
    hit[3] = 0  # the forward ray returns from cylinder 0
    told = seen.remember(blind, HOST, state, hit)
    assert told.plans == 2 and told.known[0] and told.known.sum() == 1
    np.testing.assert_array_equal(told.plan.points, oracle.points)


def test_the_known_set_only_grows_and_only_growth_replans():
    state = blocked_world()
    hit = NO_HITS.copy()
    hit[[2, 3]] = 0
    memory = seen.start(HOST, state, hit)
    assert memory.plans == 1 and memory.known.sum() == 1
    for rays in (NO_HITS, hit):  # nothing new: the very same memory, no replan
        assert seen.remember(memory, HOST, state, rays) is memory
    hit[5] = 6
    later = dataclasses.replace(state, pos=state.pos + 1.0, time=state.time + 4)
    grown = seen.remember(memory, HOST, later, hit)
    assert grown.plans == 2 and np.flatnonzero(grown.known).tolist() == [0, 6]
    # The new plan starts where and when the UAV is (the times count from the reset).
    np.testing.assert_allclose(grown.plan.points[0], later.pos, atol=1e-9)
    assert grown.plan.times[0] == 4 * float(HOST.control_dt)


def test_a_flight_replans_exactly_when_a_ray_first_hits_an_obstacle(monkeypatch):
    # Every ray answer the flight reads, and every plan it makes (time, known set).
    answers, plans = [], []
    hits_one, plan = rollout._hits_one, baselines.plan

    def read_rays(state, params):
        answers.append(np.asarray(hits_one(state, params)))
        return answers[-1]

    def make_plan(params, state, known=None):
        plans.append((int(state.time), known.copy()))
        return plan(params, state, known)

    monkeypatch.setattr(rollout, "_hits_one", read_rays)
    monkeypatch.setattr(baselines, "plan", make_plan)
    keys, k_act = rollout.episode_keys(evaluate.scenario_key(0, "E2"), 1)
    flight = list(rollout.oracle_flight(E2, HOST, keys[0], k_act, "seen"))
    assert len(answers) == len(flight)  # at the reset and after every step but the last
    for (obs, *_), rays in zip(flight, answers, strict=True):  # a named obstacle is a LIDAR return
        assert (obs[:14][rays >= 0] == 1.0).all()
    known, want = np.zeros(E2.n_obstacles, bool), []
    for step, rays in enumerate(answers):
        grown = known.copy()
        grown[rays[rays >= 0]] = True
        if step == 0 or (grown != known).any():
            want.append((step, grown))
        known = grown
    assert len(want) >= 3, "the episode should see obstacles one after another"
    assert [s for s, _ in plans] == [s for s, _ in want]
    for (_, got), (_, expected) in zip(plans, want, strict=True):
        np.testing.assert_array_equal(got, expected)
    assert flight[-1][-1]["success"][0]


def test_cli_seen_writes_the_oracles_json_layout(tmp_path):
    out = {}
    for name in ("oracle", "seen"):
        path = tmp_path / f"{name}.json"
        assert cli.main(["evaluate", "--policy", name, "--scenarios", "E2", "--episodes", "2",
                         "--json", str(path)]) == 0
        out[name] = json.loads(path.read_text())
    assert out["seen"]["algo"] == "seen"
    assert out["seen"].keys() == out["oracle"].keys()
    assert out["seen"]["scenarios"]["E2"].keys() == out["oracle"]["scenarios"]["E2"].keys()
    assert out["seen"]["scenarios"]["E2"]["episodes"] == 2
    assert out["seen"]["eval_seed"] == out["oracle"]["eval_seed"]


def test_an_unknown_planner_is_refused():
    keys, k_act = rollout.episode_keys(evaluate.scenario_key(0, "E2"), 1)
    with pytest.raises(ValueError, match="unknown planner 'lidar'"):
        next(rollout.oracle_flight(E2, HOST, keys[0], k_act, "lidar"))
