"""Build (or reuse) the explicit PWA CFTOC tables of a rig, check them, count their regions.

    python -m pam_tools.calibrate.build_cftoc config/single_pam.yaml [--growth] [--check 2000]

For every `law: cftoc` block (blocks with the same problem share one table): builds the mpQP
solution of every feasible switching sequence per mode and starting subsystem, caches it (the
node loads it at configure time), and prints per E, N and mode: sequences, regions of the
5-D parameter [x, x', x_ref, P_o, P_prev], redundant rows removed, degenerate active sets,
exploration gaps, and a sampled check against the online solve of the same problem: explicit
== online (largest first-move difference), points outside every region (coverage gaps), points in
several overlapping regions, distinct first-move laws (what merging equal-law regions leaves).
Beside them the regions of the 2-D [x, x'] slice at x_ref = 0.08 m (P_prev = P_o), the
partition the paper's Fig. 10-11 draw, against its 135 / 168 (E = 6, N = 3) and 377 / 528
(E = 11). `--growth` counts the slice for N = 1..5 (the paper's Fig. 9).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from pam_control.design.mpqp import solve_mpqp
from pam_control.design.pwa_cftoc import (
    DEFLATION,
    INFLATION,
    Muscle,
    OnlinePwa,
    PieceTable,
    PwaSettings,
    all_sequences,
    build_subsystems,
    parameter_polytope,
    sample_parameter,
    slice_problem,
    terminal_decrease_margin,
)
from pam_control.laws.cftoc import CftocConfig, build_stats, digest, explicit_tables, pwa_settings
from pam_interfaces.config import ConfigError, load_section
from pam_interfaces.rig import read_rig_file, rig_section

PAPER_REGIONS = {(6, 3): (135, 168), (11, 3): (377, 528)}
SLICE_REFERENCE_M = 0.08


def slice_regions(settings: PwaSettings, x_ref: float = SLICE_REFERENCE_M) -> dict[int, int]:
    """Regions of the [x, x'] partition at a fixed reference, per mode (the paper's 2-D count)."""
    muscle = Muscle(settings)
    counts = {}
    sequences = all_sequences(settings)
    for mode in (INFLATION, DEFLATION):
        subsystems = build_subsystems(settings, mode)
        total = 0
        for j0, sub in enumerate(subsystems):
            feedforward = muscle.feedforward_pa(x_ref, sub.spring) / 1e3
            for _, problem in sequences[(mode, j0)]:
                total += len(solve_mpqp(slice_problem(problem, x_ref, feedforward, feedforward)).regions)
        counts[mode] = total
    return counts


def check(
    settings: PwaSettings, tables: dict[tuple[int, int], PieceTable], samples: int, solver: str, seed: int = 0
) -> dict[int, dict[str, float]]:
    """Per mode: random parameters of the explicit domain solved both ways."""
    online = OnlinePwa(all_sequences(settings), solver)
    rng = np.random.default_rng(seed)
    out = {}
    for mode in (INFLATION, DEFLATION):
        subsystems = build_subsystems(settings, mode)
        feasible = gaps = overlaps = 0
        worst = 0.0
        while feasible < samples:
            j0 = int(rng.integers(len(subsystems)))
            theta = sample_parameter(settings, subsystems, j0, rng)
            if np.any(
                parameter_polytope(settings, subsystems, j0)[0] @ theta
                > parameter_polytope(settings, subsystems, j0)[1]
            ):
                continue  # P_o above P_max: outside the explicit domain by construction
            solved = online.solve(mode, j0, theta)
            if solved is None:
                continue
            feasible += 1
            table = tables[(mode, j0)]
            worst_slack = np.maximum.reduceat(table.a @ theta - table.b, table.starts)
            overlaps += int(np.sum(worst_slack <= 1e-8) > 1)
            explicit = table.first_move(theta)
            if explicit is None:
                gaps += 1
                continue
            worst = max(worst, abs(explicit - solved[0]))
        laws = sum(
            len(np.unique(np.round(np.c_[t.gain, t.offset], 9), axis=0)) for (m, _), t in tables.items() if m == mode
        )
        out[mode] = {
            "feasible": feasible,
            "gaps": gaps,
            "overlapping": overlaps,
            "max_diff_kpa": worst,
            "distinct_laws": laws,
        }
    return out


def cftoc_blocks(params: dict) -> dict[str, tuple[PwaSettings, CftocConfig]]:
    """Distinct problems of the rig's cftoc blocks: {first block name: (settings, config)}."""
    rig = rig_section(params)
    seen: set[str] = set()
    out: dict[str, tuple[PwaSettings, CftocConfig]] = {}
    for name, block in params.get("controllers", {}).items():
        if block.get("law") != "cftoc":
            continue
        config = load_section(CftocConfig, block, f"controllers.{name}")
        settings = pwa_settings(config, rig.limits.pressure_max_pa, rig.limits.pressure_slew_pa_per_s)
        if digest(settings) not in seen:
            seen.add(digest(settings))
            out[name] = (settings, config)
    return out


