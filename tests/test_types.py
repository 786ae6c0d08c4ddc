"""The package type-checks: mypy at the level pyproject.toml's [tool.mypy] sets (its default
checks: annotated functions and their calls) reports nothing on src/uavpath."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _mypy(args: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[str, str, int]:
    api = pytest.importorskip("mypy.api")
    monkeypatch.chdir(ROOT)  # where [tool.mypy]'s files = ["src/uavpath"] points
    return api.run(["--config-file", str(ROOT / "pyproject.toml"),
                    "--cache-dir", str(tmp_path / "mypy-cache"), *args])


@pytest.mark.slow
def test_the_package_type_checks(tmp_path, monkeypatch):
    stdout, stderr, status = _mypy([], tmp_path, monkeypatch)
    assert status == 0, f"mypy found errors:\n{stdout}{stderr}"
    assert "Success" in stdout, stdout


def test_the_check_catches_a_type_error(tmp_path, monkeypatch):
    bad = tmp_path / "bad.py"
    bad.write_text('x: int = "a"\n')
    stdout, stderr, status = _mypy([str(bad)], tmp_path, monkeypatch)
    assert status == 1, f"mypy passed a wrong annotation:\n{stdout}{stderr}"
    assert "bad.py:1: error: Incompatible types in assignment" in stdout, stdout
