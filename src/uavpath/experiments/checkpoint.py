"""Checkpoints of whole training states: any pytree of arrays, keys and Python scalars.

Format. One ``.npz`` file (a zip of ``.npy`` members, written without pickle): member
``leaf_00000.npy``, ``leaf_00001.npy``… per leaf in ``jax.tree_util`` flattening order and
``__header__.npy``, the UTF-8 bytes of a JSON header with

- ``format`` / ``version``: ``"uavpath-checkpoint"`` and :data:`FORMAT_VERSION`;
- ``leaves``: per leaf its key path (as text and as a structure), dtype, shape and kind
  (``array``; ``key`` for a typed PRNG key, with its key dtype and ``impl``; or
  ``int``/``float``/``bool`` for a Python scalar);
- ``sha256``: over the C-order bytes of all leaves, in order, and then the rest of the header
  (every field but ``sha256`` as sorted, compact JSON), so that neither an array nor the
  metadata can change unnoticed;
- ``metadata``: the caller's JSON-serialisable dict (config, step count…);
- ``created`` and the writer's ``versions`` (:func:`uavpath.experiments.rundir.versions`).

Version 2 (this one) added the header to the checksum; a version 1 file is refused with a
message saying so.

Typed keys (``jax.random.key``) are stored as their ``jax.random.key_data`` and rewrapped on
load; raw ``uint32`` keys (``jax.random.PRNGKey``) are ordinary arrays. Dtypes numpy cannot
store without pickle (``bfloat16``…) are stored as same-size unsigned integers.

Atomicity. :func:`save` writes a hidden temporary file next to the target, ``fsync``\\ s it,
``os.replace``\\ s it over the target and ``fsync``\\ s the folder. A run keeps ONE
checkpoint, ``<run_dir>/checkpoint.npz`` (:data:`CHECKPOINT_FILE`): at every instant it is
either the previous or the new complete checkpoint, so a crash or ``SIGKILL`` at any point
loses only the work since the last save, and there is no ``latest`` pointer that could
disagree with the files. The price is up to twice the checkpoint size on disk during a save.
Temporary files left by a killed save are named ``.checkpoint.npz.tmp-*``, never taken for a
checkpoint and removed by the next save.

Loading. :func:`load` checks the header, every leaf's dtype and shape, and the checksum,
and (given a template) the tree structure; any problem is a :class:`CheckpointError`
naming the file, never a silently fresh or partial state.

Interrupts. :class:`GracefulInterrupt` turns SIGINT/SIGTERM into a flag that the training
loop checks between jitted chunks, so that it can save and exit cleanly; the training then
raises :class:`Interrupted`, whose ``exit_status`` (130 after SIGINT, 143 after SIGTERM) the
CLI exits with.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import signal
import sys
import threading
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from uavpath.experiments.rundir import RunFile, utc_now, versions
from uavpath.files import atomic_writer
from uavpath.validate import UserError

FORMAT = "uavpath-checkpoint"
FORMAT_VERSION = 2  # 2: the SHA-256 covers the header too
CHECKPOINT_FILE = RunFile.CHECKPOINT
_HEADER = "__header__.npy"
_PY_SCALARS = {bool: "bool", int: "int", float: "float"}  # exact types: np.float64 is a float


class CheckpointError(UserError, RuntimeError):
    """A checkpoint is missing, corrupt, truncated or does not match; names the file."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped the work (after writing its checkpoint, where there was work to
    keep). :attr:`exit_status` is the shell's convention for a process ended by that signal,
    128 + its number: 130 after SIGINT, 143 after SIGTERM."""

    def __init__(self, message: str, signum: int = signal.SIGINT):
        super().__init__(message)
        self.signum = int(signum)
        self.exit_status = 128 + self.signum


# --------------------------------------------------------------------------- key paths


def _encode_key(entry: Any, where: str) -> list[Any]:
    """One key-path entry as JSON: ``["k", dict key]``, ``["i", index]`` or ``["a", name]``."""
    if isinstance(entry, jax.tree_util.DictKey):
        if not isinstance(entry.key, str | int) or isinstance(entry.key, bool):
            raise TypeError(
                f"cannot checkpoint {where}: dict keys must be str or int, not {type(entry.key).__name__}"
            )
        return ["k", entry.key]
    if isinstance(entry, jax.tree_util.SequenceKey):
        return ["i", entry.idx]
    if isinstance(entry, jax.tree_util.GetAttrKey):
        return ["a", entry.name]
    if isinstance(entry, jax.tree_util.FlattenedIndexKey):
        return ["f", entry.key]
    raise TypeError(f"cannot checkpoint {where}: unknown key-path entry {entry!r}")


def _nest(paths: list[list[list[Any]]], leaves: list[Any]) -> Any:
    """Rebuild plain containers from encoded key paths: lists for indices, dicts otherwise."""
    if not paths:
        return {}
    if paths[0] == []:
        return leaves[0]
    groups: dict[Any, tuple[list, list]] = {}
    for path, leaf in zip(paths, leaves, strict=True):
        sub_paths, sub_leaves = groups.setdefault(path[0][1], ([], []))
        sub_paths.append(path[1:])
        sub_leaves.append(leaf)
    children = {k: _nest(p, lv) for k, (p, lv) in groups.items()}
    if paths[0][0][0] == "i":
        return [children[i] for i in sorted(children)]
    return children


# --------------------------------------------------------------------------- leaves


def _is_typed_key(x: Any) -> bool:
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def _spec(leaf: Any, where: str) -> dict[str, Any]:
    """The kind, dtype and shape a leaf is stored as (for saving and template checks)."""
    if type(leaf) in _PY_SCALARS:
        kind = _PY_SCALARS[type(leaf)]
        dtype = {"bool": "bool", "int": "int64", "float": "float64"}[kind]
        return {"kind": kind, "dtype": dtype, "shape": []}
    if _is_typed_key(leaf):
        data = jax.eval_shape(jax.random.key_data, leaf)
        spec = {"kind": "key", "key_dtype": str(leaf.dtype)}  # e.g. "key<fry>"
        if isinstance(leaf, jax.Array):  # a jax.eval_shape template has no impl to ask
            spec["impl"] = str(jax.random.key_impl(leaf))
        return {**spec, "dtype": str(data.dtype), "shape": list(data.shape)}
    if isinstance(leaf, np.ndarray | np.generic | jax.Array | jax.ShapeDtypeStruct):
        return {"kind": "array", "dtype": np.dtype(leaf.dtype).name, "shape": list(leaf.shape)}
    raise TypeError(
        f"cannot checkpoint {where}: leaves must be arrays, PRNG keys or Python "
        f"bool/int/float, not {type(leaf).__name__}"
    )


def _storage_dtype(dtype: np.dtype) -> np.dtype:
    """The dtype a leaf has in the file: itself, or for dtypes numpy cannot store without
    pickle (``bfloat16``, ``float8_*``…) the unsigned integer of the same size."""
    if dtype.kind in "biufc" and dtype.isbuiltin == 1:
        return dtype
    return np.dtype(f"u{dtype.itemsize}")


def _to_numpy(leaf: Any, spec: dict[str, Any], where: str) -> np.ndarray:
    """A leaf as the numpy array that goes into the file."""
    if spec["kind"] == "key":
        leaf = jax.random.key_data(leaf)
    try:
        array = np.asarray(leaf, dtype=spec["dtype"] if spec["kind"] != "array" else None)
    except OverflowError as e:
        raise OverflowError(f"cannot checkpoint {where}: {leaf} does not fit int64") from e
    return np.asarray(array.view(_storage_dtype(array.dtype)), order="C")  # keeps 0-d


def _from_numpy(array: np.ndarray, spec: dict[str, Any]) -> Any:
    """Undo :func:`_to_numpy`: numpy array, typed key or Python scalar."""
    dtype = jnp.dtype(spec["dtype"])
    if array.dtype != dtype:
        array = array.view(dtype)
    if spec["kind"] == "key":
        return jax.random.wrap_key_data(array, impl=spec["impl"])  # type: ignore[arg-type]  # why: numpy is fine; the stub says Array
    if spec["kind"] in ("bool", "int", "float"):
        return array.item()
    return array


# --------------------------------------------------------------------------- save / load


def save(path: str | Path, tree: Any, metadata: dict[str, Any] | None = None) -> Path:
    """Write ``tree`` and ``metadata`` to ``path`` atomically and return ``path``.

    Args:
      path: the checkpoint file, conventionally ``run_dir / CHECKPOINT_FILE``.
      tree: any pytree whose leaves are numpy/JAX arrays, typed or raw PRNG keys, or Python
        ``bool``/``int``/``float``. JAX arrays are copied to the host.
      metadata: JSON-serialisable dict stored in the header (config, step, …).

    Raises:
      TypeError: an unsupported leaf, dict key or non-JSON metadata, named by its path;
        nothing is written then.
    """
    path = Path(path)
    try:
        metadata_json = json.loads(json.dumps(metadata or {}))
    except (TypeError, ValueError) as e:
        raise TypeError(f"checkpoint metadata must be JSON-serialisable: {e}") from e
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    entries, arrays = [], []
    for key_path, leaf in flat:
        where = jax.tree_util.keystr(key_path)
        spec = _spec(leaf, where)
        encoded = [_encode_key(k, where) for k in key_path]
        entries.append({"path": where, "key": encoded, **spec})
        arrays.append(_to_numpy(leaf, spec, where))
    header = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "created": utc_now(),
        "versions": versions(),
        "metadata": metadata_json,
        "leaves": entries,
    }
    header["sha256"] = _sha256(arrays, header)
    for stale in path.parent.glob(f".{path.name}.tmp-*"):  # left by a killed save
        stale.unlink(missing_ok=True)
    with atomic_writer(path, binary=True) as f, zipfile.ZipFile(f, "w") as zf:
        for i, array in enumerate(arrays):
            with zf.open(f"leaf_{i:05d}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, array, allow_pickle=False)
        with zf.open(_HEADER, "w") as member:
            header_bytes = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
            np.lib.format.write_array(member, header_bytes, allow_pickle=False)
    return path


def _sha256(arrays: list[np.ndarray], header: dict[str, Any]) -> str:
    """SHA-256 of the leaves' bytes, then of every header field but ``sha256`` itself."""
    h = hashlib.sha256()
    for array in arrays:
        h.update(array.tobytes())
    rest = {k: v for k, v in header.items() if k != "sha256"}
    h.update(json.dumps(rest, sort_keys=True, separators=(",", ":")).encode())
    return h.hexdigest()


