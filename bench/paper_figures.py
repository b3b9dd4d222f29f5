"""The papers' headline figures beside the simulated rigs' (in-process, deterministic).

    .venv/bin/python bench/paper_figures.py [--paper cftoc|corant|dual_pam|fuzzy_eso|zn ...]

Per paper: one table with the paper's figure and this project's simulated figure side by side,
then the tables the simulated figures come from. The papers' figures are hardware results unless
marked (the dual-PAM paper's are simulation); every "simulated" figure is a run of this project's
rig in the in-process loop (lockstep-equivalent, seeded noise): the same numbers on any machine.
The ZN paper's part is `bench/paper_zn.py`.
"""

from __future__ import annotations

import argparse
import copy
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml

from pam_control.laws import build_law
from pam_control.laws.lqr import closed_loop_poles, printed_model_rank
from pam_interfaces.rig import read_rig_file, rig_section
from pam_loop.inprocess import run_inprocess
from pam_sim.models import build_model
from pam_tools.bags.metrics import StepMetrics, settling_time, step_segments

# bench/ is the script's directory, first on sys.path
from paper_tables import SIDE_BY_SIDE, captured, seconds  # isort: skip

CONFIG = Path(__file__).resolve().parents[1] / "config"


def last_step(run, initial: float = 0.0) -> StepMetrics:
    """Step metrics of a run's last constant-reference segment."""
    return step_segments(run.t_s, run.position[:, 0], run.reference[:, 0], initial=initial)[-1]


def fig6_points() -> list[float]:
    """CFTOC paper Fig. 6: contraction (mm) after 12 s at 3, 0, 6 and again 3 bar, open loop."""
    model = build_model(read_rig_file(CONFIG / "single_pam.yaml")["plant"])
    state, dt, points = model.initial_state(), 1e-3, []
    for pressure in (3e5, 0.0, 6e5, 3e5):
        for _ in range(int(12 / dt)):
            state = model.step(state, np.array([pressure]), dt)
        points.append(state[0] * 1e3)
    return points


def cftoc_steps(params: dict) -> dict[tuple[str, str], StepMetrics]:
    """The paper's inflation steps and deflation step, per controller (E = 6, E = 11, the PI beside)."""
    runs = {}
    for scenario, duration in (
        ("step_0p06", 10.0),
        ("step_0p08", 10.0),
        ("step_0p086", 10.0),
        ("deflation_0p085_0p075", 20.0),
    ):
        for controller in ("cftoc", "cftoc_e11", "pid"):
            runs[scenario, controller] = (run := run_inprocess(params, controller, scenario, duration), last_step(run))
    print("**CFTOC paper experiments, simulated (single_pam, N = 3)**\n")
    print(
        "| scenario | controller | settling 2 % (s) | overshoot (%) | steady-state error (%) | explicit / online "
        "fallback / infeasible steps |\n|---|---|---|---|---|---|"
    )
    for (scenario, controller), (run, s) in runs.items():
        r = run.reports.get(controller, {})
        counts = f"{r['explicit']} / {r['outside_domain']} / {r['infeasible']}" if "explicit" in r else "-"
        print(
            f"| {scenario} | {controller} | {seconds(s.settling_time_2pct_s)} | {s.overshoot_pct:.2f} | "
            f"{abs(s.steady_state_error_pct):.3f} | {counts} |"
        )
    return {key: s for key, (_, s) in runs.items()}


def cftoc_band(params: dict) -> None:
    """`reference_mode_band_m` (shipped) against pure Eq. 19 (band 0): the mode by velocity alone."""
    band = build_law(rig_section(params), params, "cftoc").config.reference_mode_band_m  # the schema's default
    print(
        f"\n**Mode selection: the shipped `reference_mode_band_m` = {band:g} m against pure Eq. 19 "
        "(`reference_mode_band_m: 0`), simulated**\n"
    )
    print(
        "| scenario | controller | mode selection | steady-state error (%) | overshoot (%) | settling 2 % (s) "
        "| final position (mm) | mode at the end |\n|---|---|---|---|---|---|---|---|"
    )
    for scenario, duration in (("deflation_0p085_0p075", 20.0), ("step_0p08", 10.0)):
        for controller in ("cftoc", "cftoc_e11"):
            for label, value in ((f"band {band:g} m (shipped)", band), ("pure Eq. 19 (band 0)", 0.0)):
                run_params = copy.deepcopy(params)
                run_params["controllers"][controller]["reference_mode_band_m"] = value
                run = run_inprocess(run_params, controller, scenario, duration)
                s = last_step(run)
                mode = {"1": "inflation", "-1": "deflation"}.get(run.reports[controller]["mode"], "?")
                print(
                    f"| {scenario} | {controller} | {label} | {abs(s.steady_state_error_pct):.3f} | "
                    f"{s.overshoot_pct:.2f} | {seconds(s.settling_time_2pct_s)} | {run.position[-1, 0] * 1e3:.2f} "
                    f"| {mode} |"
                )