def build_parser() -> argparse.ArgumentParser:
    """`python -m pam_tools.calibrate.build_cftoc`'s command line (the docs' reference lists it from here)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rig", type=Path, help="the rig file holding the cftoc blocks")
    parser.add_argument("--growth", action="store_true", help="also count the 2-D slice for N = 1..5 (Fig. 9)")
    parser.add_argument("--growth-max-n", type=int, default=5, help="the largest horizon N of --growth")
    parser.add_argument("--check", type=int, default=500, help="random feasible parameters per mode (0: none)")
    parser.add_argument("--block", action="append", help="only these blocks (default: every cftoc block)")
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        params = read_rig_file(args.rig)
        blocks = cftoc_blocks(params)
        unknown = sorted(set(args.block or ()) - set(params.get("controllers", {})))
        if unknown:
            raise ValueError(f"--block {unknown[0]}: no such controller block in {args.rig}")
    except (ConfigError, OSError, ValueError) as error:
        print(f"build_cftoc: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    if args.block:
        blocks = {name: value for name, value in blocks.items() if name in args.block}
    print(
        "| block | E | N | mode | sequences | regions (5-D) | rows removed | degenerate | exploration gaps "
        "| check: feasible / outside every region / in several / max explicit - online (kPa) "
        "| distinct first-move laws | 2-D slice regions | paper (hardware design) | build |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, (settings, config) in blocks.items():
        started = time.perf_counter()

        def progress(text: str, name: str = name) -> None:
            print(f"{name}: {text}", file=sys.stderr, flush=True)

        tables, built = explicit_tables(settings, config.cache_dir, progress)
        elapsed = time.perf_counter() - started
        stats = build_stats(settings, config.cache_dir)
        checked = check(settings, tables, args.check, config.online_solver) if args.check else {}
        slices = slice_regions(settings)
        paper = PAPER_REGIONS.get((settings.operating_points, settings.horizon))
        how = f"built in {elapsed:.0f} s" if built else f"cached ({elapsed * 1e3:.0f} ms to load)"
        for i, mode in enumerate((INFLATION, DEFLATION)):
            st = stats.get(str(mode), {})
            regions = sum(t.regions for (m, _), t in tables.items() if m == mode)
            ck = checked.get(mode)
            ck_text = f"{ck['feasible']} / {ck['gaps']} / {ck['overlapping']} / {ck['max_diff_kpa']:.1e}" if ck else "-"
            laws = ck["distinct_laws"] if ck else "-"
            print(
                f"| {name} | {settings.operating_points} | {settings.horizon} | "
                f"{'inflation' if mode == INFLATION else 'deflation'} | {st.get('sequences', '-')} | {regions} | "
                f"{st.get('removed_rows', '-')} | {st.get('degenerate', '-')} | {st.get('exploration_gaps', '-')} | "
                f"{ck_text} | {laws} | {slices[mode]} | {paper[i] if paper else '-'} | {how} |"
            )
        margins = [terminal_decrease_margin(settings, build_subsystems(settings, m)) for m in (INFLATION, DEFLATION)]
        print(
            f"|  | terminal weight {settings.terminal}: decrease margin inflation / deflation "
            f"{margins[0]:.1e} / {margins[1]:.1e} |"
        )
    if args.growth:
        base = next(iter(blocks.values()))[0]
        print("\n| E | N | 2-D slice regions inflation | deflation | build (s) |\n|---|---|---|---|---|")
        for e in (6, 11):
            for n in range(1, args.growth_max_n + 1):
                started = time.perf_counter()
                counts = slice_regions(replace(base, operating_points=e, horizon=n))
                seconds = time.perf_counter() - started
                print(f"| {e} | {n} | {counts[INFLATION]} | {counts[DEFLATION]} | {seconds:.0f} |", flush=True)


if __name__ == "__main__":
    main()
