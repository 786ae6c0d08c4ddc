"""Validation of plain-data settings: one error type and one wording for every config.

Scenarios, environment settings, learner configs, runs and benchmarks are plain data read from
TOML or given in Python. Every check here raises :class:`ConfigError` naming the field (and the
file, where there is one), so the CLI can print it as one line.

:class:`UserError` is the base of every error a user can fix by changing an input (a config
value, a path, a run folder, a checkpoint): the CLI prints those as one line and exits with 2;
anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import math
import os
import stat
import tempfile
import tomllib
from pathlib import Path
from typing import Any


class UserError(Exception):
    """An input the user can fix (a setting, a path, a file); printed as one line by the CLI."""


class ConfigError(UserError, ValueError):
    """An invalid setting; the message names the field (and file).

    A field starting with ``-`` is a command-line option and is worded as one.
    """

    def __init__(self, field: str, message: str, source: str | None = None):
        self.field = field
        self.message = message
        self.source = source
        where = f"{source}: " if source else ""
        what = f"option {field}" if field.startswith("-") else f"field '{field}'"
        super().__init__(f"{where}{what}: {message}")


MAX_SEED = 2**31 - 1  # evaluation adds 1 000 000; JAX's PRNGKey folds seeds >= 2^32 onto others


def check_int(value: Any, name: str, low: int, high: int | None = None) -> None:
    """Raise :class:`ConfigError` for field ``name`` unless ``value`` is an int in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(name, f"must be an integer >= {low}, got {short_repr(value)}")
    if high is not None and value > high:
        raise ConfigError(name, f"must be an integer <= {high}, got {short_repr(value)}")


