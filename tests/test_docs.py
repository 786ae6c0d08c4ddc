"""The documentation: every relative link and image resolves to a tracked file, and the
README's Python snippets run as written."""

from __future__ import annotations

import dataclasses
import os
import posixpath
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parents[1]

FENCE = re.compile(r"^ {0,3}(```|~~~)(.*?)\n(.*?)^ {0,3}\1[ \t]*$", re.S | re.M)
INLINE_CODE = re.compile(r"(`+).+?\1", re.S)
# [text](target "title") and ![alt](target); the text may hold one level of brackets.
INLINE_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^)\s>]*)>?(?:\s+[\"'(].*?)?\s*\)", re.S)
REFERENCE = re.compile(r"^ {0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.M)
HTML_SRC = re.compile(r"<(?:img|a)\b[^>]*?\b(?:src|href)\s*=\s*[\"']([^\"']+)[\"']", re.I)
EXTERNAL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:|^//")


def _git(*args: str) -> list[str]:
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"not a git checkout: {done.stderr.strip()}")
    return done.stdout.splitlines()


def _doc_files() -> list[str]:
    """README.md, docs/**/*.md and research/**/*.md, tracked or new (not ignored)."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        return ["README.md"]
    names = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "--",
         "README.md", "docs", "research"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.splitlines()
    return sorted({n for n in names if n == "README.md" or n.endswith(".md")})


def link_targets(text: str) -> list[str]:
    """Every link and image target in Markdown ``text``, outside code blocks and code spans."""
    text = FENCE.sub("", text)
    text = INLINE_CODE.sub("", text)
    targets = [m.group(1) for m in INLINE_LINK.finditer(text)]
    targets += [m.group(1) for m in REFERENCE.finditer(text)]
    targets += [m.group(1) for m in HTML_SRC.finditer(text)]
    return targets


def test_link_targets_finds_links_images_and_skips_code():
    text = (
        "See [a](docs/a.md#part), ![pic](img/p.png \"title\") and [b][ref].\n"
        "[ref]: ../b.md\n"
        "`[not](a-link.md)`\n"
        "```\n[nor](this.md)\n```\n"
        "[web](https://example.org) [top](#anchor) <img src=\"x.gif\">\n"
    )
    assert link_targets(text) == [
        "docs/a.md#part", "img/p.png", "https://example.org", "#anchor", "../b.md", "x.gif"
    ]


@pytest.mark.parametrize("doc", _doc_files())
def test_relative_links_resolve_to_tracked_files(doc):
    tracked = set(_git("ls-files"))
    tracked_dirs = {str(p) for name in tracked for p in Path(name).parents}
    here = posixpath.dirname(doc)
    dead = []
    for target in link_targets((ROOT / doc).read_text(encoding="utf-8")):
        if EXTERNAL.match(target):
            continue
        path = unquote(target.split("#", 1)[0].split("?", 1)[0])
        if not path:  # an anchor in this file
            continue
        # "/x" is the repository root on GitHub; anything else is relative to the file.
        name = posixpath.normpath(path.lstrip("/") if path.startswith("/") else posixpath.join(here, path))
        if name not in tracked and name not in tracked_dirs:
            dead.append(target)
    assert not dead, f"{doc}: links to files git does not track: {', '.join(dead)}"


# ---------------------------------------------------------------------------------------
# README snippets
# ---------------------------------------------------------------------------------------
NEEDS_TRAINING = re.compile(r"experiments\.train\b|\bloop\.train|\btrain\.run\(")


def readme_snippets() -> list[str]:
    """The README's Python code blocks that start with ``import``."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = []
    for match in FENCE.finditer(text):
        info, code = match.group(2).strip(), textwrap.dedent(match.group(3)).strip("\n")
        if info.split()[:1] in (["python"], ["py"]) and code.startswith("import"):
            blocks.append(code)
    return blocks


def test_readme_has_runnable_snippets():
    assert len(readme_snippets()) >= 2


@pytest.mark.parametrize("code", readme_snippets(), ids=lambda c: c.splitlines()[0][:40])
def test_readme_snippet_runs(code, tmp_path):
    if NEEDS_TRAINING.search(code):
        pytest.skip("the snippet trains an agent")
    # A fresh process each: some snippets make process-wide settings before JAX starts.
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, f"README snippet failed:\n{code}\n--- stderr ---\n{done.stderr[-3000:]}"


# ---------------------------------------------------------------------------------------
# The generated settings reference and the documentation site
# ---------------------------------------------------------------------------------------
def _settings_reference():
    import importlib.util

    path = ROOT / "tools" / "settings_reference.py"
    spec = importlib.util.spec_from_file_location("settings_reference", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_settings_reference_is_up_to_date():
    module = _settings_reference()
    written = (ROOT / "docs" / "settings.md").read_text(encoding="utf-8")
    assert written == module.render(), "out of date: run python tools/settings_reference.py"


def test_settings_reference_has_no_notes_for_fields_that_are_gone():
    assert _settings_reference().stale_notes() == []


def test_settings_reference_reads_comments_and_refuses_an_undescribed_field():
    module = _settings_reference()

    @dataclasses.dataclass
    class Example:
        # Two sizes, in m:
        width: float = 1.0
        depth: float = 2.0  # behind
        kind: str = "a"

    @dataclasses.dataclass
    class Bare:
        lonely: int = 0

    assert module.field_comments(Example) == {"width": "Two sizes, in m:", "depth": "behind",
                                              "kind": "see `width`"}
    assert module.table(Example)[2] == "| `width` | `float` | `1.0` | Two sizes, in m: |"
    with pytest.raises(ValueError, match="Bare.lonely has no description"):
        module.table(Bare)


def test_the_documentation_site_builds_strictly(tmp_path):
    """``mkdocs build --strict``: every page in the nav, every API entry found in the package."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(ROOT / "src")}
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-f",
                           str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stdout[-2000:]}{done.stderr[-3000:]}"
    assert (tmp_path / "site" / "api" / "index.html").read_text(encoding="utf-8").count("doc-heading") > 50
