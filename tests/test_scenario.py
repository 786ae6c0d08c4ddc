"""Scenario presets (section V-B) and validation of user scenario files."""

from __future__ import annotations

import textwrap

import pytest

from uavpath.validate import ConfigError
from uavpath.world import catalog, scenario
from uavpath.world.config import EnvConfig
from uavpath.world.scenario import PRESETS

GOOD = """
name = "mine"
[[obstacles]]
kind = "cylinder"
count = 3
radius = 10.0
height = 60.0
[[obstacles]]
kind = "box"
count = 2
size = [20.0, 30.0, 40.0]
[motion]
fraction = 0.5
speed = 10.0
direction = "+x"
[env]
lidar_range = 80.0
"""


def write(tmp_path, text: str):
    path = tmp_path / "scenario.toml"
    path.write_text(textwrap.dedent(text))
    return path


# --- presets ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name, cylinders, boxes, fraction, speed",
    [
        ("E1", 5, 0, 0.0, 0.0),
        ("E2", 5, 5, 0.0, 0.0),
        ("E3", 10, 5, 0.0, 0.0),
        ("E4", 10, 10, 0.0, 0.0),
        ("E5", 5, 5, 0.5, 10.0),
        ("E6", 5, 5, 0.5, 20.0),
        ("E7", 5, 5, 1.0, 10.0),
        ("E8", 5, 5, 1.0, 20.0),
    ],
)
def test_presets_follow_section_v_b(name, cylinders, boxes, fraction, speed):
    sc = PRESETS[name]
    assert (sc.n_cylinders, sc.n_boxes) == (cylinders, boxes)
    assert (sc.motion.fraction, sc.motion.speed, sc.motion.direction) == (fraction, speed, "-y")
    assert sc.n_moving == round(fraction * (cylinders + boxes))


def test_preset_sizes():
    sizes = {g.size for g in PRESETS["E4"].obstacles}
    assert sizes == {(15.0, 100.0), (15.0, 50.0), (30.0, 30.0, 50.0), (50.0, 30.0, 30.0)}
    assert {g.size for g in PRESETS["E3"].obstacles} == {(15.0, 100.0), (15.0, 50.0), (50.0, 30.0, 50.0)}


def test_get_resolves_names_paths_and_rejects_unknown(tmp_path):
    assert catalog.get("e3") is PRESETS["E3"]
    assert catalog.get(write(tmp_path, GOOD)).name == "mine"
    with pytest.raises(ValueError, match="unknown scenario 'E99'"):
        catalog.get("E99")


def test_good_file_loads_and_round_trips(tmp_path):
    import tomli_w

    sc = catalog.load(write(tmp_path, GOOD))
    assert sc.n_obstacles == 5 and sc.n_moving == 2 and sc.motion.direction == "+x"
    assert sc.env.lidar_range == 80.0
    again = tmp_path / "again.toml"
    again.write_text(tomli_w.dumps(scenario.to_dict(sc)))
    assert catalog.load(again) == sc


# --- one test per kind of bad input -------------------------------------------------------
def expect_error(tmp_path, text: str, field: str):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        catalog.load(path)
    assert err.value.field == field
    assert str(path) in str(err.value) and f"'{field}'" in str(err.value)
    return err.value


def test_unknown_top_level_key(tmp_path):
    expect_error(tmp_path, "colour = 'red'\n" + GOOD, "colour")


def test_unknown_obstacle_key(tmp_path):
    text = GOOD.replace("radius = 10.0", "radius = 10.0\nradious = 3.0")
    expect_error(tmp_path, text, "obstacles[0].radious")


def test_unknown_motion_key(tmp_path):
    expect_error(tmp_path, GOOD.replace("speed = 10.0", "sped = 10.0"), "motion.sped")


def test_unknown_env_key(tmp_path):
    expect_error(tmp_path, GOOD.replace("lidar_range = 80.0", "lidar_rnage = 80.0"), "env.lidar_rnage")


def test_negative_size(tmp_path):
    expect_error(tmp_path, GOOD.replace("radius = 10.0", "radius = -10.0"), "obstacles[0].radius")
    expect_error(tmp_path, GOOD.replace("[20.0, 30.0, 40.0]", "[20.0, -30.0, 40.0]"), "obstacles[1].size")


def test_negative_count(tmp_path):
    expect_error(tmp_path, GOOD.replace("count = 3", "count = -3"), "obstacles[0].count")


def test_unknown_kind(tmp_path):
    expect_error(tmp_path, GOOD.replace('kind = "cylinder"', 'kind = "pyramid"'), "obstacles[0].kind")


def test_box_needs_three_sizes(tmp_path):
    expect_error(tmp_path, GOOD.replace("[20.0, 30.0, 40.0]", "[20.0, 30.0]"), "obstacles[1].size")


def test_wrong_type(tmp_path):
    expect_error(tmp_path, GOOD.replace("radius = 10.0", 'radius = "ten"'), "obstacles[0].radius")
    expect_error(tmp_path, GOOD.replace("lidar_range = 80.0", "lidar_range = true"), "env.lidar_range")


def test_count_that_cannot_be_placed_by_area(tmp_path):
    text = GOOD.replace("count = 3", "count = 200")
    err = expect_error(tmp_path, text, "obstacles")
    assert "cannot be placed" in str(err)


def test_count_that_the_sampler_cannot_place(tmp_path):
    # Under the area bound (45 % of the free floor), yet random sequential placement jams.
    text = """
    [[obstacles]]
    kind = "box"
    count = 45
    size = [34.0, 34.0, 30.0]
    """
    err = expect_error(tmp_path, text, "obstacles")
    assert "sampled layouts" in str(err)


def test_speed_out_of_range(tmp_path):
    expect_error(tmp_path, GOOD.replace("speed = 10.0", "speed = 90.0"), "motion.speed")
    expect_error(tmp_path, GOOD.replace("speed = 10.0", "speed = -1.0"), "motion.speed")


def test_fraction_out_of_range(tmp_path):
    expect_error(tmp_path, GOOD.replace("fraction = 0.5", "fraction = 1.5"), "motion.fraction")


def test_bad_direction(tmp_path):
    expect_error(tmp_path, GOOD.replace('"+x"', '"up"'), "motion.direction")


def test_obstacle_taller_than_world(tmp_path):
    expect_error(tmp_path, GOOD.replace("height = 60.0", "height = 160.0"), "obstacles[0].height")


def test_bad_env_value(tmp_path):
    expect_error(tmp_path, GOOD.replace("lidar_range = 80.0", "lidar_range = -5.0"), "env.lidar_range")
    expect_error(tmp_path, GOOD.replace("lidar_range = 80.0", 'reward = "sparse"'), "env.reward")


def test_not_toml(tmp_path):
    expect_error(tmp_path, "this is = = not toml", "<file>")


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        catalog.load(tmp_path / "nope.toml")


def test_env_config_validates_in_python():
    with pytest.raises(ConfigError, match="'flight_band'"):
        EnvConfig(flight_band=(50.0, 30.0))
    with pytest.raises(ConfigError, match="'goal_region'"):
        EnvConfig(goal_region=((350.0, 390.0), (350.0, 390.0), (10.0, 70.0)))
    with pytest.raises(ConfigError, match="'mass'"):
        EnvConfig(mass=float("nan"))
