"""mkdocs hook: the pages' links to the repository beside docs/ work in the built site.

The pages link, relatively, to files that live in the repository but not in the site: the code
(``../src/...``), the research record (``../research/...``), the benchmark files
(``../benchmarks/...``), the tests, and folders (``../src/uavpath/world/``,
``results/baselines/``). Those links are right where the Markdown is read in the repository (a
clone, or a Git host's file view) and are kept as written there; in the built site they would be
dead. At build time this hook rewrites each one, outside code blocks and code spans:

* with ``repo_url`` set (mkdocs.yml reads it from ``UAVPATH_REPO_URL``): to the file's page in
  the repository's web view, ``{repo_url}/blob/{branch}/{path}`` (a folder's ``tree/``), the
  branch read from ``edit_uri`` (``edit/main/docs/`` -> ``blob/main/``);
* without one (the project has no public address yet): to a copy inside the site, under
  :data:`COPIES`: a text file as an HTML page that shows it (``research/ppo.md`` ->
  ``repository/research/ppo.md.html``, a ``<pre>`` of the file, so that any browser shows it
  rather than downloading it), any other file (a picture, a report) as it is, a folder as a page
  listing what the repository holds in it (its files copied and linked; its folders named).

A link outside docs/ to something the repository does not have is a warning, so
``mkdocs build --strict`` fails on it. ``tests/test_docs.py`` builds the site both ways and checks
that no link of the built site is dead.
"""

from __future__ import annotations

import html
import logging
import posixpath
import re
import shutil
import subprocess
from pathlib import Path
from urllib.parse import unquote

from mkdocs.utils import get_relative_url

log = logging.getLogger("mkdocs.hooks.repo_links")

COPIES = "repository"  # the site's folder of copies (without repo_url)
SCHEME = "uavpath-repository:"  # a placeholder between the Markdown and the HTML stage
LARGEST = 5_000_000  # bytes: a folder listing's larger files are named, not copied
TEXT = {".md", ".py", ".toml", ".txt", ".json", ".jsonl", ".log", ".csv", ".cff", ".yml", ".yaml",
        ".cfg", ".ini", ".sh", ""}  # copied as a page that shows the text

FENCE = re.compile(r"^ {0,3}(```|~~~).*?^ {0,3}\1[ \t]*$", re.S | re.M)
INLINE_CODE = re.compile(r"(`+).+?\1", re.S)
# The target of an inline link or image, of a reference definition, of an HTML src or href.
TARGETS = (
    re.compile(r"(\]\(\s*<?)([^)\s>]+)"),
    re.compile(r"^( {0,3}\[[^\]]+\]:\s*<?)([^\s>]+)", re.M),
    re.compile(r"(<(?:a|img|source)\b[^>]*?\b(?:href|src)\s*=\s*[\"'])([^\"']+)", re.I),
)
EXTERNAL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:|^//|^#")
PLACEHOLDER = re.compile(r"([\"'])" + re.escape(SCHEME) + r"([^\"'#]*)(#[^\"']*)?\1")

_linked: set[str] = set()  # repository paths the pages link to, for the copies


def _prose_parts(text: str):
    """``text`` as (part, is_code) pieces: fenced blocks and code spans are code."""
    at = 0
    for fence in FENCE.finditer(text):
        yield from _spans(text[at:fence.start()])
        yield fence.group(0), True
        at = fence.end()
    yield from _spans(text[at:])


def _spans(text: str):
    at = 0
    for span in INLINE_CODE.finditer(text):
        yield text[at:span.start()], False
        yield span.group(0), True
        at = span.end()
    yield text[at:], False


