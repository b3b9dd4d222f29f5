"""ament_python package `pam_rigs`: colcon builds it on a full ROS 2 install, pip in a venv."""

import sys
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pam_tools.run.executables import console_scripts

PACKAGE = "pam_rigs"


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
        "pam_rigs.plant_models": [
            "single_pam = pam_sim.models.single_pam:build",
            "horizontal_pam = pam_sim.models.horizontal_pam:build",
            "ankle = pam_sim.models.ankle:build",
            "dual_pam_arm = pam_sim.models.dual_pam_arm:build",
            "cylinder_force = pam_sim.models.cylinder_force:build",
        ],
        "pam_rigs.control_laws": [
            "pid = pam_control.laws.pid:build",
            "computed_torque_pid = pam_control.laws.computed_torque:build",
            "lqr = pam_control.laws.lqr:build",
            "zn_pid = pam_control.laws.ziegler_nichols:build",
            "cftoc = pam_control.laws.cftoc:build",
            "fuzzy_eso_blf = pam_control.laws.fuzzy_eso:build",
            "pressure_pid = pam_control.laws.fuzzy_eso:build_pid",
            "open_loop = pam_tools.calibrate.open_loop:build",
        ],
    },
)