def check_number(
    value: Any, name: str, low: float = -math.inf, high: float = math.inf, *, open_low: bool = False
) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a finite number in [low, high]
    (``(low, high]`` with ``open_low``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (
        isinstance(value, float) and not math.isfinite(value)
    ):
        raise ConfigError(name, f"must be a finite number, got {short_repr(value)}")
    if value < low or (open_low and value == low) or value > high:
        left = "(" if open_low else "["
        raise ConfigError(name, f"must be in {left}{low:g}, {high:g}], got {short_repr(value)}")


def check_bool(value: Any, name: str) -> None:
    """Raise :class:`ConfigError` unless ``value`` is ``True`` or ``False``."""
    if not isinstance(value, bool):
        raise ConfigError(name, f"must be true or false, got {short_repr(value)}")


def check_table(value: Any, name: str, source: str | None = None) -> dict[str, Any]:
    """``value`` itself if it is a table (dict), else a :class:`ConfigError`."""
    if not isinstance(value, dict):
        what = "an array of tables" if isinstance(value, list) else type(value).__name__
        raise ConfigError(name, f"must be a table, got {what} {short_repr(value)}", source)
    return value


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for messages (a value can be huge or deep)."""
    try:
        text = repr(value)
    except RecursionError:
        text = f"<deeply nested {type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


MAX_TOML_BYTES = 1_000_000  # a config, scenario or benchmark file is a few kB


def read_toml(path: str | Path) -> dict[str, Any]:
    """The tables of a TOML file; a missing or malformed file is a :class:`ConfigError` naming it.

    Only a regular file of at most :data:`MAX_TOML_BYTES` is read: a device (``/dev/zero``), a
    pipe (which would block) or a huge file is refused before it fills the memory.
    """
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO with no writer returns at once instead of waiting forever.
        with open(path, "rb", opener=lambda p, flags: os.open(p, flags | os.O_NONBLOCK)) as f:
            mode = os.fstat(f.fileno()).st_mode
            if stat.S_ISDIR(mode):
                raise IsADirectoryError
            if not stat.S_ISREG(mode):
                raise ConfigError("<file>", "not a regular file (a device, pipe or socket); give a "
                                  "TOML file", str(path))
            data = f.read(MAX_TOML_BYTES + 1)
        if len(data) > MAX_TOML_BYTES:
            raise ConfigError("<file>", f"larger than {format_bytes(MAX_TOML_BYTES)}; a TOML input "
                              "of uavpath is a few kB", str(path))
        return tomllib.loads(data.decode("utf-8"))
    except FileNotFoundError:
        raise ConfigError("<file>", "no such file", str(path)) from None
    except IsADirectoryError:
        raise ConfigError("<file>", "is a folder, not a TOML file", str(path)) from None
    except PermissionError:
        raise ConfigError("<file>", "not readable (permission denied)", str(path)) from None
    except UnicodeDecodeError:
        raise ConfigError("<file>", "not a text file (not UTF-8)", str(path)) from None
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ConfigError("<file>", f"not valid TOML: {short_repr(exc, 200)}", str(path)) from None
    except OSError as exc:
        raise ConfigError("<file>", f"cannot be read ({exc.strerror or exc})", str(path)) from None


# --------------------------------------------------------------------------- optional dependencies


# The modules each optional extra of pyproject.toml brings, as a command needs them
EXTRAS = {"report": ("rliable", "scipy"), "ray": ("ray",), "export": ("jax2onnx", "onnx", "onnxruntime")}


class MissingExtra(UserError, ImportError):
    """An optional dependency a command needs is not installed; the message names the extra."""


def extra_hint(extra: str) -> str:
    """How to install ``extra``, from a wheel and from a clone."""
    return f'pip install "uavpath[{extra}]" (in a clone of the repository: pip install -e ".[{extra}]")'


def require_extra(extra: str, what: str) -> None:
    """Raise :class:`MissingExtra` unless every module of ``EXTRAS[extra]`` can be imported;
    ``what`` needs them (``"--report"``). Checked before any work, so that a benchmark's report
    is not refused after hours of trials."""
    import importlib.util

    missing = []
    for name in EXTRAS[extra]:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):  # a parent package missing, or a module set to None
            found = False
        if not found:
            missing.append(name)
    if missing:
        raise MissingExtra(f"{what} needs the '{extra}' extra (missing: {', '.join(missing)}); install it "
                           f"with: {extra_hint(extra)}")


# --------------------------------------------------------------------------- paths


def check_output_file(path: str | Path, name: str) -> Path:
    """``path`` as a :class:`Path` if a file can be written there, else a :class:`ConfigError`
    for option or field ``name``: the path is a folder or exists as anything but a regular
    file (a symbolic link such as ``/dev/stdout``, a device such as ``/dev/null``, a pipe, a
    socket), or its folder is missing, not a folder or not writable. Nothing is created."""
    if not str(path):
        raise ConfigError(name, "is empty; give the name of a file to write")
    p = Path(path)
    if p.is_dir() or not p.name:  # "." and "/" are folders; so is "missing/.." once made
        raise ConfigError(name, f"{p} is a folder; give the name of a file to write")
    try:
        mode = os.lstat(p).st_mode
    except OSError:
        mode = stat.S_IFREG  # missing: a new file
    if stat.S_ISLNK(mode):
        raise ConfigError(name, f"{p} is a symbolic link (as /dev/stdout is); uavpath replaces the file "
                          "it writes, which would replace the link: give the name of a regular file")
    if not stat.S_ISREG(mode):
        raise ConfigError(name, f"{p} exists and is not a regular file (a device, pipe or socket); "
                          "uavpath writes only regular files and never replaces another kind: give "
                          "the name of a file")
    parent = p.parent
    if not parent.exists():
        raise ConfigError(name, f"cannot write {p}: the folder {parent} does not exist (create it first)")
    if not parent.is_dir():
        raise ConfigError(name, f"cannot write {p}: {parent} is not a folder")
    if not _writable(parent):
        raise ConfigError(name, f"cannot write {p}: the folder {parent} is not writable")
    return p


def check_output_folder(path: str | Path, name: str) -> Path:
    """``path`` as a :class:`Path` if a folder can be used or made there, else a
    :class:`ConfigError` for ``name``: it is a file, or its nearest existing ancestor is not a
    writable folder. Nothing is created."""
    if not str(path):
        raise ConfigError(name, "is empty; give the name of a folder")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(name, f"{p} is a file, not a folder")
    ancestor = p
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ConfigError(name, f"cannot make the folder {p}: {ancestor} is a file, not a folder")
    if not _writable(ancestor):
        raise ConfigError(name, f"cannot write into {p}: {ancestor} is not writable")
    return p


def _writable(folder: Path) -> bool:
    """Whether a file can be made in ``folder``: tried with a hidden file, removed at once
    (``os.access`` says yes to root on read-only mounts such as ``/sys``)."""
    if not os.access(folder, os.W_OK):
        return False
    try:
        fd, probe = tempfile.mkstemp(prefix=".uavpath-write-probe-", dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(probe)
    return True


# --------------------------------------------------------------------------- memory


def memory_bytes() -> int | None:
    """This machine's physical memory in bytes (``None`` where the OS does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def format_bytes(n: float) -> str:
    """``n`` bytes as text: ``"512 B"``, ``"3.2 MB"``, ``"40.0 GB"``, ``"158.0 TB"``."""
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError("unreachable")


def check_memory(need: int, name: str, what: str, available: int | None = None) -> None:
    """Raise :class:`ConfigError` for field ``name`` if ``need`` bytes (of ``what``, e.g. "the
    replay buffer") exceed the machine's memory (``available``, default :func:`memory_bytes`)."""
    have = memory_bytes() if available is None else available
    if have is not None and need > have:
        raise ConfigError(
            name, f"{what} would need about {format_bytes(need)} of memory; this machine has "
            f"{format_bytes(have)}",
        )
