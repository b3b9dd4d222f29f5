"""`pam_interfaces` is the contract only: importing all of it loads no rclpy and no runtime package."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pam_interfaces

PACKAGE = Path(pam_interfaces.__file__).parent
RUNTIME_PACKAGES = ("rclpy", "pam_ros", "pam_sim", "pam_control", "pam_hw", "pam_tools")


def test_no_module_of_the_contract_imports_rclpy_or_the_runtime() -> None:
    offenders = []
    for path in sorted(PACKAGE.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            offenders += [
                f"{path.name}:{node.lineno} imports {n}" for n in names if n.split(".")[0] in RUNTIME_PACKAGES
            ]
    assert offenders == []
    assert len(list(PACKAGE.glob("*.py"))) >= 6  # the walk saw the package's modules


def test_importing_the_whole_contract_loads_no_rclpy() -> None:
    code = (
        "import importlib, pkgutil, sys, pam_interfaces\n"
        "names = [m.name for m in pkgutil.iter_modules(pam_interfaces.__path__)]\n"
        "for name in names: importlib.import_module('pam_interfaces.' + name)\n"
        f"print(len(names), sorted(m for m in sys.modules if m.split('.')[0] in {RUNTIME_PACKAGES!r}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split(" ", 1)
    assert int(out[0]) >= 5  # config, messages, rig, signals, topics
    assert out[1].strip() == "[]"
