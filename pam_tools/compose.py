"""`rig_host`: several nodes of the graph (by role) as one process, on one spinner.

    ros2 run pam_rigs rig_host --roles plant,regulator,reference --ros-args -r __ns:=/pam \\
        --params-file config/single_pam.yaml

The nodes, topics and parameters are the same as with one process per node; only the
process boundary moves. Why one would: the rig side of a deployment (plant I/O, the
safety regulator, the reference) sits on one computer anyway, and in one process their
messages to each other skip the inter-process transport and the context switches of a
2-core machine (measured in `bench/dds_loop.py`, README "Speed"). Why one would not: a
crash takes all of them down at once, and Python runs their callbacks on one core.
`pam-run --group plant,regulator,reference` starts a run this way.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from pam_ros.runner import NodeSpec, run_nodes
from pam_tools.executables import NODES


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
    options = parser.parse_args(own)
    roles = [r for r in options.roles.split(",") if r]
    try:
        specs = [node_spec(role) for role in roles]
    except ValueError as err:
        parser.error(str(err))
    raise SystemExit(run_nodes(specs))


if __name__ == "__main__":
    main()
