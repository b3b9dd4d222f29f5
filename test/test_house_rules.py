"""House rules that a reader meets first, checked on the packages' source: short functions, a
module over 400 lines says in its docstring why it is long, and no package folder holds more than
15 modules or 25 % of the packages' lines (rooms by job, not one flat room).

A function's length is its lines from `def` to its last line (docstring, comments and blank lines
included; decorators not); a nested function counts inside its parent and on its own. The packages
are the ones mypy checks (pyproject.toml `[tool.mypy] files`; a test below keeps the two lists equal).

One allow-list, `ONE_NUMBA_FUNCTION`, each entry named `path::Qualified.name`: a kernel that must
stay one numba function (numba compiles one function body; a call into another jitted function costs
per tick where it is not inlined). Its def carries the one-line reason as a comment on the line above
the def or its decorators, `# one numba function: ...`.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pam_interfaces", "pam_sim", "pam_control", "pam_hw", "pam_loop", "pam_ros", "pam_tools")
MAX_FUNCTION_LINES = 80
MAX_MODULE_LINES = 400
LONG_MARKER = "Long because:"  # a module docstring line starting so says why the module is long
NUMBA_MARKER = "# one numba function:"

MAX_FOLDER_MODULES = 15
MAX_FOLDER_SHARE = 0.25

ONE_NUMBA_FUNCTION = {"pam_loop/fastloop.py::_loop", "pam_loop/fastloop.py::_loop.run_ticks"}


def package_files() -> list[Path]:
    """Every .py file of the packages."""
    return sorted(path for package in PACKAGES for path in (ROOT / package).rglob("*.py"))


def test_the_packages_are_the_ones_mypy_checks() -> None:
    text = (ROOT / "pyproject.toml").read_text()
    files_line = next(line for line in text.splitlines() if line.startswith("files = ["))
    checked = {part.strip().strip('"') for part in files_line.removeprefix("files = [").removesuffix("]").split(",")}
    assert set(PACKAGES) <= checked  # mypy also checks docs/_ext, the docs' reference generator


def functions(tree: ast.Module) -> list[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]]:
    """(qualified name, node) of every function and method, nested ones included."""
    found: list[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                found.append((prefix + child.name, child))
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(tree, "")
    return found


def length(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines from `def` to the function's last line."""
    assert node.end_lineno is not None
    return node.end_lineno - node.lineno + 1


def long_functions(source: str, where: str) -> dict[str, int]:
    """`where::qualname` -> length of every function over MAX_FUNCTION_LINES in `source`."""
    tree = ast.parse(source)
    return {f"{where}::{name}": n for name, node in functions(tree) if (n := length(node)) > MAX_FUNCTION_LINES}


def numba_reason(source: str, qualname: str) -> str | None:
    """The `# one numba function:` comment on the line above the function's def or decorators."""
    for name, node in functions(ast.parse(source)):
        if name == qualname:
            first = min([node.lineno, *(d.lineno for d in node.decorator_list)])
            above = source.splitlines()[first - 2].strip() if first >= 2 else ""
            return above if above.startswith(NUMBA_MARKER) and above != NUMBA_MARKER else None
    return None


def says_why_long(source: str) -> bool:
    """Under MAX_MODULE_LINES, or a module docstring with a line starting LONG_MARKER."""
    if len(source.splitlines()) <= MAX_MODULE_LINES:
        return True
    doc = ast.get_docstring(ast.parse(source)) or ""
    return any(line.strip().startswith(LONG_MARKER) for line in doc.splitlines())


