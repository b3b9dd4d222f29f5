"""The package's executables: one per node, the controllers by name. setup.py, `pam-run`
and the launch-file test all read this table, so they cannot drift apart.

One name per thing (issue 18 item 5):
- a control law's name is its `pam_rigs.control_laws` entry point in setup.py (`law:` in a block);
- a controller executable is named after the law it is for (`ros2 run pam_rigs zn_pid`);
- a controller block of a rig YAML is named `<law>` or `<law>_<variant>` (`pid`, `pid_fallback`,
  `cftoc_e11`, `zn_pid_relay`); `pam_interfaces.rig.check_controller_names` refuses any other
  name, and tells a rig still using a pre-issue-18 name (`zn_pi`, `ct_pid`, ...) the new one;
- `--controller`, `--standby`, `-p controller.name:=` and `selector.active` take block names.
Each controller executable runs the one controller-node base with `controller.name` defaulting
to its own name, i.e. the rig's block named after the law; any executable runs any block.
"""

from __future__ import annotations

# role -> (executable, module whose main() runs it)
NODES: dict[str, tuple[str, str]] = {
    "recorder": ("recorder", "pam_tools.bags.recorder_node"),
    "regulator": ("regulator", "pam_control.regulator_node"),
    "reference": ("reference", "pam_control.reference_node"),
    "plant": ("plant_sim", "pam_sim.plant_node"),
}

# other plant executables with the same topics as plant_sim
PLANTS: dict[str, str] = {"sim": "pam_sim.plant_node", "daq": "pam_hw.daq_node"}
PLANT_EXECUTABLES: dict[str, str] = {"daq": "plant_daq"}

# controller executable = law name -> what it is (every law of setup.py's `pam_rigs.control_laws`
# except `open_loop`, the calibration tools' excitation law)
CONTROLLERS: dict[str, str] = {
    "pid": "PID on the main output, e.g. the rigs' in-process tuned PIs",
    "zn_pid": "Ziegler-Nichols PI / PID with a static linearizer and autotuning (ZN paper)",
    "computed_torque_pid": "computed torque + PID (CoRAnT paper)",
    "lqr": "LQR with nonlinear feed-forward (dual-PAM paper)",
    "cftoc": "feedforward + constrained finite-time optimal control on a PWA model (CFTOC paper)",
    "fuzzy_eso_blf": "inverse-hysteresis planning + fuzzy ESO + barrier-Lyapunov backstepping (fuzzy-ESO paper)",
    "pressure_pid": "PID on the chamber pressure, the fuzzy-ESO paper's comparison (Eq. 45)",
}

CONTROLLER_MODULE = "pam_control.controller_node"


def console_scripts() -> list[str]:
    """setup.py entry points: `ros2 run pam_rigs <executable>`."""
    scripts = [f"{exe} = {module}:main" for exe, module in NODES.values()]
    scripts += [f"{exe} = {PLANTS[kind]}:main" for kind, exe in PLANT_EXECUTABLES.items()]
    scripts += [f"{name} = {CONTROLLER_MODULE}:main_{name}" for name in CONTROLLERS]
    return [
        *scripts,
        "rig_host = pam_tools.run.compose:main",
        "rig_side = pam_sim.rig_side_node:main",
        "rig_loop = pam_loop.process:main",
        "rig_guard = pam_loop.guard:main",
        "pam-run = pam_tools.run.cli:main",
        "pam-bag = pam_tools.bags.tools:main",
        "pam-analyze = pam_tools.bags.analyze:main",
        "pam-replay = pam_tools.bags.replay:main",
        "pam-identify = pam_tools.calibrate.cli:main",
        "pam-campaign = pam_tools.campaign.cli:main",
        "pam-live = pam_tools.live.node:main",
    ]
