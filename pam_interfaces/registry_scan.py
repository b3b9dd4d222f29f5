"""Decorated factories found by reading modules, not importing them (Python standard library only).

A registry decorator marks a factory: `@control_law("pid", "PID on the main output")` on a law's
`build`, `@plant_model("single_pam")` on a model's. `scan_folder` finds every use in a folder of
modules with `ast`, so listing the laws imports none of them (the CFTOC law alone brings casadi and
scipy.signal, seconds of a process's start-up). The decorator's arguments must be string literals:
they are read from the source. Standard library only because setup.py runs the scan inside pip's
isolated build, where numpy and PyYAML are absent.
"""

from __future__ import annotations

import ast
import functools
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

# A law or model name is a YAML value, a controller block's name prefix and an executable's name.
NAME_PATTERN = re.compile(r"[a-z][a-z0-9_]*\Z")

# A top-level definition's first line, and a module docstring (after blank and comment lines).
DEFINITION = re.compile(r"^(?:async[ \t]+)?(?:def|class)[ \t]+(\w+)", re.MULTILINE)
DOCSTRING = re.compile(r'\A(?:[ \t]*(?:#[^\n]*)?\n)*[ \t]*[rRuU]?("""|\'\'\')(.*?)\1', re.DOTALL)

# The folder that holds pam_interfaces, pam_control and pam_sim: the repository, site-packages or
# colcon's install tree (the three are one distribution, installed side by side).
ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Kind:
    """One registry: its in-tree package (scanned) and the entry-point group of other packages."""

    what: str  # in messages: "law", "plant model"
    package: str  # the in-tree package whose modules are scanned
    decorator: str  # the decorator's name in those modules
    group: str  # entry-point group where other packages list theirs

    def folder(self) -> Path:
        """The scanned folder, beside this module's package."""
        return ROOT.joinpath(*self.package.split("."))


LAW_KIND = Kind("law", "pam_control.laws", "control_law", "pam_rigs.control_laws")
MODEL_KIND = Kind("plant model", "pam_sim.models", "plant_model", "pam_rigs.plant_models")


class ScanError(ValueError):
    """A decorator the scan cannot read, or a name given twice: one line naming the file and line."""


@dataclass(frozen=True)
class Found:
    """One decorated factory: its registered name and summary, and where it is."""

    name: str
    summary: str
    module: str  # dotted module name
    attr: str  # the factory's name in the module
    path: Path
    line: int

    @property
    def target(self) -> str:
        """`module:attr`, the form of an entry point's value."""
        return f"{self.module}:{self.attr}"

    @property
    def where(self) -> str:
        return f"{self.path}:{self.line}"


@functools.cache
def scan_folder(folder: Path, package: str, decorator: str) -> tuple[Found, ...]:
    """Every `@<decorator>(...)` on a top-level function or class of `folder/*.py` (modules named
    `<package>.<file stem>`); a name given twice is refused."""
    found: dict[str, Found] = {}
    for path in sorted(folder.glob("*.py")):
        for item in scan_file(path, f"{package}.{path.stem}", decorator):
            if item.name in found:
                raise ScanError(f"{decorator} {item.name!r} is given twice: {found[item.name].where} and {item.where}")
            found[item.name] = item
    return tuple(found.values())


def scan_file(path: Path, module: str, decorator: str) -> list[Found]:
    """The uses of `@<decorator>(...)` in one module's source. Only each decorated definition's head is
    parsed (a whole module costs about 1 ms per 10 kB, paid by every process that lists), the whole
    module when a head does not parse alone."""
    text = path.read_text(encoding="utf-8")
    starts = [match.start() for match in re.finditer(rf"^@(?:\w+\.)*{re.escape(decorator)}\(", text, re.MULTILINE)]
    if not starts:
        return []
    try:
        trees = [_head(text, start, str(path)) for start in starts]
    except SyntaxError:
        trees = [ast.parse(text, filename=str(path))]
    found = [
        (node.name, call, _arguments(call, path, decorator))
        for tree in trees
        for node, call in _decorated(tree, decorator)
    ]
    docstring = _docstring_line(text) if any(summary is None for _, _, (_, summary) in found) else ""
    return [
        Found(name, docstring if summary is None else summary, module, attr, path, call.lineno)
        for attr, call, (name, summary) in found
    ]


def _head(text: str, start: int, filename: str) -> ast.Module:
    """The decorators from `start` to the next top-level `def` / `class`, over an empty body, parsed at
    their own line numbers."""
    definition = DEFINITION.search(text, start)
    if definition is None:
        raise SyntaxError(f"no definition after the decorator at character {start}")
    padding = "\n" * text.count("\n", 0, start)
    return ast.parse(f"{padding}{text[start : definition.start()]}def {definition.group(1)}(): pass\n", filename)


def _docstring_line(text: str) -> str:
    """The first line of the module docstring."""
    match = DOCSTRING.match(text)
    literal = ast.parse(text[: match.end()]) if match else None
    return (ast.get_docstring(literal) or "").strip().split("\n")[0] if literal else ""


def _decorated(tree: ast.Module, decorator: str) -> Iterator[tuple[ast.FunctionDef | ast.ClassDef, ast.Call]]:
    """(definition, decorator call) for each top-level definition decorated `@decorator(...)` or
    `@<module>.decorator(...)`."""
    for node in tree.body:
        if not isinstance(node, ast.FunctionDef | ast.ClassDef):
            continue
        for expression in node.decorator_list:
            if isinstance(expression, ast.Call) and _called_name(expression) == decorator:
                yield node, expression


def _called_name(call: ast.Call) -> str:
    if isinstance(call.func, ast.Name):
        return call.func.id
    if isinstance(call.func, ast.Attribute):
        return call.func.attr
    return ""


def _arguments(call: ast.Call, path: Path, decorator: str) -> tuple[str, str | None]:
    """(name, summary) of one decorator call; summary None when not given (the module docstring's first
    line stands in)."""
    where = f"{path}:{call.lineno}"
    given: dict[str, ast.expr] = dict(zip(("name", "summary"), call.args, strict=False))
    given.update({keyword.arg or "": keyword.value for keyword in call.keywords})
    if len(call.args) > 2 or set(given) - {"name", "summary"}:
        raise ScanError(f"{where}: @{decorator} takes (name, summary)")
    values = {}
    for key, node in given.items():
        if not (isinstance(node, ast.Constant) and isinstance(node.value, str)):
            raise ScanError(f"{where}: @{decorator} {key} must be a string literal (the registry reads the source)")
        values[key] = node.value
    name = values.get("name", "")
    if not NAME_PATTERN.match(name):
        raise ScanError(f"{where}: @{decorator} name {name!r} must be lower case letters, digits and _")
    return name, values.get("summary")