def _read_member(zf: zipfile.ZipFile, name: str, path: Path) -> np.ndarray:
    try:
        with zf.open(name) as member:
            return np.lib.format.read_array(member, allow_pickle=False)
    except KeyError as e:
        raise CheckpointError(f"{path}: member {name} is missing; the file is damaged") from e
    except zipfile.BadZipFile as e:  # includes "Bad CRC-32": a damaged byte
        raise CheckpointError(f"{path}: checksum mismatch in {name}, the file is corrupt: {e}") from e
    except (ValueError, OSError, EOFError) as e:
        raise CheckpointError(f"{path}: member {name} is unreadable, the file is corrupt: {e}") from e


def _read_header(zf: zipfile.ZipFile, path: Path) -> dict[str, Any]:
    if _HEADER not in zf.namelist():
        raise CheckpointError(f"{path}: not a uavpath checkpoint (it has no {_HEADER})")
    raw = _read_member(zf, _HEADER, path)
    try:
        header = json.loads(raw.tobytes().decode())
    except (UnicodeDecodeError, ValueError, RecursionError) as e:  # JSONDecodeError is a ValueError
        raise CheckpointError(f"{path}: the header is not valid JSON ({str(e)[:200]})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a uavpath checkpoint (no '{FORMAT}' header)")
    if header.get("version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {header.get('version')!r}; this uavpath "
            f"reads version {FORMAT_VERSION} (use the uavpath version that wrote it)"
        )
    if not (
        isinstance(header.get("leaves"), list)
        and isinstance(header.get("sha256"), str)
        and isinstance(header.get("metadata"), dict)
        and all(_valid_entry(e) for e in header["leaves"])
    ):
        raise CheckpointError(
            f"{path}: the header lacks 'leaves', 'sha256' or 'metadata', or a leaf entry is malformed"
        )
    return header


