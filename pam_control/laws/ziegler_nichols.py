"""Ziegler-Nichols PI / PID with a static linearizer and run-time autotuning: ZN paper (law `zn_pid`).

Control (ZN paper Fig. 6): the PID acts in the output's unit and adds to the reference; the
static linearizer (open-loop steady states, output -> pressure) turns the sum into a
pressure, so the gains are dimensionless (output unit per output unit). The paper's Kc = 0.95
is more likely in bar/cm or V/mm (a gain in Pa/m divided by the linearizer's slope, see
`kc_pa_per_m`); `report()` gives Kc in those units next to the dimensionless one:

    P = linearizer(r + Kp (e + (1/Ti) int(e) + Td e'))

Gains: `tuning: gains` takes Kp, Ti, Td as given (`kp`, `ti_s`, `td_s`; the ZN paper's own
optimised gains, block `zn_pid_paper`); `tuning: none` applies Table I to a given Kc, Tc; tuning on
the live loop (`tuning: ultimate_gain` or `relay`) measures Kc, Tc first, then applies Table I:

| rule | Kp | Ti | Td |
|---|---|---|---|
| P | 0.5 Kc | inf | 0 |
| PI | 0.45 Kc | Tc / 1.2 | 0 |
| PID | 0.6 Kc | Tc / 2 | Tc / 8 |

- ultimate_gain: P only, gain raised by `gain_step_ratio` every `step_hold_s` until the error
  oscillates without decaying (last/first cycle amplitude >= 0.8); Kc = that gain, Tc = the
  mean period. The gain steps make Kc an upper estimate within one `gain_step_ratio`.
  The test must measure the plant, not the regulator driver: a command that changes faster
  than the rig's slew limit, or leaves its pressure range, is changed by the regulator, and a
  cycle sustained that way is the actuator's limit cycle (describing-function gain falls
  with amplitude, so Kc then depends on the kick: 55.6 for 0.1 mm against 20.2 for 1 mm on
  the horizontal rig). Each tick's command is checked against those limits; an oscillation
  whose second half had more than `limited_fraction` of its commands limited is rejected:
  the loop settles again (the actuator's cycle is stable once entered) and the same gain is
  tried again with `min_kick`. If even `min_kick` only gives limited cycles, the result is
  reported as `limited_by: actuator`: the rig cannot show its plant's ultimate point.
- relay (Astrom-Hagglund, bounded amplitude): r + d sign(e) with hysteresis; Kc = 4 d / (pi a),
  Tc = the oscillation period, a = the error amplitude.
Both abort to the safe side (no tuning result, output held at the reference's linearizer
pressure) if the output leaves [abort_min, abort_max] during a test. The result (Kc, Tc, gains, phase) is
in `report()`, which the controller node publishes on /diagnostics and writes as YAML.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pam_control.laws import control_law
from pam_interfaces.config import ConfigError, load_section, param
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement, Reference

TABLE_I = {"P": (0.5, math.inf, 0.0), "PI": (0.45, 1 / 1.2, 0.0), "PID": (0.6, 0.5, 0.125)}


@dataclass(frozen=True, kw_only=True)
class ZieglerNicholsConfig:
    """A `controllers.<name>` block with `law: zn_pid`."""

    law: str = param("zn_pid")
    rule: str = param("Table I row applied after tuning (or to kc/tc given)", default="PI", choices=("P", "PI", "PID"))
    tuning: str = param(
        "gains (use kp, ti_s, td_s), none (Table I on kc, tc), ultimate_gain or relay",
        default="none",
        choices=("gains", "none", "ultimate_gain", "relay"),
    )
    kp: float = param("proportional gain (output unit per output unit) when tuning is gains", default=0.0, ge=0.0)
    ti_s: float = param("s; integral time when tuning is gains (inf: no integral action)", default=math.inf, gt=0.0)
    td_s: float = param("s; derivative time when tuning is gains", default=0.0, ge=0.0)
    kc: float = param("ultimate gain (output unit per output unit) when tuning is none", default=0.0, ge=0.0)
    tc_s: float = param("s; ultimate period when tuning is none", default=1.0, gt=0.0)
    linearizer_output: tuple[float, ...] = param("output values of the open-loop steady states (increasing)")
    linearizer_pressure_pa: tuple[float, ...] = param("Pa; the pressures that hold them")
    tuning_operating_point: float = param("output value the tuning runs at (ZN paper: 30 mm)", default=0.0)
    initial_gain: float = param("first P gain of the ultimate-gain search", default=0.2, gt=0.0)
    gain_step_ratio: float = param("gain factor between search steps", default=1.3, gt=1.0)
    max_gain: float = param("the search aborts above this gain", default=500.0, gt=0.0)
    kick: float = param(
        "output units; set-point step that excites each gain level (alternating sign)", default=0.001, ge=0.0
    )
    step_hold_s: float = param("s at each gain before judging the oscillation", default=4.0, gt=0.0)
    relay_amplitude: float = param("output units; relay amplitude d", default=0.002, gt=0.0)
    relay_hysteresis: float = param("output units; relay hysteresis", default=0.0002, ge=0.0)
    min_amplitude: float = param("output units; an oscillation below this is noise", default=5e-5, gt=0.0)
    abort_min: float = param("output units; tuning aborts below this", default=-math.inf)
    abort_max: float = param("output units; tuning aborts above this", default=math.inf)
    settle_s: float = param("s of PI at the operating point before tuning starts", default=3.0, ge=0.0)
    min_kick: float = param(
        "output units; the kick the ultimate-gain test retries with when a cycle is the "
        "actuator's (above the sensor noise)",
        default=2e-5,
        gt=0.0,
    )
    limited_fraction: float = param(
        "share of an oscillation's commands the regulator may limit (slew, range) and it still counts as the plant's",
        default=0.02,
        ge=0.0,
        le=1.0,
    )

    def validate(self, prefix: str) -> None:
        xs, ps = self.linearizer_output, self.linearizer_pressure_pa
        if len(xs) != len(ps) or len(xs) < 2:
            raise ConfigError(f"{prefix}.linearizer_pressure_pa", "needs one pressure per linearizer_output (>= 2)")
        if any(b <= a for a, b in itertools.pairwise(xs)):
            raise ConfigError(f"{prefix}.linearizer_output", "must increase strictly")
        if self.tuning == "none" and self.kc <= 0.0:
            raise ConfigError(f"{prefix}.kc", "must be > 0 when tuning is none")
        if self.tuning == "gains" and self.kp <= 0.0:
            raise ConfigError(f"{prefix}.kp", "must be > 0 when tuning is gains")


def table_i(rule: str, kc: float, tc_s: float) -> tuple[float, float, float]:
    """ZN paper Table I: (Kp, Ti s, Td s) of a rule from Kc and Tc."""
    kp_ratio, ti_ratio, td_ratio = TABLE_I[rule]
    return kp_ratio * kc, ti_ratio * tc_s, td_ratio * tc_s


def initial_gains(config: ZieglerNicholsConfig) -> tuple[float, float, float]:
    """(Kp, Ti s, Td s) before any tuning: as given, Table I of the given Kc, Tc, or none (a test runs first)."""
    if config.tuning == "gains":
        return config.kp, config.ti_s, config.td_s
    if config.tuning == "none":
        return table_i(config.rule, config.kc, config.tc_s)
    return 0.0, math.inf, 0.0


def oscillation(t: np.ndarray, e: np.ndarray, min_amplitude: float) -> tuple[float, float, float] | None:
    """(period s, amplitude, amplitude ratio last/first) from the upward zero crossings of e - mean(e)."""
    centred = e - np.mean(e)
    up = np.nonzero((centred[:-1] < 0.0) & (centred[1:] >= 0.0))[0]
    if len(up) < 4:
        return None
    cycles = [centred[a:b] for a, b in itertools.pairwise(up)]
    amplitudes = np.array([0.5 * (c.max() - c.min()) for c in cycles])
    if amplitudes[-1] < min_amplitude:
        return None
    return float(np.mean(np.diff(t[up]))), float(np.mean(amplitudes[-3:])), float(amplitudes[-1] / amplitudes[0])


def unlimited_prefix(e: np.ndarray, limited: np.ndarray) -> int:
    """Samples of e from the start up to the first limited sample after the first cycle."""
    centred = e - np.mean(e)
    up = np.nonzero((centred[:-1] < 0.0) & (centred[1:] >= 0.0))[0]
    start = int(up[0]) + 1 if len(up) else 0  # the kick's own transient may slew
    hits = np.nonzero(limited[start:])[0]
    return len(e) if len(hits) == 0 else start + int(hits[0])


class ZieglerNichols:
    """PID through the static linearizer, with an optional tuning phase first."""

    def __init__(
        self,
        config: ZieglerNicholsConfig,
        period_s: float,
        pressure_range_pa: tuple[float, float] = (0.0, math.inf),
        slew_pa_per_s: float = math.inf,
    ) -> None:
        self.config = config
        self.period_s = period_s
        self.pressure_range_pa = pressure_range_pa
        self.slew_pa_per_s = slew_pa_per_s
        self.kick = config.kick
        self.limited_by = "none"
        self.window_limited: list[bool] = []
        self.last_command: float | None = None
        self.base: tuple[float, float] | None = None
        self.xs = np.asarray(config.linearizer_output, dtype=float)
        self.ps = np.asarray(config.linearizer_pressure_pa, dtype=float)
        self.phase = "run" if config.tuning in ("gains", "none") else "settle"
        self.kc, self.tc_s = (config.kc, config.tc_s) if config.tuning == "none" else (math.nan, math.nan)
        self.kp, self.ti, self.td = initial_gains(config)
        self.integral = 0.0
        self.last_error: float | None = None
        self.gain = config.initial_gain
        self.window_t: list[float] = []
        self.window_e: list[float] = []
        self.phase_start_s: float | None = None
        self.relay_sign = 1.0
        self.events: list[str] = []

    def linearizer(self, value: float) -> float:
        """Static map output -> pressure (ZN paper Fig. 6), interpolated, clamped at its ends."""
        return float(np.interp(value, self.xs, self.ps))

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """Bumpless: the integral reproduces the applied pressure through the linearizer."""
        self.last_error = None
        y = float(measurement.position[0])
        equivalent = float(np.interp(float(applied_pa[0]), self.ps, self.xs))
        if self.phase == "run" and self.kp > 0.0 and math.isfinite(self.ti):
            self.integral = (equivalent - y) / self.kp * self.ti  # at zero error

    def _pid(self, error: float, reference: float) -> float:
        dt = self.period_s
        rate = 0.0 if self.last_error is None else (error - self.last_error) / dt
        self.last_error = error
        if math.isfinite(self.ti):
            self.integral += error * dt
        correction = self.kp * (error + (self.integral / self.ti if math.isfinite(self.ti) else 0.0) + self.td * rate)
        return self.linearizer(reference + correction)

    def _start(self, phase: str, t_s: float, note: str) -> None:
        self.phase = phase
        self.phase_start_s = t_s
        self.window_t, self.window_e, self.window_limited = [], [], []
        self.base = None  # (output, bias Pa) the ultimate-gain level starts from
        self.events.append(f"t={t_s:.2f}s {note}")

    def _would_be_limited(self, demand: float, command_pa: float) -> bool:
        """True if the regulator changes this command (slew or range) or the linearizer clamps its demand.

        The slew is judged against the previous command, not the regulator's output: exact up to
        the first limited tick, which is all `unlimited_prefix` needs.
        """
        low, high = self.pressure_range_pa
        slewing = self.last_command is not None and abs(
            command_pa - self.last_command
        ) > self.slew_pa_per_s * self.period_s * (1.0 + 1e-9)
        clamped = not self.xs[0] < demand < self.xs[-1]
        return slewing or clamped or not low <= command_pa <= high

    def _judge_ultimate_gain(self, t_s: float) -> None:
        """End of a gain level: sustained -> Kc (if the plant's, else smaller kick), or a higher gain.

        Judged on the cycles after the kick's first one and before the first cycle whose commands
        the regulator limited: growth that later runs into the limits still counts (K > Kc), a
        cycle that only the limits sustain does not.
        """
        c = self.config
        t, e = np.array(self.window_t), np.array(self.window_e)
        limited = np.array(self.window_limited, dtype=bool)
        found = oscillation(t, e, c.min_amplitude)
        free = unlimited_prefix(e, limited)
        plant = oscillation(t[:free], e[:free], c.min_amplitude) if free > 0 else None
        if plant is not None and plant[2] >= 0.8:  # sustained, or growing, within the linear range
            self._finish(t_s, self.gain, plant[0])
        elif found is not None and found[2] >= 0.8 and limited[len(limited) // 2 :].mean() > c.limited_fraction:
            if self.kick > c.min_kick:  # the actuator's cycle: let it die out, then the smallest kick
                self.kick = c.min_kick
                self._start(
                    "settle",
                    t_s,
                    f"gain {self.gain:.4g}: cycle sustained by slew/range limits -> settle, kick {self.kick:.3g}",
                )
            else:
                self.limited_by = "actuator"
                self._finish(t_s, self.gain, found[0])
        elif found is not None and found[2] >= 0.8:
            self._finish(t_s, self.gain, found[0])
        elif self.gain * c.gain_step_ratio > c.max_gain:
            self._start("aborted", t_s, f"aborted: no sustained oscillation up to gain {c.max_gain}")
        else:
            self.gain *= c.gain_step_ratio
            self._start("ultimate_gain", t_s, f"gain -> {self.gain:.4g}")

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        c = self.config
        y = float(measurement.position[0])
        if self.phase == "run":
            return np.array([self._pid(float(reference.position[0]) - y, float(reference.position[0]))])
        target = c.tuning_operating_point
        if self.phase_start_s is None:
            self._start("settle", t_s, f"settling at {target}")
        if self.phase in ("ultimate_gain", "relay") and not c.abort_min <= y <= c.abort_max:
            self._start("aborted", t_s, f"aborted: output {y:.4g} outside [{c.abort_min}, {c.abort_max}]")
        if self.phase == "aborted":
            return np.array([self.linearizer(target)])
        error = target - y
        elapsed = t_s - (self.phase_start_s or 0.0)
        if self.phase == "settle":
            return np.array([self._settle(t_s, target, error, elapsed)])
        self.window_t.append(t_s)
        self.window_e.append(error)
        if self.phase == "relay":
            return np.array([self._relay(t_s, target, error, elapsed)])
        return np.array([self._ultimate_gain(t_s, y, elapsed)])

    def _settle(self, t_s: float, target: float, error: float, elapsed: float) -> float:
        """Settling at the operating point (a gentle P); the test starts after `settle_s`. Returns the command."""
        c = self.config
        if elapsed >= c.settle_s:
            self._start(c.tuning, t_s, f"{c.tuning} test starts")
        self.last_command = self.linearizer(target + 0.3 * error)
        return self.last_command

    def _relay(self, t_s: float, target: float, error: float, elapsed: float) -> float:
        """One relay-test tick: r + d sign(e) with hysteresis; Kc and Tc once an oscillation is found."""
        c = self.config
        if error > c.relay_hysteresis:
            self.relay_sign = 1.0
        elif error < -c.relay_hysteresis:
            self.relay_sign = -1.0
        if elapsed >= c.step_hold_s:
            found = oscillation(np.array(self.window_t), np.array(self.window_e), c.min_amplitude)
            if found is not None:
                period, amplitude, _ = found
                self._finish(t_s, 4.0 * c.relay_amplitude / (math.pi * amplitude), period)
        return self.linearizer(target + c.relay_amplitude * self.relay_sign)

    def _ultimate_gain(self, t_s: float, y: float, elapsed: float) -> float:
        """One ultimate-gain tick: P only around the operating point the level starts from, kicked.

        The gain rises until the error does not decay. The bias is the pressure beyond the
        linearizer's that holds that point (table friction, the P offset): so the kick, not a
        leftover offset, excites it.
        """
        if self.base is None:
            held = self.last_command if self.last_command is not None else self.linearizer(y)
            self.base = (y, held - self.linearizer(y))
        base_y, bias_pa = self.base
        kicked = base_y + self.kick * (1.0 if len(self.events) % 2 else -1.0)
        error = kicked - y
        self.window_e[-1] = error
        demand = kicked + self.gain * error
        command = self.linearizer(demand) + bias_pa
        self.window_limited.append(self._would_be_limited(demand, command))
        self.last_command = command
        if elapsed >= self.config.step_hold_s:
            self._judge_ultimate_gain(t_s)
        return command

    def _finish(self, t_s: float, kc: float, tc_s: float) -> None:
        self.kc, self.tc_s = kc, tc_s
        self.kp, self.ti, self.td = table_i(self.config.rule, kc, tc_s)
        self.integral = 0.0
        self.last_error = None
        self._start(
            "run",
            t_s,
            f"tuned: Kc={kc:.4g}, Tc={tc_s:.4g}s -> {self.config.rule} Kp={self.kp:.4g} "
            f"Ti={self.ti:.4g}s Td={self.td:.4g}s",
        )

    def kc_pa_per_m(self) -> float:
        """Kc in SI: the dimensionless gain times the linearizer's slope at the operating point [Pa/m].

        The paper's Kc = 0.95 is likely in such a unit: 0.95 bar/cm = 9.5e6 Pa/m (about this
        linearizer's slope, 8.8e6 Pa/m at 30 mm), or 0.95 V/mm on a 0-10 V = 0-6 bar regulator.
        """
        x = self.config.tuning_operating_point
        i = int(np.clip(np.searchsorted(self.xs, x) - 1, 0, len(self.xs) - 2))
        return self.kc * (self.ps[i + 1] - self.ps[i]) / (self.xs[i + 1] - self.xs[i])

    def report(self) -> dict[str, str]:
        """Tuning state and result, for /diagnostics and the gains YAML."""
        kc_si = self.kc_pa_per_m()
        return {
            "phase": self.phase,
            "kc": f"{self.kc:.6g}",
            "tc_s": f"{self.tc_s:.6g}",
            "rule": self.config.rule,
            "kc_pa_per_m": f"{kc_si:.4g}",
            "kc_bar_per_cm": f"{kc_si * 1e-7:.4g}",
            "kc_v_per_mm_at_60kpa_per_v": f"{kc_si / 6e4 * 1e-3:.4g}",
            "kick": f"{self.kick:.6g}",
            "limited_by": self.limited_by,
            "kp": f"{self.kp:.6g}",
            "ti_s": f"{self.ti:.6g}",
            "td_s": f"{self.td:.6g}",
            "events": " | ".join(self.events[-6:]),
        }


@control_law("zn_pid", "Ziegler-Nichols PI / PID with a static linearizer and autotuning (ZN paper)")
def build(rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]) -> ZieglerNichols:
    """Entry point: a single-output, single-chamber rig."""
    if len(rig.chambers) != 1:
        raise ConfigError(f"{prefix}.law", f"zn_pid drives one chamber; rig '{rig.name}' has {len(rig.chambers)}")
    limits = rig.limits
    return ZieglerNichols(
        load_section(ZieglerNicholsConfig, block, prefix),
        rig.timing.period_s,
        (limits.pressure_min_pa, limits.pressure_max_pa),
        limits.pressure_slew_pa_per_s,
    )