def repository_path(target: str, page_src: str, docs: str, root: Path, pages: set[str]) -> str | None:
    """The repository path (``research/ppo.md``, a folder with no trailing slash) that link
    ``target`` of page ``page_src`` (relative to docs/, which is ``docs`` in the repository)
    reaches, where the site has no page or file for it; ``None`` for any other link. ``pages``:
    the site's own files, relative to docs/."""
    if EXTERNAL.match(target):
        return None
    path = unquote(target.split("#", 1)[0].split("?", 1)[0])
    if not path:
        return None
    # "/x" is the repository root, as on a Git host; anything else is relative to the page.
    if path.startswith("/"):
        name = posixpath.normpath(path.lstrip("/"))
    else:
        name = posixpath.normpath(posixpath.join(docs, posixpath.dirname(page_src), path))
    if name == ".." or name.startswith("../"):
        return None  # outside the repository: mkdocs reports it
    inside = name == docs or name.startswith(docs + "/")
    if inside:
        rel = posixpath.relpath(name, docs)
        # A page, a file of the site, or a folder with an index page: mkdocs resolves it.
        if rel in pages or any(posixpath.join(rel, i) in pages for i in ("index.md", "README.md")):
            return None
        if not (root / name).is_dir():
            return None  # mkdocs reports a missing file
    return name


def rewrite(markdown: str, page_src: str, docs: str, root: Path, pages: set[str]) -> tuple[str, list[str]]:
    """``markdown`` with its links to the repository (:func:`repository_path`) replaced by
    :data:`SCHEME` placeholders, and the paths they name; a path the repository lacks is logged
    as a warning and left alone."""
    found: list[str] = []

    def one(match: re.Match) -> str:
        target = match.group(2)
        name = repository_path(target, page_src, docs, root, pages)
        if name is None:
            return match.group(0)
        if not (root / name).exists():
            log.warning("Doc file '%s' links to '%s', which the repository does not have", page_src, target)
            return match.group(0)
        found.append(name)
        anchor = "#" + target.split("#", 1)[1] if "#" in target else ""
        return match.group(1) + SCHEME + name + anchor

    parts = []
    for part, code in _prose_parts(markdown):
        if not code:
            for pattern in TARGETS:
                part = pattern.sub(one, part)
        parts.append(part)
    return "".join(parts), found


def _view_base(config, view: str = "blob") -> str:
    """``{repo_url}/{view}/{branch}/``, the branch from ``edit_uri`` (``edit/BRANCH/docs/``)."""
    edit, docs = (config.edit_uri or "").strip("/"), _docs(config)
    if not edit.endswith("/" + docs) or "edit/" not in edit:
        log.warning("repo_links: edit_uri %r is not edit/BRANCH/%s/; links go to %s/main/",
                    config.edit_uri, docs, view)
        edit = f"edit/main/{docs}"
    return config.repo_url.rstrip("/") + "/" + edit[: -len(docs)].replace("edit/", view + "/", 1)


def _docs(config) -> str:
    return Path(config.docs_dir).resolve().relative_to(_root(config)).as_posix()


def _root(config) -> Path:
    return Path(config.config_file_path).resolve().parent


def copy_url(name: str, root: Path) -> str:
    """Where the copy of repository path ``name`` lies in the site."""
    if (root / name).is_dir():
        return f"{COPIES}/{name}/index.html"
    return f"{COPIES}/{name}.html" if Path(name).suffix.lower() in TEXT else f"{COPIES}/{name}"


def on_config(config, **kwargs):
    if not config.repo_url:
        config.edit_uri = None  # an edit link needs the repository's address
    return config


def on_pre_build(config, **kwargs) -> None:
    _linked.clear()


def on_page_markdown(markdown, page, config, files, **kwargs):
    pages = {f.src_uri for f in files}
    text, found = rewrite(markdown, page.file.src_uri, _docs(config), _root(config), pages)
    _linked.update(found)
    return text


def on_page_content(html_text, page, config, files, **kwargs):
    root = _root(config)

    def one(match: re.Match) -> str:
        quote, name, anchor = match.group(1), match.group(2), match.group(3) or ""
        if config.repo_url:  # a folder's view is tree/, a file's blob/
            url = _view_base(config, "tree" if (root / name).is_dir() else "blob") + name
        else:
            url = get_relative_url(copy_url(name, root), page.url)
        return quote + html.escape(url + anchor, quote=True) + quote

    return PLACEHOLDER.sub(one, html_text)


