"""Sphinx extension: read the package's plain-text docstrings as reStructuredText.

The docstrings are written for ``help()`` and Gymnasium's env pages: ``|Z|`` means an
absolute value, env classes have Markdown headings (``## Description``) and Markdown
tables. reStructuredText reads ``|Z|`` as a substitution and a table row as a line
block, so at ``autodoc-process-docstring`` this turns each heading into a rubric, each
Markdown table into a ``list-table`` and escapes every other ``|``. The text of the
docstrings is not changed, only how Sphinx reads it.
"""

from __future__ import annotations

import re
from typing import Any

HEADING = re.compile(r"^(\s*)#{1,6}\s+(.*\S)\s*$")
TABLE_ROW = re.compile(r"^\s*\|.*\|\s*$")
SEPARATOR = re.compile(r"^\s*\|(\s*:?-+:?\s*\|)+\s*$")


def _cells(row: str) -> list[str]:
    return [c.strip() for c in row.strip().strip("|").split("|")]


def _table(rows: list[str], indent: str) -> list[str]:
    body = [r for r in rows if not SEPARATOR.match(r)]
    out = [f"{indent}.. list-table::", f"{indent}   :header-rows: 1", ""]
    for row in body:
        cells = _cells(row)
        out.append(f"{indent}   * - {cells[0] or ' '}")
        out += [f"{indent}     - {c or ' '}" for c in cells[1:]]
    return [*out, ""]


def markdown_to_rst(lines: list[str]) -> list[str]:
    """The docstring's lines with headings, tables and bare ``|`` made RST-safe."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if TABLE_ROW.match(line) and i + 1 < len(lines) and SEPARATOR.match(lines[i + 1]):
            j = i
            while j < len(lines) and TABLE_ROW.match(lines[j]):
                j += 1
            indent = re.match(r"\s*", line).group(0)  # type: ignore[union-attr]
            out += _table(lines[i:j], indent)
            i = j
            continue
        heading = HEADING.match(line)
        if heading:
            out += [f"{heading[1]}.. rubric:: {heading[2]}", ""]
        else:
            out.append(line.replace("|", r"\|"))
        i += 1
    return out


def process(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    lines[:] = markdown_to_rst(lines)


def setup(app: Any) -> dict[str, Any]:
    app.connect("autodoc-process-docstring", process)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
