"""JAX's persistent compilation cache, on by default for the CLI and the Gymnasium adapters.

Compiling the core (a reset unrolls its obstacle placement, a step sweeps every obstacle)
takes seconds; the cache keeps the compiled programs on disk, so a second process starts in
a fraction of that. Where it lives, from the environment variable ``UAVPATH_COMPILE_CACHE``:

* unset: ``$XDG_CACHE_HOME/uavpath/jax`` (``~/.cache/uavpath/jax`` without XDG), never the
  working tree;
* ``0``, ``off``, ``false``, ``no`` or empty: off;
* anything else: that folder.

A folder the user gave JAX itself (``JAX_COMPILATION_CACHE_DIR`` or
``jax.config.update("jax_compilation_cache_dir", ...)``) is left as it is. The cache changes
no result: a cached program is the compiled program. As JAX warns, a cache folder is trusted
code: do not point it at a folder that others can write.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

ENV_VAR = "UAVPATH_COMPILE_CACHE"
_OFF = {"0", "off", "false", "no", ""}
# Programs that compile faster than this are not worth a file (JAX's default is 1 s, which
# leaves out the single step; the reset and the training chunk take longer).
_MIN_COMPILE_SECONDS = 0.2


def folder() -> Path | None:
    """The cache folder that :func:`enable` uses, or None when ``UAVPATH_COMPILE_CACHE`` turns
    it off."""
    value = os.environ.get(ENV_VAR)
    if value is None:
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        return Path(base) / "uavpath" / "jax"
    if value.strip().lower() in _OFF:
        return None
    return Path(value).expanduser()


def enable() -> Path | None:
    """Point JAX's persistent compilation cache at :func:`folder` and return it (None: off).

    Safe to call many times and after JAX has started (it applies from the next
    compilation). Keeps a folder the user already gave JAX, and returns that.
    """
    mine = folder()
    if mine is None:
        return None
    chosen = jax.config.jax_compilation_cache_dir  # type: ignore[attr-defined]  # why: a flag JAX's stubs omit
    if chosen:
        return Path(chosen)
    try:
        mine.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: run without the cache rather than fail
        return None
    jax.config.update("jax_compilation_cache_dir", str(mine))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", _MIN_COMPILE_SECONDS)
    return mine
