"""A law and a rig added from another package, and a law file added here, are found with no edit to
setup.py, the executables table or the controller node (`pam_interfaces.registry`).

The other package is test/external_package: a P law with feed-forward (`p_ff`), a first-order
muscle model (`first_order_muscle`), a rig YAML and a campaign for them. It is installed into a
temporary folder put on PYTHONPATH, so the venv is untouched: its modules copied and its
`.dist-info` written from its pyproject.toml, the two files importlib.metadata reads of an
installed package. (A pip build needs the `wheel` package, absent from the venv, or the network
for an isolated build backend.)
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import tomllib

from pam_control.laws import LAWS
from pam_interfaces.config import ConfigError
from pam_interfaces.registry import Registry
from pam_interfaces.registry_scan import LAW_KIND
from pam_interfaces.rig import read_rig_file
from pam_loop.inprocess import run_inprocess
from pam_sim.models import MODELS
from pam_tools.bags.runs import load_run
from pam_tools.run.executables import CONTROLLER_MODULE, console_scripts, controllers

PACKAGE = Path(__file__).resolve().parent / "external_package"
SHIPPED_LAWS = 8  # pam_control/laws/ (7) and open_loop (pam_tools.calibrate)
SHIPPED_MODELS = 5
OURS = ("pam_rigs ", "pam-rigs ")  # this package's distribution, as its entries name it
DURATION_S = 1.0  # of the graph run: 101 ticks


def install(package: Path, site: Path) -> None:
    """`package` (a folder with a pyproject.toml) installed into `site`, as pip would: its modules and
    a `<name>-<version>.dist-info` with METADATA and entry_points.txt."""
    pyproject = tomllib.loads((package / "pyproject.toml").read_text())
    for module in pyproject["tool"]["setuptools"]["packages"]:
        shutil.copytree(package / module, site / module, ignore=shutil.ignore_patterns("__pycache__"))
    project = pyproject["project"]
    write_dist_info(site, project["name"], project["version"], project["entry-points"])


def write_dist_info(site: Path, name: str, version: str, groups: dict[str, dict[str, str]]) -> None:
    info = site / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    sections = [f"[{group}]\n" + "".join(f"{k} = {v}\n" for k, v in points.items()) for group, points in groups.items()]
    (info / "entry_points.txt").write_text("\n".join(sections))


@dataclass(frozen=True)
class External:
    site: Path
    rig: Path
    campaign: Path

    def env(self) -> dict[str, str]:
        """This process's environment (its ROS domain included) with the package on the path."""
        paths = [str(self.site), *filter(None, [os.environ.get("PYTHONPATH")])]
        return {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}


@pytest.fixture(scope="module")
def external(tmp_path_factory: pytest.TempPathFactory) -> External:
    base = tmp_path_factory.mktemp("external")
    install(PACKAGE, base / "site")
    shutil.copytree(PACKAGE / "config", base / "config")
    return External(base / "site", base / "config" / "first_order_muscle.yaml", base / "config" / "campaign.yaml")


def run(cmd: list[str], env: dict[str, str], timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout, check=False)


def pam_run(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return run([sys.executable, "-m", "pam_tools.run.cli", *args], env)


def ours_and_the_demo(lines: list[str]) -> list[str]:
    """The lines of this package's entries and the demo package's: not those of another package the venv
    may hold (a tutorial's, installed there as the page says)."""
    return [line for line in lines if not line.endswith("]") or line.endswith("[pam-demo-ext 0.1.0]")]


def section(help_text: str, title: str) -> list[str]:
    """The `  name: summary` lines under one heading of pam-run's epilog."""
    lines = help_text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(title)) + 1
    block = []
    for line in lines[start:]:
        if not line.startswith("  "):
            break
        block.append(line)
    return block


