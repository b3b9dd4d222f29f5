"""Packaging: the launch file, setup.py entry points and colcon agree with the executables table."""

from __future__ import annotations

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from pam_tools.run.executables import CONTROLLERS, NODES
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
    for controller in CONTROLLERS:
        assert controller in scripts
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
    tools = ["plant_daq", "pam-run", "pam-analyze", "pam-live", "rig_guard"]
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
    profile. A plain `set_env FASTDDS_DEFAULT_PROFILES_FILE` would replace an exported profile: the README's
    loopback one (UDP on 127.0.0.1 alone) would give way to the writers' profile, which sets no transport:
    with the README's range SUBNET, Fast DDS's default ones (every interface, multicast discovery)."""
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
    """`ros2 run pam_rigs <law>` for every control law but the calibration one."""
    from pam_control.laws import available_laws
    from pam_tools.run.executables import CONTROLLER_MODULE

    assert set(CONTROLLERS) == set(available_laws()) - {"open_loop"}
    scripts = {ep.name: ep.value for ep in entry_points(group="console_scripts")}
    for law in CONTROLLERS:
        assert scripts[law] == f"{CONTROLLER_MODULE}:main_{law}"


def test_the_contract_names_the_single_node_roles_as_their_executables() -> None:
    """The readers' provenance check (`pam_ros.provenance`) expects these node names: the executables'."""
    from pam_interfaces import topics
    from pam_tools.run.executables import PLANT_EXECUTABLES

    assert topics.NODE_NAMES["plant"] == (NODES["plant"][0], *PLANT_EXECUTABLES.values())
    for role in ("regulator", "reference"):
        assert topics.NODE_NAMES[role] == (NODES[role][0],)
