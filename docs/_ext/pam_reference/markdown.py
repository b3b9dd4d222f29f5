"""Markdown building blocks for the generated reference pages: tables and inline code that survive
any text a docstring or an error message holds (pipes, backticks, newlines)."""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

GENERATED_NOTE = (
    "<!-- Generated from the code by docs/_ext/pam_reference at each docs build; do not edit: "
    "change the code it comes from. -->"
)


def one_line(text: str) -> str:
    """`text` with every run of whitespace (newlines included) made one blank."""
    return " ".join(text.split())


def code(text: str) -> str:
    """`text` as an inline code span, whatever backticks it holds (CommonMark: a longer fence)."""
    text = one_line(text)
    if not text:
        return ""
    fence = "`"
    while fence in text:
        fence += "`"
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"


def _escaped(text: str) -> str:
    return "".join(f"\\{char}" if char in "\\`*_[]<>#$" else char for char in text)


def escape_text(text: str) -> str:
    """Plain text for a Markdown paragraph or cell: the characters Markdown would read as markup escaped
    (pipes are left to `cell`, which escapes them once)."""
    return _escaped(one_line(text))


CODE_SPAN = re.compile(r"(`+)(.+?)\1")


def doc_text(text: str) -> str:
    """A docstring or field doc as Markdown: its `code` spans kept, everything else escaped."""
    text = one_line(text)
    out, at = [], 0
    for match in CODE_SPAN.finditer(text):
        out.append(_escaped(text[at : match.start()]))
        out.append(match.group(0))
        at = match.end()
    out.append(_escaped(text[at:]))
    return "".join(out)


def cell(text: str) -> str:
    """A table cell: one line, pipes escaped (GFM tables split on a bare pipe, even inside code)."""
    return one_line(text).replace("|", "\\|")


def table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    """A GFM table: each row one line, each value a cell (already Markdown)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"row of {len(row)} cells under a header of {len(header)}: {row!r}")
        lines.append("| " + " | ".join(cell(value) for value in row) + " |")
    return lines


def page(title: str, intro: str, body: Iterable[str]) -> str:
    """A whole generated page: the note, the title, an intro paragraph, the body lines."""
    return "\n".join([GENERATED_NOTE, "", f"# {title}", "", intro, "", *body, ""])
