"""The command-line reference, from each tool's own argparse parser.

Every `pam-*` console script's module has a `build_parser()` returning the parser its `main()`
parses with, so the page lists exactly the options the tool takes; a new console script without one
fails the docs build naming it. The tools run as `python -m <module>` are the modules of pam_tools
that define `build_parser()` and run as a script (found in the source)."""

from __future__ import annotations

import argparse
import ast
import importlib
from collections.abc import Iterator
from pathlib import Path

from pam_reference.markdown import code, doc_text, page, table

SUPPRESSED = argparse.SUPPRESS


def tools() -> dict[str, str]:
    """Tool name -> its module, for every `pam-*` console script (pam_tools.run.executables)."""
    from pam_tools.run.executables import console_scripts

    found = {}
    for script in console_scripts():
        name, target = (part.strip() for part in script.split("="))
        if name.startswith("pam-"):
            found[name] = target.split(":")[0]
    return found


def _runs_as_script(tree: ast.Module) -> bool:
    return any(
        isinstance(node, ast.If) and "__name__" in ast.unparse(node.test) and "__main__" in ast.unparse(node.test)
        for node in tree.body
    )


def module_tools(root: Path) -> dict[str, str]:
    """`python -m <module>` -> module, for every pam_tools module with `build_parser()` and a
    `__main__` block that is not a console script's."""
    scripts = set(tools().values())
    found = {}
    for path in sorted((root / "pam_tools").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        defines = any(isinstance(n, ast.FunctionDef) and n.name == "build_parser" for n in tree.body)
        module = ".".join(path.relative_to(root).with_suffix("").parts)
        if defines and _runs_as_script(tree) and module not in scripts:
            found[f"python -m {module}"] = module
    return found


def tool_parser(module: str) -> argparse.ArgumentParser:
    """The parser of the tool in `module` (its `build_parser()`)."""
    build = getattr(importlib.import_module(module), "build_parser", None)
    if build is None:
        raise LookupError(f"{module} has no build_parser(): the docs cannot list its options")
    parser = build()
    if not isinstance(parser, argparse.ArgumentParser):
        raise TypeError(f"{module}.build_parser() returned {type(parser).__name__}, not an ArgumentParser")
    return parser


def help_text(action: argparse.Action, prog: str) -> str:
    """An action's help with argparse's `%(default)s`-style fields filled in, as `--help` shows it."""
    text = action.help or ""
    if "%" not in text:
        return text
    fields = {name: value for name, value in vars(action).items() if value is not SUPPRESSED}
    fields["prog"] = prog
    for name in ("choices",):
        if fields.get(name) is not None:
            fields[name] = ", ".join(map(str, fields[name]))
    try:
        return text % fields
    except (KeyError, TypeError, ValueError):
        return text


def argument_name(action: argparse.Action) -> str:
    """`--out DIR` / `bag` / `--fast`, as the usage line writes it."""
    if not action.option_strings:
        return str(action.metavar or action.dest)
    takes_value = action.nargs != 0
    metavar = action.metavar or (action.dest.upper() if takes_value else "")
    if isinstance(metavar, tuple):
        metavar = " ".join(metavar)
    if action.choices is not None and not action.metavar and takes_value:
        metavar = "{" + ",".join(map(str, action.choices)) + "}"
    return ", ".join(f"{option} {metavar}".strip() for option in action.option_strings)


def default_of(action: argparse.Action) -> str:
    if action.required and action.option_strings:
        return "required"
    if action.default in (None, SUPPRESSED, False, [], "") or action.nargs == 0:
        return ""
    return code(str(action.default))


def arguments(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """The actions `--help` lists: not `-h` itself, not hidden ones, not the sub-command selector."""
    return [
        a
        for a in parser._actions  # argparse keeps them only there
        if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)) and a.help is not SUPPRESSED
    ]


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def subcommand_help(parser: argparse.ArgumentParser, name: str) -> str:
    """The one line `--help` shows for sub-command `name` of `parser` ("" if it has none)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                if choice.dest == name:
                    return choice.help or ""
    return ""


def parser_lines(parser: argparse.ArgumentParser, heading: str, summary: str = "") -> Iterator[str]:
    """A parser's usage, description (or its one-line `summary` as a sub-command) and arguments table,
    then each sub-command's."""
    yield heading
    yield ""
    yield "```text"
    yield parser.format_usage().strip()
    yield "```"
    yield ""
    if parser.description or summary:
        yield doc_text(parser.description or summary)
        yield ""
    rows = [(code(argument_name(a)), default_of(a), doc_text(help_text(a, parser.prog))) for a in arguments(parser)]
    if rows:
        yield from table(("argument", "default", "what"), rows)
        yield ""
    level = len(heading) - len(heading.lstrip("#"))
    for name, sub in subcommands(parser).items():
        yield from parser_lines(sub, f"{'#' * (level + 1)} `{sub.prog or name}`", subcommand_help(parser, name))


def cli_page(root: Path) -> str:
    """reference/cli.md: every tool's usage and options (`root`: the directory holding pam_tools)."""
    body: list[str] = []
    for name, module in tools().items():
        body += parser_lines(tool_parser(module), f"## `{name}`")
    body += ["## Calibration and build tools run as modules", ""]
    for name, module in module_tools(root).items():
        parser = tool_parser(module)
        parser.prog = name  # as run: argparse would name the file
        body += parser_lines(parser, f"### `{name}`")
    intro = (
        "Every `pam-*` tool, from its own argparse parser (`build_parser()` beside its `main()`). In the venv "
        "they are on PATH as `.venv/bin/<tool>`; on a colcon install run them as "
        "`ros2 run pam_rigs <tool> ...`. Bad input is refused in one line naming it, exit 2 "
        "([the refusals](refusals.md))."
    )
    return page("Command-line tools", intro, body)
