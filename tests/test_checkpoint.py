"""Checkpoints: bitwise round trips, atomic replacement, and a clear error for every damage."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import threading
import time
import zipfile
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavpath.experiments import checkpoint
from uavpath.experiments.checkpoint import CHECKPOINT_FILE, CheckpointError, GracefulInterrupt


class Opt(NamedTuple):
    count: jax.Array
    mu: dict


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    params: dict
    opt: Opt
    key: jax.Array
    raw_key: jax.Array
    flags: np.ndarray
    step: int


def make_state(seed: int = 0, width: int = 4) -> State:
    k = jax.random.key(seed)
    w = jax.random.normal(k, (3, width), jnp.float32)
    return State(
        params={"dense": {"w": w, "b": jnp.full(width, -0.0, jnp.float32)}, "scale": w[0, 0]},
        opt=Opt(count=jnp.array(7, jnp.int32), mu={"w": w * 1e-30, "b": jnp.zeros(width)}),
        key=jax.random.split(k)[1],
        raw_key=jax.random.PRNGKey(seed + 1),
        flags=np.array([True, False, True]),
        step=123,
    )


def assert_bitwise_equal(a, b):
    flat_a, tree_a = jax.tree_util.tree_flatten(a)
    flat_b, tree_b = jax.tree_util.tree_flatten(b)
    assert tree_a == tree_b
    for x, y in zip(flat_a, flat_b, strict=True):
        assert type(x) is type(y)
        if isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            assert x.dtype == y.dtype
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()


@pytest.fixture
def saved(tmp_path):
    state = make_state()
    path = checkpoint.save(tmp_path / CHECKPOINT_FILE, state, {"step": 123, "algo": "itd3"})
    return path, state


def test_round_trip_into_template_is_bitwise(saved):
    path, state = saved
    restored, metadata = checkpoint.load(path, like=make_state(seed=5))
    assert_bitwise_equal(restored, state)
    assert metadata == {"step": 123, "algo": "itd3"}
    # -0.0 and denormals survive, and the typed key still draws the same numbers
    assert np.signbit(restored.params["dense"]["b"]).all()
    assert jnp.array_equal(jax.random.uniform(restored.key), jax.random.uniform(state.key))


def test_round_trip_into_abstract_template(saved):
    path, state = saved
    abstract = jax.eval_shape(make_state)  # Python ints become int32 structs: put one back
    restored, _ = checkpoint.load(path, like=dataclasses.replace(abstract, step=0))
    assert isinstance(restored.params["dense"]["w"], jax.Array)
    assert jnp.array_equal(jax.random.key_data(restored.key), jax.random.key_data(state.key))


def test_load_without_template_gives_nested_plain_containers(saved):
    path, state = saved
    tree, _ = checkpoint.load(path)
    assert tree["step"] == 123 and type(tree["step"]) is int
    assert tree["opt"]["count"].dtype == np.int32
    assert tree["raw_key"].dtype == np.uint32
    assert tree["flags"].dtype == np.bool_
    np.testing.assert_array_equal(tree["params"]["dense"]["w"], state.params["dense"]["w"])
    assert jnp.array_equal(jax.random.key_data(tree["key"]), jax.random.key_data(state.key))


def test_bfloat16_and_lists_round_trip(tmp_path):
    tree = {"h": jnp.linspace(-1, 1, 5, dtype=jnp.bfloat16), "l": [np.uint32(3), 2.5, False]}
    path = checkpoint.save(tmp_path / "c.npz", tree)
    restored, metadata = checkpoint.load(path, like=tree)
    assert_bitwise_equal(restored, tree)
    assert metadata == {}


def test_optax_state_round_trips(tmp_path):
    optax = pytest.importorskip("optax")
    params = make_state().params
    tx = optax.chain(optax.clip_by_global_norm(1.0), optax.adam(1e-3))
    opt_state = tx.init(params)
    _, opt_state = tx.update(params, opt_state)  # non-trivial moments and count
    path = checkpoint.save(tmp_path / "c.npz", opt_state)
    restored, _ = checkpoint.load(path, like=tx.init(params))
    assert_bitwise_equal(restored, opt_state)


def test_unsupported_leaf_is_refused_by_path(tmp_path):
    with pytest.raises(TypeError, match=r"\['name'\].*str"):
        checkpoint.save(tmp_path / "c.npz", {"name": "itd3"})
    assert not list(tmp_path.iterdir())


def test_crash_during_replace_keeps_previous_checkpoint(saved, monkeypatch):
    path, state = saved

    def crash(*args):
        raise OSError("simulated crash before the rename")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="simulated"):
        checkpoint.save(path, make_state(seed=9), {"step": 999})
    monkeypatch.undo()
    assert sorted(p.name for p in path.parent.iterdir()) == [CHECKPOINT_FILE]
    assert checkpoint.latest(path.parent) == path
    restored, metadata = checkpoint.load(path, like=state)
    assert metadata["step"] == 123
    assert_bitwise_equal(restored, state)


def test_crash_while_writing_leaves_previous_and_stray_temp_is_ignored(saved, monkeypatch):
    path, state = saved
    write_array = np.lib.format.write_array
    calls = []

    def dies_on_third_leaf(*args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise MemoryError("simulated failure mid-write")
        return write_array(*args, **kwargs)

    monkeypatch.setattr(np.lib.format, "write_array", dies_on_third_leaf)
    with pytest.raises(MemoryError):
        checkpoint.save(path, make_state(seed=9))
    monkeypatch.undo()
    assert checkpoint.load(path)[1]["step"] == 123
    # A save killed hard leaves its temp file: never taken for the checkpoint, removed later.
    stray = path.parent / f".{CHECKPOINT_FILE}.tmp-1-deadbeef"
    stray.write_bytes(b"partial")
    assert checkpoint.latest(path.parent) == path
    checkpoint.save(path, state, {"step": 124})
    assert not stray.exists()
    assert checkpoint.load(path)[1]["step"] == 124


def test_latest_is_none_without_checkpoint(tmp_path):
    assert checkpoint.latest(tmp_path) is None
    (tmp_path / f".{CHECKPOINT_FILE}.tmp-1-deadbeef").write_bytes(b"x")
    assert checkpoint.latest(tmp_path) is None


def test_missing_file(tmp_path):
    with pytest.raises(CheckpointError, match=f"no checkpoint at {tmp_path}"):
        checkpoint.load(tmp_path / CHECKPOINT_FILE)


@pytest.mark.parametrize("keep", [0, 10, 0.5, -22, -1])
def test_truncated_file(saved, keep):
    path, _ = saved
    data = path.read_bytes()
    n = int(len(data) * keep) if isinstance(keep, float) else keep % len(data)
    path.write_bytes(data[:n])
    with pytest.raises(CheckpointError, match=str(path)):
        checkpoint.load(path)


def test_flipped_byte_in_payload(saved):
    path, state = saved
    data = bytearray(path.read_bytes())
    needle = np.asarray(state.params["dense"]["w"]).tobytes()
    at = data.find(needle)
    assert at > 0
    data[at + 5] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=f"{path}.*checksum"):
        checkpoint.load(path)


def rewrite_members(path, change):
    """Rewrite the zip at ``path`` with ``change(name, bytes) -> bytes`` (valid zip CRCs)."""
    with zipfile.ZipFile(path) as zf:
        members = {name: zf.read(name) for name in zf.namelist()}
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, change(name, data))


def npy_bytes(array):
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def test_sha256_catches_payload_that_zip_crc_accepts(saved):
    path, _ = saved

    def change(name, data):
        if name == "leaf_00000.npy":
            array = np.lib.format.read_array(io.BytesIO(data)).copy()
            array.flat[0] += 1
            return npy_bytes(array)
        return data

    rewrite_members(path, change)
    with pytest.raises(CheckpointError, match="SHA-256 checksum mismatch"):
        checkpoint.load(path)


def change_header(path, edit):
    def change(name, data):
        if name != "__header__.npy":
            return data
        header = json.loads(np.lib.format.read_array(io.BytesIO(data)).tobytes())
        edit(header)
        return npy_bytes(np.frombuffer(json.dumps(header).encode(), np.uint8))

    rewrite_members(path, change)


def test_wrong_format_version(saved):
    path, _ = saved
    change_header(path, lambda h: h.update(version=99))
    with pytest.raises(CheckpointError, match=f"{path}: checkpoint format version 99"):
        checkpoint.load(path)


def test_header_shape_disagreeing_with_member(saved):
    path, _ = saved
    change_header(path, lambda h: h["leaves"][0].update(shape=[4, 3]))
    with pytest.raises(CheckpointError, match="in the header; corrupt file"):
        checkpoint.load(path)


def test_foreign_npz_is_not_a_checkpoint(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, a=np.zeros(3))
    with pytest.raises(CheckpointError, match="not a uavpath checkpoint"):
        checkpoint.load(path)


@pytest.mark.parametrize(
    ("template", "message"),
    [
        (
            make_state(width=5),
            r"leaf \.params\['dense'\]\['b'\] does not match the template: "
            r"expected float32\[5\], found float32\[4\]",
        ),
        (
            dataclasses.replace(make_state(), flags=np.zeros(3, np.int32)),
            r"leaf \.flags does not match .*expected int32\[3\], found bool\[3\]",
        ),
        (
            dataclasses.replace(make_state(), key=jax.random.PRNGKey(0)),
            r"leaf \.key does not match .*expected uint32\[2\], found PRNG key key<fry>",
        ),
        (
            dataclasses.replace(make_state(), params={"dense": make_state().params["dense"]}),
            r"the checkpoint has \.params\['scale'\], the template does not",
        ),
        (
            dataclasses.replace(make_state(), opt=Opt(jnp.array(0), dict(w=0.0, v=0.0, b=0))),
            r"the template has \.opt\.mu\['v'\], the checkpoint does not",
        ),
    ],
    ids=["shape", "dtype", "raw-vs-typed-key", "extra-key", "missing-key"],
)
def test_template_mismatch_names_the_path(saved, template, message):
    path, _ = saved
    with pytest.raises(CheckpointError, match=message):
        checkpoint.load(path, like=template)


WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from uavpath.experiments import checkpoint

    path = sys.argv[1]
    for step in range(1, 10**6):
        tree = {"step": step, "data": np.full(1 << 20, step, np.int32)}  # 4 MB
        checkpoint.save(path, tree, {"step": step})
        print(step, flush=True)
    """
)