def relative(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def all_long_functions() -> dict[str, int]:
    found: dict[str, int] = {}
    for path in package_files():
        found.update(long_functions(path.read_text(), relative(path)))
    return found


def test_no_function_is_over_80_lines_unless_allowed() -> None:
    allowed = ONE_NUMBA_FUNCTION
    offenders = {name: n for name, n in all_long_functions().items() if name not in allowed}
    assert not offenders, f"functions over {MAX_FUNCTION_LINES} lines (split them into named steps): " + ", ".join(
        f"{name} ({n} lines)" for name, n in sorted(offenders.items())
    )


def test_an_allowed_long_function_is_still_long() -> None:
    """An entry that no longer needs the allowance goes."""
    stale = sorted(ONE_NUMBA_FUNCTION - set(all_long_functions()))
    assert not stale, f"no longer over {MAX_FUNCTION_LINES} lines (or gone): remove from the allow-list: {stale}"


def test_a_numba_function_says_why_it_is_one() -> None:
    missing = []
    for entry in sorted(ONE_NUMBA_FUNCTION):
        where, qualname = entry.split("::")
        if numba_reason((ROOT / where).read_text(), qualname) is None:
            missing.append(entry)
    assert not missing, f"no `{NUMBA_MARKER} <reason>` line above the def: {missing}"


def test_a_module_over_400_lines_says_why() -> None:
    silent = sorted(relative(path) for path in package_files() if not says_why_long(path.read_text()))
    assert not silent, (
        f"modules over {MAX_MODULE_LINES} lines without a `{LONG_MARKER}` line in their docstring "
        f"(split them, or say why): {silent}"
    )


def folder_sizes(files: list[Path], root: Path = ROOT) -> dict[str, tuple[int, int]]:
    """(modules, lines) per folder: the folder's own .py files, `__init__.py` not counted as a module."""
    sizes: dict[str, tuple[int, int]] = {}
    for path in files:
        folder = path.parent.relative_to(root).as_posix()
        modules, lines = sizes.get(folder, (0, 0))
        sizes[folder] = (modules + (path.name != "__init__.py"), lines + len(path.read_text().splitlines()))
    return sizes


def test_no_folder_is_one_flat_room() -> None:
    sizes = folder_sizes(package_files())
    total = sum(lines for _, lines in sizes.values())
    crowded = {
        folder: f"{modules} modules, {lines / total:.0%} of {total} lines"
        for folder, (modules, lines) in sorted(sizes.items())
        if modules > MAX_FOLDER_MODULES or lines > MAX_FOLDER_SHARE * total
    }
    assert not crowded, f"folders over {MAX_FOLDER_MODULES} modules or {MAX_FOLDER_SHARE:.0%} of the lines: {crowded}"


def test_folder_sizes_count_modules_and_lines(tmp_path: Path) -> None:
    (tmp_path / "room").mkdir()
    for name, n in (("__init__.py", 1), ("a.py", 3), ("b.py", 5)):
        (tmp_path / "room" / name).write_text("x = 1\n" * n)
    assert folder_sizes(sorted((tmp_path / "room").glob("*.py")), tmp_path) == {"room": (2, 9)}


def _source_with(body_lines: int, above: str = "") -> str:
    """A module with one function whose def-to-end span is 1 + body_lines lines."""
    body = "".join(f"    x{i} = {i}\n" for i in range(body_lines))
    return f"import numba\n\n\n{above}@numba.njit\ndef kernel():\n{body}"


def test_the_rules_count_lines_from_def_to_end() -> None:
    assert long_functions(_source_with(79), "m.py") == {}
    assert long_functions(_source_with(80), "m.py") == {"m.py::kernel": 81}
    nested = "class C:\n    def f(self):\n        def g():\n" + "".join(f"            y{i} = {i}\n" for i in range(85))
    assert long_functions(nested, "n.py") == {"n.py::C.f": 87, "n.py::C.f.g": 86}


def test_the_numba_reason_is_read_above_the_decorators() -> None:
    reason = "# one numba function: the tick is one compiled loop body\n"
    assert numba_reason(_source_with(90, reason), "kernel") == reason.strip()
    assert numba_reason(_source_with(90), "kernel") is None
    assert numba_reason(_source_with(90, "# one numba function:\n"), "kernel") is None  # a reason is required


def test_a_long_module_needs_the_marker_in_its_docstring() -> None:
    filler = "".join(f"x{i} = {i}\n" for i in range(MAX_MODULE_LINES))
    assert says_why_long('"""Short."""\n' + filler.split("\n", 1)[1])  # 400 lines: not long
    assert not says_why_long('"""What it is."""\n' + filler)
    assert says_why_long('"""What it is.\n\nLong because: one derivation.\n"""\n' + filler)
    assert not says_why_long('"""What it is."""\n# Long because: a comment is not the docstring\n' + filler)
