"""The training logs of a run folder, as :mod:`uavpath.experiments.train` writes them between
chunks: ``episodes.csv`` (one row per finished episode, :mod:`uavpath.experiments.episodes`),
``metrics.jsonl`` (the learner's chunk means) and, when ``tensorboardX`` is installed,
TensorBoard events under ``tb/``.

A resume opens the logs at its checkpoint's row counts: rows written after the checkpoint
are dropped, since the resumed run writes them again.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from uavpath import files
from uavpath.agents import loop
from uavpath.experiments import resume_checks
from uavpath.experiments.episodes import EPISODE_FIELDS, EPISODES_FILE
from uavpath.experiments.resume_checks import METRICS_FILE
from uavpath.experiments.rundir import RunFile

INFO_KEYS = ("success", "collision", "out_of_bounds")  # the outcome flags of a step's info


class Logs:
    """episodes.csv, metrics.jsonl and (optionally) TensorBoard events of one run, opened with
    ``episodes_logged`` and ``metrics_logged`` rows kept (a fresh run: 0 and 0), TensorBoard
    events from ``resume_step`` on purged (``None``: a fresh run). :meth:`close` at the end."""

    def __init__(self, run_dir: Path, episodes_logged: int, metrics_logged: int, resume_step: int | None):
        self.dir = run_dir
        self.episodes_csv = run_dir / EPISODES_FILE
        self.metrics_jsonl = run_dir / METRICS_FILE
        # Rows written after the checkpoint we resume from are replayed, so drop them.
        _truncate_lines(self.episodes_csv, episodes_logged + 1)  # + header
        _truncate_lines(self.metrics_jsonl, metrics_logged)
        if not self.episodes_csv.exists():
            files.atomic_write_text(self.episodes_csv, ",".join(EPISODE_FIELDS) + "\n")
        self.episodes = episodes_logged
        self.metrics = metrics_logged
        self.tb = _tensorboard(run_dir / RunFile.TENSORBOARD, resume_step)

    def add_episodes(self, rows: list[tuple]) -> None:
        """Append ``episodes.csv`` rows (:func:`episode_rows`)."""
        if not rows:
            return
        fd = files.open_in_place(self.episodes_csv, os.O_WRONLY | os.O_APPEND)  # never through a link
        with os.fdopen(fd, "a", newline="") as f:
            csv.writer(f).writerows(rows)
            f.flush()
        self.episodes += len(rows)
        if self.tb is not None:
            for _, step, ret, length, outcome in rows:
                self.tb.add_scalar("episode/return", ret, step)
                self.tb.add_scalar("episode/length", length, step)
                self.tb.add_scalar("episode/success", float(outcome == "success"), step)

    def add_metrics(self, record: dict[str, Any]) -> None:
        """Append one ``metrics.jsonl`` row (it holds ``env_step``)."""
        files.append_jsonl(self.metrics_jsonl, record)
        self.metrics += 1
        if self.tb is not None:
            for k, v in record.items():
                if k != "env_step" and isinstance(v, float) and math.isfinite(v):
                    self.tb.add_scalar(f"train/{k}", v, record["env_step"])

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def episode_rows(records: dict[str, np.ndarray], t0: int, n_envs: int, first: int) -> list[tuple]:
    """The ``episodes.csv`` rows (:data:`EPISODE_FIELDS`) of a chunk's finished episodes,
    numbered from ``first``; ``records`` are the chunk's, from env step ``t0``."""
    ended = loop.finished_episodes(records, t0, n_envs, INFO_KEYS)
    columns = (ended["episode_end"], ended["episode_return"], ended["episode_length"])
    return [
        (first + j, int(end), round(float(ret), 6), int(length), _outcome(ended, j))
        for j, (end, ret, length) in enumerate(zip(*columns, strict=True))
    ]


def _outcome(flags: dict[str, np.ndarray], i: int) -> str:
    for name in INFO_KEYS:
        if flags[name][i]:
            return name
    return "timeout"


def _truncate_lines(path: Path, keep: int) -> None:
    """Keep the first ``keep`` lines of ``path`` byte for byte (rewritten atomically)."""
    lines = resume_checks.read_lines(path)
    if len(lines) > keep or (lines and not lines[-1].endswith(b"\n")):
        with files.atomic_writer(path, binary=True) as f:
            f.write(b"".join(line for line in lines[:keep] if line.endswith(b"\n")))


def _tensorboard(path: Path, resume_step: int | None):
    """A TensorBoard writer (None without the ``tensorboard`` extra, tensorboardX); on resume,
    events at or after ``resume_step`` (written after the checkpoint and replayed now) are
    purged so that TensorBoard shows each step once."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(path), purge_step=resume_step)
