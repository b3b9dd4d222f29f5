"""Figures of the shipped explicit CFTOC against its online solve and the PWA model, printed per mode.

    .venv/bin/python bench/cftoc_review.py [--samples 2000] [--block cftoc]

Parameters are drawn uniformly over each (mode, j0) parameter box (any P_prev, not only near
P_o as `build_cftoc --check` draws them); those with a feasible sequence are solved online and
explicitly (first move compared), and the online optimum of the chosen sequence is run on the
PWA model: guard of every predicted step (CFTOC paper Eq. 16), |dP|, 0-6 bar and slew. Also the
terminal decrease margin min_j lambda_min(W - T_j(W)) / lambda_max(W) and the largest gap between
Eq. 5's P_o and the PWA subsystem's own steady pressure at x_ref. Needs the cached table
(`python -m pam_tools.calibrate.build_cftoc config/single_pam.yaml --block cftoc`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pam_control.design.pwa_cftoc import (
    DEFLATION,
    INFLATION,
    Muscle,
    OnlinePwa,
    all_sequences,
    build_subsystems,
    parameter_polytope,
    subsystem_of,
    terminal_decrease_margin,
)
from pam_control.laws.cftoc import cache_path, explicit_tables
from pam_interfaces.rig import read_rig_file
from pam_tools.calibrate.build_cftoc import cftoc_blocks

CONFIG = Path(__file__).resolve().parents[1] / "config"


def feedforward_gap_kpa(settings, subsystems) -> float:
    """max over x_ref of |P_eq of x_ref's subsystem - P_o (Eq. 5)|: [x_ref, 0] is no equilibrium by this much."""
    muscle, worst = Muscle(settings), 0.0
    for x_ref in np.linspace(subsystems[0].x_low + 1e-6, subsystems[-1].x_high - 1e-6, 2000):
        sub = subsystems[subsystem_of(subsystems, x_ref)]
        ratio = 1.0 - sub.x_op / settings.nominal_length_m
        q = sub.spring + sub.p_op_pa * muscle.area * 2.0 * muscle.a / settings.nominal_length_m * ratio  # Eq. 9
        p_eq = sub.p_op_pa + q * (x_ref - sub.x_op) / (muscle.area * muscle.shape(sub.x_op))
        worst = max(worst, abs(p_eq - muscle.feedforward_pa(x_ref, sub.spring)) / 1e3)
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=2000, help="feasible parameters per mode")
    parser.add_argument("--block", default="cftoc")
    args = parser.parse_args()
    settings, config = cftoc_blocks(read_rig_file(CONFIG / "single_pam.yaml"))[args.block]
    if not cache_path(settings, config.cache_dir).exists():
        raise SystemExit(
            f"cftoc_review: no cached table for block {args.block}: run pam_tools.calibrate.build_cftoc first"
        )
    tables, _ = explicit_tables(settings, config.cache_dir)
    sequences = all_sequences(settings)
    online = OnlinePwa(sequences, config.online_solver)
    rng = np.random.default_rng(12345)
    slew = settings.slew_kpa_per_s * settings.sample_time_s
    print(
        "| mode | feasible / drawn | outside every region | max explicit - online (kPa) | worst guard excess (m) "
        "| worst input-constraint excess (kPa) | terminal margin | P_o vs PWA steady pressure (kPa) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for mode in (INFLATION, DEFLATION):
        subs = build_subsystems(settings, mode)
        feasible = drawn = outside = 0
        worst_diff, worst_guard, worst_input = 0.0, -np.inf, -np.inf
        while feasible < args.samples:
            drawn += 1
            j0 = int(rng.integers(len(subs)))
            box = parameter_polytope(settings, subs, j0)[1]
            theta = rng.uniform(-box[5:], box[:5])
            solved = online.solve(mode, j0, theta)
            if solved is None:
                continue
            feasible += 1
            explicit = tables[(mode, j0)].first_move(theta)
            if explicit is None:
                outside += 1
            else:
                worst_diff = max(worst_diff, abs(explicit - solved[0]))
            index = [seq for seq, _ in sequences[(mode, j0)]].index(solved[1])
            p, solver = sequences[(mode, j0)][index][1], online.solvers[(mode, j0)][index]
            u = np.asarray(solver(h=p.h, g=p.f @ theta + p.c, a=p.g, lba=-np.inf, uba=p.w + p.s @ theta)["x"]).ravel()
            s, previous = theta[:2].copy(), theta[4]
            for k, j in enumerate(solved[1]):
                worst_guard = max(worst_guard, subs[j].x_low - s[0], s[0] - subs[j].x_high)
                pressure = theta[3] + u[k]
                worst_input = max(
                    worst_input,
                    abs(u[k]) - settings.input_bound_kpa,
                    -pressure,
                    pressure - settings.pressure_max_kpa,
                    abs(pressure - previous) - slew,
                )
                s, previous = subs[j].step(s, pressure), pressure
        print(
            f"| {'inflation' if mode == INFLATION else 'deflation'} | {feasible} / {drawn} | {outside} | "
            f"{worst_diff:.1e} | {worst_guard:.1e} | {worst_input:.1e} | "
            f"{terminal_decrease_margin(settings, subs):.1e} | {feedforward_gap_kpa(settings, subs):.1f} |"
        )


if __name__ == "__main__":
    main()