def test_sigkill_during_saves_leaves_a_loadable_checkpoint(tmp_path):
    path = tmp_path / CHECKPOINT_FILE
    rng = random.Random()
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        proc.stdout.readline()  # the first checkpoint is complete
        time.sleep(rng.uniform(0.0, 0.5))
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert checkpoint.latest(tmp_path) == path
    tree, metadata = checkpoint.load(path)
    assert metadata["step"] == tree["step"] >= 1
    assert (tree["data"] == tree["step"]).all()


def test_graceful_interrupt_sets_flag_and_restores_handlers():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    with GracefulInterrupt() as stop:
        assert not stop.requested
        os.kill(os.getpid(), signal.SIGTERM)
        deadline = time.monotonic() + 5
        while not stop.requested and time.monotonic() < deadline:
            time.sleep(0.001)  # Python runs the handler between bytecodes
        assert stop.requested and stop.signal_name == "SIGTERM"
        os.kill(os.getpid(), signal.SIGTERM)  # a repeated SIGTERM changes nothing
        time.sleep(0.01)
    assert {s: signal.getsignal(s) for s in before} == before


def test_second_sigint_raises_keyboard_interrupt(capsys):
    with pytest.raises(KeyboardInterrupt), GracefulInterrupt() as stop:
        signal.raise_signal(signal.SIGINT)
        assert stop.requested
        signal.raise_signal(signal.SIGINT)
        pytest.fail("the second SIGINT did not interrupt")
    assert "SIGINT received" in capsys.readouterr().err


def test_graceful_interrupt_only_in_main_thread():
    errors = []

    def enter():
        try:
            with GracefulInterrupt():
                pass
        except RuntimeError as e:
            errors.append(str(e))

    thread = threading.Thread(target=enter)
    thread.start()
    thread.join()
    assert errors == ["GracefulInterrupt can only be used in the main thread"]
