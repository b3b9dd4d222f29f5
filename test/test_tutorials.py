"""The tutorials (docs/tutorials/*.md) run as a reader runs them: each page's marked blocks in order, then
the numbers the page promises checked against what its commands left.

A page marks a fenced block for this test with MyST comment lines (not rendered) right above it:

    % test: run          a bash block; it must exit 0
    % test: exit N       a bash block that must exit N (a failure the page shows on purpose)
    % test: file PATH    the block's text is saved as PATH (a file the page asks the reader to write)
    % test: expect TEXT  with run / exit: the block's output (stdout and stderr) must contain TEXT

Blocks without a mark (installing, hardware-only lines, sample output) are not run. Each page runs in
its own tmp_path with `config` and `.venv` linked to the checkout's (the pages are written for the
checkout's top directory, where ./setup.sh leaves `.venv`), the venv's bin first on PATH, and
PIP_TARGET / PYTHONPATH on tmp_path/site: the `pip install` of a reader's own package goes there, not
into the venv this suite runs in. A number a page promises is read from the page itself (`promised`),
so the page and this test cannot disagree unnoticed.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = ROOT / "docs" / "tutorials"
BLOCK_TIMEOUT_S = 600.0  # one block; a lockstep run's wall time grows with the machine's load

MARK = re.compile(r"^% test: (run|exit (\d+)|file (\S+)|expect (.+))$")
FENCE = re.compile(r"^(`{3,})\s*(\{code-block\}\s*)?([\w-]*)")


@dataclass
class Block:
    """One fenced block of a page that this test runs or writes."""

    line: int  # 1-based line of its opening fence
    text: str
    action: str  # "run" or "file"
    exit_code: int = 0
    path: str = ""
    expects: list[str] = field(default_factory=list)


@dataclass
class Ran:
    block: Block
    output: str  # stdout and stderr, interleaved


def parse_blocks(text: str, where: str) -> list[Block]:
    """The marked blocks of a page, in order; a mark not followed by a fence is an error naming its line."""
    lines = text.splitlines()
    blocks: list[Block] = []
    marks: list[tuple[int, re.Match[str]]] = []
    i = 0
    while i < len(lines):
        fence = FENCE.match(lines[i])
        if lines[i].startswith("% test:"):
            marks.append((i + 1, mark_of(lines[i], f"{where}:{i + 1}")))
            i += 1
        elif fence is not None:
            end = next((j for j in range(i + 1, len(lines)) if lines[j].strip() == fence.group(1)), None)
            if end is None:
                raise ValueError(f"{where}:{i + 1}: fenced block is not closed")
            if marks:
                body = body_of(lines[i + 1 : end], directive=bool(fence.group(2)))
                blocks.append(block_of(marks, body, i + 1, where))
                marks = []
            i = end + 1
        else:
            unplaced(marks, where)
            i += 1
    unplaced(marks, where)
    return blocks


def mark_of(line: str, where: str) -> re.Match[str]:
    match = MARK.match(line)
    if match is None:
        raise ValueError(f"{where}: unknown test mark {line!r}")
    return match


def unplaced(marks: list[tuple[int, re.Match[str]]], where: str) -> None:
    if marks:
        raise ValueError(f"{where}:{marks[0][0]}: a test mark must stand right above a fenced block")


def body_of(lines: list[str], directive: bool) -> str:
    """A block's text; of a {code-block} directive without its options (":caption: ...") and the blank line
    after them."""
    if directive:
        while lines and lines[0].startswith(":"):
            lines = lines[1:]
        if lines and not lines[0].strip():
            lines = lines[1:]
    return "\n".join(lines) + "\n"


def block_of(marks: list[tuple[int, re.Match[str]]], text: str, line: int, where: str) -> Block:
    """A Block from its marks: exactly one of run / exit / file, any number of expects (not on files)."""
    block = Block(line=line, text=text, action="")
    for _, match in marks:
        if match.group(4) is not None:
            block.expects.append(match.group(4))
        elif block.action:
            raise ValueError(f"{where}:{line}: a block has one of run / exit / file, not two")
        elif match.group(3) is not None:
            block.action, block.path = "file", match.group(3)
        else:
            block.action = "run"
            block.exit_code = int(match.group(2) or 0)
    if not block.action:
        raise ValueError(f"{where}:{line}: `expect` needs a `run` or `exit` mark")
    if block.action == "file" and block.expects:
        raise ValueError(f"{where}:{line}: a file block has no output to expect")
    return block


def page_text(page: str) -> str:
    return (TUTORIALS / f"{page}.md").read_text(encoding="utf-8")


def promised(page: str, pattern: str) -> float:
    """The number the page states where `pattern` (one group) matches its text."""
    match = re.search(pattern, " ".join(page_text(page).split()))  # lines joined: a phrase may wrap
    assert match is not None, f"docs/tutorials/{page}.md no longer says {pattern!r}"
    return float(match.group(1))


def work_environment(work: Path) -> dict[str, str]:
    """The test's environment (its ROS domain among it) with the venv first on PATH and pip aimed at work/site."""
    site = work / "site"
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["PIP_TARGET"] = str(site)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(site), env.get("PYTHONPATH", "")) if p)
    env["MPLBACKEND"] = "Agg"
    return env