def cftoc_tracking(params: dict) -> None:
    print("\n**CFTOC paper pulse and sinusoid, simulated: tracking RMSE after 2 s (mm)**\n")
    print("| scenario | cftoc | cftoc_e11 | pid |\n|---|---|---|---|")
    for scenario in ("pulse", "sinusoid"):
        cells = []
        for controller in ("cftoc", "cftoc_e11", "pid"):
            run = run_inprocess(params, controller, scenario, 20.0)
            k = run.t_s >= 2.0
            cells.append(f"{np.sqrt(np.mean((run.reference[k, 0] - run.position[k, 0]) ** 2)) * 1e3:.3f}")
        print(f"| {scenario} | {' | '.join(cells)} |")


def cftoc_regions(params: dict) -> tuple[str, str]:
    """Print the regions table; return the E = 6 block's (5-D table, 2-D slice) counts."""
    from pam_control.design.pwa_cftoc import DEFLATION, INFLATION
    from pam_control.laws.cftoc import build_stats, explicit_tables
    from pam_tools.calibrate.build_cftoc import PAPER_REGIONS, SLICE_REFERENCE_M, cftoc_blocks, slice_regions

    print(
        f"\n**Explicit regions, simulated rig's problem** (build: `python -m pam_tools.calibrate.build_cftoc "
        f"config/single_pam.yaml`)\n\n| block | E | N | regions inflation / deflation: 5-D table | 2-D slice at "
        f"x_ref = {SLICE_REFERENCE_M} m | paper (Fig. 10-11) | build (s) |\n|---|---|---|---|---|---|---|"
    )
    found = ("-", "-")
    for name, (settings, config) in cftoc_blocks(params).items():
        if config.solver != "explicit":  # no table here (build_cftoc --block builds it): minutes on 2 cores
            print(f"| {name} | {settings.operating_points} | {settings.horizon} | online | - | - | - |")
            continue
        tables, _ = explicit_tables(settings, config.cache_dir)
        regions = [sum(t.regions for (m, _), t in tables.items() if m == mode) for mode in (INFLATION, DEFLATION)]
        slices = slice_regions(settings)
        paper = PAPER_REGIONS.get((settings.operating_points, settings.horizon), ("-", "-"))
        stats = build_stats(settings, config.cache_dir)
        built_s = sum(stats.get(str(m), {}).get("seconds", float("nan")) for m in (INFLATION, DEFLATION))
        table, cut = f"{regions[0]} / {regions[1]}", f"{slices[INFLATION]} / {slices[DEFLATION]}"
        print(
            f"| {name} | {settings.operating_points} | {settings.horizon} | {table} | {cut} | "
            f"{paper[0]} / {paper[1]} | {built_s:.0f} |"
        )
        if name == "cftoc":
            found = (table, cut)
    return found


def cftoc_details(params: dict) -> tuple[dict[tuple[str, str], StepMetrics], tuple[str, str]]:
    steps = cftoc_steps(params)
    cftoc_band(params)
    cftoc_tracking(params)
    return steps, cftoc_regions(params)


