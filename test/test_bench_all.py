"""`bench/all`: it lists its benches, and every table of the measured-figures page is a block one of them writes."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"<!-- bench/all (?P<name>[a-z0-9_]+): (?P<edge>begin|end) -->")


def listed() -> dict[str, tuple[str, str]]:
    """bench/all --list: {name: (page, commands)}."""
    done = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "all"), "--list"], capture_output=True, text=True, check=True, timeout=60
    )
    rows = [line.split("\t") for line in done.stdout.splitlines()]
    assert all(len(row) == 4 for row in rows), done.stdout
    return {name: (page, commands) for name, page, _, commands in rows}


def tables_by_block(text: str) -> list[tuple[int, str | None]]:
    """(line number, name of the enclosing bench/all block or None) of each Markdown table's head row."""
    found, block, in_table = [], None, False
    for number, line in enumerate(text.splitlines(), 1):
        if m := BLOCK.search(line):
            assert (m["edge"] == "begin") == (block is None), f"line {number}: {line!r} does not nest"
            block = m["name"] if m["edge"] == "begin" else None
        is_row = line.lstrip().startswith("|")
        if is_row and not in_table:
            found.append((number, block))
        in_table = is_row
    assert block is None, f"block {block!r} is not closed"
    return found


def test_list_names_each_bench_once_with_its_page_and_command() -> None:
    benches = listed()
    assert {"sim_speed", "lockstep_dds", "realtime_layouts", "memory", "paper_cftoc", "paper_zn"} <= benches.keys()
    for name, (page, commands) in benches.items():
        assert page in ("docs/measured.md", "docs/papers.md"), name
        for command in commands.split(" ; "):
            program, script = command.split()[:2]
            assert program == ".venv/bin/python", (name, command)
            if script != "-m":  # else a module of the project
                assert (ROOT / script).is_file(), f"{name}: {script} does not exist"


def test_every_table_of_the_measured_page_is_a_block_of_a_known_bench() -> None:
    benches = listed()
    text = (ROOT / "docs" / "measured.md").read_text()
    tables = tables_by_block(text)
    assert len(tables) >= 10
    for number, block in tables:
        assert block is not None, f"docs/measured.md line {number}: a table outside every bench/all block"
        assert block in benches, f"docs/measured.md line {number}: bench/all has no bench {block!r}"


def test_every_bench_has_its_block_on_its_page_and_every_block_a_bench() -> None:
    benches = listed()
    for page in ("docs/measured.md", "docs/papers.md"):
        names = [m["name"] for m in BLOCK.finditer((ROOT / page).read_text()) if m["edge"] == "begin"]
        assert len(names) == len(set(names)), f"{page}: a block twice"
        assert set(names) == {name for name, (where, _) in benches.items() if where == page}, page


def test_a_name_it_does_not_know_is_refused_in_one_line() -> None:
    done = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "all"), "--only", "no_such_bench"],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert done.returncode == 2
    assert "no bench 'no_such_bench'" in done.stderr.splitlines()[-1]


def bench_all_module():
    """bench/all imported (it has no .py suffix), for its pure functions."""
    import importlib.machinery
    import importlib.util

    loader = importlib.machinery.SourceFileLoader("bench_all", str(ROOT / "bench" / "all"))
    spec = importlib.util.spec_from_loader("bench_all", loader)
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_all"] = module  # dataclasses look the module up while it is executed
    loader.exec_module(module)
    return module


def test_a_bench_table_is_set_apart_from_the_lines_around_it() -> None:
    spaced = bench_all_module().spaced
    assert spaced("load 1.2\n| a |\n|---|\n| 1 |\nload 3.4") == "load 1.2\n\n| a |\n|---|\n| 1 |\n\nload 3.4"
    assert spaced("x\n\n| a |\n|---|\n\ny") == "x\n\n| a |\n|---|\n\ny"  # already apart: unchanged
