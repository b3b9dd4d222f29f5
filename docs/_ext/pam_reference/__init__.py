"""Sphinx extension: writes the reference pages from the code before Sphinx reads the sources.

The pages (docs/reference/<name>.md, git-ignored) and the snippets the how-to pages include
(docs/_generated/) are rendered from the tables and schemas the code runs on, at every build, so
they cannot drift from it. A page is rewritten only when its text changed (Sphinx then rebuilds
it alone). `PYTHONPATH=docs/_ext python -m pam_reference docs` writes them without Sphinx.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from pam_reference import cli, graph, refusals, schema


def package_root() -> Path:
    """The directory holding the pam_* packages (the repository in an editable install)."""
    import pam_interfaces

    return Path(pam_interfaces.__file__).resolve().parents[1]


def generated(docs_dir: Path) -> dict[Path, Callable[[], str]]:
    """Every generated file under `docs_dir` -> what renders it."""
    root = package_root()
    reference = docs_dir / "reference"
    return {
        reference / "topics.md": graph.topics_page,
        reference / "executables.md": graph.executables_page,
        reference / "parameters.md": schema.parameters_page,
        reference / "campaign_file.md": schema.campaign_page,
        reference / "cli.md": lambda: cli.cli_page(root),
        reference / "refusals.md": lambda: refusals.refusals_page(root),
        docs_dir / "_generated" / "executables_list.md": graph.executables_list,
    }


def write_reference(docs_dir: Path) -> list[Path]:
    """Render every generated file; write those whose text changed; return the written ones."""
    written = []
    for path, render in generated(docs_dir).items():
        text = render()
        if path.exists() and path.read_text(encoding="utf-8") == text:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


def _on_builder_inited(app: Any) -> None:
    write_reference(Path(app.srcdir))


def setup(app: Any) -> dict[str, Any]:
    """Sphinx entry: generate at `builder-inited`, before the sources are read."""
    app.connect("builder-inited", _on_builder_inited)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
