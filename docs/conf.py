"""Sphinx configuration of the pam-rigs docs: MyST Markdown pages, the furo theme, and the reference
pages generated from the code at each build (`_ext/pam_reference`).

Build: `.venv/bin/python -m sphinx -W --keep-going -n -b html docs docs/_build/html`
(`test/docs/test_docs.py` runs exactly that in ./test.sh)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "_ext"))

project = "pam-rigs"
author = "pam-rigs developers"
copyright = "pam-rigs developers, Apache-2.0"

extensions = ["myst_parser", "pam_reference"]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_generated", "Thumbs.db", ".DS_Store"]

# MyST: `[text](page.md#a-heading)` links are checked against the headings (levels 1-3)
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence", "deflist"]

# Pages written beside this site by other changes (the tutorials, the papers, the measured figures).
# While one is absent, its index line is left out (Sphinx warns about a glob that matches nothing, and
# that warning cannot be suppressed) and links to it read as plain text; any other glob that matches
# nothing and any other broken link still fail the build. Once all are there, this does nothing.
DOCS = Path(__file__).resolve().parent
PENDING_PAGES = (
    "tutorials/first_run.md",
    "tutorials/add_a_law.md",
    "tutorials/add_a_rig.md",
    "tutorials/real_rig.md",
    "tutorials/calibrate.md",
    "tutorials/campaign.md",
    "tutorials/live_view.md",
    "papers.md",
    "measured.md",
)
OPTIONAL_GLOBS = {"tutorials/*": "tutorials/*.md", "papers*": "papers*.md", "measured*": "measured*.md"}
LINK = re.compile(r"\[([^\]]*)\]\(([^)\s#]+)(#[^)\s]*)?\)")


def absent_pending(docname: str, target: str) -> bool:
    """True if `target`, a link of page `docname`, is a pending page that is not there yet."""
    path = (DOCS / docname).parent / target
    relative = path.resolve().relative_to(DOCS) if path.resolve().is_relative_to(DOCS) else None
    return relative is not None and relative.as_posix() in PENDING_PAGES and not path.exists()


def leave_out_absent_pages(app: object, docname: str, source: list[str]) -> None:
    """`source-read`: no index line and no link for a pending page not written yet."""
    text = source[0]
    if docname == "index":
        absent = {line for line, files in OPTIONAL_GLOBS.items() if not list(DOCS.glob(files))}
        text = "\n".join(line for line in text.split("\n") if line.strip() not in absent)
    source[0] = LINK.sub(lambda m: m.group(1) if absent_pending(docname, m.group(2)) else m.group(0), text)


def setup(app: object) -> None:
    app.connect("source-read", leave_out_absent_pages)  # type: ignore[attr-defined]  # a Sphinx application


html_theme = "furo"
html_title = "pam-rigs"
html_static_path = ["_static"]