def _valid_entry(entry: Any) -> bool:
    """Whether a header's leaf entry has the fields :func:`load` reads, of the right types."""
    if not isinstance(entry, dict):
        return False
    shape = entry.get("shape")
    kinds = ("array", "key", *_PY_SCALARS.values())
    if not (
        isinstance(entry.get("path"), str)
        and isinstance(entry.get("key"), list)
        and isinstance(entry.get("dtype"), str)
        and entry.get("kind") in kinds
        and isinstance(shape, list)
        and all(isinstance(n, int) and n >= 0 for n in shape)
    ):
        return False
    try:
        jnp.dtype(entry["dtype"])
    except TypeError:
        return False
    return entry["kind"] != "key" or isinstance(entry.get("impl"), str)


def _check_template(like: Any, entries: list[dict[str, Any]], path: Path) -> tuple[Any, list[Any]]:
    """The treedef and leaves of ``like``, after checking its key paths, kinds, dtypes and
    shapes against the checkpoint's ``entries``."""
    flat, treedef = jax.tree_util.tree_flatten_with_path(like)
    expected = [jax.tree_util.keystr(k) for k, _ in flat]
    found = [e["path"] for e in entries]
    if expected != found:
        missing = [p for p in expected if p not in set(found)]
        extra = [p for p in found if p not in set(expected)]
        if missing:
            detail = f"the template has {missing[0]}, the checkpoint does not"
        elif extra:
            detail = f"the checkpoint has {extra[0]}, the template does not"
        else:
            detail = "the same leaves in another order"
        raise CheckpointError(
            f"{path}: the checkpoint does not match the template: {detail} "
            f"({len(expected)} leaves expected, {len(found)} found). Was it written by "
            "another algorithm or config?"
        )
    for (_, leaf), entry in zip(flat, entries, strict=True):
        want = _spec(leaf, entry["path"])
        for field in ("kind", "key_dtype", "dtype", "shape"):
            if want.get(field) != entry.get(field):
                raise CheckpointError(
                    f"{path}: leaf {entry['path']} does not match the template: expected "
                    f"{_describe(want)}, found {_describe(entry)}. Was it written with "
                    "another config (buffer size, network widths, n_envs)?"
                )
    return treedef, [leaf for _, leaf in flat]


