"""Execute the book's notebooks in parallel into the execution cache, before `jupyter-book build`.

Jupyter Book 1 executes pages one after another, so a clean `make book` uses one core of two.
With `execute_notebooks: cache` (our `_config.yml`), a page whose code cells match an executed
notebook in `_build/.jupyter_cache` is not executed again. This fills that cache with
jupyter-cache's own `local-parallel` executor (a process per core): every page of `_toc.yml`
that is a MyST notebook is added with myst-nb's reader plugin (`myst_nb_md`, the reader the build
itself uses, so the cache keys match) and executed in its own folder, as the build would. The
build then only renders. A page that fails here is reported with its traceback and the script
exits 1; a page the cache misses for any reason is simply executed by the build, so the result
is the same book either way, only slower.

    ROSER_MODE=book python scripts/execute_chapters.py [--cache _build/.jupyter_cache]
"""
from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
SUFFIXES = (".md", ".ipynb")


def toc_files(toc: Path) -> list[Path]:
    """Every file `_toc.yml` names (root, chapters, sections), as paths under the book root."""
    names: list[str] = []

    def walk(node):
        if isinstance(node, dict):
            for key in ("root", "file"):
                if isinstance(node.get(key), str):
                    names.append(node[key])
            for value in node.values():
                walk(value)
        elif isinstance(node, list):
            for item in node:
                walk(item)

    walk(yaml.safe_load(toc.read_text()))
    paths = []
    for name in names:
        path = next((ROOT / f"{name}{s}" for s in ("", *SUFFIXES) if (ROOT / f"{name}{s}").is_file()), None)
        if path is None:
            raise FileNotFoundError(f"{toc} names {name!r}, but no {name}.md or {name}.ipynb exists")
        paths.append(path)
    return list(dict.fromkeys(paths))


def notebooks(paths: list[Path]) -> list[Path]:
    """The pages that execute: .ipynb, and .md with a jupytext/mystnb top matter."""
    from myst_nb.core.read import is_myst_markdown_notebook
    return [p for p in paths if p.suffix == ".ipynb" or is_myst_markdown_notebook(p.read_text())]


def execute(pages: list[Path], cache_path: Path, timeout: int) -> int:
    from jupyter_cache import get_cache
    from jupyter_cache.executors import load_executor

    cache = get_cache(str(cache_path))
    for page in pages:
        read_data = {"type": "plugin", "name": "myst_nb_md"} if page.suffix == ".md" else {"name": "nbformat",
                                                                                              "type": "plugin"}
        cache.add_nb_to_project(str(page), read_data=read_data)
    logger = logging.getLogger("execute_chapters")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    started = time.perf_counter()
    result = load_executor("local-parallel", cache, logger=logger).run_and_cache(timeout=timeout)
    wall = time.perf_counter() - started
    for record in cache.list_cache_records():
        print(f"  executed {Path(record.uri).relative_to(ROOT)} in {record.data.get('execution_seconds', 0):.0f} s")
    failed = result.excepted + result.errored
    for uri in failed:
        record = cache.get_project_record(uri)
        print(f"FAILED {uri}:\n{record.traceback or '(no traceback recorded)'}", file=sys.stderr)
    print(f"{len(result.succeeded)} of {len(pages)} notebooks executed in parallel in {wall:.0f} s wall", file=sys.stderr)
    return 1 if failed else 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cache", type=Path, default=ROOT / "_build" / ".jupyter_cache")
    p.add_argument("--toc", type=Path, default=ROOT / "_toc.yml")
    p.add_argument("--config", type=Path, default=ROOT / "_config.yml", help="for execute.timeout")
    args = p.parse_args()
    timeout = int((yaml.safe_load(args.config.read_text()).get("execute") or {}).get("timeout", 30))
    return execute(notebooks(toc_files(args.toc)), args.cache, timeout)


if __name__ == "__main__":
    sys.exit(main())
