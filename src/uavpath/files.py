"""Crash-safe files: atomic replacement and append-only JSON lines.

- :func:`atomic_write_text` (and :func:`atomic_writer`) write a hidden temporary file in the
  same folder, flush and ``fsync`` it, ``os.replace`` it over the target and ``fsync`` the
  folder: a reader sees the old complete file or the new complete file, never a mix.
- :func:`append_jsonl` writes one record per line and ``fsync``\\ s it. A record counts once
  its newline is on disk: :func:`read_jsonl` ignores a last line without one (torn by a
  crash), and the next :func:`append_jsonl` cuts such a fragment off before appending.

:func:`read_json` reads back a JSON record that uavpath wrote (``run.json``, ``teacher.json``,
a shipped or exported manifest, ``eval.json``, ``result.json``...) and checks its shape
(:func:`check_shape`) in one place: a file that is not JSON, or whose key is missing or of
another kind, is a :class:`DamagedFile` naming the file and the key, in one line.

Nothing here writes through a symbolic link or onto a special file: a file updated in place
(:func:`open_in_place`: a log, a lock) is opened with ``O_NOFOLLOW`` and must be a regular
file, and :func:`atomic_writer` replaces only a regular file, never a link, device, pipe,
socket or folder, so ``--json /dev/null`` run as root cannot replace ``/dev/null``. Both raise
:class:`NotARegularFile`, a :class:`~uavpath.validate.UserError` naming the path.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from uavpath.validate import UserError, short_repr


class NotARegularFile(UserError, OSError):
    """A path uavpath would write is a symbolic link (inside its folders), a device, a pipe,
    a socket or a folder; the message names it."""


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a pipe (FIFO)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISDIR, "a folder"), (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return name
    return "not a regular file"


def kind(path: str | Path) -> str:
    """What ``path`` is, for messages: ``"a regular file"``, ``"a folder"``, ``"a character
    device"`` (``/dev/zero``), ``"a pipe (FIFO)"``..., or ``"missing"``; links are followed."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return "missing"
    return "a regular file" if stat.S_ISREG(mode) else _kind(mode)


