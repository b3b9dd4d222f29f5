"""The ZN paper (Sakthivelu and Chong) beside the simulated horizontal PAM: `bench/paper_figures.py --paper zn`.

The paper's gains as it ran them (block `zn_pid_paper`), Table I applied to its Kc and Tc
(`zn_pid_paper_gains`), and the rig's own ultimate-gain and relay tests, all on
`config/single_pam_horizontal.yaml` in the in-process loop (deterministic).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import brentq

from pam_control.laws import build_law
from pam_interfaces.rig import read_rig_file, rig_section
from pam_loop.inprocess import run_inprocess
from pam_tools.bags.metrics import StepMetrics, step_segments

# bench/ is the script's directory, first on sys.path
from paper_tables import SIDE_BY_SIDE, captured, seconds  # isort: skip

CONFIG = Path(__file__).resolve().parents[1] / "config"
RIG = CONFIG / "single_pam_horizontal.yaml"
# readings of the paper's "Kp is 0.57, Ki is 1.555 and Kd is 0.01" as (label, ti_s, td_s) overrides
READINGS = (
    ("Ti = 1.555 s, Td = 0.01 s, PID (the block)", {}),
    ("Ti = 1.555 s, PI (Td = 0)", {"td_s": 0.0}),
    ("gains: Ki = Kp / Ti = 1.555 1/s, Kd = Kp Td = 0.01 s, PID", {"ti_s": 0.57 / 1.555, "td_s": 0.01 / 0.57}),
)

RIG_TEST = "rig (30 bar/s slew, friction, 2 um noise)"
LINEAR_TEST = "linear plant (no slew limit, no friction, no noise)"


def steps_of(run, start_s: float = 0.0) -> list[tuple[StepMetrics, float]]:
    """Each step of the run from `start_s` on, with the largest |error| over its last second (m)."""
    k = run.t_s >= start_s
    t, y, r = run.t_s[k], run.position[k, 0], run.reference[k, 0]
    initial = 0.0 if start_s == 0.0 else float(y[0])
    out = []
    for s in step_segments(t, y, r, initial=initial):
        tail = (t >= s.start_s + 4.0) & (t < s.start_s + 5.0) & (r == s.target)
        out.append((s, float(np.abs(r[tail] - y[tail]).max())))
    return out


def span(values: list[float], unit: str, digits: int = 0) -> str:
    """'low to high unit' (the values may be negative)."""
    return f"{min(values):.{digits}f} to {max(values):.{digits}f} {unit}"


def paper_gains() -> dict[str, list[tuple[StepMetrics, float]]]:
    """The block `zn_pid_paper` (printed) and its readings on the paper's 10-50 mm steps."""
    params = read_rig_file(RIG)
    block = {"zn_pid_paper": {k: v for k, v in params["controllers"]["zn_pid_paper"].items() if "linearizer" not in k}}
    print("**The gains the ZN paper ran: block `zn_pid_paper` of `config/single_pam_horizontal.yaml`**")
    print("(its linearizer rows left out)")
    print(f"\n```yaml\n{yaml.safe_dump(block, sort_keys=False).rstrip()}\n```\n")
    print("**Measured on the simulated horizontal PAM: `steps_10_50mm` (0 -> 10 mm, then +10 mm every 5 s)**\n")
    print(
        "| reading of the paper's gains | step | settling 2 % (s) | settling 5 % (s) | overshoot (%) "
        "| steady-state error (um) | max abs error, last 1 s of the step (um) |\n|---|---|---|---|---|---|---|"
    )
    found = {}
    for label, override in READINGS:
        run_params = copy.deepcopy(params)
        run_params["controllers"]["zn_pid_paper"].update(override)
        found[label] = steps_of(run_inprocess(run_params, "zn_pid_paper", "steps_10_50mm", 25.0))
        for s, tail in found[label]:
            print(
                f"| {label} | {s.target * 1e3:.0f} mm | {seconds(s.settling_time_2pct_s)} | "
                f"{seconds(s.settling_time_5pct_s)} | {s.overshoot_pct:.1f} | {s.steady_state_error * 1e6:.0f} | "
                f"{tail * 1e6:.0f} |"
            )
    return found


