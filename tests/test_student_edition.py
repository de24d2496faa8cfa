"""The student edition ships no solution: not on a page, not in a source copy, not in a download.

Why: hiding solutions on the page is not enough; Sphinx copies every page's source into
``_sources/``, the theme offers each chapter's ``.md``/``.ipynb`` for download, and the search
index holds every word (book spec, "Toolchain facts"). ``make test-student`` (run by ``make test``)
builds the student edition in smoke mode and runs this file with ``ROSER_STUDENT_HTML`` naming the
built tree; without it the tree tests are skipped and only the parser tests run.

How a leak is found: every ``{solution}`` fence in ``notebooks/*.md`` is cut into overlapping runs
of ``SHINGLE`` words (math, roles and cross-references are cut out, because they render
differently), every file of the built tree is reduced to its words the same way, and no run of any
solution may appear. The same matcher must find the *exercises*' text in the tree (they are on the
pages), which shows it would find a solution that was there.
"""
from __future__ import annotations

import html
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = "ROSER_STUDENT_HTML"
SHINGLE = 8  # words in a run: long enough to be specific to one passage
CUT = " \x00 "  # stands where math or a role was removed: no run spans it
OPEN = re.compile(r"^(?P<fence>`{3,}|:{3,})\{(?P<kind>solution|exercise)\}(?P<arg>.*)$")


# ------------------------------------------------------------------------------ the parser
def directive_bodies(text: str, kind: str = "solution") -> list[tuple[str, str]]:
    """``(argument, body)`` of every ``{kind}`` directive in MyST text: fences of backticks or
    colons, closed by a fence of the same character at least as long (nested shorter fences, e.g.
    a ```python block inside a ````{solution}, stay in the body); option lines are dropped."""
    lines, out, i = text.splitlines(), [], 0
    while i < len(lines):
        m = OPEN.match(lines[i].rstrip())
        if not m or m["kind"] != kind:
            i += 1
            continue
        fence = m["fence"]
        close = re.compile(rf"^{re.escape(fence[0])}{{{len(fence)},}}\s*$")
        body, i = [], i + 1
        while i < len(lines) and not close.match(lines[i]):
            body.append(lines[i])
            i += 1
        if i == len(lines):
            raise ValueError(f"unclosed {{{kind}}} {m['arg'].strip()!r}")
        while body and (re.match(r"^:[\w-]+:", body[0]) or not body[0].strip()):
            body.pop(0)
        out.append((m["arg"].strip(), "\n".join(body)))
        i += 1
    return out


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z0-9]+|\x00", text.lower())


def source_words(body: str) -> list[str]:
    """Words of MyST source as a page would show them, with CUT where math or roles were."""
    t = re.sub(r"\$\$.*?\$\$", CUT, body, flags=re.S)
    t = re.sub(r"\$[^$\n]+\$", CUT, t)
    t = re.sub(r"\\begin\{.*?\\end\{[^}]*\}", CUT, t, flags=re.S)
    t = re.sub(r"\{[\w:.-]+\}`[^`]*`", CUT, t)  # {ref}`x`, {glue:text}`y`, {math}`z`
    t = re.sub(r"\]\([^)]*\)", "]", t)  # [text](url) -> text
    t = re.sub(r"^`{3,}.*$", CUT, t, flags=re.M)  # nested code fences
    return _words(t)


def page_words(raw: str) -> list[str]:
    """Words of a built file: math elements cut, tags stripped, entities decoded."""
    t = re.sub(r'<(span|div)[^>]*class="[^"]*\bmath\b[^"]*"[^>]*>.*?</\1>', CUT, raw, flags=re.S)
    t = re.sub(r"<style\b[^>]*>.*?</style>", CUT, t, flags=re.S)  # script text is kept: it may embed data
    t = re.sub(r"<[^>]+>", " ", t)
    return _words(html.unescape(t))


def shingles(words: list[str], n: int = SHINGLE) -> set[tuple[str, ...]]:
    return {tuple(words[i:i + n]) for i in range(len(words) - n + 1) if "\x00" not in words[i:i + n]}


def chapter_directives(kind: str) -> dict[str, str]:
    found = {}
    for path in sorted((ROOT / "notebooks").glob("*.md")):
        for arg, body in directive_bodies(path.read_text(encoding="utf-8"), kind):
            found[f"{path.name}:{arg.split()[0] if arg else '?'}"] = body
    return found


def test_parser_cuts_solution_bodies_with_nested_fences():
    text = ("x\n````{solution} ex-a\n:class: dropdown\n\nFirst line $a$ here.\n```python\nprint(1)\n```\n"
            "last line\n````\nafter\n:::{solution} ex-b\nB body\n:::\n````{exercise} E\nnot a solution\n````\n")
    got = directive_bodies(text)
    assert [a for a, _ in got] == ["ex-a", "ex-b"]
    assert got[0][1].startswith("First line") and "print(1)" in got[0][1] and got[0][1].endswith("last line")
    assert got[1][1] == "B body"
    with pytest.raises(ValueError, match="unclosed"):
        directive_bodies("````{solution} ex-c\nnever closed\n")


def test_parser_finds_every_solution_of_the_chapters():
    text = "\n".join(p.read_text(encoding="utf-8") for p in (ROOT / "notebooks").glob("*.md"))
    opened = len(re.findall(r"^(?:`{3,}|:{3,})\{solution\}", text, flags=re.M))
    solutions = chapter_directives("solution")
    assert opened > 0 and len(solutions) == opened, f"{opened} {{solution}} fences, parsed {len(solutions)}"
    short = [k for k, body in solutions.items() if not shingles(source_words(body))]
    assert not short, f"solutions too short to search for (no {SHINGLE}-word run of plain text): {short}"


