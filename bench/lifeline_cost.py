"""The cost of `Lifeline.beat()` (what the loop pays per tick for the guard), median and p99.

Each sample times one beat with perf_counter_ns; the timer's own cost (an empty sample) is
printed beside it and not subtracted.

    .venv/bin/python bench/lifeline_cost.py --beats 200000 --outputs 2
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from pam_loop.lifeline import Lifeline


def percentiles(samples: list[int]) -> tuple[float, float, float]:
    samples.sort()
    n = len(samples)
    return samples[n // 2] * 1e-3, samples[int(n * 0.99)] * 1e-3, samples[-1] * 1e-3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--beats", type=int, default=200_000)
    parser.add_argument("--outputs", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(dir="/dev/shm") as tmp:
        lifeline = Lifeline.create(Path(tmp) / "bench.lifeline", args.outputs, [0.0] * args.outputs, 0.002)
        values = [0.1 * (i + 1) for i in range(args.outputs)]
        clock = time.perf_counter_ns
        beats, empty = [], []
        for _ in range(args.beats):
            t0 = clock()
            lifeline.beat(values)
            t1 = clock()
            t2 = clock()
            beats.append(t1 - t0)
            empty.append(t2 - t1)
        lifeline.close()
    beat, timer = percentiles(beats), percentiles(empty)
    print(
        f"beat() with {args.outputs} outputs, {args.beats} beats: "
        f"median {beat[0]:.2f} us, p99 {beat[1]:.2f} us, max {beat[2]:.1f} us"
    )
    print(f"  the timer alone: median {timer[0]:.2f} us, p99 {timer[1]:.2f} us")


if __name__ == "__main__":
    main()
