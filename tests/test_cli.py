"""The ``uavpath`` command line: pictures, GIFs, the preset list, and one-line errors."""

from __future__ import annotations

import re
import subprocess
import sys

import imageio.v3 as iio
import pytest

from uavpath import cli
from uavpath.world.scenario import PRESETS


def test_scenarios_lists_every_preset(capsys):
    assert cli.main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in [f"E{i}" for i in range(1, 9)]:
        assert re.search(rf"^{name}\s+{re.escape(PRESETS[name].description)}$", out, re.M)


def test_show_writes_a_png_of_the_requested_size(tmp_path, capsys):
    out = tmp_path / "world.png"
    assert cli.main(["show", "E5", "--seed", "0", "--out", str(out), "--size", "320x240"]) == 0
    assert iio.imread(out).shape == (240, 320, 3)
    assert "step 0" in capsys.readouterr().out


def test_show_after_steps_of_a_policy(tmp_path, capsys):
    out = tmp_path / "w.png"
    args = ["show", "E5", "--steps", "3", "--policy", "goal", "--no-lidar", "--out", str(out),
            "--size", "200x150"]
    assert cli.main(args) == 0
    assert "step 3" in capsys.readouterr().out
    assert iio.imread(out).shape == (150, 200, 3)


@pytest.mark.parametrize("every", [1, 2])
def test_render_gif_has_one_frame_per_drawn_state(tmp_path, capsys, every):
    # Hover: seed 0 ends nothing in 5 steps, so the frame count is known exactly.
    gif = tmp_path / "ep.gif"
    args = ["render", "E5", "--policy", "hover", "--gif", str(gif), "--max-steps", "5",
            "--every", str(every), "--size", "200x150"]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    steps = int(re.search(r"(\d+) steps, return -?\d+\.\d+", out).group(1))
    assert steps == 5
    expected = {1: 6, 2: 4}[every]  # states 0..5, or 0, 2, 4 and the last one
    assert iio.imread(gif, index=None).shape[:3] == (expected, 150, 200)
    assert f"({expected} frames)" in out


def test_frame_indices_always_end_on_the_last_state():
    assert cli.frame_indices(6, 1) == [0, 1, 2, 3, 4, 5]
    assert cli.frame_indices(6, 2) == [0, 2, 4, 5]
    assert cli.frame_indices(7, 3) == [0, 3, 6]
    assert cli.frame_indices(1, 4) == [0]


def test_unknown_scenario_is_a_one_line_usage_error(tmp_path, capsys):
    assert cli.main(["show", "E99", "--out", str(tmp_path / "x.png")]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert "'E99'" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.png").exists()


def test_bad_toml_names_the_field(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\n[[obstacles]]\nkind = "cylinder"\ncount = 2\nradius = -1\n'
                   "height = 50\n")
    assert cli.main(["render", str(bad), "--gif", str(tmp_path / "x.gif")]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert "obstacles[0].radius" in err and str(bad) in err
    assert len(err.strip().splitlines()) == 1


def test_the_process_exit_status_is_2():
    proc = subprocess.run(
        [sys.executable, "-m", "uavpath.cli", "show", "nowhere"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert "nowhere" in proc.stderr and "Traceback" not in proc.stderr


def test_a_reader_that_leaves_early_is_no_error():
    # `uavpath scenarios | head -1`: the pipe closes after one line
    proc = subprocess.Popen([sys.executable, "-m", "uavpath.cli", "scenarios"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, bufsize=0)
    proc.stdout.close()  # before a line is read: every write after this one breaks the pipe
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 1 and err == ""
