"""The training log of a run folder: one row per finished episode, plain or compressed.

:mod:`uavpath.experiments.train` appends rows to ``episodes.csv`` (the columns
:data:`EPISODE_FIELDS`, an outcome of :data:`OUTCOMES` per row). A run that finishes keeps it
compressed, as ``episodes.csv.gz`` (:func:`compress_log`); a resume turns that back into the
plain file it appends to (:func:`decompress_log`). Every reader takes either form
(:func:`read_log`, :func:`read_episodes`): the run summary, :mod:`uavpath.experiments.plot`,
the resume checks and the benchmark report. Light on purpose: numpy and the standard
library, so that reading a log never starts JAX.

The compressed log is deterministic, gzip at level 6 with no file name and a modification
time of 0: the same run gives the same bytes (with the same zlib). Either direction writes the
new form atomically before it removes the old one, so a crash between the two leaves both
forms with the same rows; the plain file is then the log and the ``.gz`` a leftover, which
the next :func:`compress_log` replaces and :func:`decompress_log` removes.
"""

from __future__ import annotations

import csv
import gzip
import io
import os
import shutil
import zlib
from pathlib import Path

import numpy as np

from uavpath import files
from uavpath.experiments.rundir import RunFile
from uavpath.validate import UserError

EPISODES_FILE = RunFile.EPISODES
COMPRESSED_FILE = RunFile.EPISODES_COMPRESSED
EPISODE_FIELDS = ("episode", "env_step", "return", "length", "outcome")
OUTCOMES = ("success", "collision", "out_of_bounds", "timeout")
_LEVEL = 6  # zlib's default: within 1 % of level 9's size on these logs, and about a fifth faster


class DamagedLog(UserError, ValueError):
    """A compressed episode log that does not decompress (cut, corrupt, not gzip); the
    message names the file."""


def log_file(run_dir: str | Path) -> Path:
    """The episode log a reader opens: ``episodes.csv``, or ``episodes.csv.gz`` where only that
    exists (``episodes.csv`` where neither does)."""
    plain, packed = Path(run_dir) / EPISODES_FILE, Path(run_dir) / COMPRESSED_FILE
    return packed if packed.exists() and not plain.exists() else plain


def read_log(run_dir: str | Path) -> bytes:
    """The bytes of the episode log of ``run_dir`` as written, from either form (:func:`log_file`).

    Raises ``FileNotFoundError`` (naming ``episodes.csv``) if it has neither and
    :class:`DamagedLog` for a ``.gz`` that does not decompress.
    """
    return read_log_file(log_file(run_dir))


def read_log_file(path: str | Path) -> bytes:
    """The bytes of one episode log file, decompressed if it is ``episodes.csv.gz``;
    :class:`DamagedLog` if that does not decompress."""
    path = Path(path)
    data = path.read_bytes()  # an OSError here is the system's (missing, a folder, a permission)
    if path.name != COMPRESSED_FILE:
        return data
    try:
        return gzip.decompress(data)
    except (OSError, EOFError, zlib.error) as e:  # BadGzipFile is an OSError
        raise DamagedLog(f"{path}: not a complete gzip file ({str(e) or type(e).__name__}); the "
                         "episode log is damaged") from None


def read_episodes(run_dir: str | Path) -> dict[str, np.ndarray]:
    """The episode log of a run (either form) as columns (``return``, ``length``, ``outcome``, ...)."""
    rows = list(csv.DictReader(io.StringIO(read_log(run_dir).decode("utf-8"))))
    return {
        "episode": np.array([int(r["episode"]) for r in rows], np.int64),
        "env_step": np.array([int(r["env_step"]) for r in rows], np.int64),
        "return": np.array([float(r["return"]) for r in rows], np.float64),
        "length": np.array([int(r["length"]) for r in rows], np.int64),
        "outcome": np.array([r["outcome"] for r in rows]),
    }


def compress_log(run_dir: str | Path) -> Path | None:
    """Replace ``episodes.csv`` of ``run_dir`` by ``episodes.csv.gz`` (deterministic, written
    atomically; the plain file is removed once it is in place) and return its path; ``None``
    where there is no plain log. A finished run calls this after its final checkpoint."""
    plain, packed = Path(run_dir) / EPISODES_FILE, Path(run_dir) / COMPRESSED_FILE
    if not plain.exists():
        return None
    with os.fdopen(files.open_in_place(plain, os.O_RDONLY), "rb") as src, \
            files.atomic_writer(packed, binary=True) as out:
        # filename="": the temporary file's name would go into the header (and change the bytes)
        with gzip.GzipFile(filename="", mode="wb", compresslevel=_LEVEL, fileobj=out, mtime=0) as gz:
            shutil.copyfileobj(src, gz)
    plain.unlink()
    return packed


def decompress_log(run_dir: str | Path) -> None:
    """Turn ``episodes.csv.gz`` of ``run_dir`` back into ``episodes.csv`` (written atomically;
    the ``.gz`` is removed once it is in place), for a resume to append to. Nothing happens
    without a ``.gz``; beside a plain log it is the leftover of an interrupted compression or
    decompression and is removed. :class:`DamagedLog` (nothing written) if it does not decompress."""
    plain, packed = Path(run_dir) / EPISODES_FILE, Path(run_dir) / COMPRESSED_FILE
    if not packed.exists():
        return
    if not plain.exists():
        data = read_log_file(packed)
        with files.atomic_writer(plain, binary=True) as out:
            out.write(data)
    packed.unlink()
