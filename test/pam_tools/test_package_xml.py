"""package.xml names every third-party package the code imports (rosdep installs what it lists)."""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
OWN = {"pam_interfaces", "pam_ros", "pam_sim", "pam_control", "pam_hw", "pam_tools", "pam_loop"}

# Top-level module -> its rosdep key: ROS packages by their own name, Python packages as
# python3-<name> where the distribution ships them, <name>-pip where only PyPI does.
ROSDEP_KEY = {
    "rclpy": "rclpy",
    "builtin_interfaces": "builtin_interfaces",
    "rcl_interfaces": "rcl_interfaces",
    "std_msgs": "std_msgs",
    "sensor_msgs": "sensor_msgs",
    "trajectory_msgs": "trajectory_msgs",
    "rosgraph_msgs": "rosgraph_msgs",
    "diagnostic_msgs": "diagnostic_msgs",
    "std_srvs": "std_srvs",
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",  # plot.png of every pam-run
    "mcap": "python3-mcap-pip",
    "rosbags": "python3-rosbags-pip",
    "casadi": "python3-casadi-pip",  # cftoc; the PyPI wheel (numpy 2 ABI)
    "numba": "python3-numba",  # compiled kernels (PAM_KERNEL=python runs without)
    "distributed": "python3-distributed",  # pam-campaign's Dask engine
    "optuna": "python3-optuna",  # pam-campaign's gain search
    "foxglove": "python3-foxglove-sdk-pip",  # pam-live
}
# Imported, deliberately not a dependency of every install.
NOT_LISTED = {
    "nidaqmx": "the NI-DAQmx driver: only on a PC with the NI hardware (the fake backend needs none)",
    "grpc": "NI-DAQmx remote sessions only (pam_hw.backends)",
    "pandas": "runs.dataframes, a notebook helper: pip install pandas (requirements-dev.txt has it)",
    "websockets": "live_client, the test client of pam-live (requirements-dev.txt)",
}
# Listed without an import of their own: loaded by rclpy.
INDIRECT = {
    "rmw_implementation": "the RMW rclpy loads",
    "lifecycle_msgs": "rclpy.lifecycle's services of the controller nodes",
}


def imported_modules() -> dict[str, str]:
    """Third-party top-level modules imported anywhere in the packages -> one file importing each."""
    found: dict[str, str] = {}
    for path in sorted(ROOT.glob("pam_*/**/*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in OWN and top not in sys.stdlib_module_names:
                    found.setdefault(top, str(path.relative_to(ROOT)))
    return found


def exec_depends() -> set[str]:
    root = ET.parse(ROOT / "package.xml").getroot()
    return {element.text.strip() for element in root.iter("exec_depend") if element.text}


def test_every_imported_package_is_an_exec_depend() -> None:
    imported = imported_modules()
    unmapped = {m: f for m, f in imported.items() if m not in ROSDEP_KEY and m not in NOT_LISTED}
    assert not unmapped, f"imported but not in ROSDEP_KEY or NOT_LISTED of this test: {unmapped}"
    missing = {m: ROSDEP_KEY[m] for m in imported if m in ROSDEP_KEY and ROSDEP_KEY[m] not in exec_depends()}
    assert not missing, f"imported, not an <exec_depend> of package.xml: {missing}"


@pytest.mark.slow
def test_every_exec_depend_is_imported_or_loaded_by_rclpy() -> None:
    imported = imported_modules()
    used = {ROSDEP_KEY[m] for m in imported if m in ROSDEP_KEY} | set(INDIRECT)
    assert exec_depends() - used == set(), "listed in package.xml but imported nowhere"
    assert set(ROSDEP_KEY) - set(imported) == set(), "ROSDEP_KEY names a module no package imports"
    assert set(NOT_LISTED) <= set(imported), "NOT_LISTED names a module no package imports"


def test_the_scan_finds_lazy_imports() -> None:
    """Imports inside functions count (foxglove, casadi, nidaqmx are imported where used)."""
    imported = imported_modules()
    assert {"foxglove", "casadi", "nidaqmx", "numpy", "rclpy"} <= set(imported)
    assert "json" not in imported and "pam_sim" not in imported
