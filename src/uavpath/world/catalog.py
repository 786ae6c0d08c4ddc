"""Scenarios by name or file: the presets E0-E8 and TOML files, validated on load.

A file is checked in two steps: :mod:`uavpath.world.scenario` checks its structure and
numbers, then the layout sampler must place its obstacles in every one of 64 sampled layouts.
"""

from __future__ import annotations

from pathlib import Path

from uavpath.validate import ConfigError, read_toml
from uavpath.world import scenario as scenario_lib
from uavpath.world.layout import check_placeable
from uavpath.world.params import from_scenario
from uavpath.world.scenario import PRESETS, Scenario


def get(name_or_path: str | Path | Scenario) -> Scenario:
    """A preset by name (``"E1"`` … ``"E8"``, ``"E0"``), a TOML file by path, or a Scenario."""
    if isinstance(name_or_path, Scenario):
        return name_or_path
    key = str(name_or_path)
    if key.upper() in PRESETS:
        return PRESETS[key.upper()]
    path = Path(key)
    if path.suffix == ".toml" or path.exists():
        return load(path)
    raise ValueError(
        f"unknown scenario {key!r}: use one of {', '.join(sorted(PRESETS))} or a .toml file"
    )


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; errors name the field and the file."""
    path = Path(path)
    source = str(path)
    data = read_toml(path)
    scenario = scenario_lib.from_dict(data, source=source, default_name=path.stem)
    _check_sampled_layouts(scenario, source)
    return scenario


def _check_sampled_layouts(scenario: Scenario, source: str | None, trials: int = 64) -> None:
    """Refuse a scenario whose obstacles the layout sampler cannot always place."""
    if scenario.n_obstacles == 0:
        return
    placed = check_placeable(from_scenario(scenario), trials=trials)
    if placed < 1.0:
        raise ConfigError(
            "obstacles",
            f"could be placed without overlap in only {placed:.0%} of {trials} sampled layouts; "
            "use fewer or smaller obstacles, or a smaller env.obstacle_gap",
            source,
        )