def run_block(block: Block, work: Path, env: dict[str, str], where: str) -> Ran:
    """Run one bash block in `work` (its own process group, so that whatever it left behind is stopped)."""
    process = subprocess.Popen(
        ["bash", "-e", "-o", "pipefail", "-c", block.text],
        cwd=work,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        output, _ = process.communicate(timeout=BLOCK_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGTERM)
        output, _ = process.communicate()
        pytest.fail(f"{where}:{block.line}: running after {BLOCK_TIMEOUT_S:.0f} s\n{block.text}{output[-4000:]}")
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGTERM)  # a background command the block did not wait for
    shown = f"{where}:{block.line}:\n{block.text}--- output (last 4000 characters) ---\n{output[-4000:]}"
    assert process.returncode == block.exit_code, f"exit {process.returncode}, expected {block.exit_code}: {shown}"
    for expected in block.expects:
        assert expected in output, f"output lacks {expected!r}: {shown}"
    return Ran(block, output)


def run_page(page: str, tmp_path: Path) -> list[Ran]:
    """Every marked block of the page in order, in tmp_path set up as the checkout's top directory."""
    where = f"docs/tutorials/{page}.md"
    blocks = parse_blocks(page_text(page), where)
    (tmp_path / "config").symlink_to(ROOT / "config")
    (tmp_path / ".venv").symlink_to(Path(sys.prefix))
    env = work_environment(tmp_path)
    ran = []
    for block in blocks:
        if block.action == "file":
            path = tmp_path / block.path
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(block.text, encoding="utf-8")
        else:
            ran.append(run_block(block, tmp_path, env, where))
    return ran


def output_of(ran: list[Ran], command: str) -> str:
    """The output of the first block that runs `command`."""
    return next(r.output for r in ran if command in r.block.text)


