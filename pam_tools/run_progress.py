"""What `pam-run` shows while and after it runs: the progress line and the summary.

`Progress` reads /clock on a terminal (simulated seconds of the total, real-time factor);
`summarise` reads the bag back, writes metrics.json/.md and plot.png and prints the table.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pam_interfaces import topics
from pam_interfaces.rig import RigConfig


class Progress:
    """Simulated time of the total and real-time factor, read from /clock, on a terminal."""

    def __init__(self, env: Mapping[str, str], total_s: float, enabled: bool) -> None:
        self.total_s = total_s
        self.enabled = enabled
        self.sim_s = 0.0
        self.started = time.monotonic()
        self._node = None
        if enabled:
            os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
            import rclpy
            from rclpy.qos import QoSProfile, ReliabilityPolicy
            from rosgraph_msgs.msg import Clock

            rclpy.init(args=[])
            self._rclpy = rclpy
            self._node = rclpy.create_node("pam_run_progress")
            self._node.create_subscription(
                Clock, topics.CLOCK, self._on_clock, QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
            )

    def _on_clock(self, msg: Any) -> None:
        self.sim_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def poll(self) -> None:
        if self._node is None:
            return
        self._rclpy.spin_once(self._node, timeout_sec=0.0)
        wall = time.monotonic() - self.started
        rtf = self.sim_s / wall if wall > 0 else 0.0
        sys.stderr.write(f"\r  sim {self.sim_s:7.2f} / {self.total_s:.2f} s   real-time factor {rtf:6.2f}x ")
        sys.stderr.flush()

    def close(self) -> None:
        if self._node is not None:
            sys.stderr.write("\n")
            self._node.destroy_node()
            self._rclpy.shutdown()


def summarise(
    bag_dir: Path, out: Path, rig: RigConfig, controller: str, scenario: str, wall_s: float, quiet: bool
) -> int:
    from pam_tools.bag import iter_counts
    from pam_tools.runs import load_run, run_metrics, write_report

    run = load_run(bag_dir, rig.namespace)
    metrics: dict[str, Any] = run_metrics(run)
    counts = dict(iter_counts(bag_dir))
    metrics["run"] = {
        "rig": rig.name,
        "controller": controller,
        "scenario": scenario,
        "wall_time_s": wall_s,
        "sim_time_s": float(run.t_s[-1]),
        "real_time_factor": float(run.t_s[-1]) / wall_s,
        "message_counts": counts,
    }
    title = f"{rig.name} / {controller} / {scenario}"
    files = write_report(run, metrics, out, title)
    if not quiet:
        track = metrics["tracking"]
        steps = metrics["steps"]
        settle = [s["settling_time_2pct_s"] for s in steps]
        print(
            f"\n{title}: {len(run.t_s)} ticks, {sum(counts.values())} messages recorded, "
            f"{wall_s:.1f} s wall ({metrics['run']['real_time_factor']:.2f}x real time)"
        )
        print(f"  RMSE {track['rmse']:.4g}   max error {track['max_abs_error']:.4g}   ({run.output_name}, SI units)")
        if steps:
            print(
                "  settling 2 % (s): "
                + ", ".join("not settled" if s is None else f"{s:.2f}" for s in settle)
                + "   overshoot (%): "
                + ", ".join(f"{s['overshoot_pct']:.1f}" for s in steps)
            )
        print(f"  bag: {bag_dir}   report: {', '.join(str(f) for f in files)}")
    return 0