def tuned() -> dict[str, tuple[dict[str, str], list[tuple[StepMetrics, float]]]]:
    """Each law with its tuning phase (60 s at 30 mm), then the paper's steps."""
    params = read_rig_file(RIG)
    print("\n**Tuned on the simulated rig, then the paper's steps (`tune_then_steps`: 60 s at 30 mm first)**\n")
    print(
        "| controller | Kc (through the linearizer) | Kc (bar/cm) | Tc (s) | limited by | step | settling 2 % (s) "
        "| overshoot (%) | steady-state error (um) |\n|---|---|---|---|---|---|---|---|---|"
    )
    found = {}
    for controller in ("zn_pid", "zn_pid_relay", "zn_pid_paper_gains", "pid"):
        run = run_inprocess(params, controller, "tune_then_steps", 85.0)
        report = run.reports.get(controller, {})
        found[controller] = (report, steps_of(run, 60.0))
        for s, _ in found[controller][1]:
            print(
                f"| {controller} | {report.get('kc', '-')} | {report.get('kc_bar_per_cm', '-')} | "
                f"{report.get('tc_s', '-')} | {report.get('limited_by', '-')} | {s.target * 1e3:.0f} mm | "
                f"{seconds(s.settling_time_2pct_s)} | {s.overshoot_pct:.1f} | {s.steady_state_error * 1e6:.0f} |"
            )
    return found


def ultimate_gain_by_kick() -> dict[str, dict[str, str]]:
    """The ultimate-gain test on the rig and on its linear plant, per kick (tuning phase only)."""
    params = read_rig_file(RIG)
    print("\n**Ultimate-gain test against the kick, simulated (tuning phase only)**\n")
    print("| conditions | kick (mm) | Kc | Tc (s) | limited by |\n|---|---|---|---|---|")
    linear = copy.deepcopy(params)
    linear["rig"]["limits"]["pressure_slew_pa_per_s"] = 1e9
    linear["plant"]["params"].update(friction_coulomb_n=0.0, friction_static_n=0.0)
    linear["plant"]["sensors"]["position"].update(noise_std=0.0, resolution=0.0)
    found = {}
    for label, base, extra, duration in (
        (RIG_TEST, params, {}, 56.0),
        (
            LINEAR_TEST,
            linear,
            {"initial_gain": 200.0, "gain_step_ratio": 1.05, "min_amplitude": 1e-7},
            40.0,
        ),
    ):
        for kick in (1e-4, 1e-3) if base is params else (2e-5, 1e-4):
            run_params = copy.deepcopy(base)
            run_params["controllers"]["zn_pid"].update(kick=kick, **extra)
            r = found[label] = run_inprocess(run_params, "zn_pid", "tune_then_steps", duration).reports["zn_pid"]
            print(f"| {label} | {kick * 1e3:g} | {r['kc']} | {r['tc_s']} | {r['limited_by']} |")
    return found


def limit_cycle() -> dict[str, tuple[float, float]]:
    """Peak-to-peak of the output from 20 s to 30 s at a held 10 mm and 40 mm (the paper's low-contraction cycle).

    From 20 s: the paper's gains (Ti = 1.555 s) creep in by stick-slip for the first 20 s, which is no cycle.
    """
    params = read_rig_file(RIG)
    params["scenarios"]["hold_10mm"] = {"kind": "steps", "times_s": [0.0], "values": [0.01]}
    params["scenarios"]["hold_40mm"] = {"kind": "steps", "times_s": [0.0], "values": [0.04]}
    print(
        "\n**Limit cycle at low contraction, simulated: output peak-to-peak from 20 s to 30 s at a held reference**\n"
    )
    print("| controller | at 10 mm (um) | at 40 mm (um) |\n|---|---|---|")
    found = {}
    for controller in ("pid", "zn_pid_paper", "zn_pid_paper_gains"):  # no tuning phase: a hold from t = 0
        spread = []
        for scenario in ("hold_10mm", "hold_40mm"):
            run = run_inprocess(params, controller, scenario, 30.0)
            spread.append(float(np.ptp(run.position[run.t_s > 20.0, 0])))
        found[controller] = (spread[0], spread[1])
        print(f"| {controller} | {spread[0] * 1e6:.0f} | {spread[1] * 1e6:.0f} |")
    return found