def test_pam_run_help_lists_the_added_law_and_model(external: External) -> None:
    result = pam_run("--help", env=external.env())
    assert result.returncode == 0, result.stderr
    laws = ours_and_the_demo(section(result.stdout, "control laws"))
    models = ours_and_the_demo(section(result.stdout, "plant models"))
    assert len(laws) == SHIPPED_LAWS + 1
    assert len(models) == SHIPPED_MODELS + 1
    assert "  p_ff: P on the main output plus a static feed-forward (pam-demo-ext)  [pam-demo-ext 0.1.0]" in laws
    assert (
        "  first_order_muscle: One muscle as two first-order lags: regulator P' = (u - P) / tau_p, "
        "contraction y' = (g P - y) / tau.  [pam-demo-ext 0.1.0]"
    ) in models
    assert any(line.startswith("  cftoc: ") for line in laws)
    assert next(line for line in laws if line.startswith("  open_loop: ")).endswith("(pam-identify)")  # ours: no origin
    executables = next(line for line in result.stdout.splitlines() if line.startswith("controller executables"))
    assert "p_ff" not in executables  # another package's law runs with the generic `controller`


def test_without_the_package_its_rig_is_refused_in_one_line(external: External, tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    result = pam_run(str(external.rig), "--duration", "1", "--out", str(tmp_path / "out"), env=env)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "pam-run: error: config key 'plant.model': unknown model 'first_order_muscle' (known: ankle, "
        "cylinder_force, dual_pam_arm, horizontal_pam, single_pam)"
    ]


def test_a_block_of_an_unknown_law_is_refused_in_one_line(external: External, tmp_path: Path) -> None:
    rig = tmp_path / "rig.yaml"
    rig.write_text(
        external.rig.read_text().replace(
            "    controllers:\n", "    controllers:\n      p_gain:\n        law: p_gain\n        kp_pa_per_m: 1.0\n"
        )
    )
    result = pam_run(str(rig), "--controller", "p_gain", "--out", str(tmp_path / "out"), env=external.env())
    assert result.returncode == 2
    [line] = result.stderr.strip().splitlines()
    assert line.startswith("pam-run: error: config key 'controllers.p_gain.law': unknown law 'p_gain' (known: ")
    assert ", p_ff, " in line


