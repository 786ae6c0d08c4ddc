"""The documentation: every relative link and image resolves to a tracked file, the Python
code blocks of the README and of docs/ run as written, and the site builds with no dead link."""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import os
import posixpath
import re
import shlex
import shutil
import subprocess
import sys
import textwrap
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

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
# Python code blocks: the README's and every page's under docs/ run as written
# ---------------------------------------------------------------------------------------
# Each ```python block runs in a fresh process (some make process-wide settings before JAX
# starts) in a temporary folder. Its leading "# after: uavpath ..." comment lines name what the
# reader runs first (say `uavpath export best --onnx best.onnx`): the test runs those commands
# once per session and copies what they wrote into the block's folder. A block preceded by the
# HTML comment "<!-- not-run: why -->" is not run: it is reported as skipped, with where it is
# and why (`pytest -rs` lists them).
SNIPPET_LANGUAGES = ("python", "py", "python3")
NOT_RUN = re.compile(r"<!--\s*not-run:((?:(?!-->).)*)-->\s*\Z", re.S)  # right before the block
AFTER = re.compile(r"#\s*after:\s*(.+?)\s*$")
LOOKS_LIKE_PYTHON = re.compile(r"(?:import \w|from [\w.]+ import |>>> )")


@dataclasses.dataclass(frozen=True)
class Snippet:
    doc: str  # README.md or docs/...
    line: int  # of the opening fence, from 1
    code: str
    after: tuple[str, ...]  # commands to run first (each "uavpath ...")
    not_run: str | None  # why the block is not run, or None

    @property
    def where(self) -> str:
        return f"{self.doc}:{self.line}"


def snippet_docs() -> list[str]:
    """README.md and every page under docs/."""
    return ["README.md", *sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").rglob("*.md"))]


def snippets(doc: str) -> list[Snippet]:
    """The Python code blocks of ``doc``."""
    text = (ROOT / doc).read_text(encoding="utf-8")
    found = []
    for match in FENCE.finditer(text):
        if match.group(2).strip().split()[:1] not in ([lang] for lang in SNIPPET_LANGUAGES):
            continue
        code = textwrap.dedent(match.group(3)).strip("\n")
        after = []
        for line in code.splitlines():
            if not line.startswith("#"):
                break
            if m := AFTER.match(line):
                after.append(m.group(1))
        marker = NOT_RUN.search(text[: match.start()].rstrip())
        reason = " ".join(marker.group(1).split()) if marker else None
        found.append(Snippet(doc, text.count("\n", 0, match.start()) + 1, code, tuple(after), reason))
    return found


def all_snippets() -> list[Snippet]:
    return [s for doc in snippet_docs() for s in snippets(doc)]


def test_snippets_are_found_and_marked_on_purpose(tmp_path):
    doc = tmp_path / "page.md"
    doc.write_text(
        "```python\n# after: uavpath export best --onnx best.onnx\n# a note\nimport uavpath\n```\n\n"
        "<!-- not-run: it trains\n  for an hour -->\n```python\nimport x\n```\n"
        "```\nuavpath scenarios\n```\n```toml\n[run]\n```\n<!-- a comment -->\n```py\npass\n```\n",
        encoding="utf-8")
    found = snippets(str(doc))  # ROOT / an absolute path is that path
    assert [(s.line, s.after, s.not_run) for s in found] == [
        (1, ("uavpath export best --onnx best.onnx",), None), (9, (), "it trains for an hour"),
        (19, (), None)]


def test_docs_have_runnable_snippets():
    runnable = [s for s in all_snippets() if s.not_run is None]
    assert len([s for s in runnable if s.doc == "README.md"]) >= 3
    assert any(s.doc == "docs/evaluation.md" for s in runnable)


def test_not_run_markers_mark_a_python_block_and_say_why():
    """Every ``<!-- not-run: why -->`` stands right before a Python block and gives a reason;
    and no unlabelled block holds Python, which would escape the snippet tests."""
    marked = {s.where for s in all_snippets() if s.not_run is not None}
    problems = []
    for doc in snippet_docs():
        text = (ROOT / doc).read_text(encoding="utf-8")
        for m in re.finditer(r"<!--\s*not-run:(.*?)-->", text, re.S):
            after = text[m.end():]
            fence = FENCE.match(after.lstrip())
            line = text.count("\n", 0, m.end() + len(after) - len(after.lstrip())) + 1
            if fence is None or f"{doc}:{line}" not in marked:
                problems.append(f"{doc}:{line}: a not-run marker not followed by a ```python block")
            elif len(m.group(1).strip()) < 8:
                problems.append(f"{doc}:{line}: a not-run marker without a reason")
        for fence in FENCE.finditer(text):
            body = textwrap.dedent(fence.group(3)).lstrip()
            if not fence.group(2).strip() and LOOKS_LIKE_PYTHON.match(body):
                problems.append(f"{doc}:{text.count(chr(10), 0, fence.start()) + 1}: Python in a block "
                                "without a language: open it with ```python")
    assert not problems, "\n".join(problems)


UAVPATH = "import sys; from uavpath.cli import main; sys.exit(main(sys.argv[1:]))"
COMMAND_NEEDS = {"export": ("jax2onnx", "onnx", "onnxruntime")}  # `uavpath export`: the export extra


def missing_modules(snippet: Snippet) -> list[str]:
    """The modules ``snippet`` imports, or its ``# after:`` commands need, that are not installed."""
    names: set[str] = set()
    try:
        tree = ast.parse(snippet.code)
    except SyntaxError:
        tree = None  # the run reports it
    for node in ast.walk(tree) if tree else ():
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module.split(".")[0])
    for command in snippet.after:
        names.update(*(COMMAND_NEEDS.get(word, ()) for word in shlex.split(command)[1:2]))
    return sorted(n for n in names if importlib.util.find_spec(n) is None)