def metrics(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


def assert_rmse_as_promised(run_dir: Path, page: str) -> None:
    """The run's tracking RMSE (metrics.json, m) is the page's "expect an RMSE of X mm", to 0.005 mm."""
    rmse_mm = metrics(run_dir)["tracking"]["rmse"] * 1e3
    assert rmse_mm == pytest.approx(promised(page, r"expect an RMSE of (\d+\.\d+) mm"), abs=5e-3)


# ---- the pages ----


PAGES = ("first_run", "add_a_rig", "add_a_law", "real_rig", "calibrate", "campaign", "live_view")


def test_every_tutorial_page_is_run_here_and_its_marks_parse() -> None:
    """A page added to docs/tutorials without a test here fails; so does a page whose marks do not parse,
    with a second H1, or with a link to a tutorial that does not exist (the docs build checks the others)."""
    pages = sorted(p.stem for p in TUTORIALS.glob("*.md"))
    assert pages == sorted(PAGES)
    for page in pages:
        where = f"docs/tutorials/{page}.md"
        text = page_text(page)
        assert any(b.action == "run" for b in parse_blocks(text, where)), f"{where} runs nothing"
        prose = re.sub(r"^(`{3,}).*?^\1\s*$", "", text, flags=re.S | re.M)  # headings and links outside blocks
        assert len(re.findall(r"^# ", prose, flags=re.M)) == 1, f"{where}: one H1 per page"
        for target in re.findall(r"\]\(([^)#\s/]+\.md)(?:#[^)]*)?\)", prose):  # a tutorial's link to a tutorial
            assert (TUTORIALS / target).is_file(), f"{where}: link to {target}, no such page"


def test_the_marks_are_read_as_documented() -> None:
    text = (
        "% test: file pkg/a.py\n```{code-block} python\n:caption: pkg/a.py\n\nx = 1\n```\n"
        "```text\nnot run\n```\n% test: exit 2\n% test: expect error:\n````bash\nfalse\n````\n"
    )
    file_block, failing = parse_blocks(text, "t.md")
    assert (file_block.action, file_block.path, file_block.text) == ("file", "pkg/a.py", "x = 1\n")
    assert (failing.action, failing.exit_code, failing.expects, failing.text) == ("run", 2, ["error:"], "false\n")
    with pytest.raises(ValueError, match=r"t\.md:1: a test mark must stand right above"):
        parse_blocks("% test: run\ntext\n```bash\ntrue\n```\n", "t.md")
    with pytest.raises(ValueError, match=r"t\.md:1: unknown test mark"):
        parse_blocks("% test: maybe\n```bash\ntrue\n```\n", "t.md")


def test_the_python_files_a_page_has_the_reader_save_pass_this_trees_ruff(tmp_path: Path) -> None:
    """A reader saves them in the checkout's top directory, where `./test.sh` runs `ruff check .` and
    `ruff format --check .` over them: a page's code that broke the project's rules stopped ./test.sh."""
    saved = []
    for page in PAGES:
        for block in parse_blocks(page_text(page), f"docs/tutorials/{page}.md"):
            if block.action == "file" and block.path.endswith(".py"):
                path = tmp_path / block.path
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(block.text)
                saved.append(str(path))
    assert saved
    ruff = [sys.executable, "-m", "ruff"]
    config = ["--config", str(ROOT / "pyproject.toml")]
    for command in ([*ruff, "check", *config, "--output-format", "concise"], [*ruff, "format", "--check", *config]):
        result = subprocess.run([*command, *saved], check=False, capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.graph
def test_first_run(ros_domain: int, tmp_path: Path) -> None:
    ran = run_page("first_run", tmp_path)
    assert_rmse_as_promised(tmp_path / "runs" / "first", "first_run")
    result = metrics(tmp_path / "runs" / "first")
    assert result["run"]["message_counts"]["/pam/state"] == promised("first_run", r"Over the (\d+) ticks")
    assert result["control"]["controlled_pct"] == 100.0
    assert "RMSE (mm)" in (tmp_path / "runs" / "first" / "metrics.md").read_text()
    last_mm = promised("first_run", r"last contraction (\d+\.\d+) mm")
    assert f"last contraction {last_mm:.2f} mm" in output_of(ran, "load_run")


@pytest.mark.graph
def test_add_a_rig(ros_domain: int, tmp_path: Path) -> None:
    """The page's marks check that `pam-run --help` lists the model and that bad values are refused."""
    run_page("add_a_rig", tmp_path)
    assert_rmse_as_promised(tmp_path / "runs" / "linear_pam", "add_a_rig")
    assert metrics(tmp_path / "runs" / "linear_pam")["control"]["controlled_pct"] == 100.0


@pytest.mark.graph
def test_add_a_law(ros_domain: int, tmp_path: Path) -> None:
    """The page's marks check that `pam-run --help` lists the law and that bad values are refused."""
    run_page("add_a_law", tmp_path)
    assert_rmse_as_promised(tmp_path / "runs" / "feedforward_p", "add_a_law")
    assert metrics(tmp_path / "runs" / "feedforward_p")["control"]["controlled_pct"] == 100.0


@pytest.mark.graph
def test_real_rig(ros_domain: int, tmp_path: Path) -> None:
    ran = run_page("real_rig", tmp_path)
    cap_bar = promised("real_rig", r"never above (\d+\.\d+) bar")
    assert f"applied max {cap_bar:.3f} bar" in output_of(ran, "load_run")
    staircase = output_of(ran, "pam-identify linearizer")
    line = next(line for line in staircase.splitlines() if line.startswith("linearizer_output: "))
    outputs_m = json.loads(line.split(": ", 1)[1])  # JSON: YAML 1.1 would read -5e-07 as text
    top_mm = promised("real_rig", r"about (\d+\.\d+) mm at 0\.475 bar")
    # realtime: a loop that misses periods holds each level for fewer of them (lower values, the page says)
    assert 0.85 * top_mm <= outputs_m[-1] * 1e3 <= top_mm + 0.5
    assert len(outputs_m) == 6 and outputs_m == sorted(outputs_m)  # rises at every level


@pytest.mark.graph
def test_calibrate(ros_domain: int, tmp_path: Path) -> None:
    run_page("calibrate", tmp_path)
    overlay = yaml.safe_load((tmp_path / "runs" / "calib" / "fitted.yaml").read_text())
    fitted = overlay["/**"]["ros__parameters"]["plant"]["params"]
    truth = {"spring_n_per_m": 9240.25, "damping_inflation_n_s_per_m": 21250.0, "regulator_time_constant_s": 0.0575}
    assert fitted["spring_n_per_m"][2] == pytest.approx(truth["spring_n_per_m"], rel=1e-3)
    assert fitted["damping_inflation_n_s_per_m"][2] == pytest.approx(truth["damping_inflation_n_s_per_m"], rel=1e-3)
    assert fitted["regulator_time_constant_s"] == pytest.approx(truth["regulator_time_constant_s"], rel=1e-3)
    shown = promised("calibrate", r"9240\.25 N/m \| (\d+\.\d+) N/m")  # the table's fitted S
    assert fitted["spring_n_per_m"][2] == pytest.approx(shown, abs=0.05)
    report = tmp_path / "runs" / "calib" / "fitted_report"
    assert (report / "fit.md").is_file() and len(list(report.glob("*.png"))) == 2


@pytest.mark.slow
def test_campaign(tmp_path: Path) -> None:
    run_page("campaign", tmp_path)
    with open(tmp_path / "runs" / "campaign" / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == promised("campaign", r"cases = (\d+) runs") and {r["status"] for r in rows} == {"ok"}
    nominal = next(r for r in rows if r["controller"] == "pid" and r["case"] == "nominal")
    first_run_mm = promised("first_run", r"expect an RMSE of (\d+\.\d+) mm")  # the in-process loop = the graph's run
    assert float(nominal["rmse"]) * 1e3 == pytest.approx(first_run_mm, abs=5e-3)
    with open(tmp_path / "runs" / "tune" / "trials.csv", newline="") as f:
        trials = [r for r in csv.reader(line for line in f if not line.startswith("#"))][1:]
    assert len(trials) == promised("campaign", r"--trials (\d+)")
    best_mm = min(float(t[-1]) for t in trials) * 1e3
    assert best_mm == pytest.approx(promised("campaign", r"worst RMSE of (\d+\.\d+) mm"), abs=5e-3)
    tuned = yaml.safe_load((tmp_path / "runs" / "tune" / "best_controller.yaml").read_text())
    assert tuned["controllers"]["pid_tuned"]["law"] == "pid"


@pytest.mark.graph
def test_live_view(ros_domain: int, tmp_path: Path) -> None:
    ran = run_page("live_view", tmp_path)
    beside, from_start = output_of(ran, "--live 8765"), output_of(ran, "--wait-for live")
    states, signals = received(beside)
    assert 0 < states <= promised("live_view", r"of its (\d+) ticks") and signals > 0
    assert received(from_start)[0] == promised("live_view", r"every state of the run: (\d+) of")
    last = json.loads(beside.split("last signals: ", 1)[1].splitlines()[0])
    contraction, muscle = last["outputs"]["contraction"], last["pressures_bar"]["muscle"]
    assert last["units"]["contraction"] == "mm"
    assert contraction["value"] == pytest.approx(contraction["reference"], abs=1.0)  # mm: settled on the step
    assert muscle["measured"] == pytest.approx(promised("live_view", r"at about (\d+\.\d+) bar"), abs=0.05)


def received(watched: str) -> tuple[int, int]:
    """(states, signal messages) as watch_live.py prints them."""
    match = re.search(r"received (\d+) states and (\d+) signal messages", watched)
    assert match is not None, watched
    return int(match.group(1)), int(match.group(2))
