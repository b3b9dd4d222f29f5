"""Sphinx configuration of the pam-rigs docs: MyST Markdown pages, the furo theme, and the reference
pages generated from the code at each build (`_ext/pam_reference`).

Build: `.venv/bin/python -m sphinx -W --keep-going -n -b html docs docs/_build/html`
(`test/docs/test_docs.py` runs exactly that in ./test.sh)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "_ext"))

project = "pam-rigs"
author = "pam-rigs developers"
copyright = "pam-rigs developers, Apache-2.0"

extensions = ["myst_parser", "sphinx.ext.autodoc", "pam_reference"]
# reference/python_api.md: the signatures without their annotations (numpy's and typing's names
# would each need a cross-reference target), the annotations' meaning in the docstrings
autodoc_typehints = "none"
autodoc_member_order = "bysource"
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_generated", "Thumbs.db", ".DS_Store"]

# MyST: `[text](page.md#a-heading)` links are checked against the headings (levels 1-3)
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence", "deflist"]

html_theme = "furo"
html_title = "pam-rigs"
html_static_path = ["_static"]