@pytest.fixture(scope="session")
def prepared(tmp_path_factory):
    """``commands -> folder``: each set of ``# after:`` commands run once, in its own folder."""
    done: dict[tuple[str, ...], Path] = {}

    def prepare(commands: tuple[str, ...]) -> Path:
        if commands not in done:
            folder = tmp_path_factory.mktemp("snippet-setup")
            for command in commands:
                argv = shlex.split(command)
                assert argv[:1] == ["uavpath"], f"'# after: {command}': only uavpath commands are run"
                ran = subprocess.run([sys.executable, "-c", UAVPATH, *argv[1:]], cwd=folder,
                                     capture_output=True, text=True, timeout=600)
                assert ran.returncode == 0, f"'{command}' failed:\n{ran.stdout[-2000:]}{ran.stderr[-3000:]}"
            done[commands] = folder
        return done[commands]

    return prepare


@pytest.mark.slow
@pytest.mark.parametrize("snippet", all_snippets(), ids=lambda s: s.where)
def test_snippet_runs(snippet, tmp_path, prepared):
    if snippet.not_run is not None:
        pytest.skip(f"{snippet.where} is marked not-run: {snippet.not_run}")
    if missing := missing_modules(snippet):
        pytest.skip(f"{snippet.where} needs {', '.join(missing)}, not installed (the dev extra has them)")
    if snippet.after:
        shutil.copytree(prepared(snippet.after), tmp_path, dirs_exist_ok=True)
    done = subprocess.run([sys.executable, "-c", snippet.code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, (f"{snippet.where}: the snippet failed:\n{snippet.code}\n"
                                  f"--- stderr ---\n{done.stderr[-3000:]}")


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


REPO_URL = "https://git.example.org/uavpath"  # stands for the repository's address (UAVPATH_REPO_URL)
SITE_PACKAGES = ("mkdocs", "material", "mkdocstrings")


def build_site(out: Path, repo_url: str | None = None) -> Path:
    """``mkdocs build --strict`` into ``out``, with ``UAVPATH_REPO_URL`` set to ``repo_url`` or unset."""
    for name in SITE_PACKAGES:
        pytest.importorskip(name, reason=f"the documentation site needs {name} (the dev extra)")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(ROOT / "src")}
    env.pop("UAVPATH_REPO_URL", None)
    if repo_url:
        env["UAVPATH_REPO_URL"] = repo_url
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-f",
                           str(ROOT / "mkdocs.yml"), "-d", str(out)],
                          cwd=out.parent, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stdout[-2000:]}{done.stderr[-3000:]}"
    return out


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site as built without a repository address: links to the repository go to copies."""
    return build_site(tmp_path_factory.mktemp("site") / "site")


@pytest.fixture(scope="module")
def site_with_repo_url(tmp_path_factory) -> Path:
    return build_site(tmp_path_factory.mktemp("site-url") / "site", REPO_URL)


class _Links(HTMLParser):
    """The links (``href`` and ``src`` of a, img, link, script, source) and element ids of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.links: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.ids.update(v for k, v in attrs.items() if v and (k == "id" or (tag == "a" and k == "name")))
        if tag in ("a", "img", "link", "script", "source"):
            self.links += [v for k, v in attrs.items() if k in ("href", "src") and v]


def dead_links(site_dir: Path) -> tuple[list[str], list[str]]:
    """``(dead, outside)``: the links of the built site that reach no file of it (or no element of
    the page they name with ``#``), and those that leave it; a link ``/x`` is from the site's root."""
    pages = {}
    for page in site_dir.rglob("*.html"):
        parser = _Links()
        parser.feed(page.read_text(encoding="utf-8", errors="replace"))
        pages[page.resolve()] = parser
    dead, outside = [], []
    for page, parser in pages.items():
        for link in parser.links:
            url = urlsplit(link)
            if url.scheme or url.netloc:
                outside.append(link)
                continue
            path = unquote(url.path)
            target = (site_dir / path.lstrip("/") if path.startswith("/") else page.parent / path).resolve()
            if not path:
                target = page
            elif target.is_dir():
                target = target / "index.html"
            where = f"{page.relative_to(site_dir.resolve())}: {link}"
            if not target.is_file():
                dead.append(where)
            elif url.fragment and target in pages and unquote(url.fragment) not in pages[target].ids:
                dead.append(f"{where} (no such anchor)")
    return dead, outside


