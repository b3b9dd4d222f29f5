"""The papers' headline figures beside the simulated rigs' (in-process, deterministic).

    .venv/bin/python bench/paper_figures.py

Every number here is simulation; the papers' are hardware unless marked. Same numbers on
any machine (lockstep-equivalent in-process loop, seeded noise).
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import yaml
from scipy.optimize import brentq

from pam_control.laws import build_law
from pam_control.laws.lqr import closed_loop_poles, printed_model_rank
from pam_interfaces.rig import read_rig_file, rig_section
from pam_loop.inprocess import run_inprocess
from pam_sim.models import build_model
from pam_tools.bags.metrics import settling_time, step_segments

CONFIG = Path(__file__).resolve().parents[1] / "config"


def fig6() -> None:
    params = read_rig_file(CONFIG / "single_pam.yaml")
    model = build_model(params["plant"])
    state, dt = model.initial_state(), 1e-3
    print("### CFTOC paper Fig. 6 step points (single_pam)\n\n| point | paper (mm) | sim (mm) |\n|---|---|---|")
    for label, pressure, paper in (
        ("b: 3 bar", 3e5, 80.56),
        ("c: 0 bar", 0.0, 1.3),
        ("d: 6 bar", 6e5, 91.59),
        ("e: 3 bar from 6", 3e5, 84.70),
    ):
        for _ in range(int(12 / dt)):
            state = model.step(state, np.array([pressure]), dt)
        print(f"| {label} | {paper} | {state[0] * 1e3:.2f} |")


def cftoc() -> None:
    from pam_control.laws.cftoc import build_stats, explicit_tables
    from pam_control.pwa_cftoc import DEFLATION, INFLATION
    from pam_tools.calibrate.build_cftoc import PAPER_REGIONS, SLICE_REFERENCE_M, cftoc_blocks, slice_regions

    params = read_rig_file(CONFIG / "single_pam.yaml")
    print("\n### CFTOC paper experiments (single_pam, N = 3; paper: hardware, sim: this rig)\n")
    print(
        "| scenario | controller | settling 2 % (s) | overshoot (%) | steady-state error (%) | explicit / online "
        "fallback / infeasible steps |"
    )
    print("|---|---|---|---|---|---|")
    for scenario, duration in (
        ("step_0p06", 10.0),
        ("step_0p08", 10.0),
        ("step_0p086", 10.0),
        ("deflation_0p085_0p075", 20.0),
    ):
        for controller in ("cftoc", "cftoc_e11", "pid"):
            run = run_inprocess(params, controller, scenario, duration)
            s = step_segments(run.t_s, run.position[:, 0], run.reference[:, 0], initial=0.0)[-1]
            settle = "not settled" if s.settling_time_2pct_s is None else f"{s.settling_time_2pct_s:.2f}"
            sse = abs(s.steady_state_error_pct)
            r = run.reports.get(controller, {})
            counts = f"{r['explicit']} / {r['outside_domain']} / {r['infeasible']}" if "explicit" in r else "-"
            print(f"| {scenario} | {controller} | {settle} | {s.overshoot_pct:.2f} | {sse:.3f} | {counts} |")
    print("\nPaper (hardware): no overshoot; deflation step steady-state error 0.309 % (E = 6), 0.0221 % (E = 11).")
    for scenario in ("pulse", "sinusoid"):
        for controller in ("cftoc", "cftoc_e11", "pid"):
            run = run_inprocess(params, controller, scenario, 20.0)
            k = run.t_s >= 2.0
            rmse = np.sqrt(np.mean((run.reference[k, 0] - run.position[k, 0]) ** 2)) * 1e3
            print(f"- {scenario}, {controller}: tracking RMSE after 2 s {rmse:.3f} mm")
    print(
        f"\n| block | E | N | regions inflation / deflation: 5-D table | 2-D slice at x_ref = {SLICE_REFERENCE_M} m "
        "| paper (Fig. 10-11) | build (s) |\n|---|---|---|---|---|---|---|"
    )
    for name, (settings, config) in cftoc_blocks(params).items():
        if config.solver != "explicit":  # no table here (build_cftoc --block builds it): minutes on 2 cores
            print(f"| {name} | {settings.operating_points} | {settings.horizon} | online | - | - | - |")
            continue
        tables, _ = explicit_tables(settings, config.cache_dir)
        regions = [sum(t.regions for (m, _), t in tables.items() if m == mode) for mode in (INFLATION, DEFLATION)]
        slices = slice_regions(settings)
        paper = PAPER_REGIONS.get((settings.operating_points, settings.horizon), ("-", "-"))
        stats = build_stats(settings, config.cache_dir)
        seconds = sum(stats.get(str(m), {}).get("seconds", float("nan")) for m in (INFLATION, DEFLATION))
        print(
            f"| {name} | {settings.operating_points} | {settings.horizon} | {regions[0]} / {regions[1]} | "
            f"{slices[INFLATION]} / {slices[DEFLATION]} | {paper[0]} / {paper[1]} | {seconds:.0f} |"
        )
    print("\nFig. 9 growth with N: `python -m pam_tools.calibrate.build_cftoc config/single_pam.yaml --growth`.")


def corant() -> None:
    params = read_rig_file(CONFIG / "ankle.yaml")
    print("\n### CoRAnT paper (ankle; paper: hardware with a patient, sim: this rig with its model patient)\n")
    print(
        "| scenario | controller | RMSE (deg) | max error (deg) | max error after 0.28 s (deg) | error at 2 s (deg) |"
    )
    print("|---|---|---|---|---|---|")
    for controller in ("computed_torque_pid", "computed_torque_pid_no_compensation", "pid"):
        for scenario, duration in (("sinusoid_0p5hz", 10.0), ("sinusoid_1hz", 10.0)):
            run = run_inprocess(params, controller, scenario, duration)
            e = np.degrees(run.reference[:, 0] - run.position[:, 0])[run.t_s >= 2.0]
            print(f"| {scenario} | {controller} | {np.sqrt(np.mean(e**2)):.2f} | {np.abs(e).max():.2f} | - | - |")
        for scenario in ("step_plus15", "step_minus15"):
            run = run_inprocess(params, controller, scenario, 3.0)
            after = run.t_s >= 1.0
            t, e = run.t_s[after] - 1.0, np.degrees(np.abs(run.reference[after, 0] - run.position[after, 0]))
            print(
                f"| {scenario} | {controller} | - | {e.max():.2f} | {e[t >= 0.28].max():.2f} | "
                f"{e[np.searchsorted(t, 2.0) - 1]:.3f} |"
            )
    print(
        "\nPaper (hardware, CT + PID): RMSE 1.25 deg (0.5 Hz), 1.76 deg (1 Hz); steps: below 0.4 deg after 0.28 s,"
        " 0.114 / 0.057 deg at 2 s (+15 deg flexion / -15 deg extension)."
    )


def dual_pam() -> None:
    print("\n### dual-PAM paper (arm; paper: simulation, sim: this re-derived model)\n")
    print(
        "| rig | gains (Eq. 29 reading) | slowest closed-loop pole (1/s) | settling 2 % th1 / th2 / Lp1 / Lp2 (s) "
        "| settling 5 % (s) | residual peak-to-peak after 8 s (rad) | max pressure (bar) |"
    )
    print("|---|---|---|---|---|---|---|")
    targets = (0.5266, 0.5255, 0.175, 0.275)
    for rig in ("dual_pam_arm", "dual_pam_arm_paper"):
        params = read_rig_file(CONFIG / f"{rig}.yaml")
        for controller in ("lqr", "lqr_paper_gains", "lqr_paper_gains_force"):
            law = build_law(rig_section(params), params, controller)
            slowest = closed_loop_poles(law).real.max()
            run = run_inprocess(params, controller, "raise_shoulder", 10.0)
            cells = []
            for band in (0.02, 0.05):
                times = [
                    settling_time(run.t_s, run.position[:, i], target, band * abs(target - run.position[0, i]))
                    for i, target in enumerate(targets)
                ]
                cells.append(" / ".join("-" if t is None else f"{t:.2f}" for t in times))
            tail = run.position[run.t_s > 8.0, :2]
            stable = np.all(np.isfinite(run.position)) and np.abs(run.position[:, :2]).max() < 3.0
            ptp = f"{np.ptp(tail, axis=0).max():.1e}" if stable else "diverges"
            reading = "designed" if controller == "lqr" else law.config.paper_reading
            print(
                f"| {rig} | {controller} ({reading}) | {slowest:.3f} | {cells[0]} | {cells[1]} | {ptp} | "
                f"{run.applied_pa.max() / 1e5:.2f} |"
            )
    model = build_law(rig_section(params), params, "lqr").model
    print(
        f"\nPrinted Eq. 26-28: controllability rank {printed_model_rank(model.params, 0.0)} of 8 with f2 = 0, "
        f"{printed_model_rank(model.params, model.params.muscle_lower.f1)} with f3 (slowest pole: linearised at "
        "the target, no sampling, no regulator)."
    )
    print("Paper (simulation): all four states at target within 5 s, no residual vibration.")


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


def zn() -> None:
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    print("\n### ZN paper (horizontal PAM; paper: hardware, sim: this rig)\n")
    print(
        "| controller | Kc (through the linearizer) | Kc (bar/cm) | Tc (s) | limited by | step | settling 2 % (s) "
        "| overshoot (%) | steady-state error (um) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for controller in ("zn_pid", "zn_pid_relay", "zn_pid_paper_gains", "pid"):
        run = run_inprocess(params, controller, "tune_then_steps", 85.0)
        report = run.reports.get(controller, {})
        k = run.t_s >= 60.0
        for s in step_segments(run.t_s[k], run.position[k, 0], run.reference[k, 0], initial=run.position[k, 0][0]):
            settle = "not settled" if s.settling_time_2pct_s is None else f"{s.settling_time_2pct_s:.2f}"
            print(
                f"| {controller} | {report.get('kc', '-')} | {report.get('kc_bar_per_cm', '-')} | "
                f"{report.get('tc_s', '-')} | {report.get('limited_by', '-')} | {s.target * 1e3:.0f} mm | "
                f"{settle} | {s.overshoot_pct:.1f} | {s.steady_state_error * 1e6:.0f} |"
            )
    print(
        "\nUltimate-gain test against the kick (tuning phase only; the actuator's limit cycle taken for the plant's "
        "would give 55.6 for 0.1 mm, 20.2 for 1 mm):\n"
    )
    print("| conditions | kick (mm) | Kc | Tc (s) | limited by |\n|---|---|---|---|---|")
    linear = copy.deepcopy(params)
    linear["rig"]["limits"]["pressure_slew_pa_per_s"] = 1e9
    linear["plant"]["params"].update(friction_coulomb_n=0.0, friction_static_n=0.0)
    linear["plant"]["sensors"]["position"].update(noise_std=0.0, resolution=0.0)
    for label, base, extra, duration in (
        ("rig (30 bar/s slew, friction, 2 um noise)", params, {}, 56.0),
        (
            "linear plant (no slew limit, no friction, no noise)",
            linear,
            {"initial_gain": 200.0, "gain_step_ratio": 1.05, "min_amplitude": 1e-7},
            40.0,
        ),
    ):
        for kick in (1e-4, 1e-3) if base is params else (2e-5, 1e-4):
            run_params = copy.deepcopy(base)
            run_params["controllers"]["zn_pid"].update(kick=kick, **extra)
            r = run_inprocess(run_params, "zn_pid", "tune_then_steps", duration).reports["zn_pid"]
            print(f"| {label} | {kick * 1e3:g} | {r['kc']} | {r['tc_s']} | {r['limited_by']} |")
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
        f"in this loop (then Kc = "
        f"{kc_dead:.2f} through the linearizer). Linearizer slope at 30 mm: {slope:.3g} Pa/m, so the paper's 0.95 "
        f"read as bar/cm is {0.95e7 / slope:.2f} through it, read as V/mm (0.6 bar/V) {0.95 * 6e7 / slope:.2f}."
    )
    print("Paper (hardware): Kc = 0.95, Tc = 7.532 s; PI settles below 5 s, steady-state error within +-600 um.")


def fuzzy_eso() -> None:
    params = read_rig_file(CONFIG / "cylinder_force.yaml")
    print("\n### fuzzy-ESO paper (cylinder; paper: hardware, sim: this rig)\n")
    print(
        "| experiment | controller | force RMSE (N) | mean error (N) | constraint violations z1 / z2 "
        "| min margin z1 / z2 | observer RMS error (bar) |\n|---|---|---|---|---|---|---|"
    )
    for experiment, proposed, disturbance in (
        ("experiment_1", "fuzzy_eso_blf", 0.0),
        ("experiment_2", "fuzzy_eso_blf_exp2", 0.3),
    ):
        run_params = copy.deepcopy(params)
        run_params["plant"]["params"]["disturbance_amplitude"] = disturbance
        for controller in (proposed, "pressure_pid"):
            run = run_inprocess(run_params, controller, experiment, 30.0)
            k = run.t_s >= 1.0
            e = run.reference[k, 0] - run.position[k, 0]
            r = run.reports.get(controller, {})
            print(
                f"| {experiment} | {controller} | {np.sqrt(np.mean(e**2)):.3f} | {np.mean(e):+.3f} | "
                f"{r.get('violations_z1', '-')} / {r.get('violations_z2', '-')} | "
                f"{r.get('min_margin_z1_bar', '-')} / {r.get('min_margin_z2_bar_s', '-')} | "
                f"{r.get('observer_rms_error_bar', '-')} |"
            )
    identified = yaml.safe_load((CONFIG / "cylinder_force_hysteresis.yaml").read_text())["identification"]
    print(
        f"\nInverse hysteresis model on the Eq. 43 excitation (`python -m pam_tools.calibrate.hysteresis "
        f"config/cylinder_force.yaml`): direct model (Eq. 42 form) {identified['rmse_bar']:.4f} bar, comparison "
        f"model (Eq. 44) {identified['comparison_model_rmse_bar']:.4f} bar; paper (hardware) 0.0217 / 0.0859 bar."
    )
    print("Paper (hardware): force RMSE 1.3323 N vs 2.8398 N (PID), 1.3052 N vs 3.3680 N; constraints never violated.")


if __name__ == "__main__":
    fig6()
    cftoc()
    corant()
    dual_pam()
    zn()
    fuzzy_eso()