def _describe(spec: dict[str, Any]) -> str:
    shape = ",".join(str(n) for n in spec["shape"])
    text = f"{spec['dtype']}[{shape}]"
    if spec["kind"] == "key":
        return f"PRNG key {spec['key_dtype']} with data {text}"
    return text if spec["kind"] == "array" else f"Python {spec['kind']}"


def _restore_like(value: Any, template: Any) -> Any:
    """``value`` as the same kind of object as ``template``: JAX array, numpy or scalar."""
    if isinstance(template, jax.Array):
        return jax.device_put(value, template.sharding)
    if isinstance(template, jax.ShapeDtypeStruct):
        return jax.device_put(value)
    if isinstance(template, np.generic):
        return template.dtype.type(value)
    return value


def load(path: str | Path, like: Any = None) -> tuple[Any, dict[str, Any]]:
    """Read a checkpoint written by :func:`save`, verifying it completely.

    Args:
      path: the checkpoint file.
      like: optional template pytree (e.g. a freshly initialised carry, or its
        ``jax.eval_shape``): the result gets its structure and leaf types (JAX arrays on the
        template's devices, numpy arrays, Python scalars) after its key paths, dtypes and
        shapes are checked against the file. Without it, the result is nested dicts and
        lists of numpy arrays, typed keys and Python scalars.

    Returns:
      ``(tree, metadata)``.

    Raises:
      CheckpointError: the file is missing, truncated, not a checkpoint, of another format
        version, fails a dtype/shape or checksum check, or does not match ``like`` (the
        message names the first differing leaf, expected vs found).
    """
    path = Path(path)
    with _open(path) as zf:
        header = _read_header(zf, path)
        entries = header["leaves"]
        arrays = []
        for i, entry in enumerate(entries):
            array = _read_member(zf, f"leaf_{i:05d}.npy", path)
            stored = _storage_dtype(np.dtype(jnp.dtype(entry["dtype"])))
            if list(array.shape) != entry["shape"] or array.dtype != stored:
                raise CheckpointError(
                    f"{path}: leaf {entry['path']} is {array.dtype}{list(array.shape)} in the "
                    f"file but {entry['dtype']}{entry['shape']} in the header; corrupt file"
                )
            arrays.append(array)
    if _sha256(arrays, header) != header["sha256"]:
        raise CheckpointError(
            f"{path}: SHA-256 checksum mismatch: the arrays or the header are not the ones it "
            "was written with (corrupt or tampered file)"
        )
    values = [_from_numpy(a, e) for a, e in zip(arrays, entries, strict=True)]
    if like is None:
        return _nest([e["key"] for e in entries], values), header["metadata"]
    treedef, templates = _check_template(like, entries, path)
    restored = [_restore_like(v, t) for v, t in zip(values, templates, strict=True)]
    return jax.tree_util.tree_unflatten(treedef, restored), header["metadata"]