def cftoc() -> None:
    params = read_rig_file(CONFIG / "single_pam.yaml")
    points = fig6_points()
    (steps, (table, cut)), details = captured(cftoc_details, params)
    inflation = ("step_0p06", "step_0p08", "step_0p086")

    def row(controller: str) -> str:
        s = [steps[scenario, controller] for scenario in inflation]
        return (
            f"overshoot {' / '.join(f'{x.overshoot_pct:.2f}' for x in s)} %, settling (2 %) "
            f"{' / '.join(seconds(x.settling_time_2pct_s) for x in s)} s, steady-state error "
            f"{' / '.join(f'{abs(x.steady_state_error_pct):.3f}' for x in s)} %"
        )

    deflation = {
        c: abs(steps["deflation_0p085_0p075", c].steady_state_error_pct) for c in ("cftoc", "cftoc_e11", "pid")
    }
    print("**CFTOC paper (Andrikopoulos et al.): paper hardware beside the simulated `single_pam.yaml`**\n")
    print(SIDE_BY_SIDE)
    print(
        "| Fig. 6 step points b / c / d / e (open loop, 3 / 0 / 6 / 3 bar) | 80.56 / 1.3 / 91.59 / 84.70 mm (hardware) "
        f"| {' / '.join(f'{p:.2f}' for p in points)} mm |"
    )
    print(
        "| inflation steps 0.06 / 0.08 / 0.086 m | no overshoot (hardware) "
        f"| E = 6: {row('cftoc')}; E = 11: {row('cftoc_e11')} |"
    )
    print(
        "| deflation step 0.085 -> 0.075 m, steady-state error | 0.309 % (E = 6), 0.0221 % (E = 11) (hardware) "
        f"| {deflation['cftoc']:.3f} % (E = 6), {deflation['cftoc_e11']:.3f} % (E = 11); the PI beside it "
        f"{deflation['pid']:.3f} % |"
    )
    print(
        "| explicit regions, E = 6, N = 3, inflation / deflation | 135 / 168 (2-D [x, x'] partition) "
        f"| 2-D slice at x_ref = 0.08 m: {cut}; the law's 5-D table (x, x', x_ref, P_o, P_prev): {table} |"
    )
    print(
        "| evaluation time per step | 10 ms (E = 6), 15 ms (E = 11), +34-100 ms at a mode switch, i7 (hardware PC) "
        "| timing, not simulation: `bench/law_step_time.py` (measured figures page) |"
    )
    print(f"\n{details}", end="")


def corant_details(params: dict) -> dict[tuple[str, str], tuple[float, float, float]]:
    """The table of every law on the paper's scenarios; (RMSE, max error from 0.28 s, error at 2 s) in deg."""
    print(
        "| scenario | controller | RMSE (deg) | max error (deg) | max error after 0.28 s (deg) | error at 2 s (deg) |"
    )
    print("|---|---|---|---|---|---|")
    figures: dict[tuple[str, str], tuple[float, float, float]] = {}
    for controller in ("computed_torque_pid", "computed_torque_pid_no_compensation", "pid"):
        for scenario, duration in (("sinusoid_0p5hz", 10.0), ("sinusoid_1hz", 10.0)):
            run = run_inprocess(params, controller, scenario, duration)
            e = np.degrees(run.reference[:, 0] - run.position[:, 0])[run.t_s >= 2.0]
            figures[scenario, controller] = (float(np.sqrt(np.mean(e**2))), 0.0, 0.0)
            print(f"| {scenario} | {controller} | {np.sqrt(np.mean(e**2)):.2f} | {np.abs(e).max():.2f} | - | - |")
        for scenario in ("step_plus15", "step_minus15"):
            run = run_inprocess(params, controller, scenario, 3.0)
            after = run.t_s >= 1.0
            t, e = run.t_s[after] - 1.0, np.degrees(np.abs(run.reference[after, 0] - run.position[after, 0]))
            late, at_2 = float(e[t >= 0.28].max()), float(e[np.searchsorted(t, 2.0) - 1])
            figures[scenario, controller] = (0.0, late, at_2)
            print(f"| {scenario} | {controller} | - | {e.max():.2f} | {late:.2f} | {at_2:.3f} |")
    return figures


