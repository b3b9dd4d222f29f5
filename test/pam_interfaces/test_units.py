"""One PA_PER_BAR: defined in pam_interfaces.units only, imported by every Pa <-> bar conversion."""

from __future__ import annotations

import ast

from pam_interfaces.units import PA_PER_BAR

from ..conftest import ROOT

PACKAGES = ("pam_control", "pam_hw", "pam_interfaces", "pam_sim", "pam_tools")


def test_pa_per_bar_is_defined_once() -> None:
    assert PA_PER_BAR == 100_000.0
    defined = [
        f"{path.relative_to(ROOT)}:{node.lineno}"
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.Assign | ast.AnnAssign)
        and any(
            isinstance(t, ast.Name) and t.id == "PA_PER_BAR"
            for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
        )
    ]
    assert defined == ["pam_interfaces/units.py:5"]
