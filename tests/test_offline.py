"""The built book reads offline: no page loads a script, style sheet or font from the network.

Why: Sphinx loads MathJax from a CDN by default and MyST-NB loads require.js and the widget
manager from two more, so without a network every formula shows as raw LaTeX (book spec,
"Toolchain facts"). This test builds nothing itself: it scans built HTML trees named by
``ROSER_BUILT_HTML`` (one or more folders separated by ``os.pathsep``). ``make test-built``, which
``make test`` runs after the smoke-mode book build, points it at ``_build/smoke/_build/html``;
without the variable the scan tests are skipped (the fast unit-test run has no built book).

What counts as a load: ``<script src>``, ``<link href>`` for style sheets, preloads and icons,
``<img src>``/``srcset``, ``<iframe src>``, ``<source src>``, CSS ``url(...)`` and ``@import``
in the tree's .css files and inline styles, and ``import(...)``/``fetch(...)``/``loadScript``
of a URL in its .js files. Plain hyperlinks (``<a href>``) are navigation, not loads, and are
allowed.
"""
from __future__ import annotations

import os
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = "ROSER_BUILT_HTML"
REMOTE = re.compile(r"^\s*(?:[a-z][a-z0-9+.-]*:)?//", re.I)  # http://, https://, //host (not data:)
CSS_URL = re.compile(r"""(?:url\(\s*['"]?|@import\s+['"])([^'")\s]+)""", re.I)
JS_LOAD = re.compile(r"""(?:import\(|fetch\(|loadScript\(|\.src\s*=\s*)\s*['"]((?:https?:)?//[^'"]+)['"]""")
LOAD_ATTRS = {"script": ("src",), "img": ("src", "srcset"), "iframe": ("src",), "source": ("src", "srcset"),
              "audio": ("src",), "video": ("src", "poster"), "embed": ("src",), "object": ("data",)}
LINK_LOADS = {"stylesheet", "preload", "modulepreload", "prefetch", "icon", "shortcut", "apple-touch-icon",
              "manifest", "preconnect", "dns-prefetch"}


class _Loads(HTMLParser):
    """Collect every URL an HTML page would fetch while it renders."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.urls: list[tuple[str, str]] = []
        self._in_style = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for name in LOAD_ATTRS.get(tag, ()):
            for url in (a.get(name) or "").split(","):
                if url.strip():
                    self.urls.append((f"<{tag} {name}>", url.strip().split(" ")[0]))
        if tag == "link" and set((a.get("rel") or "").lower().split()) & LINK_LOADS and a.get("href"):
            self.urls.append((f"<link rel={a.get('rel')}>", a["href"]))
        if a.get("style"):
            self.urls += [("style attribute", u) for u in CSS_URL.findall(a["style"])]
        self._in_style = tag == "style"

    def handle_endtag(self, tag):
        if tag == "style":
            self._in_style = False

    def handle_data(self, data):
        if self._in_style:
            self.urls += [("<style>", u) for u in CSS_URL.findall(data)]


def external_loads(tree: Path) -> list[str]:
    """``'file: what -> url'`` for every remote load in a built HTML tree."""
    found = []
    for path in sorted(tree.rglob("*")):
        if not path.is_file():
            continue
        rel = path.relative_to(tree).as_posix()
        if path.suffix == ".html":
            parser = _Loads()
            parser.feed(path.read_text(encoding="utf-8", errors="replace"))
            found += [f"{rel}: {what} -> {url}" for what, url in parser.urls if REMOTE.match(url)]
        elif path.suffix == ".css":
            text = path.read_text(encoding="utf-8", errors="replace")
            found += [f"{rel}: css -> {u}" for u in CSS_URL.findall(text) if REMOTE.match(u)]
        elif path.suffix in (".js", ".mjs") and "/mathjax/" not in f"/{rel}":
            # MathJax's own loader only fetches its components relative to its own (local) path
            text = path.read_text(encoding="utf-8", errors="replace")
            found += [f"{rel}: js -> {u}" for u in JS_LOAD.findall(text)]
    return found


def built_trees() -> list[Path]:
    value = os.environ.get(ENV, "").strip()
    if not value:
        pytest.skip(f"{ENV} is not set: run `make test-built` after a book build (make test does)")
    trees = [Path(p) if Path(p).is_absolute() else ROOT / p for p in value.split(os.pathsep) if p]
    missing = [str(t) for t in trees if not (t / "index.html").is_file()]
    assert not missing, f"{ENV} names folders without a built book (index.html): {missing}"
    return trees


# ------------------------------------------------------------------- the scanner itself
def test_scanner_finds_remote_loads_and_ignores_local_ones(tmp_path):
    (tmp_path / "_static").mkdir()
    (tmp_path / "index.html").write_text(
        '<html><head><script src="_static/mathjax/tex-chtml.js"></script>'
        '<script src="https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js"></script>'
        '<link rel="stylesheet" href="//fonts.googleapis.com/css?family=Roboto">'
        '<style>@font-face { src: url("https://example.org/f.woff2") }</style></head>'
        '<body><a href="https://github.com/x/y">a link is fine</a>'
        '<img src="data:image/png;base64,AAAA"><img src="_images/a.png"></body></html>')
    (tmp_path / "_static" / "a.css").write_text("body { background: url(../img/bg.png) }"
                                               " @import 'https://example.org/x.css';")
    (tmp_path / "_static" / "b.js").write_text("fetch('https://example.org/data.json')")
    found = external_loads(tmp_path)
    assert len(found) == 5, found
    assert not any("github.com" in f or "_images" in f or "data:" in f for f in found)


# ------------------------------------------------------------------------ the built book
def test_built_book_loads_nothing_from_the_network():
    problems = [f"{tree.name}/{p}" for tree in built_trees() for p in external_loads(tree)]
    assert not problems, "pages load from the network (the book must read offline):\n  " + "\n  ".join(problems[:40])


def test_pages_with_math_load_the_local_mathjax():
    for tree in built_trees():
        assert (tree / "_static" / "mathjax" / "tex-chtml.js").is_file(), f"{tree}: no local MathJax copy"
        pages = [p for p in tree.rglob("*.html") if "class=\"math" in p.read_text(encoding="utf-8", errors="replace")]
        assert pages, f"{tree}: no page has math (the check would prove nothing)"
        bad = [p.relative_to(tree).as_posix() for p in pages
               if "_static/mathjax/tex-chtml.js" not in p.read_text(encoding="utf-8", errors="replace")]
        assert not bad, f"pages with math that do not load the local MathJax: {bad}"