def corant() -> None:
    figures, details = captured(corant_details, read_rig_file(CONFIG / "ankle.yaml"))

    def rmse(controller: str) -> str:
        return f"{figures['sinusoid_0p5hz', controller][0]:.2f} / {figures['sinusoid_1hz', controller][0]:.2f} deg"

    plus, minus = figures["step_plus15", "computed_torque_pid"], figures["step_minus15", "computed_torque_pid"]
    print("**CoRAnT paper (Merola et al.): paper hardware (with a patient) beside the simulated `ankle.yaml`**\n")
    print(SIDE_BY_SIDE)
    print(
        "| sinusoid of 20 deg, 0.5 Hz / 1 Hz, RMSE (CT + PID) | 1.25 / 1.76 deg (hardware) | CT + PID "
        f"{rmse('computed_torque_pid')}; without the compensation {rmse('computed_torque_pid_no_compensation')}; "
        f"the PID alone {rmse('pid')} |"
    )
    print(
        "| steps +15 / -15 deg: max error from 0.28 s on; error at 2 s (CT + PID) | below 0.4 deg; 0.114 / 0.057 deg "
        f"(hardware) | {plus[1]:.2f} / {minus[1]:.2f} deg; {plus[2]:.3f} / {minus[2]:.3f} deg |"
    )
    print("\n**Every law on the paper's scenarios, simulated (after 2 s for the sinusoids; steps at 1 s)**\n")
    print(details, end="")


def settling_times(run, targets: tuple[float, ...], band: float) -> list[float | None]:
    """Settling times of th1 / th2 / Lp1 / Lp2 into `band` of each state's move."""
    return [
        settling_time(run.t_s, run.position[:, i], target, band * abs(target - run.position[0, i]))
        for i, target in enumerate(targets)
    ]


def dual_pam_details() -> dict[tuple[str, str], tuple[list[float | None], str]]:
    """The table; per (rig, controller): the 2 % settling times and the residual peak-to-peak."""
    print(
        "| rig | gains (Eq. 29 reading) | slowest closed-loop pole (1/s) | settling 2 % th1 / th2 / Lp1 / Lp2 (s) "
        "| settling 5 % (s) | residual peak-to-peak after 8 s (rad) | max pressure (bar) |"
    )
    print("|---|---|---|---|---|---|---|")
    targets = (0.5266, 0.5255, 0.175, 0.275)
    found = {}
    for rig in ("dual_pam_arm", "dual_pam_arm_paper"):
        params = read_rig_file(CONFIG / f"{rig}.yaml")
        for controller in ("lqr", "lqr_paper_gains", "lqr_paper_gains_force"):
            law = build_law(rig_section(params), params, controller)
            run = run_inprocess(params, controller, "raise_shoulder", 10.0)
            times = {band: settling_times(run, targets, band) for band in (0.02, 0.05)}
            cells = [" / ".join("-" if t is None else f"{t:.2f}" for t in times[band]) for band in (0.02, 0.05)]
            tail = run.position[run.t_s > 8.0, :2]
            stable = np.all(np.isfinite(run.position)) and np.abs(run.position[:, :2]).max() < 3.0
            ptp = f"{np.ptp(tail, axis=0).max():.1e} rad" if stable else "diverges"
            found[rig, controller] = (times[0.02], ptp)
            reading = "designed" if controller == "lqr" else law.config.paper_reading
            print(
                f"| {rig} | {controller} ({reading}) | {closed_loop_poles(law).real.max():.3f} | {cells[0]} | "
                f"{cells[1]} | {ptp} | {run.applied_pa.max() / 1e5:.2f} |"
            )
    model = build_law(rig_section(params), params, "lqr").model
    print(
        f"\nPrinted Eq. 26-28: controllability rank {printed_model_rank(model.params, 0.0)} of 8 with f2 = 0, "
        f"{printed_model_rank(model.params, model.params.muscle_lower.f1)} with f3 (slowest pole: linearised at "
        "the target, no sampling, no regulator)."
    )
    return found


def dual_pam() -> None:
    found, details = captured(dual_pam_details)

    def settled(rig: str, controller: str) -> str:
        times, ptp = found[rig, controller]
        if any(t is None for t in times):
            return f"not all within 2 % in 10 s (residual {ptp})"
        return f"all within 2 % in {min(times):.1f}-{max(times):.1f} s (residual after 8 s {ptp})"  # type: ignore[type-var]

    print("**dual-PAM paper (Liang et al.): the paper's simulation beside this project's re-derived arm**\n")
    print(SIDE_BY_SIDE)
    print(
        "| all four states at the target (0.5266 rad, 0.5255 rad, 0.175 m, 0.275 m) | within 5 s, no residual "
        "vibration (the paper's own simulation) | at the paper's conditions (`dual_pam_arm_paper.yaml`), Eq. 32 read "
        f"in bar: {settled('dual_pam_arm_paper', 'lqr_paper_gains')}; Eq. 32 as printed (force / lambda): "
        f"{settled('dual_pam_arm_paper', 'lqr_paper_gains_force')}. The realistic rig (`dual_pam_arm.yaml`), "
        f"LQR designed on it: {settled('dual_pam_arm', 'lqr')}; Eq. 32 in bar there: "
        f"{settled('dual_pam_arm', 'lqr_paper_gains')} |"
    )
    print("\n**Every gain reading on both arms, simulated (`raise_shoulder`, 10 s)**\n")
    print(details, end="")