# Steady-state tracking error of the rig's sinusoid, from the linear loop: plant G = g / (D(s)),
# D = (tau s + 1)(tau_p s + 1); law u = r / g + Kp e. Then e / r = (D - 1) / (D + Kp g), with the
# zero-order hold's half-period delay on the command (D e^{s T/2}). Over one whole period the RMSE
# of the error sinusoid is its amplitude / sqrt(2).
INPROCESS = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from pam_interfaces.rig import read_rig_file
    from pam_loop.inprocess import run_inprocess
    params = read_rig_file(sys.argv[1])
    out = {}
    for controller in ("p_ff", "p_ff_soft"):
        result = run_inprocess(params, controller, "sinusoid", 10.0)
        error = result.reference[:, 0] - result.position[:, 0]
        period = result.t_s > 5.0  # (5, 10] s: one whole period of the 0.2 Hz sinusoid, the start-up long gone
        out[controller] = {"rmse": float(np.sqrt(np.mean(error[period] ** 2))), "ticks": len(result.t_s),
                           "loop": result.loop}
    out["modules"] = sorted(m for m in sys.modules if m.startswith("pam_demo_ext."))
    print(json.dumps(out))
    """
)


def predicted_rmse(params: dict, kp_pa_per_m: float, scenario: dict, period_s: float) -> float:
    s = 2j * math.pi * scenario["frequency_hz"]
    lags = (params["time_constant_s"] * s + 1) * (params["regulator_time_constant_s"] * s + 1)
    lags *= np.exp(s * period_s / 2)
    loop_gain = kp_pa_per_m * params["gain_m_per_pa"]
    amplitude = (scenario["high"] - scenario["low"]) / 2
    return float(abs((lags - 1) / (lags + loop_gain)) * amplitude / math.sqrt(2))


@pytest.mark.slow
def test_the_added_law_tracks_the_added_rig_in_process(external: External) -> None:
    result = run([sys.executable, "-c", INPROCESS, str(external.rig)], external.env())
    assert result.returncode == 0, result.stderr
    measured = json.loads(result.stdout)
    assert measured["modules"] == ["pam_demo_ext.first_order_muscle", "pam_demo_ext.p_ff"]
    rig = read_rig_file(external.rig)
    params, scenario = rig["plant"]["params"], rig["scenarios"]["sinusoid"]
    for controller, expected_mm in (("p_ff", 0.82), ("p_ff_soft", 1.87)):
        predicted = predicted_rmse(params, rig["controllers"][controller]["kp_pa_per_m"], scenario, 0.01)
        assert predicted * 1e3 == pytest.approx(expected_mm, abs=0.01)
        # within 3 %: the sensors' 10 um noise and resolution and the regulator's slew limit are left out
        assert measured[controller]["rmse"] == pytest.approx(predicted, rel=0.03), controller
        assert measured[controller]["ticks"] == 1001
        assert measured[controller]["loop"] == "python"  # no compiled form: the Python loop runs it


@pytest.mark.slow
def test_a_campaign_runs_the_added_rig(external: External, tmp_path: Path) -> None:
    out = tmp_path / "campaign"
    cmd = [sys.executable, "-m", "pam_tools.campaign.cli", "run", str(external.campaign), "--out", str(out)]
    result = run([*cmd, "--engine", "inprocess"], external.env())
    assert result.returncode == 0, result.stderr + result.stdout
    with (out / "results.csv").open() as handle:
        rows = {(row["controller"], row["case"]): row for row in csv.DictReader(handle)}
    assert set(rows) == {(c, case) for c in ("p_ff", "p_ff_soft") for case in ("nominal", "slow_muscle")}
    assert {row["status"] for row in rows.values()} == {"ok"}
    assert json.loads(rows["p_ff", "slow_muscle"]["overrides"]) == {"plant.params.time_constant_s": 0.15 * 1.5}
    rmse = {key: float(row["rmse"]) for key, row in rows.items()}
    for case in ("nominal", "slow_muscle"):
        assert rmse["p_ff", case] < rmse["p_ff_soft", case]  # the higher gain tracks closer
    for controller in ("p_ff", "p_ff_soft"):
        assert rmse[controller, "slow_muscle"] > rmse[controller, "nominal"]  # a slower muscle lags more
    # 5 s from rest, 20 mm below the sinusoid's start: the first 0.3 s dominate (2.8-3.4 mm measured)
    assert max(rmse.values()) < 0.005


@pytest.mark.graph
def test_a_lockstep_graph_run_of_the_added_law_and_rig(
    external: External, tmp_path: Path, ros_domain: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """pam-run's node graph with the added law in its controller node and the added model in plant_sim:
    the law drives every tick, and the run gives the in-process loop's numbers, bit for bit."""
    out = tmp_path / "run"
    args = (
        str(external.rig),
        "--duration",
        str(DURATION_S),
        "--out",
        str(out),
        "--domain-id",
        str(ros_domain),
        "--quiet",
    )
    result = pam_run(*args, env=external.env())
    assert result.returncode == 0, result.stderr + result.stdout
    control = json.loads((out / "metrics.json").read_text())["control"]
    assert control["ticks_by_source"] == {"p_ff": 101}
    assert control["controlled_pct"] == 100.0
    monkeypatch.syspath_prepend(str(external.site))  # importlib.metadata finds the package here too
    for registry in (LAWS, MODELS):
        monkeypatch.setattr(registry, "_entries", None)  # read again, with the package
    local = run_inprocess(read_rig_file(external.rig), "p_ff", "sinusoid", DURATION_S)
    graph = load_run(out / "bag")
    assert np.array_equal(graph.output, local.position[:, 0])
    assert np.array_equal(graph.applied_pa, local.applied_pa)


