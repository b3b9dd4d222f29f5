"""The part of a rig YAML every node reads: names, channels, rates, limits, defaults.

A rig file is a ROS 2 parameter file (`/**: ros__parameters:`) with four sections:
`rig` (this schema), `plant` (the model's schema, in pam_sim), `controllers.<name>`
(each law's schema, in pam_control; `<name>` is the law's name or `<law>_<variant>`) and
`scenarios.<name>` (pam_control.reference).
Units are SI: Pa (gauge), m, rad, N, s.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pam_interfaces.config import (
    ConfigError,
    check_ros_parameters,
    load_section,
    load_yaml_text,
    param,
    read_parameter_text,
)

ROS_WILDCARD = "/**"


@dataclass(frozen=True, kw_only=True)
class Limits:
    """Actuation and state limits, enforced by the regulator driver only."""

    pressure_min_pa: float = param("Pa (gauge); lowest setpoint the regulator lets through", ge=0.0)
    pressure_max_pa: float = param(
        "Pa (gauge); highest setpoint the regulator lets through. At most 1.2 MPa (12 bar): above "
        "any PAM or cylinder supply here, so bar typed as Pa x 10 fails instead of bursting a muscle",
        gt=0.0,
        le=1.2e6,
    )
    pressure_slew_pa_per_s: float = param(
        "Pa/s; largest change of the applied setpoint (at most 1e9: larger is a typo, use 1e9 for no limit)",
        gt=0.0,
        le=1.0e9,
    )
    safe_pressure_pa: float = param("Pa (gauge); what the regulator applies when it fails safe", ge=0.0)
    output_min: tuple[float, ...] = param("per output channel, SI; lowest plausible measurement")
    output_max: tuple[float, ...] = param("per output channel, SI; highest plausible measurement")

    def validate(self, prefix: str) -> None:
        if self.pressure_min_pa >= self.pressure_max_pa:
            raise ConfigError(f"{prefix}.pressure_min_pa", "pressure range is inverted or empty")
        if not self.pressure_min_pa <= self.safe_pressure_pa <= self.pressure_max_pa:
            raise ConfigError(f"{prefix}.safe_pressure_pa", "must lie inside the pressure range")
        if len(self.output_min) != len(self.output_max):
            raise ConfigError(f"{prefix}.output_max", "needs one entry per output channel")
        for i, (low, high) in enumerate(zip(self.output_min, self.output_max, strict=True)):
            if low >= high:
                raise ConfigError(f"{prefix}.output_min[{i}]", "output range is inverted or empty")


# A braided (McKibben) muscle, CFTOC paper Eq. 1: F = pi r0^2 P [3 (1 - eps)^2 / tan^2 th0 - 1 / sin^2 th0].
# The force is zero at eps_max = 1 - 1 / (sqrt(3) cos th0), the muscle's largest contraction; at or above
# the neutral angle acos(1/sqrt(3)) = 54.7 deg, eps_max <= 0: no pressure contracts it.
NEUTRAL_BRAID_ANGLE_RAD = math.acos(1.0 / math.sqrt(3.0))


def check_braid_angle(key: str, angle_rad: float) -> None:
    """ConfigError naming `key` unless 0 < angle < the neutral angle (54.7 deg, 0.9553 rad)."""
    if not 0.0 < angle_rad < NEUTRAL_BRAID_ANGLE_RAD:
        raise ConfigError(
            key,
            f"{angle_rad:g} rad ({math.degrees(angle_rad):.1f} deg) must lie between 0 and the neutral angle "
            f"54.7 deg ({NEUTRAL_BRAID_ANGLE_RAD:.4f} rad); at or above it the muscle cannot contract (Eq. 1)",
        )


def max_contraction_m(nominal_length_m: float, braid_angle_rad: float) -> float:
    """The largest contraction (m) of a muscle of length l0 and braid angle th0 (Eq. 1's zero force)."""
    return nominal_length_m * (1.0 - 1.0 / (math.sqrt(3.0) * math.cos(braid_angle_rad)))


# A realtime period is missed when the plant's next sample comes more than this many periods after
# the previous one: its timer could not run on time, so that period's sample and command were late or
# skipped. One rule for the plant's own count (/diagnostics `late_ticks`), pam-run's summary,
# pam-analyze's `deadline_misses` and the benches.
MISSED_FACTOR = 1.5


@dataclass(frozen=True, kw_only=True)
class Timing:
    """Loop rate, integration step and how time advances."""

    control_rate_hz: float = param("Hz; one plant tick, one command per chamber", gt=0.0, le=10000.0)
    integration_step_s: float = param("s; fixed fine step of the plant integrator", gt=0.0)
    mode: str = param(
        "lockstep (deterministic sim time) or realtime (wall clock)",
        default="lockstep",
        choices=("lockstep", "realtime"),
    )
    lockstep_timeout_s: float = param(
        "s (wall); plant waits this long for a command, then reports", default=2.0, gt=0.0, le=3600.0
    )
    clock_period_s: float = param(
        "s (sim); /clock is published on the ticks this far apart (rounded to whole periods, at least "
        "every tick). Nodes run on the stamps of the messages that drive them; /clock serves the ROS "
        "clocks of use_sim_time nodes (logs, tools), and each delivery costs every such node about "
        "0.3 ms of CPU (bench/executor_cost.py)",
        default=0.05,
        gt=0.0,
    )

    @property
    def period_s(self) -> float:
        return 1.0 / self.control_rate_hz

    @property
    def lockstep(self) -> bool:
        """True in lockstep mode (sim time advances tick by tick), False in realtime (wall clock)."""
        return self.mode == "lockstep"

    @property
    def clock_every_ticks(self) -> int:
        """Ticks between two /clock messages."""
        return max(1, round(self.clock_period_s / self.period_s))

    def validate(self, prefix: str) -> None:
        ratio = self.period_s / self.integration_step_s
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ConfigError(
                f"{prefix}.integration_step_s",
                f"must divide the control period {self.period_s} s a whole number of times",
            )


@dataclass(frozen=True, kw_only=True)
class Watchdog:
    """When the regulator stops trusting its inputs."""

    stale_periods: int = param(
        "control periods a command may be old before the regulator (and the plant, watching the applied "
        "stream) fail safe. Checked every period, so the safe pressure comes within stale_periods + 1 "
        "periods of the last good command; the promise is 2, hence at most 1",
        ge=1,
        le=1,
    )
    stale_action: str = param(
        "hold the last applied pressure, or go to safe_pressure_pa", default="safe", choices=("hold", "safe")
    )
    latch: bool = param("a stale trip stays safe until an explicit reset (hardware: true)", default=False)


@dataclass(frozen=True, kw_only=True)
class Defaults:
    """What `pam-run <rig.yaml>` runs when no option says otherwise."""

    controller: str = param("name of a controller block under `controllers`")
    scenario: str = param("name of a scenario block under `scenarios`")
    duration_s: float = param("s of simulated time", gt=0.0)


@dataclass(frozen=True, kw_only=True)
class RigConfig:
    """The `rig` section of a rig YAML."""

    name: str = param("rig name, used in run directories and reports")
    description: str = param("one line: what the rig is and which paper it comes from")
    namespace: str = param("ROS namespace of the rig's topics", default="/pam")
    outputs: tuple[str, ...] = param("state channel names; the first is the main controlled output")
    chambers: tuple[str, ...] = param("pressure channel names, one per regulator")
    limits: Limits = param("pressure and output limits")
    timing: Timing = param("rates and time mode")
    watchdog: Watchdog = param("regulator watchdog")
    defaults: Defaults = param("defaults of pam-run")

    def validate(self, prefix: str) -> None:
        if not self.outputs:
            raise ConfigError(f"{prefix}.outputs", "needs at least one output channel")
        if not self.chambers:
            raise ConfigError(f"{prefix}.chambers", "needs at least one chamber")
        if len(self.limits.output_min) != len(self.outputs):
            raise ConfigError(f"{prefix}.limits.output_min", "needs one entry per output channel")
        if not self.namespace.startswith("/"):
            raise ConfigError(f"{prefix}.namespace", "must be absolute, e.g. /pam")


def read_rig_file(path: str | Path) -> dict[str, Any]:
    """The parameter mapping of a rig YAML, with the ROS wrapper removed.

    Accepts the ROS 2 parameter-file form (`/**: ros__parameters: ...`) that
    `--params-file` takes, so the same file serves `ros2 run` and `pam-run`.
    """
    path = Path(path)
    text = read_parameter_text(path)  # bounded: regular file, size cap, UTF-8 (config.py)
    document = load_yaml_text(text, str(path))  # numbers typed as ROS 2's parser types them
    parameters = unwrap_ros_parameters(document, str(path))
    check_ros_parameters(parameters)  # what a node's --params-file would refuse, refused before start
    return parameters


def unwrap_ros_parameters(document: Any, where: str) -> dict[str, Any]:
    """`{'/**': {'ros__parameters': P}}` -> P; a plain mapping is returned as is."""
    if not isinstance(document, Mapping):
        raise ConfigError(where, "must be a mapping")
    if ROS_WILDCARD in document:
        block = document[ROS_WILDCARD]
        if not isinstance(block, Mapping) or "ros__parameters" not in block:
            raise ConfigError(f"{where}: {ROS_WILDCARD}", "must hold a ros__parameters mapping")
        document = block["ros__parameters"]
        if not isinstance(document, Mapping):
            raise ConfigError(f"{where}: ros__parameters", "must be a mapping")
    return dict(document)


def rig_section(parameters: Mapping[str, Any]) -> RigConfig:
    """Validate the `rig` section of a rig parameter mapping, and the names of its controller blocks."""
    if "rig" not in parameters:
        raise ConfigError("rig", "required section is missing")
    check_controller_names(parameters)
    return load_section(RigConfig, parameters["rig"], "rig")


# Controller block names outside the one scheme `<law>` / `<law>_<variant>`: old -> new.
# A rig YAML still using an old name is told the new one, not silently mapped.
RENAMED_CONTROLLERS: dict[str, str] = {
    "zn_pi": "pid",
    "zn_pi_fallback": "pid_fallback",
    "pi": "pid",
    "force_pi": "pid",
    "shoulder_pi": "pid_shoulder",
    "ct_pid": "computed_torque_pid",
    "pid_only": "computed_torque_pid_no_compensation",
    "zn_autotune": "zn_pid",
    "zn_relay": "zn_pid_relay",
    "zn_paper_gains": "zn_pid_paper_gains",
    "calib_open_loop": "open_loop",
}


def controller_name_fits(name: str, law: str) -> bool:
    """The naming rule: a controller block is named after its law, `<law>` or `<law>_<variant>`."""
    return name == law or name.startswith(f"{law}_")


def check_controller_names(parameters: Mapping[str, Any]) -> None:
    """Every `controllers.<name>` block obeys the naming rule; one error naming the block and its new name."""
    blocks = parameters.get("controllers")
    if not isinstance(blocks, Mapping):
        return  # the section's own checks (named_block, build_law) say what is wrong
    for name, block in blocks.items():
        law = block.get("law") if isinstance(block, Mapping) else None
        if not isinstance(law, str) or controller_name_fits(str(name), law):
            continue  # a missing or unknown law is the law registry's error
        new = RENAMED_CONTROLLERS.get(str(name), "")
        what = f"renamed to {new!r}" if controller_name_fits(new, law) else "not named after its law"
        raise ConfigError(
            f"controllers.{name}",
            f"{what} (a block of law {law!r} is named '{law}' or "
            f"'{law}_<variant>'); rename the block and where it is named (rig.defaults.controller, "
            "--controller, controller.name)",
        )


def named_block(parameters: Mapping[str, Any], section: str, name: str) -> Mapping[str, Any]:
    """`parameters[section][name]`, with an error that lists what the rig offers."""
    blocks = parameters.get(section)
    if not isinstance(blocks, Mapping) or not blocks:
        raise ConfigError(section, "required section is missing")
    if name not in blocks:
        renamed = RENAMED_CONTROLLERS.get(name) if section == "controllers" else None
        hint = f"renamed to {renamed!r}; " if renamed in blocks else ""
        raise ConfigError(f"{section}.{name}", f"not in this rig ({hint}it has: {', '.join(sorted(blocks))})")
    block = blocks[name]
    if not isinstance(block, Mapping):
        raise ConfigError(f"{section}.{name}", "must be a mapping")
    return block
