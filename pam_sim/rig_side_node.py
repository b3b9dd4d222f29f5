"""`rig_side`: plant and regulator fused in one process for realtime, one hop fewer each way.

    ros2 run pam_rigs rig_side [--plant daq] --ros-args -r __ns:=/pam --params-file config/single_pam.yaml \\
        --params-file run.yaml -p rig.timing.mode:=realtime

(in place of `plant_sim` and `regulator`; `pam-run --fused` starts a run this way, with the
reference in the same process). The two nodes are the usual `PlantNode` (`/pam/plant_sim`) and
`RegulatorNode` (`/pam/regulator`) with the same parameters, services, /diagnostics keys and
topics, except the edge between them, which is a direct call instead of a DDS delivery: each
pressure the regulator publishes on `pressure/applied` (the same message, for the recorder and
the controllers) is handed to `PlantNode.take_applied` (clamped to the limits and applied at the
plant's next tick; the plant has no `pressure/applied` subscription). The other edge, `state` to
the regulator, exists in lockstep only (`topics.GRAPH`): a realtime regulator runs on the wall
clock, its watchdog and /diagnostics on its own timers, so it gets no states here either.

So the critical path of a period, plant --state--> controller --setpoint--> regulator --applied-->
plant, has two DDS deliveries instead of three, and the plant takes and deserialises none of the
regulator's messages. Safety is unchanged: the regulator (`pam_control.regulator.PressureRegulator`)
is still the one place of every limit and its watchdog still runs on its own timer (every half
period); the plant still clamps, still watches its input stream and still checks every 0.2 s
who publishes `pressure/applied` (anyone but `/pam/regulator`: safe pressure, exit 3). A stray
publisher there cannot move the plant at all, as the plant does not listen to the topic.

The price: one process. A crash or a stall of it (the GIL, a GC pause) takes plant and regulator
together. On `plant_sim` that ends the simulation. On a real DAQ the plant's own stale watch dies
with the regulator, so what the valves do is what the DAQ does when its writer dies: SIGINT,
SIGTERM and Python exceptions still write the safe outputs on the way out (`plant_daq`'s close; `--plant daq`),
but after a SIGKILL or a segfault an NI analog output holds its last value until the device is
reset (the regulators stay at the last applied pressure); with separate processes the surviving
plant goes safe on its 2nd period without a command. Realtime only: in lockstep the direct call
would advance the plant inside the regulator's callback and, with the controller dead, free-run
the rest of the run in one callback (no setpoint, service or e-stop served meanwhile).
"""

from __future__ import annotations

import argparse
import sys

from pam_control.regulator_node import NODE_SPEC as REGULATOR_SPEC
from pam_control.regulator_node import RegulatorNode
from pam_interfaces.config import ConfigError
from pam_ros.runner import NodeSpec, run_nodes
from pam_sim.plant_node import NODE_SPEC as PLANT_SPEC
from pam_sim.plant_node import PlantNode


def fused_specs(plant_kind: str = "sim") -> list[NodeSpec]:
    """The regulator and the plant (`sim`: plant_sim, `daq`: plant_daq) as two nodes of this process,
    wired to each other directly."""
    made: list[RegulatorNode] = []

    def make_regulator() -> RegulatorNode:
        regulator = RegulatorNode(plant_direct=True)
        if regulator.lockstep:
            raise ConfigError(
                "rig.timing.mode",
                "rig_side (plant and regulator fused) runs in realtime only; lockstep: separate processes or --group",
            )
        made.append(regulator)
        return regulator

    def make_plant() -> PlantNode:
        if plant_kind == "daq":
            from pam_hw.daq_node import DaqSource  # pam_hw imports this package: not at module level

            plant = PlantNode("plant_daq", DaqSource, applied_direct=True)
        else:
            plant = PlantNode(applied_direct=True)
        made[-1].applied_listener = plant.take_applied
        return plant

    return [
        NodeSpec(make_regulator, close=REGULATOR_SPEC.close),
        NodeSpec(make_plant, PLANT_SPEC.finished, PLANT_SPEC.close),
    ]


def run_fused(specs: list[NodeSpec], plant_kind: str) -> int:
    """Run the fused pair (and any other nodes in `specs`); a DAQ's start-up faults as `plant_daq` reports them."""
    if plant_kind != "daq":
        return run_nodes(specs)
    from pam_hw.daq_node import daq_exit_code

    return daq_exit_code(lambda: run_nodes(specs))


def plant_option(args: list[str]) -> str:
    """`--plant sim|daq` among the arguments before `--ros-args` (default sim)."""
    parser = argparse.ArgumentParser(prog="rig_side", description=__doc__.split("\n\n")[0])
    parser.add_argument("--plant", choices=("sim", "daq"), default="sim")
    return str(parser.parse_args(args).plant)


def main() -> None:
    own = sys.argv[1 : sys.argv.index("--ros-args")] if "--ros-args" in sys.argv else sys.argv[1:]
    kind = plant_option(own)
    raise SystemExit(run_fused(fused_specs(kind), kind))


if __name__ == "__main__":
    main()