@pytest.mark.parametrize(
    ("group", "name", "in_tree"),
    [
        ("pam_rigs.control_laws", "pid", "pam_control/laws/pid.py"),
        ("pam_rigs.plant_models", "single_pam", "pam_sim/models/single_pam.py"),
    ],
)
def test_a_name_given_by_another_package_too_is_one_line(tmp_path: Path, group: str, name: str, in_tree: str) -> None:
    write_dist_info(tmp_path, "pam-clash", "0.2", {group: {name: "pam_clash.module:build"}})
    result = pam_run("--help", env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert result.returncode == 2
    [line] = result.stderr.strip().splitlines()
    what = "law" if group.endswith("laws") else "plant model"
    assert line.startswith(f"pam-run: error: {what} {name!r} is given twice: ")
    assert f"{in_tree}:" in line
    assert line.endswith(f"and entry point {name} = pam_clash.module:build of pam-clash 0.2")


LAW_FILE = '''\
"""Bang-bang on the main output."""

import numpy as np

from pam_control.laws import control_law


@control_law("bang_bang", "full pressure below the reference, none above")
def build(rig, block, prefix, parameters):
    return None
'''


def test_a_law_file_added_here_is_found_by_the_scan(tmp_path: Path) -> None:
    """A copy of the laws folder with one more module: its law is listed, gets its executable, and its
    name is the decorator's, with no other file changed (the real tree is left alone)."""
    laws = tmp_path / "laws"
    shutil.copytree(LAW_KIND.folder(), laws, ignore=shutil.ignore_patterns("__pycache__"))
    shipped = controllers()
    (laws / "bang_bang.py").write_text(LAW_FILE)
    found = controllers(laws)
    assert found == {**shipped, "bang_bang": "full pressure below the reference, none above"}
    assert list(found) == sorted(found)
    assert f"bang_bang = {CONTROLLER_MODULE}:main_bang_bang" in console_scripts(found)
    registry = Registry(LAW_KIND, laws)
    entry = registry.entries()["bang_bang"]
    assert entry.target == "pam_control.laws.bang_bang:build"
    assert entry.source == f"{laws / 'bang_bang.py'}:8"
    ours = {name for name, e in registry.entries().items() if not e.entry_point or e.distribution.startswith(OURS)}
    assert ours == {*found, "open_loop"}  # other installed packages' laws (a tutorial's) aside


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ('@control_law("pid", "a second pid")\ndef build(): ...\n', "control_law 'pid' is given twice: "),
        (
            "NAME = 'x'\n\n@control_law(NAME, 'summary')\ndef build(): ...\n",
            ":3: @control_law name must be a string literal",
        ),
        ('@control_law("Bang", "summary")\ndef build(): ...\n', ":1: @control_law name 'Bang' must be lower case"),
    ],
)
def test_a_law_file_the_scan_cannot_take_is_one_line(tmp_path: Path, text: str, problem: str) -> None:
    laws = tmp_path / "laws"
    shutil.copytree(LAW_KIND.folder(), laws, ignore=shutil.ignore_patterns("__pycache__"))
    (laws / "zz_law.py").write_text(text)
    with pytest.raises(ConfigError) as raised:
        Registry(LAW_KIND, laws).names()
    message = str(raised.value)
    assert problem in message and "\n" not in message
    assert str(laws / "zz_law.py") in message


