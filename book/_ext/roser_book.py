"""Small Sphinx fixes for this book (a local extension, see ``sphinx.local_extensions``).

1. Each page's scripts are de-duplicated. sphinx-thebe (which Jupyter Book 1 always loads, thebe
   off or not) adds its inline configuration script twice per build, and the second copy is a
   ``SyntaxError: Identifier 'THEBE_JS_URL' has already been declared`` in every page's console.

2. The API page (book/api.md): roser_lib's docstrings are plain text with RST inline literals,
   so a few plain-text habits must not be taken as RST markup.

* ``|x|`` (an absolute value, |delta|) is an RST substitution reference, undefined here, and a
  -W build fails on it: every ``|`` outside a backtick span is escaped.
* A bullet list straight after a line of text ("Index vocabulary:" then "* ...") is an
  "unexpected indentation" error in RST: a blank line is put before such a list.

Everything else in a docstring is left to autodoc as written.
"""
from __future__ import annotations

import re

_CODE = re.compile(r"(``.*?``|`[^`]*`)")


def escape_bars(line: str) -> str:
    """``|`` outside inline literals and roles becomes ``\\|``."""
    parts = _CODE.split(line)
    return "".join(p if i % 2 else p.replace("|", r"\|") for i, p in enumerate(parts))


_BULLET = re.compile(r"^(\s*)[*-] \S")


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def separate_lists(lines: list[str]) -> list[str]:
    """A blank line before a bullet that directly follows a (non-bullet) line of text."""
    out: list[str] = []
    for line in lines:
        prev = out[-1] if out else ""
        if (_BULLET.match(line) and prev.strip() and not _BULLET.match(prev)
                and _indent(prev) <= _indent(line)):
            out.append("")
        out.append(line)
    return out


def _process(app, what, name, obj, options, lines):
    lines[:] = separate_lists([escape_bars(line) for line in lines])


def _unique_scripts(app, pagename, templatename, context, doctree):
    """Drop repeated entries (same file or inline body, same attributes) from the page's scripts."""
    scripts, seen, kept = context.get("script_files"), set(), []
    if not scripts:
        return
    for js in scripts:
        # an inline script is filed under None by one extension and "" by another: the same script
        key = (str(getattr(js, "filename", js) or ""), repr(sorted(getattr(js, "attributes", {}).items())))
        if key not in seen:
            seen.add(key)
            kept.append(js)
    scripts[:] = kept


def setup(app):
    app.connect("autodoc-process-docstring", _process)
    app.connect("html-page-context", _unique_scripts)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
