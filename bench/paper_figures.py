"""The papers' headline figures beside the simulated rigs' (in-process, deterministic).

    .venv/bin/python bench/paper_figures.py

Every number here is simulation; the papers' are hardware unless marked. Same numbers on
any machine (lockstep-equivalent in-process loop, seeded noise).
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from pam_interfaces.rig import read_rig_file
from pam_sim.models import build_model
from pam_tools.inprocess import run_inprocess
from pam_tools.metrics import settling_time, step_segments

CONFIG = Path(__file__).resolve().parents[1] / "config"


def fig6() -> None:
    params = read_rig_file(CONFIG / "single_pam.yaml")
    model = build_model(params["plant"])
    state, dt = model.initial_state(), 1e-3
    print("### CFTOC paper Fig. 6 step points (single_pam)\n\n| point | paper (mm) | sim (mm) |\n|---|---|---|")
    for label, pressure, paper in (("b: 3 bar", 3e5, 80.56), ("c: 0 bar", 0.0, 1.3), ("d: 6 bar", 6e5, 91.59),
                                   ("e: 3 bar from 6", 3e5, 84.70)):
        for _ in range(int(12 / dt)):
            state = model.step(state, np.array([pressure]), dt)
        print(f"| {label} | {paper} | {state[0] * 1e3:.2f} |")


def cftoc() -> None:
    from pam_control.laws.cftoc import build_stats, explicit_tables
    from pam_control.pwa_cftoc import DEFLATION, INFLATION
    from pam_tools.build_cftoc import PAPER_REGIONS, SLICE_REFERENCE_M, cftoc_blocks, slice_regions

    params = read_rig_file(CONFIG / "single_pam.yaml")
    print("\n### CFTOC paper experiments (single_pam, N = 3; paper: hardware, sim: this rig)\n")
    print("| scenario | controller | settling 2 % (s) | overshoot (%) | steady-state error (%) | explicit / online "
          "fallback / infeasible steps |")
    print("|---|---|---|---|---|---|")
    for scenario, duration in (("step_0p06", 10.0), ("step_0p08", 10.0), ("step_0p086", 10.0),
                               ("deflation_0p085_0p075", 20.0)):
        for controller in ("cftoc", "cftoc_e11", "zn_pi"):
            run = run_inprocess(params, controller, scenario, duration)
            s = step_segments(run.t_s, run.position[:, 0], run.reference[:, 0], initial=0.0)[-1]
            settle = "not settled" if s.settling_time_2pct_s is None else f"{s.settling_time_2pct_s:.2f}"
            sse = abs(s.steady_state_error_pct)
            r = run.reports.get(controller, {})
            counts = f"{r['explicit']} / {r['outside_domain']} / {r['infeasible']}" if "explicit" in r else "-"
            print(f"| {scenario} | {controller} | {settle} | {s.overshoot_pct:.2f} | {sse:.3f} | {counts} |")
    print("\nPaper (hardware): no overshoot; deflation step steady-state error 0.309 % (E = 6), 0.0221 % (E = 11).")
    for scenario in ("pulse", "sinusoid"):
        for controller in ("cftoc", "cftoc_e11", "zn_pi"):
            run = run_inprocess(params, controller, scenario, 20.0)
            k = run.t_s >= 2.0
            rmse = np.sqrt(np.mean((run.reference[k, 0] - run.position[k, 0]) ** 2)) * 1e3
            print(f"- {scenario}, {controller}: tracking RMSE after 2 s {rmse:.3f} mm")
    print(f"\n| block | E | N | regions inflation / deflation: 5-D table | 2-D slice at x_ref = {SLICE_REFERENCE_M} m "
          "| paper (Fig. 10-11) | build (s) |\n|---|---|---|---|---|---|---|")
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
        print(f"| {name} | {settings.operating_points} | {settings.horizon} | {regions[0]} / {regions[1]} | "
              f"{slices[INFLATION]} / {slices[DEFLATION]} | {paper[0]} / {paper[1]} | {seconds:.0f} |")
    print("\nFig. 9 growth with N: `python -m pam_tools.build_cftoc config/single_pam.yaml --growth`.")


def corant() -> None:
    params = read_rig_file(CONFIG / "ankle.yaml")
    print("\n### CoRAnT paper (ankle; paper: hardware with a patient, sim: this rig with its model patient)\n")
    print("| scenario | controller | RMSE (deg) | max error (deg) | max error after 0.28 s (deg) "
          "| error at 2 s (deg) |")
    print("|---|---|---|---|---|---|")
    for controller in ("ct_pid", "pid_only", "pi"):
        for scenario, duration in (("sinusoid_0p5hz", 10.0), ("sinusoid_1hz", 10.0)):
            run = run_inprocess(params, controller, scenario, duration)
            e = np.degrees(run.reference[:, 0] - run.position[:, 0])[run.t_s >= 2.0]
            print(f"| {scenario} | {controller} | {np.sqrt(np.mean(e ** 2)):.2f} | {np.abs(e).max():.2f} | - | - |")
        for scenario in ("step_plus15", "step_minus15"):
            run = run_inprocess(params, controller, scenario, 3.0)
            after = run.t_s >= 1.0
            t, e = run.t_s[after] - 1.0, np.degrees(np.abs(run.reference[after, 0] - run.position[after, 0]))
            print(f"| {scenario} | {controller} | - | {e.max():.2f} | {e[t >= 0.28].max():.2f} | "
                  f"{e[np.searchsorted(t, 2.0) - 1]:.3f} |")
    print("\nPaper (hardware, CT + PID): RMSE 1.25 deg (0.5 Hz), 1.76 deg (1 Hz); steps: below 0.4 deg after 0.28 s,"
          " 0.057 / 0.114 deg at 2 s.")


def dual_pam() -> None:
    params = read_rig_file(CONFIG / "dual_pam_arm.yaml")
    print("\n### dual-PAM paper (arm; paper: simulation, sim: this re-derived model)\n")
    print("| gains | state | settling 2 % (s) | final | residual peak-to-peak after 8 s |\n|---|---|---|---|---|")
    targets = (0.5266, 0.5255, 0.175, 0.275)
    names = ("theta1 (rad)", "theta2 (rad)", "Lp1 (m)", "Lp2 (m)")
    for controller in ("lqr", "lqr_paper_gains"):
        run = run_inprocess(params, controller, "raise_shoulder", 10.0)
        for i, (name, target) in enumerate(zip(names, targets, strict=True)):
            y = run.position[:, i]
            st = settling_time(run.t_s, y, target, 0.02 * abs(target - y[0]))
            tail = y[run.t_s > 8.0]
            print(f"| {controller} | {name} | {'not settled' if st is None else f'{st:.2f}'} | {y[-1]:.4f} | "
                  f"{tail.max() - tail.min():.2e} |")
    print("\nPaper (simulation): all four states at target within 5 s, no residual vibration.")


def zn() -> None:
    params = read_rig_file(CONFIG / "single_pam_horizontal.yaml")
    print("\n### ZN paper (horizontal PAM; paper: hardware, sim: this rig)\n")
    print("| controller | Kc | Tc (s) | step | settling 2 % (s) | overshoot (%) | steady-state error (um) |")
    print("|---|---|---|---|---|---|---|")
    for controller in ("zn_autotune", "zn_relay", "zn_paper_gains", "zn_pi"):
        run = run_inprocess(params, controller, "tune_then_steps", 85.0)
        report = run.reports.get(controller, {})
        k = run.t_s >= 60.0
        for s in step_segments(run.t_s[k], run.position[k, 0], run.reference[k, 0], initial=run.position[k, 0][0]):
            settle = "not settled" if s.settling_time_2pct_s is None else f"{s.settling_time_2pct_s:.2f}"
            print(f"| {controller} | {report.get('kc', '-')} | {report.get('tc_s', '-')} | {s.target * 1e3:.0f} mm | "
                  f"{settle} | {s.overshoot_pct:.1f} | {s.steady_state_error * 1e6:.0f} |")
    print("\nPaper (hardware): Kc = 0.95, Tc = 7.532 s; PI settles below 5 s, steady-state error within +-600 um.")


def fuzzy_eso() -> None:
    params = read_rig_file(CONFIG / "cylinder_force.yaml")
    print("\n### fuzzy-ESO paper (cylinder; paper: hardware, sim: this rig)\n")
    print("| experiment | controller | force RMSE (N) | force MSE (N^2) | constraint violations z1 / z2 "
          "| min margin z1 / z2 | observer RMS error (bar) |\n|---|---|---|---|---|---|---|")
    for experiment, proposed, disturbance in (("experiment_1", "fuzzy_eso_blf", 0.0),
                                              ("experiment_2", "fuzzy_eso_blf_exp2", 0.3)):
        run_params = copy.deepcopy(params)
        run_params["plant"]["params"]["disturbance_amplitude"] = disturbance
        for controller in (proposed, "pressure_pid"):
            run = run_inprocess(run_params, controller, experiment, 30.0)
            k = run.t_s >= 1.0
            e = run.reference[k, 0] - run.position[k, 0]
            r = run.reports.get(controller, {})
            print(f"| {experiment} | {controller} | {np.sqrt(np.mean(e ** 2)):.3f} | {np.mean(e ** 2):.3f} | "
                  f"{r.get('violations_z1', '-')} / {r.get('violations_z2', '-')} | "
                  f"{r.get('min_margin_z1_bar', '-')} / {r.get('min_margin_z2_bar_s', '-')} | "
                  f"{r.get('observer_rms_error_bar', '-')} |")
    print("\nPaper (hardware): force RMSE 1.3323 N vs 2.8398 N (PID), 1.3052 N vs 3.3680 N; constraints never violated."
          "\nInverse hysteresis model: `python -m pam_tools.identify_hysteresis config/cylinder_force.yaml`.")


if __name__ == "__main__":
    fig6()
    cftoc()
    corant()
    dual_pam()
    zn()
    fuzzy_eso()