def linear_ultimate_point(params: dict, law, dead_time_s: float = 0.0) -> tuple[float, float]:
    """(Kc, Tc s) of the P loop through the linearizer on the frictionless small-signal plant.

    L(jw) = Kc * s_L * 1/(tau s + 1) * (f1 - k1 x0) / (M s^2 + B s + K0 + k1 P0) * exp(-s (T/2 - h/2 + T_d)):
    linearizer slope s_L at the operating point x0, regulator lag tau, ZN paper Eq. 1 linearised,
    zero-order hold T/2, less the half integration step h/2 by which the plant's semi-implicit step
    leads (it applies each substep's end pressure over the whole substep), and an added dead time
    T_d. Kc = 1 / |L(j w180)|, Tc = 2 pi / w180. The phase crossover is flat (about 0.12 deg per
    rad/s), so this quarter millisecond matters: without it Kc = 196, Tc = 34.6 ms, against the
    243 / 29.8 ms the simulated test measures.
    """
    p = params["plant"]["params"]
    x0 = law.config.tuning_operating_point
    slope = law.kc_pa_per_m() / law.kc if law.kc else math.nan
    p0 = float(np.interp(x0, law.xs, law.ps))
    period = 1.0 / params["rig"]["timing"]["control_rate_hz"]
    delay = period / 2 - params["rig"]["timing"]["integration_step_s"] / 2
    damping = p["damping_n_s_per_m"] + p["damping_n_s_per_m_pa"] * p0 + p["friction_viscous_n_s_per_m"]

    def loop(w: np.ndarray) -> np.ndarray:
        s_ = 1j * w
        muscle = (p["contractile_n_per_pa"] - p["stiffness_n_per_m_pa"] * x0) / (
            p["moving_mass_kg"] * s_**2 + damping * s_ + p["stiffness_n_per_m"] + p["stiffness_n_per_m_pa"] * p0
        )
        return slope * muscle / (p["regulator_time_constant_s"] * s_ + 1.0) * np.exp(-s_ * (delay + dead_time_s))

    w = np.logspace(-3, 4, 200000)
    phase = np.unwrap(np.angle(loop(w)))
    i = int(np.nonzero(phase <= -math.pi)[0][0])
    return float(1.0 / abs(loop(w[i : i + 1])[0])), float(2.0 * math.pi / w[i])


def small_signal() -> None:
    params = read_rig_file(RIG)
    law = build_law(rig_section(params), params, "zn_pid_paper_gains")
    kc_lin, tc_lin = linear_ultimate_point(params, law)
    slew = params["rig"]["limits"]["pressure_slew_pa_per_s"]
    slope = law.kc_pa_per_m() / law.kc
    amplitude = slew * tc_lin / (2 * math.pi) / (kc_lin * slope)
    dead = brentq(lambda d: linear_ultimate_point(params, law, d)[1] - 7.532, 1.0, 6.0)
    kc_dead, _ = linear_ultimate_point(params, law, dead)
    print(
        f"\nSmall-signal loop (frictionless, frequency response): Kc {kc_lin:.0f}, Tc {tc_lin * 1e3:.1f} ms; there "
        f"the {slew / 1e5:.0f} bar/s slew passes +-{slew * tc_lin / (2 * math.pi) / 1e3:.1f} kPa = "
        f"+-{amplitude * 1e6:.1f} um of error. The paper's Tc = 7.532 s needs a dead time of {dead:.2f} s "
        f"in this loop (then Kc = {kc_dead:.2f} through the linearizer). Linearizer slope at 30 mm: "
        f"{slope:.3g} Pa/m, so the paper's 0.95 read as bar/cm is {0.95e7 / slope:.2f} through it, read as V/mm "
        f"(0.6 bar/V) {0.95 * 6e7 / slope:.2f}."
    )