def _listing(name: str, root: Path) -> tuple[list[str], list[str]]:
    """The files and folders the repository holds directly in folder ``name``: those git
    tracks, or without git those on disk (dot-files left out)."""
    try:
        tracked = subprocess.run(["git", "ls-files", "--", name], cwd=root, capture_output=True,
                                 text=True, check=True).stdout.splitlines()
    except (OSError, subprocess.CalledProcessError):
        tracked = [p.relative_to(root).as_posix() for p in (root / name).rglob("*")
                   if p.is_file() and not any(s.startswith(".") for s in p.relative_to(root).parts)]
    files, folders = set(), set()
    for path in tracked:
        rest = posixpath.relpath(path, name).split("/")
        (files if len(rest) == 1 else folders).add(rest[0])
    return sorted(files), sorted(folders)


def heading_id(title: str) -> str:
    """A heading's anchor as a Git host's Markdown view makes it: lower case, punctuation
    dropped, spaces as hyphens (``## Seeds in one program`` -> ``seeds-in-one-program``)."""
    title = re.sub(r"[^\w\- ]", "", title.strip().lower())
    return title.replace(" ", "-")


def _shown(text: str, markdown: bool) -> str:
    """``text`` escaped for a ``<pre>``; of Markdown, each heading (outside code blocks) after
    an empty element with its anchor, so that a link to ``file.md#heading`` lands on it."""
    if not markdown:
        return html.escape(text)
    lines, fence, seen = [], None, {}
    for line in text.splitlines(keepends=True):
        opening = re.match(r" {0,3}(```|~~~)", line)
        if opening and fence is None:
            fence = opening.group(1)
        elif opening and line.strip().startswith(fence):
            fence = None
        heading = re.match(r" {0,3}#{1,6}\s+(.*?)\s*#*\s*$", line) if fence is None else None
        if heading:
            slug = heading_id(heading.group(1))
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            lines.append(f'<span id="{html.escape(slug if n == 0 else f"{slug}-{n}", quote=True)}"></span>')
        lines.append(html.escape(line))
    return "".join(lines)


def _page(title: str, body: str) -> str:
    return (f"<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}"
            "</title></head>\n<body>\n" + body + "</body></html>\n")


def _write_copy(name: str, root: Path, site: Path, done: set[str]) -> None:
    if name in done:
        return
    done.add(name)
    source, dest = root / name, site / copy_url(name, root)
    dest.parent.mkdir(parents=True, exist_ok=True)
    note = "<p>A copy of a file of the uavpath repository, outside the documentation.</p>\n"
    if source.is_dir():
        files, folders = _listing(name, root)
        items = []
        for f in files:
            size = (root / name / f).stat().st_size
            if size > LARGEST:
                items.append(f"<li>{html.escape(f)} (not copied: {size / 1e6:.0f} MB)</li>")
                continue
            _write_copy(f"{name}/{f}", root, site, done)
            href = get_relative_url(copy_url(f"{name}/{f}", root), copy_url(name, root))
            items.append(f'<li><a href="{html.escape(href, quote=True)}">{html.escape(f)}</a></li>')
        items += [f"<li>{html.escape(f)}/ (not copied)</li>" for f in folders]
        body = (f"<h1>{html.escape(name)}/</h1>\n<p>A folder of the uavpath repository, outside the "
                "documentation: what it holds.</p>\n<ul>\n" + "\n".join(items) + "\n</ul>\n")
        dest.write_text(_page(name + "/", body), encoding="utf-8")
    elif source.suffix.lower() in TEXT:
        text = source.read_text(encoding="utf-8", errors="replace")
        shown = _shown(text, markdown=source.suffix.lower() == ".md")
        body = f"<h1>{html.escape(name)}</h1>\n{note}<pre>{shown}</pre>\n"
        dest.write_text(_page(name, body), encoding="utf-8")
    else:
        shutil.copyfile(source, dest)


def on_post_build(config, **kwargs) -> None:
    if config.repo_url:
        return
    root, site, done = _root(config), Path(config.site_dir), set()
    for name in sorted(_linked):
        _write_copy(name, root, site, done)
