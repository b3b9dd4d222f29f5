"""Packaging: the launch file, setup.py entry points and colcon agree with the executables table, and
the laws and plant models setup.py lists are the registry's (its static scan)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from pam_tools.run.executables import CONTROLLERS, GENERIC_CONTROLLER, NODES
from pam_tools.run.launch_file import launch_xml

ROOT = Path(__file__).resolve().parents[2]


def test_committed_launch_file_is_generated_from_the_table() -> None:
    committed = (ROOT / "launch" / "pam_graph.launch.xml").read_text()
    assert committed == launch_xml()
    execs = [n.get("exec") for n in ET.fromstring(committed).iter("node")]
    assert set(execs) == {exe for role, (exe, _) in NODES.items() if role != "plant"} | {
        "$(var controller_exec)",
        "$(var plant_exec)",
    }


def test_every_executable_is_a_console_script() -> None:
    scripts = {ep.name for ep in entry_points(group="console_scripts")}
    for exe, _ in NODES.values():
        assert exe in scripts
    for controller in [*CONTROLLERS, GENERIC_CONTROLLER]:
        assert controller in scripts, f"{controller}: reinstall (./setup.sh --no-demo), setup.py writes it"
    assert "rig_guard" in scripts  # pam_loop.guard, started by the one-process loop


def test_package_xml_is_format_3_ament_python() -> None:
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "pam_rigs"
    assert root.find("export").findtext("build_type") == "ament_python"
    depends = {e.text for e in root.iter("exec_depend")}
    assert {"rclpy", "sensor_msgs", "trajectory_msgs", "rosgraph_msgs", "diagnostic_msgs"} <= depends


COLCON = shutil.which("colcon", path=str(Path(sys.executable).parent)) or shutil.which("colcon")


@pytest.mark.skipif(COLCON is None, reason="colcon is not installed")
@pytest.mark.slow
def test_colcon_build_installs_every_executable(tmp_path: Path) -> None:
    source = tmp_path / "src" / "pam_rigs"
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for name in files:
        target = source / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target)
    result = subprocess.run(
        [str(COLCON), "build", "--base-paths", "src"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    lib = tmp_path / "install" / "pam_rigs" / "lib" / "pam_rigs"
    tools = ["plant_daq", "pam-run", "pam-analyze", "pam-live", "rig_guard", GENERIC_CONTROLLER]
    for exe in [exe for exe, _ in NODES.values()] + list(CONTROLLERS) + tools:
        assert (lib / exe).is_file(), exe
    share = tmp_path / "install" / "pam_rigs" / "share" / "pam_rigs"
    assert (share / "config" / "single_pam.yaml").is_file()
    assert (share / "config" / "foxglove" / "single_pam.json").is_file()
    assert (share / "launch" / "pam_graph.launch.xml").is_file()
    # pam-run's Fast DDS profiles (pam_tools.run.transport), beside the module that names them
    installed = list((tmp_path / "install" / "pam_rigs").glob("lib/python*/site-packages/pam_tools/run/transport.py"))
    assert len(installed) == 1
    for profile in ("fastdds_udp_loopback.xml", "fastdds_writers.xml"):
        assert (share / "config" / "fastdds" / profile).is_file() and installed[0].with_name(profile).is_file()
    assert (
        tmp_path / "install" / "pam_rigs" / "share" / "ament_index" / "resource_index" / "packages" / "pam_rigs"
    ).is_file()


def test_launch_keeps_an_exported_profile_and_else_sets_the_writers_heartbeat() -> None:
    """The launch file's profile is the exported one (launch's `$(env NAME DEFAULT)`), else the writers'
    profile. A plain `set_env FASTDDS_DEFAULT_PROFILES_FILE` would replace an exported profile: the how-to's
    loopback one (UDP on 127.0.0.1 alone) would give way to the writers' profile, which sets no transport:
    with the how-to's range SUBNET, Fast DDS's default ones (every interface, multicast discovery)."""
    root = ET.fromstring(launch_xml())
    defaults = {arg.get("name"): arg.get("default") for arg in root.iter("arg")}
    assert defaults["dds_profile"] == (
        "$(env FASTDDS_DEFAULT_PROFILES_FILE $(find-pkg-share pam_rigs)/config/fastdds/fastdds_writers.xml)"
    )
    env = {e.get("name"): e.get("value") for e in root.iter("set_env")}
    assert env["FASTDDS_DEFAULT_PROFILES_FILE"] == "$(var dds_profile)"


def test_launch_graph_shuts_down_with_any_node_and_names_are_unique() -> None:
    """`ros2 launch` exits when the plant completes or plant or
    regulator dies (on_exit="shutdown" on every node, as pam-run stops on any node's exit), and no
    two nodes share a name: each <node> has its own name, and the only process with a second node
    (the recorder) names it `<name>_io` whatever the launch remap (tested over DDS in
    test_supervision.py)."""
    root = ET.fromstring(launch_xml())
    nodes = list(root.iter("node"))
    assert len(nodes) == 5
    assert all(node.get("on_exit") == "shutdown" for node in nodes)
    by_exec = {node.get("exec"): node for node in nodes}
    assert by_exec["$(var plant_exec)"].get("on_exit") == "shutdown"
    assert by_exec["regulator"].get("on_exit") == "shutdown"
    defaults = {arg.get("name"): arg.get("default") for arg in root.iter("arg")}
    resolved = []
    for node in nodes:
        name = node.get("name")
        if name.startswith("$(var "):
            name = defaults[name[len("$(var ") : -1]]
        resolved.append((node.get("namespace"), name))
    helpers = [(ns, f"{name}_io") for ns, name in resolved if name == "recorder"]
    assert len(set(resolved + helpers)) == len(resolved) + len(helpers) == 6
    plant = by_exec["$(var plant_exec)"]
    params = {p.get("name"): p.get("value") for p in plant.iter("param") if p.get("name")}
    assert params["run.duration_s"] == "$(var duration)"  # the plant completes: the graph ends
    regulator = {p.get("name"): p.get("value") for p in by_exec["regulator"].iter("param") if p.get("name")}
    assert regulator["selector.active"] == "$(var controller)" == by_exec["$(var controller_exec)"].get("name")


def test_controller_executables_are_the_law_names() -> None:
    """`ros2 run pam_rigs <law>` for every law of `pam_control/laws/` (the registry's scan), each the
    controller node's `main_<law>`; `open_loop` (pam_tools.calibrate's excitation law, listed by an
    entry point) has none: the generic `controller` runs its block."""
    from pam_control import controller_node
    from pam_control.laws import LAWS
    from pam_tools.run.executables import CONTROLLER_MODULE

    entries = LAWS.entries()
    assert set(CONTROLLERS) == {name for name, entry in entries.items() if entry.entry_point is None}
    assert set(entries) - set(CONTROLLERS) == {"open_loop"}
    assert len(CONTROLLERS) == 7
    scripts = {ep.name: ep.value for ep in entry_points(group="console_scripts")}
    for law in CONTROLLERS:
        assert scripts[law] == f"{CONTROLLER_MODULE}:main_{law}"
        assert getattr(controller_node, f"main_{law}").__name__ == f"main_{law}"
    assert scripts[GENERIC_CONTROLLER] == f"{CONTROLLER_MODULE}:main"
    with pytest.raises(AttributeError):
        controller_node.main_no_such_law  # noqa: B018  (only laws have a main_<law>)


def test_installed_law_and_model_entry_points_are_the_scan() -> None:
    """setup.py lists the scanned laws and models in its entry-point groups (for tools that read the
    installed metadata), and `open_loop` by hand; the registry reads the folders themselves."""
    from pam_control.laws import LAWS
    from pam_sim.models import MODELS

    for registry, extra in ((LAWS, {"open_loop": "pam_tools.calibrate.open_loop:build"}), (MODELS, {})):
        installed = {ep.name: ep.value for ep in entry_points(group=registry.kind.group) if ep.dist.name == "pam_rigs"}
        scanned = {name: e.target for name, e in registry.entries().items() if e.entry_point is None}
        assert installed == {**scanned, **extra}, "reinstall (./setup.sh --no-demo): setup.py writes them"
    assert len(MODELS.names()) == 5


def test_listing_the_laws_and_models_imports_none_of_them() -> None:
    """pam-run's epilog lists every law and model by reading their sources: no law's module is imported,
    so neither casadi nor scipy.signal (the CFTOC law's, seconds of a process's start-up)."""
    code = (
        "import sys\n"
        "from pam_tools.run.cli import describe_known\n"
        "text = describe_known()\n"
        "loaded = [m for m in sys.modules if m in ('casadi', 'scipy.signal') or m.startswith('pam_sim.models.')\n"
        "          or m.startswith('pam_control.laws.') and not m.endswith('_kernel')]\n"
        "print(text.count('\\n  cftoc: '), text.count('\\n  single_pam: '), sorted(loaded))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    assert out.split(" ", 2) == ["1", "1", "[]\n"]


def test_the_contract_names_the_single_node_roles_as_their_executables() -> None:
    """The readers' provenance check (`pam_ros.provenance`) expects these node names: the executables'."""
    from pam_interfaces import topics
    from pam_tools.run.executables import PLANT_EXECUTABLES

    assert topics.NODE_NAMES["plant"] == (NODES["plant"][0], *PLANT_EXECUTABLES.values())
    for role in ("regulator", "reference"):
        assert topics.NODE_NAMES[role] == (NODES[role][0],)


@pytest.mark.parametrize("law", ["recorder", "controller", "pam-run"])
def test_a_law_named_like_another_executable_is_refused(law: str) -> None:
    from pam_interfaces.registry_scan import ScanError
    from pam_tools.run.executables import console_scripts

    with pytest.raises(ScanError, match=f"law '{law}' has the name of the executable '{law}'"):
        console_scripts({law: "a law"})
