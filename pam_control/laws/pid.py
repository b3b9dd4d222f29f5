"""PI / PID on the rig's main output, with anti-windup and a filtered derivative.

u = u_ff + Kp e + Ki integral(e) + Kd (filtered de/dt), clamped to [u_min, u_max];
each chamber gets bias_i + gain_i * u (one chamber: 0 + 1 u; an antagonistic pair
p0 + u and p0 - u, CoRAnT paper Eq. 3). Anti-windup by conditional integration: the
integrator stops while the output is saturated in the direction the error pushes.
The derivative acts on the measurement (no kick on reference steps), through a
first-order filter of time constant Tf, discretised by backward Euler.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.laws import control_law, pid_kernel
from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement, Reference


@dataclass(frozen=True, kw_only=True)
class PidConfig:
    """A `controllers.<name>` block with `law: pid`."""

    law: str = param("pid")
    kp_pa_per_unit: float = param("Pa per unit of the main output (m or rad); proportional gain", ge=0.0)
    ki_pa_per_unit_s: float = param("Pa per (unit s); integral gain", default=0.0, ge=0.0)
    kd_pa_s_per_unit: float = param("Pa s per unit; derivative gain", default=0.0, ge=0.0)
    derivative_filter_s: float = param("s; time constant Tf of the derivative filter", default=0.01, gt=0.0)
    feedforward_pa: float = param("Pa; constant feed-forward added to u", default=0.0)
    output_min_pa: float = param("Pa; lower clamp of u")
    output_max_pa: float = param("Pa; upper clamp of u")
    chamber_bias_pa: tuple[float, ...] = param("Pa per chamber; p_i = bias_i + gain_i u", default=[0.0])
    chamber_gain: tuple[float, ...] = param("per chamber; p_i = bias_i + gain_i u", default=[1.0])

    def validate(self, prefix: str) -> None:
        if self.output_min_pa >= self.output_max_pa:
            raise ConfigError(f"{prefix}.output_min_pa", "output range is inverted or empty")
        if len(self.chamber_bias_pa) != len(self.chamber_gain):
            raise ConfigError(f"{prefix}.chamber_gain", "needs one entry per chamber_bias_pa entry")


class Pid:
    """Scalar PID with conditional-integration anti-windup and a filtered derivative.

    Its state is a `pid_kernel.STATE` list and its equations are `pid_kernel`'s, the functions the
    compiled loop runs compiled."""

    def __init__(self, config: PidConfig, period_s: float) -> None:
        self.config = config
        self.period_s = period_s
        c = config
        named = {
            "kp": c.kp_pa_per_unit,
            "ki": c.ki_pa_per_unit_s,
            "kd": c.kd_pa_s_per_unit,
            "derivative_filter_s": c.derivative_filter_s,
            "feedforward_pa": c.feedforward_pa,
            "output_min_pa": c.output_min_pa,
            "output_max_pa": c.output_max_pa,
            "dt": period_s,
        }
        self.constants = [float(named[name]) for name in pid_kernel.CONSTANTS]
        self.state = pid_kernel.initial_state()

    @property
    def integral(self) -> float:
        """The integral of the error [unit s]."""
        return self.state[pid_kernel._INTEGRAL]

    @property
    def derivative(self) -> float:
        """The filtered derivative term [Pa]."""
        return self.state[pid_kernel._DERIVATIVE]

    def reset(self, error: float, measurement: float, output: float) -> None:
        """Bumpless start: the integrator takes the value that makes u(error) == `output`."""
        pid_kernel.pid_start(self.state, self.constants, error, measurement, output)

    def update(self, error: float, measurement: float) -> float:
        """u for this period."""
        return pid_kernel.pid_update(self.state, self.constants, error, measurement)


class PidLaw:
    """The PID as a control law: main output error -> chamber pressures."""

    def __init__(self, config: PidConfig, chambers: int, period_s: float) -> None:
        if len(config.chamber_gain) != chambers:
            raise ConfigError("chamber_gain", f"has {len(config.chamber_gain)} entries for {chambers} chambers")
        self.pid = Pid(config, period_s)
        self.bias = np.asarray(config.chamber_bias_pa, dtype=float)
        self.gain = np.asarray(config.chamber_gain, dtype=float)
        self._chambers = list(zip(self.bias.tolist(), self.gain.tolist(), strict=True))  # per tick, as floats

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """Bumpless: the first command after a reset equals the first chamber's applied pressure."""
        bias0, gain0 = self._chambers[0]
        pid_kernel.pid_reset(self.pid.state, bias0, gain0, float(applied_pa[0]))

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        y = float(measurement.position[0])
        error = float(reference.position[0]) - y
        return self._pressures(pid_kernel.pid_tick(self.pid.state, self.pid.constants, error, y))

    def kernel_state(self) -> np.ndarray:
        """The law's state in `pid_kernel.STATE` order (the compiled in-process loop starts from it)."""
        return np.array(self.pid.state, dtype=float)

    def kernel_constants(self) -> np.ndarray:
        """The gains in `pid_kernel.CONSTANTS` order."""
        return np.array(self.pid.constants, dtype=float)

    def load_kernel_state(self, state: np.ndarray) -> None:
        """Take the state back from the compiled loop (`kernel_state`'s order): the law ends as the Python
        loop leaves it."""
        self.pid.state[:] = [float(v) for v in state]

    def _pressures(self, u: float) -> np.ndarray:
        """bias + gain u per chamber: the same IEEE operations as the array expression, one array."""
        return np.array([bias + gain * u for bias, gain in self._chambers])


@control_law("pid", "PID on the main output, e.g. the rigs' in-process tuned PIs")
def build(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> PidLaw:
    """Entry point: a PID law from its YAML block."""
    config = load_section(PidConfig, block, prefix)
    try:
        return PidLaw(config, len(rig.chambers), rig.timing.period_s)
    except ConfigError as err:
        raise ConfigError(f"{prefix}.{err.key}", err.problem) from None
