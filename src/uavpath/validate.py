"""Validation of plain-data settings: one error type and one wording for every config.

Scenarios, environment settings, learner configs, runs and benchmarks are plain data read from
TOML or given in Python. Every check here raises :class:`ConfigError` naming the field (and the
file, where there is one), so the CLI can print it as one line.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """An invalid setting; the message names the field (and file)."""

    def __init__(self, field: str, message: str, source: str | None = None):
        self.field = field
        self.message = message
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}field '{field}': {message}")


def check_int(value: Any, name: str, low: int, high: int | None = None) -> None:
    """Raise :class:`ConfigError` for field ``name`` unless ``value`` is an int in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(name, f"must be an integer >= {low}, got {value!r}")
    if high is not None and value > high:
        raise ConfigError(name, f"must be an integer <= {high}, got {value!r}")


def check_number(
    value: Any, name: str, low: float = -math.inf, high: float = math.inf, *, open_low: bool = False
) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a finite number in [low, high]
    (``(low, high]`` with ``open_low``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(name, f"must be a finite number, got {value!r}")
    if value < low or (open_low and value == low) or value > high:
        left = "(" if open_low else "["
        raise ConfigError(name, f"must be in {left}{low:g}, {high:g}], got {value!r}")


def check_table(value: Any, name: str, source: str | None = None) -> dict[str, Any]:
    """``value`` itself if it is a table (dict), else a :class:`ConfigError`."""
    if not isinstance(value, dict):
        raise ConfigError(name, f"must be a table, got {type(value).__name__} {value!r}", source)
    return value


def read_toml(path: str | Path) -> dict[str, Any]:
    """The tables of a TOML file; a missing or malformed file is a :class:`ConfigError` naming it."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("<file>", "no such file", str(path)) from None
    except IsADirectoryError:
        raise ConfigError("<file>", "is a folder, not a TOML file", str(path)) from None
    except PermissionError:
        raise ConfigError("<file>", "not readable (permission denied)", str(path)) from None
    except UnicodeDecodeError:
        raise ConfigError("<file>", "not a text file (not UTF-8)", str(path)) from None
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ConfigError("<file>", f"not valid TOML: {exc}", str(path)) from None
