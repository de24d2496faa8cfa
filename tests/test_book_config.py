"""Static checks of the book's configuration: fast (no build, no execution), run by `make test`.

Why: a Jupyter Book 1 build that fails on a missing toc entry, an unparsable bibliography or a
hidden folder read as a page costs a full (slow) execution of every chapter to find out. These
checks catch the same mistakes in well under a second. The facts they encode come from the book
spec ("Toolchain facts"): chapters are jupytext MyST Markdown in notebooks/, no .ipynb is
committed, exclude_patterns must list the repo's non-book folders, solutions are non-gated, and
the student edition differs from the book only in hide_solutions.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
SOURCE_SUFFIXES = (".md", ".ipynb", ".rst")

# Book spec, "Toolchain facts": Sphinx reads these as pages unless excluded, despite
# only_build_toc_files. runs/ holds CLI output; the nbval notebooks are converted under _build/.
REQUIRED_EXCLUDES = {
    ".venv", ".git", "_build", "tests", "data", "roser_lib", "bench", "scripts", "runs",
    "**.ipynb_checkpoints",
}
REQUIRED_MYST_EXTENSIONS = {"dollarmath", "amsmath", "colon_fence", "deflist", "html_image"}
CITE_ROLE = re.compile(r"\{cite(?::[a-z]+)?\}`([^`]+)`")


def _load_yaml(name: str) -> dict:
    return yaml.safe_load((ROOT / name).read_text(encoding="utf-8"))


def _toc_files(node) -> list[str]:
    """Every `file:` entry of a jb-book toc, in order (root, parts, chapters, sections)."""
    found: list[str] = []
    if isinstance(node, dict):
        for key in ("root", "file"):
            if key in node:
                found.append(node[key])
        for key in ("parts", "chapters", "sections"):
            for child in node.get(key, []) or []:
                found.extend(_toc_files(child))
    return found


def _source_path(entry: str) -> Path | None:
    base = ROOT / entry
    if base.suffix in SOURCE_SUFFIXES and base.is_file():
        return base
    for suffix in SOURCE_SUFFIXES:
        candidate = base.with_name(base.name + suffix)
        if candidate.is_file():
            return candidate
    return None


def _chapters() -> list[Path]:
    return sorted(NOTEBOOKS.glob("*.md"))


def _front_matter(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    match = re.match(r"---\n(.*?)\n---\n", text, flags=re.S)
    assert match, f"{path.relative_to(ROOT)}: no YAML front matter (jupytext header) at the top"
    return yaml.safe_load(match.group(1)) or {}


def _git(*args: str) -> list[str]:
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    proc = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"not a git checkout: {proc.stderr.strip()}")
    return [line for line in proc.stdout.splitlines() if line]


# ------------------------------------------------------------------------------------------ toc
def test_toc_is_jupyter_book_1_format():
    toc = _load_yaml("_toc.yml")
    assert toc.get("format") == "jb-book", "_toc.yml must use format: jb-book"
    assert toc.get("root") == "book/intro"


def test_every_toc_entry_exists():
    entries = _toc_files(_load_yaml("_toc.yml"))
    missing = [e for e in entries if _source_path(e) is None]
    assert not missing, f"_toc.yml lists files that do not exist: {missing}"


def test_toc_entries_are_unique():
    entries = _toc_files(_load_yaml("_toc.yml"))
    dupes = sorted({e for e in entries if entries.count(e) > 1})
    assert not dupes, f"_toc.yml lists these more than once: {dupes}"


def test_every_chapter_is_in_the_toc():
    listed = {e.removesuffix(".md") for e in _toc_files(_load_yaml("_toc.yml"))}
    chapters = {p.relative_to(ROOT).with_suffix("").as_posix() for p in _chapters()}
    absent = sorted(chapters - listed)
    assert not absent, (
        f"chapters missing from _toc.yml (only_build_toc_files would silently drop them): {absent}"
    )


# ------------------------------------------------------------------------------------- chapters
def test_no_ipynb_committed_in_notebooks():
    # Tracked files plus untracked ones that `git add .` would pick up.
    files = _git("ls-files", "--cached", "--others", "--exclude-standard", "--", "notebooks")
    ipynb = [f for f in files if f.endswith(".ipynb")]
    assert not ipynb, f"chapters are committed as jupytext .md only; remove: {ipynb}"


def test_ipynb_in_notebooks_is_gitignored():
    ignored = _git("check-ignore", "--no-index", "notebooks/x.ipynb", "notebooks/sub/x.ipynb")
    assert len(ignored) == 2


@pytest.mark.parametrize("chapter", _chapters(), ids=lambda p: p.name)
def test_chapter_has_jupytext_myst_header(chapter):
    meta = _front_matter(chapter)
    rep = (meta.get("jupytext") or {}).get("text_representation") or {}
    assert rep.get("format_name") == "myst", f"{chapter.name}: jupytext format_name must be myst"
    assert rep.get("extension") == ".md", f"{chapter.name}: jupytext extension must be .md"
    kernel = meta.get("kernelspec") or {}
    assert kernel.get("name") == "python3", f"{chapter.name}: kernelspec name must be python3"


@pytest.mark.parametrize("chapter", _chapters(), ids=lambda p: p.name)
def test_chapter_avoids_known_breakages(chapter):
    text = chapter.read_text(encoding="utf-8")
    # Book spec: matplotlib.use("Agg") makes the figures vanish from the book.
    assert not re.search(r"matplotlib\.use\(|\buse\(\s*['\"]agg['\"]", text, flags=re.I), (
        f"{chapter.name}: never switch the matplotlib backend in a chapter"
    )
    # Book spec: gated solutions crash when solutions are hidden (sphinx-exercise#89).
    assert "solution-start" not in text and "solution-end" not in text, (
        f"{chapter.name}: use non-gated {{solution}} directives with :class: dropdown"
    )


# --------------------------------------------------------------------------------------- config
def test_config_execution_and_toc_settings():
    cfg = _load_yaml("_config.yml")
    assert cfg.get("only_build_toc_files") is True
    execute = cfg.get("execute") or {}
    assert execute.get("execute_notebooks") == "cache"
    timeout = execute.get("timeout")
    assert isinstance(timeout, int) and timeout > 30, "set an explicit per-cell timeout (default 30 s)"


def test_exclude_patterns_cover_non_book_folders():
    patterns = set(_load_yaml("_config.yml").get("exclude_patterns") or [])
    missing = sorted(REQUIRED_EXCLUDES - patterns)
    assert not missing, f"_config.yml exclude_patterns lacks {missing}"
    # The Makefile converts chapters for nbval under _build/, which the patterns exclude.
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert "_build/nbval" in makefile


def test_config_extensions_and_repository():
    cfg = _load_yaml("_config.yml")
    assert "sphinx_exercise" in (cfg.get("sphinx") or {}).get("extra_extensions", [])
    exts = set((cfg.get("parse") or {}).get("myst_enable_extensions") or [])
    assert REQUIRED_MYST_EXTENSIONS <= exts, f"missing myst extensions {REQUIRED_MYST_EXTENSIONS - exts}"
    url = (cfg.get("repository") or {}).get("url")
    assert url is None or re.match(r"https://github\.com/[^/]+/[^/]+/?$", url), (
        "repository.url must be a GitHub-style URL or be left out (the theme aborts otherwise)"
    )
    assert (cfg.get("sphinx") or {}).get("config", {}).get("hide_solutions") is False
    for bib in cfg.get("bibtex_bibfiles") or []:
        assert (ROOT / bib).is_file(), f"bibtex file {bib} does not exist"


# Settings only the student edition has: no chapter source copied into the output (_sources/),
# linked from a page, or offered by the theme's download button (book spec, "Toolchain facts").
STUDENT_ONLY = {"html_copy_source": False, "html_show_sourcelink": False,
                "html_theme_options": {"use_download_button": False}}


def test_student_config_differs_only_in_hide_solutions_and_sources():
    book, student = _load_yaml("_config.yml"), _load_yaml("_config_student.yml")
    assert student["sphinx"]["config"]["hide_solutions"] is True
    for key, value in STUDENT_ONLY.items():
        assert student["sphinx"]["config"].get(key) == value, f"_config_student.yml: set sphinx.config.{key}: {value}"
        assert key not in book["sphinx"]["config"], f"_config.yml must not set the student-only {key}"
    # html_theme_options is merged into Jupyter Book's own theme options only with recursive_update
    assert student["sphinx"].get("recursive_update") is True
    for cfg in (book, student):
        cfg.pop("title", None)
        cfg["sphinx"]["config"].pop("hide_solutions")
    for key in STUDENT_ONLY:
        student["sphinx"]["config"].pop(key)
    assert student == book, "_config_student.yml drifted from _config.yml (copy the change over)"


def test_student_toc_drops_only_the_instructor_guide():
    import importlib.util

    spec = importlib.util.spec_from_file_location("student_toc", ROOT / "scripts" / "student_toc.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    toc = {"format": "jb-book", "root": "book/intro", "parts": [
        {"caption": "Foundations", "chapters": [{"file": "notebooks/01_sac"}]},
        {"caption": "Instructor guide", "chapters": [{"file": "book/instructor/index",
                                                       "sections": [{"file": "book/instructor/assignments"}]}]},
        {"caption": "Other name", "chapters": [{"file": "book/instructor/teaching"}]},
        {"caption": "Reference", "chapters": [{"file": "book/glossary"}]}]}
    assert _toc_files(mod.student_toc(toc)) == ["book/intro", "notebooks/01_sac", "book/glossary"]
    real = _load_yaml("_toc.yml")
    kept = set(_toc_files(mod.student_toc(real)))
    dropped = set(_toc_files(real)) - kept
    assert all(f.startswith("book/instructor/") for f in dropped), dropped
    assert {f for f in _toc_files(real) if f.startswith("notebooks/")} <= kept, "a chapter left the student edition"


def test_book_reads_offline():
    """MathJax from the local copy, no MyST-NB widget loader from a CDN (tests/test_offline.py
    checks the built HTML itself)."""
    cfg = _load_yaml("_config.yml")
    sphinx = cfg.get("sphinx") or {}
    assert "sphinx-mathjax-offline" in sphinx.get("extra_extensions", [])
    mathjax = sphinx.get("config", {}).get("mathjax_path", "")
    assert mathjax and "://" not in mathjax and not mathjax.startswith("//"), f"mathjax_path {mathjax!r} is remote"
    assert sphinx.get("config", {}).get("nb_ipywidgets_js") == {}, "nb_ipywidgets_js loads require.js from a CDN"


def test_css_is_in_jupyter_books_static_folder():
    # Jupyter Book 1 adds every .css under <book root>/_static to every page.
    css = sorted((ROOT / "_static").glob("*.css"))
    assert css, "_static/*.css (wide equations scroll, figures fit) is missing"
    text = "\n".join(p.read_text(encoding="utf-8") for p in css)
    assert "overflow-x: auto" in text and "max-width: 100%" in text


# --------------------------------------------------------------------------------- bibliography
def test_bibliography_parses_and_citations_resolve():
    import pybtex.errors
    from pybtex.database import parse_file

    pybtex.errors.set_strict_mode(True)  # duplicates and syntax errors raise, as -W builds fail
    try:
        db = parse_file(str(ROOT / "book" / "references.bib"))
    finally:
        pybtex.errors.set_strict_mode(False)
    keys = {k.lower() for k in db.entries}
    pages = _chapters() + sorted((ROOT / "book").glob("*.md"))
    cited = {
        (page.relative_to(ROOT).as_posix(), key.strip())
        for page in pages
        for group in CITE_ROLE.findall(page.read_text(encoding="utf-8"))
        for key in group.split(",")
    }
    unknown = sorted((page, key) for page, key in cited if key.lower() not in keys)
    assert not unknown, f"citations with no entry in book/references.bib: {unknown}"


# ---------------------------------------------------------------------------------- packaging
def test_requirements_pins_satisfy_pyproject_bounds():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    pins = {}
    for line in (ROOT / "requirements.txt").read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            req = Requirement(line)
            (spec,) = req.specifier  # requirements.txt holds exact pins only
            assert spec.operator == "==", f"requirements.txt: {line} is not an exact pin"
            pins[canonicalize_name(req.name)] = spec.version
    assert "torch" in pins, "requirements.txt must pin torch (the Makefile installs it first, alone)"

    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    bad = []
    extras = project.get("optional-dependencies", {}).values()
    for line in [*project["dependencies"], *(dep for group in extras for dep in group)]:
        req = Requirement(line)
        name = canonicalize_name(req.name)
        if name in pins and not req.specifier.contains(pins[name], prereleases=True):
            bad.append(f"{line} vs {name}=={pins[name]}")
    assert not bad, f"pyproject.toml bounds exclude the pinned versions: {bad}"


def test_ci_entry_point_runs_make_test():
    run = ROOT / ".ci" / "run"
    assert os.access(run, os.X_OK), ".ci/run must be executable"
    text = run.read_text(encoding="utf-8")
    assert "set -euo pipefail" in text and "make test" in text


def _execute_chapters():
    import importlib.util
    spec = importlib.util.spec_from_file_location("execute_chapters", ROOT / "scripts" / "execute_chapters.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_parallel_execution_finds_every_executable_page_of_the_toc_and_only_those():
    module = _execute_chapters()
    pages = module.toc_files(ROOT / "_toc.yml")
    assert pages[0] == ROOT / "book" / "intro.md" and len(pages) == len(set(pages))
    executable = module.notebooks(pages)
    chapters = sorted((ROOT / "notebooks").glob("*.md"))
    assert set(chapters) <= set(executable)  # every chapter is executed ahead of the build
    assert ROOT / "book" / "references.md" not in executable  # a plain Markdown page is not a notebook


def test_parallel_execution_keys_match_the_builds_reader(tmp_path):
    """The cache is only useful if the build's reader (myst-nb with the book's MyST config) and the
    pre-execution's (the myst_nb_md plugin) give the same cache key for a chapter."""
    from jupyter_cache import get_cache
    from myst_nb.core.read import myst_nb_reader_plugin, read_myst_markdown_notebook
    from myst_parser.config.main import MdParserConfig
    config = yaml.safe_load((ROOT / "_config.yml").read_text())
    extensions = set(config.get("parse", {}).get("myst_enable_extensions", []))
    cache = get_cache(str(tmp_path / "cache"))
    for chapter in ("notebooks/04_replay.md", "notebooks/A3_explorers.md"):
        path = ROOT / chapter
        ours = myst_nb_reader_plugin(str(path))
        builds = read_myst_markdown_notebook(path.read_text(), config=MdParserConfig(enable_extensions=extensions),
                                             add_source_map=True, path=str(path))
        assert cache.create_hashed_notebook(ours)[1] == cache.create_hashed_notebook(builds)[1], chapter
        assert sum(c.cell_type == "code" for c in ours.cells) > 3


def test_api_page_lists_and_documents_every_module():
    """A module split off another (config -> presets, fieldspec) must reach the API page too."""
    text = (ROOT / "book" / "api.md").read_text(encoding="utf-8")
    modules = sorted({f"roser_lib.{p.stem}" for p in (ROOT / "roser_lib").glob("*.py") if not p.stem.startswith("__")}
                     | {f"roser_lib.{p.parent.name}" for p in (ROOT / "roser_lib").glob("*/__init__.py")})
    summary = set(re.findall(r"^   (roser_lib\.\w+)$", text, flags=re.M))
    documented = set(re.findall(r"^\.\. automodule:: (roser_lib\.\w+)$", text, flags=re.M))
    assert not set(modules) - summary, f"modules missing from the autosummary of book/api.md: {set(modules) - summary}"
    assert not set(modules) - documented, f"modules without an automodule in book/api.md: {set(modules) - documented}"