def fuzzy_eso_details(params: dict) -> tuple[dict[str, float], int]:
    """The table; force RMSE per (experiment, proposed law or PID) and the constraint violations."""
    print(
        "| experiment | controller | force RMSE (N) | mean error (N) | constraint violations z1 / z2 "
        "| min margin z1 (bar) / z2 (bar/s) | observer RMS error (bar) |\n|---|---|---|---|---|---|---|"
    )
    rmse: dict[str, float] = {}
    violations = 0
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
            rmse[f"{experiment} {'proposed' if controller == proposed else 'pid'}"] = float(np.sqrt(np.mean(e**2)))
            violations += sum(int(r.get(f"violations_{z}", 0)) for z in ("z1", "z2"))
            print(
                f"| {experiment} | {controller} | {np.sqrt(np.mean(e**2)):.3f} | {np.mean(e):+.3f} | "
                f"{r.get('violations_z1', '-')} / {r.get('violations_z2', '-')} | "
                f"{r.get('min_margin_z1_bar', '-')} / {r.get('min_margin_z2_bar_s', '-')} | "
                f"{r.get('observer_rms_error_bar', '-')} |"
            )
    return rmse, violations


def fuzzy_eso() -> None:
    (rmse, violations), details = captured(fuzzy_eso_details, read_rig_file(CONFIG / "cylinder_force.yaml"))
    identified = yaml.safe_load((CONFIG / "cylinder_force_hysteresis.yaml").read_text())["identification"]
    print("**fuzzy-ESO paper (Liu et al.): paper hardware beside the simulated `cylinder_force.yaml`**\n")
    print(SIDE_BY_SIDE)
    print(
        "| force RMSE, fuzzy ESO + BLF against PID: Exp. 1; Exp. 2 | 1.3323 vs 2.8398 N; 1.3052 vs 3.3680 N "
        f"(hardware) | {rmse['experiment_1 proposed']:.2f} vs {rmse['experiment_1 pid']:.2f} N; "
        f"{rmse['experiment_2 proposed']:.2f} vs {rmse['experiment_2 pid']:.2f} N (pressure PID) |"
    )
    print(
        f"| state constraints z1, z2 | never violated (hardware) | {violations} violations in both experiments "
        "(margins below) |"
    )
    print(
        "| inverse hysteresis model RMSE (Table 1): direct model against the Eq. 44 model | 0.0217 vs 0.0859 bar "
        f"(hardware) | {identified['rmse_bar']:.4f} vs {identified['comparison_model_rmse_bar']:.4f} bar on the "
        "simulated Eq. 43 excitation (the record in `config/cylinder_force_hysteresis.yaml`, written by "
        "`python -m pam_tools.calibrate.hysteresis config/cylinder_force.yaml`) |"
    )
    print("| pressure RMSE | 0.0194 bar (hardware) | not computed here |")
    print("\n**Both experiments, simulated (30 s, after 1 s)**\n")
    print(details, end="")


def zn() -> None:
    import paper_zn

    paper_zn.zn()


PAPERS: dict[str, Callable[[], None]] = {
    "cftoc": cftoc,
    "corant": corant,
    "dual_pam": dual_pam,
    "fuzzy_eso": fuzzy_eso,
    "zn": zn,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--paper", action="append", choices=tuple(PAPERS), help="one paper (repeatable); default all")
    args = parser.parse_args()
    for i, name in enumerate(args.paper or PAPERS):
        print("" if i == 0 else "\n", end="")
        PAPERS[name]()


if __name__ == "__main__":
    main()
