"""Files and links (issue 33): no command writes over a file that a run or results folder's
owner writes, onto a device or pipe, or through a symbolic link out of its folders.

Devices are scratch nodes made in a temporary folder (``os.mknod``, as root), never a real
``/dev`` node: a copy of ``/dev/null`` (1, 3) is harmless whatever a failing test does with it.
The tests that need one are skipped where it cannot be made.
"""

from __future__ import annotations

import os
import shutil
import stat
from pathlib import Path

import pytest

from uavpath import cli, files
from uavpath.experiments import benchmark, checkpoint, export, rundir, train, validation
from uavpath.experiments import teacher as teachers
from uavpath.experiments.episodes import COMPRESSED_FILE, EPISODES_FILE
from uavpath.experiments.report.figures import FIGURES_DIR
from uavpath.experiments.resume_checks import METRICS_FILE

TINY = dict(
    algo="td3", scenario="E0", steps=300, episodes=None, chunk=150, checkpoint_every=1,
    progress=False, agent={"learning_starts": 150, "hidden": [16, 16], "replay": {"capacity": 512}},
    env={"max_steps": 30},
)
SMOKE = Path(__file__).resolve().parents[1] / "benchmarks" / "smoke.toml"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return train.run(train.RunConfig(**TINY), out=tmp_path_factory.mktemp("links") / "run")


