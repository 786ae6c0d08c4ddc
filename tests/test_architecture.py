"""The package's rooms and their one-way arrows (docs/architecture.md), read from the source.

Every import counts, at module level, inside functions and under ``TYPE_CHECKING`` alike.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
BASE = {"uavpath.validate", "uavpath.files"}


def modules() -> dict[str, Path]:
    out = {}
    for path in sorted((SRC / "uavpath").rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def imports(path: Path, known: set[str]) -> set[str]:
    """The uavpath modules that ``path`` imports (a name imported from a package counts as
    the package, a submodule as itself)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in known else node.module
                     for a in node.names]
        else:
            continue
        found |= {n for n in names if n.split(".")[0] == "uavpath"}
    return found


def room(module: str) -> str:
    if module in BASE:
        return "base"
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "root"


# Which rooms each room may import. agents may reach the world only through the
# functional-env description (checked below).
ALLOWED = {
    "base": {"base"},
    "world": {"base", "world"},
    "baselines": {"base", "world", "baselines"},
    "agents": {"base", "agents", "world"},
    "experiments": {"base", "world", "baselines", "agents", "experiments"},
    "cli": {"base", "world", "baselines", "agents", "experiments", "root", "cli"},
    "root": {"base", "world", "experiments"},  # experiments only inside load_policy
}


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {m: imports(p, known) - {m} for m, p in mods.items()}


def upward(edges: dict[str, set[str]]) -> list[str]:
    bad = []
    for mod, targets in edges.items():
        for t in sorted(targets):
            r, rt = room(mod), room(t)
            if rt not in ALLOWED[r]:
                bad.append(f"{mod} -> {t} ({r} may not import {rt})")
            elif r == "agents" and rt == "world" and mod != "uavpath.agents.functional":
                bad.append(f"{mod} -> {t} (agents reach the world only through agents.functional)")
    return bad


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle's members, by Tarjan's strongly connected components."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_every_module_lives_in_a_room():
    rooms = {room(m) for m in modules()}
    assert rooms <= set(ALLOWED), rooms - set(ALLOWED)
    assert {"world", "baselines", "agents", "experiments", "cli"} <= rooms


def test_no_upward_imports():
    assert upward(graph()) == []


def test_no_import_cycles():
    assert cycles(graph()) == []


@pytest.mark.parametrize(
    "mod, extra, expect",
    [
        ("uavpath.world.env", "uavpath.experiments.train", "world may not import experiments"),
        ("uavpath.agents.td3", "uavpath.world.env", "only through agents.functional"),
        ("uavpath.agents.loop", "uavpath.experiments.rundir", "agents may not import experiments"),
        ("uavpath.world.render", "uavpath.baselines", "world may not import baselines"),
        ("uavpath.baselines", "uavpath.experiments.rollout", "baselines may not import experiments"),
        ("uavpath.agents.td3", "uavpath.baselines", "agents may not import baselines"),
    ],
)
def test_the_check_catches_an_upward_import(mod, extra, expect):
    edges = graph()
    edges[mod] = edges[mod] | {extra}
    assert any(expect in line for line in upward(edges))


def test_the_check_catches_a_cycle_even_inside_a_function(tmp_path):
    # Today's edges plus a function-level import from the LIDAR back to the core.
    lidar = tmp_path / "lidar.py"
    lidar.write_text("def f():\n    from uavpath.world.env import step\n")
    edges = graph()
    edges["uavpath.world.lidar"] |= imports(lidar, set(modules()))
    assert any({"uavpath.world.env", "uavpath.world.lidar"} <= set(c) for c in cycles(edges))


# --------------------------------------------------------------------------- the learner table

LEARNER_MODULES = {"td3", "sac", "ppo", "ppo_gru", "onpolicy"}  # modules of uavpath.agents a learner is
NOT_LEARNERS = {"ReplayConfig", "RunConfig", "EnvConfig", "BenchmarkConfig"}  # configs of other things


def learner_lookups(path: Path) -> list[str]:
    """Where ``path`` finds out which learner runs other than by the table
    (``uavpath.agents.learners``): ``isinstance`` on a config class (a name ending in ``Config``
    but those of :data:`NOT_LEARNERS`) and ``hasattr``/``getattr`` on a learner module."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and len(node.args) >= 2):
            continue
        second = node.args[1]
        names = [n for n in ast.walk(second) if isinstance(n, ast.Name | ast.Attribute)]
        named = {n.id if isinstance(n, ast.Name) else n.attr for n in names}
        first = node.args[0]
        learner_config = any(n.endswith("Config") and n not in NOT_LEARNERS for n in named)
        if node.func.id == "isinstance" and learner_config:
            found.append(f"{path.name}:{node.lineno}: isinstance on a config class")
        probed = isinstance(first, ast.Name) and first.id in LEARNER_MODULES
        if node.func.id in ("hasattr", "getattr") and probed:
            found.append(f"{path.name}:{node.lineno}: {node.func.id} on a learner module")
    return found


def test_which_learner_runs_is_asked_of_the_learner_table_only():
    table = SRC / "uavpath" / "agents" / "learners.py"
    found = [line for path in sorted(SRC.rglob("*.py")) if path != table for line in learner_lookups(path)]
    assert found == []


def test_the_lookup_check_catches_both_kinds(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f(c):\n    return isinstance(c, ppo.PPOConfig) or hasattr(ppo_gru, 'init_hidden')\n")
    assert len(learner_lookups(bad)) == 2
    good = tmp_path / "good.py"
    good.write_text("def f(c):\n    return isinstance(c.replay, ReplayConfig) or learners.of(c).recurrent\n")
    assert learner_lookups(good) == []


def test_no_source_file_is_over_the_houses_600_lines():
    long = {p.relative_to(SRC).as_posix(): n for p in SRC.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 600}
    assert long == {}
