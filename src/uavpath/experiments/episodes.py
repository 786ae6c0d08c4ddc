"""The training log of a run folder, ``episodes.csv``: one row per finished episode.

:mod:`uavpath.experiments.train` writes it (the columns :data:`EPISODE_FIELDS`, an outcome of
:data:`OUTCOMES` per row); the run summary, :mod:`uavpath.experiments.plot` and the benchmark
report read it back with :func:`read_episodes`. Light on purpose: numpy and the standard
library, so that reading a log never starts JAX.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

EPISODES_FILE = "episodes.csv"
EPISODE_FIELDS = ("episode", "env_step", "return", "length", "outcome")
OUTCOMES = ("success", "collision", "out_of_bounds", "timeout")


def read_episodes(run_dir: str | Path) -> dict[str, np.ndarray]:
    """``episodes.csv`` of a run as columns (``return``, ``length``, ``outcome``, ...)."""
    path = Path(run_dir) / EPISODES_FILE
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    return {
        "episode": np.array([int(r["episode"]) for r in rows], np.int64),
        "env_step": np.array([int(r["env_step"]) for r in rows], np.int64),
        "return": np.array([float(r["return"]) for r in rows], np.float64),
        "length": np.array([int(r["length"]) for r in rows], np.int64),
        "outcome": np.array([r["outcome"] for r in rows]),
    }