def check_replaceable(path: str | Path) -> None:
    """Raise :class:`NotARegularFile` unless ``path`` is missing or a regular file: what
    :func:`atomic_writer` may replace. A symbolic link (``/dev/stdout`` is one) is refused, as
    the rename would replace the link itself, and so are a device, pipe, socket or folder."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    if not stat.S_ISREG(mode):
        raise NotARegularFile(
            f"{path} is {_kind(mode)}, not a regular file: uavpath replaces only regular files "
            "(give the name of a file to write)"
        )


def open_in_place(path: str | Path, flags: int, mode: int = 0o644) -> int:
    """``os.open(path, flags)`` without following a symbolic link, for a file updated in place
    inside a run or results folder (a log appended to, a lock); returns the descriptor.

    A link (``O_NOFOLLOW``) or anything but a regular file (``O_NONBLOCK`` keeps a pipe from
    blocking the open) is a :class:`NotARegularFile`: writes never leave the folder.
    """
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, mode)
    except OSError:
        try:
            mode = os.lstat(path).st_mode
        except OSError:
            mode = stat.S_IFREG
        if stat.S_ISLNK(mode):
            raise NotARegularFile(
                f"{path} is a symbolic link: uavpath does not write the files of its folders "
                "through links (remove the link)"
            ) from None
        if not stat.S_ISREG(mode):
            raise NotARegularFile(f"{path} is {_kind(mode)}, not a regular file") from None
        raise
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise NotARegularFile(f"{path} is {_kind(mode)}, not a regular file")
    os.set_blocking(fd, True)
    return fd

# --------------------------------------------------------------------------- atomic files


def _temp_name(path: Path) -> Path:
    # Hidden and without the target's suffix, so no glob for checkpoints or logs matches it.
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")


def fsync_dir(directory: str | Path) -> None:
    """``fsync`` a folder so that a rename or a new file in it survives a power cut."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_writer(path: str | Path, binary: bool = False) -> Iterator[IO[Any]]:
    """Open a temporary file that replaces ``path`` atomically when the block succeeds.

    If the block raises (or the process dies), ``path`` keeps its previous content and the
    temporary file is removed (or, after a hard kill, left as a hidden ``.NAME.tmp-*``). A
    ``path`` that exists as anything but a regular file (a link, a device, a pipe) is refused
    before anything is written (:func:`check_replaceable`).
    """
    path = Path(path)
    check_replaceable(path)
    temp = _temp_name(path)
    try:
        with open(temp, "wb") if binary else open(temp, "w", encoding="utf-8") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(temp, path)
    except BaseException:
        temp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically: old or new content, never a mix."""
    with atomic_writer(path) as f:
        f.write(text)


# --------------------------------------------------------------------------- JSON lines


def _cut_torn_tail(f: IO[bytes]) -> None:
    """Truncate ``f`` (opened ``r+b``) after its last newline if it does not end with one."""
    end = f.seek(0, os.SEEK_END)
    if end == 0:
        return
    f.seek(end - 1)
    if f.read(1) == b"\n":
        return
    pos = end
    while pos > 0:
        start = max(0, pos - 65536)
        f.seek(start)
        cut = f.read(pos - start).rfind(b"\n")
        if cut >= 0:
            f.truncate(start + cut + 1)
            return
        pos = start
    f.truncate(0)


def append_jsonl(path: str | Path, record: dict[str, Any]) -> None:
    """Append ``record`` as one JSON line to ``path`` and ``fsync`` it.

    A torn last line left by a crash is cut off first, so it never merges with this record.
    The file is opened with :func:`open_in_place` (a link is refused, never followed).
    """
    line = (json.dumps(record, separators=(",", ":")) + "\n").encode()
    with os.fdopen(open_in_place(path, os.O_RDWR | os.O_CREAT), "r+b") as f:
        _cut_torn_tail(f)
        f.seek(0, os.SEEK_END)
        f.write(line)  # one write per record: a crash tears at most this line
        f.flush()
        os.fsync(f.fileno())


def read_jsonl(path: str | Path) -> list[Any]:
    """The records of a JSON-lines file, ignoring a last line without its newline (torn).

    Raises ``ValueError`` naming the file and line for any other line that is not JSON.
    """
    data = Path(path).read_bytes()
    lines = data.split(b"\n")
    records = []
    for number, line in enumerate(lines[:-1], start=1):  # lines[-1]: "" or the torn tail
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}:{number}: not a JSON record ({e.msg})") from e
    return records


# --------------------------------------------------------------------------- JSON records read back


class DamagedFile(UserError, ValueError):
    """A JSON file uavpath wrote is not what it wrote: not JSON, not an object, or a key missing
    or of another kind. The message names the file and the key."""


# A shape: {key: kind}, where a kind is a type, a tuple of types or a nested shape (a dict); a
# key ending in "?" may be absent. int never admits a bool; float admits an int.
Shape = dict[str, Any]
_KIND_NAMES = {dict: "a JSON object", list: "a list", str: "a string", int: "an integer",
               float: "a number", bool: "true or false", type(None): "null"}


def _is(value: Any, kind: type) -> bool:
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, kind)


def check_shape(data: Any, shape: Shape, source: str | Path, prefix: str = "") -> dict[str, Any]:
    """``data`` itself if it is a JSON object with every key of ``shape`` of its kind, else a
    :class:`DamagedFile` for ``source`` naming the (dotted) key."""
    if not isinstance(data, dict):
        where = f"field '{prefix}' must be" if prefix else "must hold"
        raise DamagedFile(f"{source}: {where} a JSON object, got {type(data).__name__} "
                          f"{short_repr(data)}: it was not written by uavpath, or was damaged")
    for name, kind in shape.items():
        key = name.removesuffix("?")
        dotted = f"{prefix}.{key}" if prefix else key
        if key not in data:
            if name.endswith("?"):
                continue
            raise DamagedFile(f"{source}: lacks the field '{dotted}': it was not written by uavpath, "
                              "or was damaged")
        value = data[key]
        if isinstance(kind, dict):
            check_shape(value, kind, source, dotted)
            continue
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if not any(_is(value, k) for k in kinds):
            want = " or ".join(_KIND_NAMES.get(k, k.__name__) for k in kinds)
            raise DamagedFile(f"{source}: field '{dotted}' must be {want}, got {type(value).__name__} "
                              f"{short_repr(value)}: it was not written by uavpath, or was damaged")
    return data


def read_json(path: str | Path, shape: Shape | None = None) -> dict[str, Any]:
    """The JSON object in ``path``, checked against ``shape`` (:func:`check_shape`; none: any
    object). A file that is not UTF-8 JSON, or not of that shape, is a :class:`DamagedFile`
    naming it; one that cannot be read (missing, a folder) raises the ``OSError``."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:  # JSONDecodeError is a ValueError
        raise DamagedFile(f"{path}: not valid JSON ({short_repr(str(e), 120)})") from None
    return check_shape(data, shape or {}, path)