def metadata(path: str | Path) -> dict[str, Any]:
    """The metadata of a checkpoint from its header alone (arrays are not read or verified).

    Raises:
      CheckpointError: the file is missing, not a zip file or not a uavpath checkpoint.
    """
    path = Path(path)
    with _open(path) as zf:
        return _read_header(zf, path)["metadata"]


def _open(path: Path) -> zipfile.ZipFile:
    """The checkpoint at ``path`` as an open zip file, or a :class:`CheckpointError` saying why
    it cannot be read."""
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        return zipfile.ZipFile(path)
    except PermissionError as e:
        raise CheckpointError(f"cannot read the checkpoint {path}: {e.strerror or e}") from e
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise CheckpointError(
            f"{path} is not a complete checkpoint (truncated or not a zip file: {e})"
        ) from e


def latest(run_dir: str | Path) -> Path | None:
    """The checkpoint of ``run_dir`` (``run_dir / CHECKPOINT_FILE``), or ``None`` if none."""
    path = Path(run_dir) / CHECKPOINT_FILE
    return path if path.is_file() else None


# --------------------------------------------------------------------------- interrupts


class GracefulInterrupt:
    """Turn SIGINT/SIGTERM into a flag the training loop checks between chunks.

    ::

        with GracefulInterrupt() as stop:
            while not done:
                carry = run_chunk(carry)
                if stop.requested:
                    checkpoint.save(run_dir / CHECKPOINT_FILE, carry, meta)
                    break

    The first signal sets :attr:`requested` (and :attr:`signal_name`) and prints what
    happens next; a second SIGINT raises ``KeyboardInterrupt`` as soon as Python runs
    again (a jitted chunk in progress finishes first), and a third ends the process.

    Enter it before any JAX work (compiling, initialising): a plain ``KeyboardInterrupt``
    raised while JAX runs Python callbacks can be swallowed there ("Exception ignored in
    _xla_gc_callback") and the Ctrl+C lost; a flag cannot be. The previous handlers come back on
    exit. Signals can only be caught in the main thread: entering from another raises
    ``RuntimeError``.
    """

    _SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self.signal_name: str | None = None
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested and signum == signal.SIGINT:
            # If this KeyboardInterrupt lands where Python ignores exceptions (a garbage
            # collector callback inside JAX), the next Ctrl+C ends the process the OS's way.
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            raise KeyboardInterrupt
        if self.requested:
            return
        self.requested = True
        self.signum = signum
        self.signal_name = signal.Signals(signum).name
        print(
            f"\nuavpath: {self.signal_name} received; finishing the current chunk, saving a "
            "checkpoint and exiting (press Ctrl+C again to abort without saving)",
            file=sys.stderr,
            flush=True,
        )

    def __enter__(self) -> GracefulInterrupt:
        if threading.current_thread() is not threading.main_thread():
            raise RuntimeError("GracefulInterrupt can only be used in the main thread")
        for signum in self._SIGNALS:
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info: Any) -> None:
        for signum, handler in self._previous.items():
            # None: a handler not installed from Python, which cannot be reinstated
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
        self._previous.clear()


@contextlib.contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """For the block, SIGTERM raises :class:`Interrupted` (exit status 143) where SIGINT raises
    ``KeyboardInterrupt``: for a process that only waits (a benchmark's parent, whose children
    checkpoint when it stops them), so that both signals end it the same way. A
    :class:`GracefulInterrupt` entered inside takes precedence while it is held."""

    def handle(signum: int, frame: Any) -> None:
        raise Interrupted(f"{signal.Signals(signum).name} received", signum)

    previous = signal.signal(signal.SIGTERM, handle)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)
