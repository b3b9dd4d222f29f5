"""Controller tick synchroniser cost, in-process: microseconds per lockstep tick (4 messages fed).

    .venv/bin/python bench/tick_sync_cost.py [--ticks 2000] [--repeat 100]

`LockstepSync` (pam_control.tick_sync) beside the dict matching it replaced (kept verbatim in
logic as the test oracle, test/pam_control/test_tick_sync.py). Best of `--repeat` runs, each
over `--ticks` ticks fed in order; pure Python, no DDS. Prints a Markdown table. Figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import functools
import platform
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pam_control.tick_sync import LockstepSync
from test.pam_control.test_tick_sync import PERIOD_NS, DictMatching, tick_messages


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=100)
    args = parser.parse_args()
    stream = [m for k in range(args.ticks) for m in tick_messages(k)]

    def run(policy: type) -> None:
        sync = policy(PERIOD_NS)
        for kind, stamp, msg in stream:
            sync.add(kind, stamp, msg)

    print(f"{platform.processor() or platform.machine()}, Python {platform.python_version()}\n")
    print(f"| policy | us per tick (4 messages), best of {args.repeat} runs of {args.ticks} ticks |\n|---|---|")
    for policy, label in ((DictMatching, "dict matching (the test oracle)"), (LockstepSync, "`LockstepSync`")):
        best = min(timeit.repeat(functools.partial(run, policy), number=1, repeat=args.repeat))
        print(f"| {label} | {best / args.ticks * 1e6:.2f} |")


if __name__ == "__main__":
    main()
