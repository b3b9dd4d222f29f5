"""`rig_host`: several nodes of the graph (by role) as one process, on one spinner.

    ros2 run pam_rigs rig_host --roles plant,regulator,reference --ros-args -r __ns:=/pam \\
        --params-file config/single_pam.yaml

The nodes, topics and parameters are the same as with one process per node; only the
process boundary moves. Why one would: the rig side of a deployment (plant I/O, the
safety regulator, the reference) sits on one computer anyway, and in one process their
messages to each other skip the inter-process transport and the context switches of a
2-core machine (measured by `bench/dds_loop.py`, docs/measured.md). Why one would not: a
crash takes all of them down at once, and Python runs their callbacks on one core.
`pam-run --group plant,regulator,reference` starts a run this way.

`--fused` (realtime only): plant and regulator call each other directly instead of exchanging
`state` and `pressure/applied` over DDS (`pam_sim.rig_side_node`); `pam-run --fused`.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from pam_ros.runner import NodeSpec, run_nodes
from pam_sim.rig_side_node import fused_specs, run_fused
from pam_tools.run.executables import NODES

FUSED = ("plant", "regulator")  # the roles `--fused` runs as `pam_sim.rig_side_node`


def node_spec(role: str) -> NodeSpec:
    """The `NODE_SPEC` of the role's own executable module, so both ways run the same node."""
    if role not in NODES:
        raise ValueError(f"--roles: unknown role {role!r} ({', '.join(NODES)})")
    return importlib.import_module(NODES[role][1]).NODE_SPEC


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    own = args[: args.index("--ros-args")] if "--ros-args" in args else args
    parser = argparse.ArgumentParser(prog="rig_host", description=__doc__.split("\n\n")[0])
    parser.add_argument("--roles", required=True, help=f"comma-separated: {', '.join(NODES)}")
    parser.add_argument("--fused", action="store_true", help="plant and regulator wired directly (realtime)")
    parser.add_argument("--plant", choices=("sim", "daq"), default="sim", help="with --fused: plant_sim or plant_daq")
    options = parser.parse_args(own)
    roles = [r for r in options.roles.split(",") if r]
    if options.fused and not {"plant", "regulator"} <= set(roles):
        parser.error("--fused needs plant and regulator in --roles")
    try:
        specs = [node_spec(role) for role in roles if not (options.fused and role in FUSED)]
    except ValueError as err:
        parser.error(str(err))
    if options.fused:
        raise SystemExit(run_fused([*fused_specs(options.plant), *specs], options.plant))
    raise SystemExit(run_nodes(specs))


if __name__ == "__main__":
    main()
