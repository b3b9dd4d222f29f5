"""Build (or reuse) the explicit CFTOC tables of a rig, and count their regions.

    python -m pam_tools.build_cftoc config/single_pam.yaml [--growth]

For every `law: cftoc` block: builds the mpQP solution per mode and PWA region, caches it
(the node loads it at configure time), and prints the number of regions per E, N and mode
beside the paper's 135 / 168 (E = 6, N = 3) and 377 / 528 (E = 11). `--growth` also counts
N = 1..5 (the paper's Fig. 9).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from pam_control.laws.cftoc import (
    DEFLATION,
    INFLATION,
    CftocConfig,
    build_subsystems,
    explicit_tables,
    qp_matrices,
    theta_box,
)
from pam_control.mpqp import solve_mpqp
from pam_interfaces.config import load_section
from pam_interfaces.rig import read_rig_file

PAPER_REGIONS = {(6, 3): (135, 168), (11, 3): (377, 528)}


def region_counts(config: CftocConfig) -> dict[int, int]:
    counts = {}
    for mode in (INFLATION, DEFLATION):
        counts[mode] = sum(len(solve_mpqp(*qp_matrices(config, sub), theta_box(config)).regions)
                           for sub in build_subsystems(config, mode))
    return counts


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rig", type=Path)
    parser.add_argument("--growth", action="store_true", help="also count regions for N = 1..5")
    args = parser.parse_args(argv)
    params = read_rig_file(args.rig)
    print("| block | E | N | regions inflation | regions deflation | paper (hardware design) | build |")
    print("|---|---|---|---|---|---|---|")
    for name, block in params.get("controllers", {}).items():
        if block.get("law") != "cftoc":
            continue
        config = load_section(CftocConfig, block, f"controllers.{name}")
        started = time.perf_counter()
        tables, built = explicit_tables(config)
        elapsed = time.perf_counter() - started
        counts = [sum(len(s.regions) for s in tables[m]) for m in (INFLATION, DEFLATION)]
        paper = PAPER_REGIONS.get((config.operating_points, config.horizon))
        paper_text = f"{paper[0]} / {paper[1]}" if paper else "-"
        how = f"built in {elapsed:.1f} s" if built else f"cached ({elapsed * 1e3:.0f} ms to load)"
        print(f"| {name} | {config.operating_points} | {config.horizon} | {counts[0]} | {counts[1]} | {paper_text} "
              f"| {how} |")
    if args.growth:
        base = next(load_section(CftocConfig, b, "growth") for b in params["controllers"].values()
                    if b.get("law") == "cftoc")
        print("\n| E | N | regions inflation | regions deflation |\n|---|---|---|---|")
        for e in (6, 11):
            for n in range(1, 6):
                counts = region_counts(replace(base, operating_points=e, horizon=n))
                print(f"| {e} | {n} | {counts[INFLATION]} | {counts[DEFLATION]} |")


if __name__ == "__main__":
    main()