@pytest.fixture
def copy(run, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(run, dst)
    return dst


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def scratch_null(path: Path) -> Path:
    """A character device like /dev/null at ``path``, or skip the test."""
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except (PermissionError, OSError) as exc:
        pytest.skip(f"cannot make a device node here: {exc}")
    return path


def one_line_error(capsys, code: int) -> str:
    err = capsys.readouterr().err.strip()
    assert code == 2 and "Traceback" not in err, err
    assert len(err.splitlines()) == 1, err
    return err


def test_the_owned_names_are_those_the_modules_write():
    assert {checkpoint.CHECKPOINT_FILE, EPISODES_FILE, COMPRESSED_FILE, METRICS_FILE,
            validation.VALIDATION_FILE, validation.SELECTED_FILE, validation.SCHEMA1_FILE, rundir.MANIFEST,
            rundir.LOCK_FILE, teachers.TEACHER_FILE} <= rundir.RUN_FILES
    assert {benchmark.BENCHMARK_FILE, benchmark.TRIALS_DIR, benchmark.BASELINES_DIR, FIGURES_DIR,
            rundir.LOCK_FILE} <= rundir.RESULTS_FILES


def only_owned(run_dir: Path) -> None:
    """Every entry a run of ``uavpath train`` wrote in ``run_dir`` is one the run owns
    (``rundir.RUN_FILES``), so no output option can replace it; called on a finished run of
    each learner (here and in test_ppo_run, test_ppo_gru_run and test_dagger)."""
    written = {p.name for p in Path(run_dir).iterdir()}
    assert written <= rundir.RUN_FILES, f"not in rundir.RunFile: {sorted(written - rundir.RUN_FILES)}"


def test_a_finished_run_writes_only_what_the_run_owns(run, tmp_path, capsys):
    only_owned(run)
    sac = dict(TINY, algo="sac", validate_every=1, validate_episodes=2, snapshot_every=2)
    sac_run = train.run(train.RunConfig(**sac), out=tmp_path / "sac")
    assert cli.main(["plot", str(sac_run)]) == 0
    capsys.readouterr()
    assert {"snapshots", "selected.npz", "validation.jsonl", "training.png"} <= {
        p.name for p in sac_run.iterdir()}
    only_owned(sac_run)


# --------------------------------------------------------------------------- 1: owned files

OWNED = [  # (id, argv given the run folder r and a results folder b)
    ("export-onto-checkpoint", lambda r, b: ["export", str(r), "--onnx", f"{r}/checkpoint.npz"]),
    ("export-manifest-onto-run-json", lambda r, b: ["export", str(r), "--onnx", f"{r}/run"]),
    ("evaluate-json-onto-episodes", lambda r, b: ["evaluate", "--policy", "goal", "--scenarios", "E0",
                                                  "--episodes", "2", "--json", f"{r}/episodes.csv"]),
    ("evaluate-json-onto-compressed-episodes",
     lambda r, b: ["evaluate", "--policy", "goal", "--scenarios", "E0", "--episodes", "2", "--json",
                   f"{r}/episodes.csv.gz"]),
    ("show-out-onto-checkpoint", lambda r, b: ["show", "E0", "--out", f"{r}/checkpoint.npz"]),
    ("render-gif-onto-metrics", lambda r, b: ["render", "E0", "--gif", f"{r}/metrics.jsonl"]),
    ("plot-out-onto-run-json", lambda r, b: ["plot", str(r), "--out", f"{r}/run.json"]),
    ("show-out-into-snapshots", lambda r, b: ["show", "E0", "--out", f"{r}/snapshots/x.png"]),
    ("evaluate-json-onto-benchmark-record",
     lambda r, b: ["evaluate", "--policy", "goal", "--scenarios", "E0", "--episodes", "2", "--json",
                   f"{b}/benchmark.json"]),
    ("evaluate-json-onto-teacher-record",  # a DAgger student's record of its teacher (issue 44)
     lambda r, b: ["evaluate", "--policy", "goal", "--scenarios", "E0", "--episodes", "2", "--json",
                   f"{r}/teacher.json"]),
    ("export-manifest-onto-teacher-record", lambda r, b: ["export", "best", "--onnx", f"{r}/teacher"]),
    ("show-out-into-trials", lambda r, b: ["show", "E0", "--out", f"{b}/trials/x-E1-s0/result.json"]),
]


@pytest.mark.parametrize("argv", [c[1] for c in OWNED], ids=[c[0] for c in OWNED])
def test_no_output_option_names_a_file_a_run_or_results_folder_owns(copy, tmp_path, capsys, argv):
    results = tmp_path / "results"
    (results / "trials" / "x-E1-s0").mkdir(parents=True)
    (results / "benchmark.json").write_text("{}\n")
    (copy / "snapshots").mkdir()
    before = snapshot(copy), snapshot(results)
    err = one_line_error(capsys, cli.main(argv(copy, results)))
    assert "uavpath writes itself" in err
    assert (snapshot(copy), snapshot(results)) == before


def test_a_new_file_in_a_run_folder_and_plots_own_picture_are_allowed(copy, capsys):
    assert cli.main(["plot", str(copy)]) == 0  # RUN/training.png is plot's own
    assert cli.main(["plot", str(copy), "--out", f"{copy}/mine.png"]) == 0
    assert (copy / "training.png").is_file() and (copy / "mine.png").is_file()
    capsys.readouterr()


# --------------------------------------------------------------------------- 2: special files

TARGETS = [  # (option, argv given the target t)
    ("--json", lambda t: ["evaluate", "--policy", "goal", "--scenarios", "E0", "--episodes", "2",
                          "--json", str(t)]),
    ("--out", lambda t: ["show", "E0", "--out", str(t), "--size", "64x64"]),
    ("--gif", lambda t: ["render", "E0", "--gif", str(t), "--max-steps", "2"]),
    ("--onnx", lambda t: ["export", "best", "--onnx", str(t)]),
]


@pytest.mark.parametrize("kind", ["device", "fifo", "link-to-fifo", "link-to-file"])
@pytest.mark.parametrize(("option", "argv"), TARGETS, ids=[t[0] for t in TARGETS])
def test_an_output_that_exists_and_is_not_a_regular_file_is_refused(tmp_path, capsys, kind, option, argv):
    """A device (as /dev/null), a pipe, or a link (as /dev/stdout, a link to a pipe): refused,
    and left as it was; the atomic rename would have replaced it with a regular file."""
    target = tmp_path / "target"
    if kind == "device":
        scratch_null(target)
    elif kind == "fifo":
        os.mkfifo(target)
    else:
        pointee = tmp_path / "pointee"
        os.mkfifo(pointee) if kind == "link-to-fifo" else pointee.write_text("keep\n")
        target.symlink_to(pointee)
    before = os.lstat(target)
    err = one_line_error(capsys, cli.main(argv(target)))
    assert option in err and str(target) in err
    after = os.lstat(target)
    assert (after.st_mode, after.st_ino) == (before.st_mode, before.st_ino)
    if kind == "link-to-file":
        assert (tmp_path / "pointee").read_text() == "keep\n"


def test_atomic_writes_replace_only_regular_files(tmp_path):
    fifo, link = tmp_path / "fifo", tmp_path / "link"
    os.mkfifo(fifo)
    link.symlink_to(tmp_path / "elsewhere")
    for path in (fifo, link, tmp_path):
        with pytest.raises(files.NotARegularFile, match="not a regular file"):
            files.atomic_write_text(path, "x")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and link.is_symlink()
    assert not (tmp_path / "elsewhere").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


# --------------------------------------------------------------------------- 3: links inside folders


@pytest.mark.parametrize("name", [rundir.LOCK_FILE, "episodes.csv", "episodes.csv.gz", "metrics.jsonl", "tb"])
def test_a_link_inside_a_run_folder_is_refused_before_anything_is_written(copy, tmp_path, capsys, name):
    outside = tmp_path / "outside"
    outside.mkdir()
    entry = copy / name
    if entry.is_dir():
        shutil.rmtree(entry)
    elif entry.is_file():
        (outside / name).write_bytes(entry.read_bytes())  # the link's target: the file's content
        entry.unlink()
    entry.symlink_to(outside / name if (outside / name).exists() else outside)
    before, outside_before = snapshot(copy), snapshot(outside)
    err = one_line_error(capsys, cli.main(["train", "--resume", str(copy), "--steps", "450"]))
    assert "symbolic link" in err and name in err
    assert snapshot(copy) == before and snapshot(outside) == outside_before


def test_a_link_inside_a_results_folder_is_refused(tmp_path, capsys):
    results, outside = tmp_path / "results", tmp_path / "outside"
    results.mkdir()
    outside.write_text("not yours\n")
    (results / rundir.LOCK_FILE).symlink_to(outside)
    err = one_line_error(capsys, cli.main(["benchmark", str(SMOKE), "--out", str(results)]))
    assert "symbolic link" in err and rundir.LOCK_FILE in err
    assert outside.read_text() == "not yours\n" and sorted(p.name for p in results.iterdir()) == [".lock"]


def test_files_updated_in_place_are_never_opened_through_a_link_or_as_a_pipe(tmp_path):
    outside = tmp_path / "outside.jsonl"
    outside.write_text('{"a":1}\n')
    (tmp_path / "log.jsonl").symlink_to(outside)
    with pytest.raises(files.NotARegularFile, match="symbolic link"):
        files.append_jsonl(tmp_path / "log.jsonl", {"b": 2})
    assert outside.read_text() == '{"a":1}\n'
    os.mkfifo(tmp_path / "pipe")
    with pytest.raises(files.NotARegularFile, match="pipe"):  # refused at once, not blocked on
        files.append_jsonl(tmp_path / "pipe", {"b": 2})
    with pytest.raises(rundir.RunDirError, match="symbolic link"):
        (tmp_path / "lockdir").mkdir()
        (tmp_path / "lockdir" / rundir.LOCK_FILE).symlink_to(outside)
        with rundir.lock(tmp_path / "lockdir"):
            pass
    assert outside.read_text() == '{"a":1}\n'


def test_export_checks_both_of_its_files(tmp_path, capsys):
    """``--onnx F`` also writes ``F.json``: a FIFO there is refused before the export starts."""
    target = tmp_path / "p.onnx"
    os.mkfifo(export.manifest_path(target))
    err = one_line_error(capsys, cli.main(["export", "best", "--onnx", str(target)]))
    assert "p.onnx.json" in err and not target.exists()
