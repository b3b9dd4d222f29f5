"""ament_python package `pam_rigs`: colcon builds it on a full ROS 2 install, pip in a venv."""

import sys
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pam_interfaces.registry_scan import LAW_KIND, MODEL_KIND, Kind, scan_folder
from pam_tools.run.executables import console_scripts

PACKAGE = "pam_rigs"

# laws of this distribution outside `pam_control/laws/`, listed as another package lists its laws
OTHER_LAWS = ["open_loop = pam_tools.calibrate.open_loop:build"]


def scanned(kind: Kind) -> list[str]:
    """The entry points of the decorated factories in the kind's folder (the registry's own scan), for
    tools that read the installed metadata; pam-rigs itself reads the folder."""
    return [f"{found.name} = {found.target}" for found in scan_folder(kind.folder(), kind.package, kind.decorator)]


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(
        include=["pam_interfaces*", "pam_ros*", "pam_sim*", "pam_control*", "pam_hw*", "pam_loop*", "pam_tools*"]
    ),
    package_data={"pam_tools.run": ["fastdds_udp_loopback.xml", "fastdds_writers.xml"]},  # pam-run's Fast DDS profiles
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.xml")),
        (f"share/{PACKAGE}/config/foxglove", glob("config/foxglove/*.json")),
        (
            f"share/{PACKAGE}/config/fastdds",
            ["pam_tools/run/fastdds_udp_loopback.xml", "pam_tools/run/fastdds_writers.xml"],
        ),
    ],
    install_requires=["setuptools", "numpy", "scipy", "PyYAML", "rosbags", "mcap"],
    zip_safe=True,
    maintainer="pam-rigs developers",
    maintainer_email="pam-rigs@example.invalid",
    description="ROS 2 node graph for pneumatic-artificial-muscle rigs: plants, regulator, controllers, recorder.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": console_scripts(),
        MODEL_KIND.group: scanned(MODEL_KIND),
        LAW_KIND.group: scanned(LAW_KIND) + OTHER_LAWS,
    },
)