def test_other_packages_laws_are_listed_without_their_decorator_or_module(tmp_path: Path) -> None:
    """A law whose module is missing is listed with why (pam-run --help still works); an undecorated
    factory is described by its docstring's first line."""
    (tmp_path / "pam_plain").mkdir()
    (tmp_path / "pam_plain" / "__init__.py").write_text(
        'def build(rig, block, prefix, parameters):\n    """Hold the last pressure.\n\n    More."""\n'
    )
    points = {"ghost": "pam_ghost.law:build", "ghost_module": "pam_ghost:build", "plain": "pam_plain:build"}
    write_dist_info(tmp_path, "pam-others", "0.3", {"pam_rigs.control_laws": points})
    result = pam_run("--help", env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert result.returncode == 0, result.stderr
    laws = section(result.stdout, "control laws")
    assert "  ghost: (cannot be read: ModuleNotFoundError: No module named 'pam_ghost')  [pam-others 0.3]" in laws
    assert (
        "  ghost_module: (cannot be read: ModuleNotFoundError: No module named 'pam_ghost')  [pam-others 0.3]" in laws
    )
    assert "  plain: Hold the last pressure.  [pam-others 0.3]" in laws


@pytest.mark.parametrize(
    ("text", "error", "refusal"),
    [
        ('raise RuntimeError("broken at import")\n', "RuntimeError: broken at import", "cannot be imported: "),
        ("def build(:\n", "SyntaxError: ", "cannot be imported: "),
        ('"""No factory."""\n', "AttributeError: module 'pam_broken' has no attribute 'build'", "has no factory: "),
    ],
)
def test_a_law_whose_module_is_broken_is_listed_and_refused_in_one_line(
    tmp_path: Path, text: str, error: str, refusal: str
) -> None:
    """Another package's law whose module raises or does not compile at import, or lacks its factory:
    `pam-run --help` (so every pam-run) still works and lists why; building that law is one line."""
    (tmp_path / "pam_broken.py").write_text(text)
    write_dist_info(tmp_path, "pam-broken", "0.5", {"pam_rigs.control_laws": {"broken": "pam_broken:build"}})
    result = pam_run("--help", env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert result.returncode == 0, result.stderr
    [listed] = [line for line in section(result.stdout, "control laws") if line.startswith("  broken: ")]
    assert listed.startswith(f"  broken: (cannot be read: {error}")
    sys.path.insert(0, str(tmp_path))
    try:
        with pytest.raises(ConfigError) as raised:
            Registry(LAW_KIND).load("broken")
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("pam_broken", None)
    message = str(raised.value)
    assert message.startswith(f"law 'broken' (entry point broken = pam_broken:build of pam-broken 0.5) {refusal}")
    assert error.partition(": ")[2] in message and "\n" not in message


@pytest.mark.parametrize(
    ("name", "target", "problem"),
    [
        ("p_other", "pam_demo_ext.p_ff:build", "law 'p_other' (entry point p_other = pam_demo_ext.p_ff:build of "),
        ("P-FF", "pam_demo_ext.p_ff:build", "law name 'P-FF' must be lower case letters, digits and _"),
    ],
)
def test_an_entry_point_that_misnames_its_law_is_one_line(
    external: External, tmp_path: Path, name: str, target: str, problem: str
) -> None:
    write_dist_info(tmp_path, "pam-misnamed", "0.4", {"pam_rigs.control_laws": {name: target}})
    env = external.env()
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env["PYTHONPATH"]])
    result = pam_run("--help", env=env)
    assert result.returncode == 2
    [line] = result.stderr.strip().splitlines()
    assert problem in line


def test_a_decorator_quoted_in_a_docstring_is_not_a_law(tmp_path: Path) -> None:
    """The scan parses each decorated definition's head alone, and the whole module when a head does not
    parse so (here: a line of the docstring that looks like a decorator)."""
    from pam_interfaces.registry_scan import scan_file

    path = tmp_path / "quoted.py"
    path.write_text(
        '"""Quoting the decorator:\n\n@control_law("fake", "not a law")\n"""\n\n\n'
        '@control_law("real", "a law")\ndef build(): ...\n\n\n@control_law("other")\nclass Other: ...\n'
    )
    found = scan_file(path, "pkg.quoted", "control_law")
    assert [(f.name, f.summary, f.attr, f.line) for f in found] == [
        ("real", "a law", "build", 7),
        ("other", "Quoting the decorator:", "Other", 11),
    ]
