"""Named training presets, shipped as package data: ``uavpath train --preset NAME``.

Each preset is a TOML file of this folder in the ``--config`` format (``[run]``, ``[agent]``,
``[env]``) with a ``[preset]`` table whose ``summary`` is the one line ``uavpath presets``
prints. Two kinds:

* the paper's algorithms under its protocol (section V-C, Table 1): ``ddpg``, ``td3``, ``sac``,
  ``itd3`` and the two ablations of I-TD3 (``td3-per``, ``td3-mean``), plus ``itd3-rank`` (eq. 11
  read literally), each trained on E1 for 2000 episodes with Table 1's constants;
* the recipes trained on all eight scenarios: ``ppo-dagger``, the recommended one, that of the
  agent shipped in the package (``--policy best``), distilled from a run of ``ppo-teacher``
  (``--teacher RUN_DIR``); and ``sac-mixture``, the best off-policy recipe.

The benchmark files ship here too, in ``benchmarks/`` (``uavpath benchmark NAME``,
:func:`benchmark_path`): ``paper``, the paper's protocol at ten seeds, and ``smoke``, every part
of the pipeline in about a minute. In a clone, ``benchmarks/paper.toml`` and
``benchmarks/smoke.toml`` are links to them.
"""

from __future__ import annotations

from pathlib import Path

from uavpath.validate import ConfigError, read_toml

DIR = Path(__file__).resolve().parent
RECOMMENDED = "ppo-dagger"
RECIPES = ("ppo-dagger", "ppo-teacher", "sac-mixture")  # the presets not of the paper


def names() -> list[str]:
    """The presets, the recommended one first, then the paper's in alphabetical order."""
    found = sorted(p.stem for p in DIR.glob("*.toml"))
    return [RECOMMENDED, *(n for n in found if n != RECOMMENDED)]


def path(name: str) -> Path:
    """The TOML file of preset ``name``; a ``ConfigError`` naming the presets if there is none."""
    if name not in names():
        raise ConfigError("preset", f"unknown preset {name!r} (known: {', '.join(names())})")
    return DIR / f"{name}.toml"


def summary(name: str) -> str:
    """The one-line description of preset ``name`` (its ``[preset]`` table's ``summary``)."""
    table = read_toml(path(name)).get("preset", {})
    text = table.get("summary") if isinstance(table, dict) else None
    if not isinstance(text, str):
        raise ConfigError("preset.summary", "missing: every preset says in one line what it trains",
                          str(path(name)))
    return text


BENCHMARKS = DIR / "benchmarks"


def benchmark_names() -> list[str]:
    """The benchmark files shipped in the package (``uavpath benchmark NAME``)."""
    return sorted(p.stem for p in BENCHMARKS.glob("*.toml"))


def benchmark_path(name: str) -> Path:
    """The TOML file of shipped benchmark ``name``; a ``ConfigError`` naming them if there is none."""
    if name not in benchmark_names():
        shipped = ", ".join(benchmark_names())
        raise ConfigError("benchmark", f"unknown benchmark {name!r} (shipped: {shipped}; or give the path "
                          "of a benchmark TOML file)")
    return BENCHMARKS / f"{name}.toml"
