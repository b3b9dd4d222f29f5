"""The mypy run of ./test.sh covers every package of the project (a new one is not silently skipped)."""

from __future__ import annotations

from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]


def _mypy_config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]


def test_mypy_checks_every_top_level_package() -> None:
    packages = sorted(p.parent.name for p in ROOT.glob("*/__init__.py") if p.parent.name != "test")
    assert "pam_control" in packages  # the glob found the tree
    missing = sorted(set(packages) - set(_mypy_config()["files"]))
    assert missing == [], f"add {missing} to [tool.mypy] files in pyproject.toml"


def test_every_type_ignore_names_its_code_and_reason() -> None:
    bare = []
    for package in _mypy_config()["files"]:
        for path in sorted((ROOT / package).rglob("*.py")):
            for number, line in enumerate(path.read_text().splitlines(), 1):
                if "# type: ignore" not in line:
                    continue
                after = line.split("# type: ignore", 1)[1]
                if not after.startswith("[") or "]  # " not in after:
                    bare.append(f"{path.relative_to(ROOT)}:{number}")
    assert bare == [], f"`# type: ignore[code]  # reason` wanted at {bare}"
