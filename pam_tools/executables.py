"""The package's executables: one per node, the controllers by name. setup.py, `pam-run`
and the launch-file test all read this table, so they cannot drift apart."""

from __future__ import annotations

# role -> (executable, module whose main() runs it)
NODES: dict[str, tuple[str, str]] = {
    "recorder": ("recorder", "pam_tools.recorder_node"),
    "regulator": ("regulator", "pam_control.regulator_node"),
    "reference": ("reference", "pam_control.reference_node"),
    "plant": ("plant_sim", "pam_sim.plant_node"),
}

# other plant executables with the same topics as plant_sim
PLANTS: dict[str, str] = {"sim": "pam_sim.plant_node", "daq": "pam_hw.daq_node"}
PLANT_EXECUTABLES: dict[str, str] = {"daq": "plant_daq"}

# controller executable -> what it is. Each runs the one controller-node base with
# `controller.name` defaulting to the executable's name; the law comes from
# `controllers.<name>.law` in the rig YAML, so `-p controller.name:=<block>` runs any block.
CONTROLLERS: dict[str, str] = {
    "zn_pi": "Ziegler-Nichols PI / PID (ZN paper)",
    "ct_pid": "computed torque + PID (CoRAnT paper)",
    "lqr": "LQR with nonlinear feed-forward (dual-PAM paper)",
    "cftoc": "feedforward + constrained finite-time optimal control on a PWA model (CFTOC paper)",
    "fuzzy_eso_blf": "inverse-hysteresis planning + fuzzy ESO + barrier-Lyapunov backstepping (fuzzy-ESO paper)",
}

CONTROLLER_MODULE = "pam_control.controller_node"


def console_scripts() -> list[str]:
    """setup.py entry points: `ros2 run pam_rigs <executable>`."""
    scripts = [f"{exe} = {module}:main" for exe, module in NODES.values()]
    scripts += [f"{exe} = {PLANTS[kind]}:main" for kind, exe in PLANT_EXECUTABLES.items()]
    scripts += [f"{name} = {CONTROLLER_MODULE}:main_{name}" for name in CONTROLLERS]
    return [*scripts, "rig_host = pam_tools.compose:main", "pam-run = pam_tools.run:main",
            "pam-bag = pam_tools.bag_tools:main", "pam-analyze = pam_tools.analyze:main",
            "pam-replay = pam_tools.replay:main", "pam-identify = pam_tools.calibrate.cli:main",
            "pam-campaign = pam_tools.campaign:main", "pam-live = pam_tools.live:main"]
