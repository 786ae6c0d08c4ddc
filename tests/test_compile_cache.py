"""The persistent compilation cache: where it goes, switching it off, cold and warm starts."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from uavpath.world import compile_cache

# A fresh process that creates a Gymnasium env, resets and steps it, and prints JAX's cache dir.
SCRIPT = """
import gymnasium, jax, numpy as np, uavpath
env = gymnasium.make("uavpath/E1-v0")
obs, _ = env.reset(seed=0)
obs, reward, *_ = env.step(np.zeros(4, np.float32))
print(jax.config.jax_compilation_cache_dir, float(reward))
"""


def run_fresh(home: Path, **env_vars: str) -> tuple[str, float]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "XDG_", "UAVPATH_"))}
    env.update(HOME=str(home), **env_vars)
    out = subprocess.run([sys.executable, "-c", SCRIPT], cwd=home, env=env, capture_output=True,
                         text=True, timeout=300, check=True)
    folder, reward = out.stdout.split()
    return folder, float(reward)


@pytest.mark.parametrize(
    "value, expect",
    [(None, "HOME/.cache/uavpath/jax"), ("off", None), ("0", None), ("", None), ("~/jc", "HOME/jc")],
)
def test_folder_follows_the_environment_variable(monkeypatch, tmp_path, value, expect):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    if value is None:
        monkeypatch.delenv(compile_cache.ENV_VAR, raising=False)
    else:
        monkeypatch.setenv(compile_cache.ENV_VAR, value)
    got = compile_cache.folder()
    assert got == (None if expect is None else Path(expect.replace("HOME", str(tmp_path))))


def test_xdg_cache_home_is_respected(monkeypatch, tmp_path):
    monkeypatch.delenv(compile_cache.ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache.folder() == tmp_path / "xdg" / "uavpath" / "jax"


@pytest.mark.slow
def test_cold_then_warm_start_in_a_fresh_home(tmp_path):
    cache = tmp_path / ".cache" / "uavpath" / "jax"
    folder, cold = run_fresh(tmp_path)
    assert Path(folder) == cache
    entries = sorted(p.name for p in cache.iterdir())
    assert entries, "the cold start wrote no compiled program"
    folder, warm = run_fresh(tmp_path)
    assert warm == cold  # a cached program gives the same result
    after = sorted(p.name for p in cache.iterdir())
    assert set(entries) <= set(after)
    # None compiled anew: a cached program found again writes no second entry. A program that
    # compiled in under 0.2 s cold (not cached) may take longer on a loaded machine and be
    # written now; a second entry of a cached program's name would be one not found.
    def programs(names):  # "jit_reset_flat-<key>-cache" -> "jit_reset_flat"
        return {name.split("-", 1)[0] for name in names}

    assert not programs(set(after) - set(entries)) & programs(entries)
    assert [p.name for p in tmp_path.iterdir()] == [".cache"]  # nothing in the working folder


def test_switched_off(tmp_path):
    folder, _ = run_fresh(tmp_path, UAVPATH_COMPILE_CACHE="off")
    assert folder == "None"
    assert not (tmp_path / ".cache").exists()


def test_a_folder_given_to_jax_is_kept(tmp_path):
    mine = tmp_path / "jax-own"
    folder, _ = run_fresh(tmp_path, JAX_COMPILATION_CACHE_DIR=str(mine))
    assert Path(folder) == mine and any(mine.iterdir())
    assert not (tmp_path / ".cache").exists()
