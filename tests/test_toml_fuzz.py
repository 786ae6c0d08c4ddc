"""Fuzzed TOML files: mutations of the shipped scenario, run and benchmark files are valid or a
ConfigError naming the file and the field, and at the command line one line with status 2;
never another exception. Validation only (no layout sampling, no training): a few seconds.
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import random
import stat
import threading
from pathlib import Path

import pytest
import tomli_w

from uavpath import cli
from uavpath.experiments.benchmark import BenchmarkConfig
from uavpath.experiments.train import RunConfig
from uavpath.validate import ConfigError, read_toml
from uavpath.world import scenario as scenario_lib

ROOT = Path(__file__).resolve().parents[1]
SEED = 15
CASES_PER_FILE = 30

RUN_TOML = {  # docs/training.md's example of a --config file
    "run": {"chunk": 1000},
    "agent": {"hidden": [64, 64], "learning_starts": 5000, "replay": {"alpha": 0.7}},
    "env": {"reward": "progress"},
}


def _bases() -> list[tuple[str, str, dict]]:
    """(kind, name, data) of every file to mutate: the presets as scenario files, a run
    config, and the shipped benchmark files."""
    presets = sorted(scenario_lib.PRESETS.items())
    bases = [("scenario", name, scenario_lib.to_dict(sc)) for name, sc in presets]
    custom = {"lidar_range": 80.0, "world_size": [400.0, 400.0, 100.0]}
    e5 = scenario_lib.to_dict(scenario_lib.PRESETS["E5"])
    bases.append(("scenario", "E5-custom", {**e5, "env": custom}))
    bases.append(("run", "training-md", RUN_TOML))
    benchmark_files = [*(ROOT / "benchmarks").glob("*.toml"), *(ROOT / "research/benchmarks").glob("*.toml")]
    for path in sorted(benchmark_files):
        bases.append(("benchmark", path.stem, read_toml(path)))
    return bases


def _load(kind: str, path: Path) -> None:
    """Read and validate ``path`` as a file of ``kind``, as the CLI does before any work."""
    if kind == "scenario":
        scenario_lib.from_dict(read_toml(path), source=str(path), default_name=path.stem)
    elif kind == "run":
        RunConfig.from_toml(path)
    else:
        BenchmarkConfig.from_toml(path)


def _paths(data, prefix=()):
    """Every (path, value) below ``data``: keys of tables, indices of arrays."""
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in items:
        yield (*prefix, key), value
        yield from _paths(value, (*prefix, key))


def _set(data, path, value):
    for key in path[:-1]:
        data = data[key]
    data[path[-1]] = value


NASTY = [1e308, -1e308, math.nan, math.inf, -math.inf, 10**30, -(10**30), 0, -1, True, "", "x" * 300,
         [], [1, "a"], {}, {"k": 1}, [{"a": 1}], 1.5]


def _mutate(data: dict, rng: random.Random) -> tuple[str, tuple]:
    """Change ``data`` in place one way; returns (what, path changed)."""
    paths = list(_paths(data))
    op = rng.choice(["type", "type", "number", "table-as-scalar", "array-of-tables", "unknown-key",
                     "deep", "drop"])
    tables = [(p, v) for p, v in paths if isinstance(v, dict)] + [((), data)]
    if op == "table-as-scalar" and len(tables) > 1:
        path, _ = rng.choice(tables[:-1])
        _set(data, path, rng.choice([5, "x", 1.5, True, [1, 2]]))
    elif op == "array-of-tables" and len(tables) > 1:
        path, value = rng.choice(tables[:-1])
        _set(data, path, [value, value])
    elif op == "unknown-key":
        path, table = rng.choice(tables)
        table["bogus_key"] = rng.choice([1, "x", {"a": 1}])
        path = (*path, "bogus_key")
    elif op == "deep":
        path, _ = rng.choice(paths)
        value = 1
        for _ in range(rng.choice([50, 200])):
            value = [value] if rng.random() < 0.5 else {"d": value}
        _set(data, path, value)
    elif op == "drop" and paths:
        path, _ = rng.choice(paths)
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        del parent[path[-1]]
    elif op == "number":
        numeric = [(p, v) for p, v in paths if isinstance(v, int | float) and not isinstance(v, bool)]
        path, _ = rng.choice(numeric or paths)
        _set(data, path, rng.choice(NASTY[:7]))
    else:
        path, _ = rng.choice(paths)
        _set(data, path, copy.deepcopy(rng.choice(NASTY)))
    return op, path


RAW = [  # mutations of the text itself
    lambda text, rng: text + "\nx = " + "[" * 3000 + "]" * 3000 + "\n",
    lambda text, rng: text + "\n[" + ".".join(["deep"] * 2000) + "]\nk = 1\n",
    lambda text, rng: text[: rng.randrange(len(text))],
    lambda text, rng: text + "\n" + "".join(chr(rng.randrange(1, 0x7F)) for _ in range(40)),
]


def _cases():
    rng = random.Random(SEED)
    cases = []
    for kind, name, base in _bases():
        for i in range(CASES_PER_FILE):
            data = copy.deepcopy(base)
            if i % 6 == 5:
                text = RAW[(i // 6) % len(RAW)](tomli_w.dumps(base), rng)
                cases.append((kind, f"{name}-{i}-raw", text.encode(), ()))
                continue
            try:
                op, path = _mutate(data, rng)
                text = tomli_w.dumps(data)
            except (TypeError, ValueError, RecursionError):  # not writable as TOML: write the base raw
                continue
            cases.append((kind, f"{name}-{i}-{op}", text.encode(), path))
        binary = bytes(rng.randrange(256) for _ in range(200))
        cases.append((kind, f"{name}-binary", binary, ()))
    return cases


CASES = _cases()


def test_the_fuzz_covers_every_kind_of_mutation():
    names = " ".join(c[1] for c in CASES)
    for op in ("type", "number", "table-as-scalar", "array-of-tables", "unknown-key", "deep", "raw",
               "binary"):
        assert f"-{op}" in names
    assert len(CASES) > 300


def test_fuzzed_files_are_valid_or_name_the_file_and_field(tmp_path, capsys):
    refused = 0
    for kind, name, content, path in CASES:
        file = tmp_path / f"{name}.toml"
        file.write_bytes(content)
        try:
            _load(kind, file)
        except ConfigError as err:
            refused += 1
            message = str(err)
            assert str(file) in message and err.field, (name, message)
            assert "\n" not in message and len(message) < 1000, (name, message)
            keys = [str(k) for k in path if isinstance(k, str)]
            assert err.field == "<file>" or not keys or any(k in message for k in keys), (name, path, message)
        else:
            continue
        # ... and the command line says it in one line with status 2, before any work.
        argv = {"scenario": ["show", str(file), "--out", str(tmp_path / "x.png")],
                "run": ["train", "--config", str(file)],
                "benchmark": ["benchmark", str(file), "--out", str(tmp_path / "results")]}[kind]
        assert cli.main(argv) == 2, name
        err_text = capsys.readouterr().err.strip()
        assert len(err_text.splitlines()) == 1 and str(file) in err_text, (name, err_text)
    assert refused > len(CASES) // 2  # the mutations do break the files


@pytest.mark.parametrize("kind", ["scenario", "run", "benchmark"])
def test_the_unmutated_files_load(tmp_path, kind):
    for base_kind, name, data, *_ in _bases():
        if base_kind == kind:
            file = tmp_path / f"{name}.toml"
            file.write_text(tomli_w.dumps(data))
            _load(kind, file)


# --------------------------------------------------------------------------- what is read (issue 33)

SHORT = ["--chunk", "1", "--steps", "1", "--no-progress"]
INPUTS = [  # (id, argv given the TOML input f and a scratch folder d)
    ("show", lambda f, d: ["show", str(f), "--out", f"{d}/x.png", "--size", "64x64"]),
    # --chunk 1 --steps 1: if the file were read as an empty config, training would be short
    ("train-config", lambda f, d: ["train", "--config", str(f), "--out", f"{d}/run", *SHORT]),
    ("train-scenario", lambda f, d: ["train", "--scenario", str(f), "--out", f"{d}/run", *SHORT]),
    ("evaluate-scenarios", lambda f, d: ["evaluate", "--policy", "goal", "--scenarios", str(f),
                                         "--episodes", "2"]),
    ("benchmark", lambda f, d: ["benchmark", str(f), "--out", f"{d}/results"]),
]


@contextlib.contextmanager
def _writer_after(fifo: Path, seconds: float = 10.0):
    """Code that waits for a FIFO's writer forever (the bug) gets one after ``seconds``, so that
    the test fails instead of hanging."""
    stop = threading.Event()

    def write() -> None:
        if stop.wait(seconds):
            return
        while not stop.is_set():
            try:
                fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
            except OSError:  # no reader (yet)
                stop.wait(0.1)
                continue
            os.write(fd, b"x = 1\n")
            os.close(fd)
            return

    thread = threading.Thread(target=write, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


@pytest.mark.parametrize("kind", ["device", "fifo", "huge"])
@pytest.mark.parametrize("argv", [i[1] for i in INPUTS], ids=[i[0] for i in INPUTS])
def test_toml_inputs_are_read_only_from_regular_files_of_at_most_1_mb(tmp_path, capsys, kind, argv):
    """A device (a scratch copy of /dev/null, as /dev/zero would fill the memory), a FIFO (which
    blocked forever) or a file over 1 MB is refused in one line, before it is read."""
    path = tmp_path / "in.toml"
    if kind == "device":
        try:
            os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        except OSError as exc:
            pytest.skip(f"cannot make a device node here: {exc}")
    elif kind == "fifo":
        os.mkfifo(path)
    else:
        path.write_text("# a comment\n" * 100_000)  # 1.2 MB of valid TOML
    with _writer_after(path) if kind == "fifo" else contextlib.nullcontext():
        code = cli.main(argv(path, tmp_path))
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert str(path) in err and ("larger than 1.0 MB" if kind == "huge" else "not a regular file") in err, err