def test_page_words_cut_math_and_tags():
    raw = '<p>The <em>temperature</em> rises <span class="math notranslate">\\(\\alpha\\)</span> fast&nbsp;now</p>'
    assert page_words(raw) == ["the", "temperature", "rises", "\x00", "fast", "now"]


# --------------------------------------------------------------------------- the built tree
@pytest.fixture(scope="module")
def tree() -> Path:
    value = os.environ.get(ENV, "").strip()
    if not value:
        pytest.skip(f"{ENV} is not set: `make test-student` builds the student edition and runs this")
    path = Path(value) if Path(value).is_absolute() else ROOT / value
    assert (path / "index.html").is_file(), f"{ENV}={value}: no built book there (index.html)"
    return path


@pytest.fixture(scope="module")
def tree_shingles(tree) -> dict[str, set]:
    out = {}
    for path in sorted(tree.rglob("*")):
        if path.is_file() and path.suffix not in (".png", ".jpg", ".svg", ".woff", ".woff2", ".ttf", ".ico", ".gif"):
            out[path.relative_to(tree).as_posix()] = shingles(page_words(path.read_text(encoding="utf-8", errors="replace")))
    return out


def test_no_chapter_source_in_the_tree(tree):
    assert not (tree / "_sources").exists(), "_sources/ ships every page's source: html_copy_source must be false"
    assert not (tree / "_downloads").exists(), "_downloads/ in the student tree"
    sources = [p.relative_to(tree).as_posix() for p in tree.rglob("*") if p.suffix in (".md", ".ipynb", ".myst")]
    assert not sources, f"page sources (with their solutions) in the student tree: {sources}"
    index = (tree / "index.html").read_text(encoding="utf-8")
    assert "btn-download-source-button" not in index and "dropdown-download-buttons" not in index, \
        "the theme's download button is on (html_theme_options.use_download_button: false)"


def public_shingles() -> set:
    """Runs of words the student edition may show although a solution contains them too: the
    chapters' text outside their solution fences, the book's other pages (the instructor guide
    excepted) and roser_lib's source (chapters display its code, the API page its docstrings)."""
    texts = []
    for path in sorted((ROOT / "notebooks").glob("*.md")):
        text = path.read_text(encoding="utf-8")
        for _, body in directive_bodies(text, "solution"):
            text = text.replace(body, CUT)
        texts.append(source_words(text))
    texts += [source_words(p.read_text(encoding="utf-8")) for p in sorted((ROOT / "book").rglob("*.md"))
              if "instructor" not in p.relative_to(ROOT / "book").parts]
    texts += [_words(p.read_text(encoding="utf-8")) for p in sorted((ROOT / "roser_lib").rglob("*.py"))]
    return set().union(*(shingles(t) for t in texts))


def test_no_solution_text_anywhere_in_the_tree(tree_shingles):
    leaks, public = [], public_shingles()
    for name, body in chapter_directives("solution").items():
        runs = shingles(source_words(body)) - public  # text that only the solution has
        where = sorted(f for f, s in tree_shingles.items() if runs & s)
        if where:
            example = " ".join(next(iter(runs & tree_shingles[where[0]])))
            leaks.append(f"{name} in {where[:5]} (e.g. '{example}')")
    assert not leaks, "solution text in the student edition:\n  " + "\n  ".join(leaks)


def test_matcher_finds_the_exercises_that_are_on_the_pages(tree_shingles):
    """Positive control: the exercises are shown in the student edition, so each must be found."""
    pages = set().union(*(s for f, s in tree_shingles.items() if f.endswith(".html")))
    exercises = chapter_directives("exercise")
    assert exercises, "no {exercise} in the chapters"
    searchable = {name: shingles(source_words(body)) for name, body in exercises.items()}
    searchable = {name: runs for name, runs in searchable.items() if runs}
    assert len(searchable) >= len(exercises) // 2, "most exercises have no searchable text"
    missing = [name for name, runs in searchable.items() if not runs & pages]
    assert not missing, f"exercise text not found in the built pages (the matcher is broken?): {missing}"


def test_matcher_finds_the_solutions_in_the_edition_that_shows_them():
    """Positive control on the real solutions: in the book with solutions (``ROSER_FULL_HTML``,
    ``make test-student`` passes the smoke book) the same search finds every solution."""
    value = os.environ.get("ROSER_FULL_HTML", "").strip()
    if not value:
        pytest.skip("ROSER_FULL_HTML is not set (make test-student sets it to the smoke book)")
    full = Path(value) if Path(value).is_absolute() else ROOT / value
    if not (full / "index.html").is_file():
        pytest.skip(f"ROSER_FULL_HTML={value}: no built book there (make test-book builds it)")
    shown = set().union(*(shingles(page_words(p.read_text(encoding="utf-8", errors="replace")))
                          for p in full.rglob("*.html")))
    public = public_shingles()
    solutions = {n: shingles(source_words(b)) - public for n, b in chapter_directives("solution").items()}
    unfound = [n for n, runs in solutions.items() if not runs & shown]
    assert not unfound, f"solutions not found in the book that shows them (the search is broken?): {unfound}"