def zn() -> None:
    gains, gains_text = captured(paper_gains)
    runs, tuned_text = captured(tuned)
    kicks, kicks_text = captured(ultimate_gain_by_kick)
    cycles, cycle_text = captured(limit_cycle)
    _, small_text = captured(small_signal)

    def steps(found: list[tuple[StepMetrics, float]]) -> str:
        settle = [s.settling_time_5pct_s for s, _ in found]
        settled = (
            "settles (5 %) in " + span([t for t in settle if t is not None], "s", 2)
            if None not in settle
            else (f"{settle.count(None)} of {len(settle)} steps not within 5 % in 5 s")
        )
        return f"{settled}, steady-state error {span([s.steady_state_error * 1e6 for s, _ in found], 'um')}"

    pid, pi = gains[READINGS[0][0]], gains[READINGS[1][0]]
    rig, linear = kicks[RIG_TEST], kicks[LINEAR_TEST]
    relay = runs["zn_pid_relay"][0]
    print("**ZN paper (Sakthivelu and Chong): paper hardware beside the simulated `single_pam_horizontal.yaml`**\n")
    print(SIDE_BY_SIDE)
    print(
        "| ultimate gain Kc, period Tc | Kc = 0.95, Tc = 7.532 s (hardware) | ultimate-gain test: Kc "
        f"{float(rig['kc']):.0f} ({rig['kc_bar_per_cm']} bar/cm), Tc {float(rig['tc_s']):.2f} s, limited by "
        f"{rig['limited_by']}; on the linear plant Kc {float(linear['kc']):.0f}, Tc "
        f"{float(linear['tc_s']) * 1e3:.0f} ms; relay test Kc {float(relay['kc']):.1f} ({relay['kc_bar_per_cm']} "
        f"bar/cm), Tc {float(relay['tc_s']):.2f} s |"
    )
    print(
        '| the paper\'s gains (Kp 0.57, Ki 1.555, Kd 0.01, "for both PI and PID"), steps 10-50 mm | PI settles below '
        "5 s, PID below 9.8 s; steady-state error within +-600 um (PI), +-800 um (PID) (hardware) | "
        f"`zn_pid_paper` read as Ti, Td: PID {steps(pid)}; PI {steps(pi)} |"
    )
    print(
        "| Table I from the paper's Kc, Tc (`zn_pid_paper_gains`, PI), steps 10-50 mm | - | "
        f"{steps(runs['zn_pid_paper_gains'][1])} |"
    )
    print(
        "| Table I from the rig's relay test (`zn_pid_relay`, PI), steps 10-50 mm | - | "
        f"{steps(runs['zn_pid_relay'][1])}, overshoot "
        f"{span([s.overshoot_pct for s, _ in runs['zn_pid_relay'][1]], '%')} |"
    )
    low, mid = cycles["zn_pid_paper"]
    print(
        "| limit cycle at low contraction | seen (hardware) | `zn_pid_paper` held at 10 mm: "
        f"{low * 1e6:.0f} um peak-to-peak, at 40 mm {mid * 1e6:.0f} um; the rig's `pid`: "
        f"{cycles['pid'][0] * 1e6:.0f} / {cycles['pid'][1] * 1e6:.0f} um |"
    )
    print(f"\n{gains_text}{tuned_text}{kicks_text}{small_text}{cycle_text}", end="")
