"""The refusals reference: every place the code refuses bad input with a one-line error, read from
the source (each `raise ConfigError(key, problem)` and each tool's own refusal error), so a new
check appears here with no edit. Placeholders (`{prefix}`, `{value!r}`) stand where the message
holds a value of the case at hand."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from pam_reference.markdown import code, page, table

PACKAGES = ("pam_interfaces", "pam_sim", "pam_control", "pam_hw", "pam_loop", "pam_ros", "pam_tools")

# The exceptions a tool turns into one `error:` line and an exit code (the class -> who says it).
REFUSAL_ERRORS: dict[str, str] = {
    "ConfigError": "every node and tool: a rig, campaign or option value (exit 2 before anything starts)",
    "RunError": "pam-run: the run directory or a run that failed (exit 1)",
    "BagError": "pam-bag, pam-analyze, pam-replay: a bag that cannot be read as it is (exit 2)",
    "StorageError": "pam-bag: a truncated or damaged recording (exit 1)",
    "ReplayError": "pam-replay: what it will not publish or cannot read (exit 2)",
    "RecordingError": "pam-identify: a bag the fit cannot use (exit 2)",
    "IdentifiabilityError": "pam-identify: parameters the bags cannot tell apart (exit 2)",
    "ProcedureError": "pam-identify: a calibration procedure's bag or option (exit 2)",
    "DaqSelfCheckError": "plant_daq: the start-up self-check of the channels",
    "DaqNotFoundError": "plant_daq: no NI-DAQmx driver or device (exit 4)",
}


@dataclass(frozen=True)
class Site:
    """One refusal in the source: where, which error, the key it names (ConfigError), the message."""

    path: str
    line: int
    error: str
    key: str
    message: str


def render(node: ast.expr) -> str:
    """A message expression as text: literal parts as they are, computed parts as `{expression}`."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        parts = []
        for value in node.values:
            if isinstance(value, ast.Constant):
                parts.append(str(value.value))
            elif isinstance(value, ast.FormattedValue):
                parts.append("{" + ast.unparse(value.value) + "}")
        return "".join(parts)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return render(node.left) + render(node.right)
    return "{" + ast.unparse(node) + "}"


def raised_error(node: ast.Raise) -> tuple[str, list[ast.expr]] | None:
    """(error class name, its arguments) of `raise Name(...)` for a refusal error, else None."""
    call = node.exc
    if not isinstance(call, ast.Call):
        return None
    func = call.func
    name = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""
    if name not in REFUSAL_ERRORS:
        return None
    return name, list(call.args)


def file_sites(path: Path, root: Path) -> Iterator[Site]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    relative = path.relative_to(root).as_posix()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Raise):
            continue
        found = raised_error(node)
        if found is None:
            continue
        error, args = found
        if error == "ConfigError" and len(args) >= 2:
            yield Site(relative, node.lineno, error, render(args[0]), render(args[1]))
        else:
            yield Site(relative, node.lineno, error, "", " ".join(render(a) for a in args))


def refusal_sites(root: Path) -> list[Site]:
    """Every refusal of the packages under `root` (the repository), in file and line order."""
    sites: list[Site] = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            sites += file_sites(path, root)
    return sorted(sites, key=lambda s: (s.path, s.line))


def refusals_page(root: Path) -> str:
    """reference/refusals.md: the errors, then every site grouped by file."""
    sites = refusal_sites(root)
    body = [
        *table(("error", "raised by"), [(code(name), what) for name, what in REFUSAL_ERRORS.items()]),
        "",
        "A `ConfigError` prints as `config key '<key>': <problem>`, after the tool's name: e.g. "
        "`pam-run: error: config key 'rig.limits.pressure_max_pa': must be <= 1200000.0, got 5000000.0`.",
        "The bounds and choices of single keys (`must be >= ...`, `must be one of ...`) come from the schema "
        "and are listed in [the rig file parameters](parameters.md); below are the checks written out in the "
        "code.",
        "",
    ]
    for path in sorted({s.path for s in sites}):
        here = [s for s in sites if s.path == path]
        body += [f"## `{path}`", ""]
        body += table(
            ("line", "error", "key", "refusal"),
            [(str(s.line), s.error, code(s.key), code(s.message)) for s in here],
        )
        body.append("")
    intro = (
        f"{len(sites)} places where the code refuses bad input with one line naming the culprit, read from "
        "the source at each docs build. `{...}` stands for a value of the case at hand (the key's prefix, "
        "the value given)."
    )
    return page("Refusals of bad input", intro, body)