def test_the_documentation_site_builds_strictly(site):
    """``mkdocs build --strict``: every page in the nav, every API entry found in the package, every
    link mkdocs checks resolved."""
    assert (site / "api" / "index.html").read_text(encoding="utf-8").count("doc-heading") > 50


def test_the_built_site_has_no_dead_links(site):
    """Without ``repo_url``, links to files outside docs/ go to copies in the site (the hook
    docs/hooks/repo_links.py), and every link of every page, the copies' included, reaches something."""
    dead, _ = dead_links(site)
    assert not dead, f"{len(dead)} dead links in the built site:\n" + "\n".join(dead[:40])
    training = (site / "training" / "index.html").read_text(encoding="utf-8")
    assert 'href="../repository/research/ppo.md.html"' in training
    assert "<pre>" in (site / "repository" / "research" / "ppo.md.html").read_text(encoding="utf-8")
    assert "edit/main/docs" not in training  # no edit link without a repository address


def test_with_a_repo_url_the_site_links_to_the_repository(site_with_repo_url):
    """With ``UAVPATH_REPO_URL``, links to files outside docs/ go to the repository's web view,
    each to a path git tracks, and each page has its edit link; no copies, no dead links."""
    site = site_with_repo_url
    dead, outside = dead_links(site)
    assert not dead, f"{len(dead)} dead links in the built site:\n" + "\n".join(dead[:40])
    assert not (site / "repository").exists()
    tracked = set(_git("ls-files"))
    tracked |= {str(p) for name in tracked for p in Path(name).parents}
    to_repo = {}
    for view in ("blob", "tree"):  # a file's view, a folder's
        base = f"{REPO_URL}/{view}/main/"
        to_repo[view] = {unquote(urlsplit(link).path)[len(urlsplit(base).path):] for link in outside
                         if link.startswith(base)}
    assert {"research/ppo.md", "src/uavpath/agents/learners.py"} <= to_repo["blob"]
    assert {"src/uavpath/world", "src/uavpath/cli", "docs/results/baselines"} <= to_repo["tree"]
    assert not {p for p in to_repo["blob"] if (ROOT / p).is_dir()}
    to_repo = to_repo["blob"] | to_repo["tree"]
    assert not to_repo - tracked, f"links to paths git does not track: {sorted(to_repo - tracked)}"
    training = (site / "training" / "index.html").read_text(encoding="utf-8")
    assert f'href="{REPO_URL}/edit/main/docs/training.md"' in training


def _hook():
    import importlib.util

    pytest.importorskip("mkdocs")
    spec = importlib.util.spec_from_file_location("repo_links", ROOT / "docs" / "hooks" / "repo_links.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_hook_rewrites_links_to_the_repository_outside_code(caplog):
    hook = _hook()
    text = ("See [ppo](../research/ppo.md#round-7), ![fig](../research/paper/figures/q_bias.png),\n"
            "[the world](../src/uavpath/world/), [a page](training.md), [web](https://example.org),\n"
            "[json](results/baselines/seen.json), [folder](results/baselines/) and `[code](../src/x.py)`.\n"
            '<img src="../research/paper/figures/q_bias.png">\n[ref]: ../benchmarks/paper.toml\n'
            "```\n[in a block](../research/ppo.md)\n```\n[gone](../research/no-such-file.md)\n")
    pages = {"training.md", "index.md", "results/baselines.md", "results/baselines/seen.json"}
    with caplog.at_level("WARNING"):
        out, found = hook.rewrite(text, "index.md", "docs", ROOT, pages)
    s = hook.SCHEME
    figure = "research/paper/figures/q_bias.png"
    assert sorted(found) == ["benchmarks/paper.toml", "docs/results/baselines", figure, figure,
                             "research/ppo.md", "src/uavpath/world"]
    assert f"[ppo]({s}research/ppo.md#round-7)" in out and f"[the world]({s}src/uavpath/world)" in out
    assert f'<img src="{s}{figure}">' in out and f"[ref]: {s}benchmarks/paper.toml" in out
    for kept in ("[a page](training.md)", "[web](https://example.org)", "[json](results/baselines/seen.json)",
                 "`[code](../src/x.py)`", "[in a block](../research/ppo.md)",
                 "[gone](../research/no-such-file.md)"):
        assert kept in out
    assert "no-such-file.md" in caplog.text  # a warning: --strict fails on it
    assert hook.heading_id("Seeds in one program (round 2)") == "seeds-in-one-program-round-2"
