"""Control-law protocol and the registry that finds laws by name (entry points).

A law is a plain object: measurement and reference in, chamber pressures (Pa) out.
Adding a law = one module + one YAML block + one `pam_rigs.control_laws` entry point + its
executable of the same name (`pam_tools.run.executables.CONTROLLERS`, `controller_node.main_<law>`);
the block is named `<law>` or `<law>_<variant>` (`pam_interfaces.rig.check_controller_names`).

How a model-based law gets its model (one way, issue 18): from its own `controllers.<name>`
block, never from the rig's `plant` section.
- Parameters: in the block, in SI with units in the names, as the law's config dataclass
  declares them: `cftoc` (muscle geometry, identified S and D tables of the PWA model),
  `computed_torque_pid` (Table 1 joint model), `fuzzy_eso_blf` (identified inverse
  hysteresis, valve model), `lqr` (`model`: the arm in the `dual_pam_arm` parameter schema).
- Equations: the law's own module, or `pam_sim.models` when the design model is one of the
  plant models (`lqr` builds `pam_sim.models.dual_pam_arm.DualPamArmModel` from its `model`),
  imported inside `build()`: one implementation of each physics, no rclpy either way.
- Built once, at configure time, in `build()`; never re-read in the loop.
Why: `plant` is the simulator's truth. A controller knows what was identified on the rig
(`pam-identify`, the papers' tables), not the truth: on hardware `plant` only describes the
simulated twin, and a campaign that perturbs `plant.params` must test the law against a plant
it was not designed on (before, `lqr` re-designed K on each perturbed arm). When the block's
model equals `plant.params` (the shipped rig files), the law is the same to the last bit.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Protocol

import numpy as np

from pam_interfaces.config import ConfigError
from pam_interfaces.rig import RigConfig
from pam_interfaces.signals import Measurement, Reference

ENTRY_POINT_GROUP = "pam_rigs.control_laws"

# Laws whose block repeats the plant's muscle geometry and must equal plant.params unless the block says
# `model_mismatch: true` (a law designed on another muscle on purpose).
CHECKS_NOMINAL_MODEL = frozenset({"cftoc"})


class ControlLaw(Protocol):
    """A discrete-time control law run once per control period."""

    def reset(self, measurement: Measurement, applied_pa: np.ndarray) -> None:
        """Start bumpless: the next command continues from `applied_pa` at `measurement`."""
        ...

    def compute(self, t_s: float, measurement: Measurement, reference: Reference) -> np.ndarray:
        """Chamber pressure setpoints [Pa] for this period."""
        ...


class LawFactory(Protocol):
    """Builds a law from its YAML block (its model included, see above); `parameters` is the whole rig
    parameter mapping, for what a law may need beyond its block (no shipped law reads it)."""

    def __call__(
        self, rig: RigConfig, block: Mapping[str, Any], prefix: str, parameters: Mapping[str, Any]
    ) -> ControlLaw: ...


@functools.cache  # scanning the installed distributions costs 40-300 ms; once per process
def law_entry_points() -> dict[str, EntryPoint]:
    """Law name -> its entry point, not loaded (loading imports the law's module and what it needs:
    the CFTOC law alone brings casadi and scipy.signal, seconds of a process's start-up)."""
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


@functools.cache
def load_law(name: str) -> LawFactory:
    """The factory of law `name` (KeyError if no entry point has that name); its module imported once."""
    factory: LawFactory = law_entry_points()[name].load()
    return factory


def available_laws() -> dict[str, LawFactory]:
    """Law name -> factory, every installed law loaded."""
    return {name: load_law(name) for name in law_entry_points()}


def build_law(rig: RigConfig, parameters: Mapping[str, Any], controller: str) -> ControlLaw:
    """The law of `controllers.<controller>` in a rig parameter mapping, validated; only that law's
    module is imported."""
    from pam_interfaces.rig import named_block

    block = named_block(parameters, "controllers", controller)
    prefix = f"controllers.{controller}"
    law = block.get("law")
    known = law_entry_points()
    if law not in known:
        raise ConfigError(f"{prefix}.law", f"unknown law {law!r} (known: {', '.join(sorted(known))})")
    return load_law(str(law))(rig, block, prefix, parameters)


def allow_model_mismatch(parameters: dict[str, Any]) -> None:
    """`model_mismatch: true` in every controller block of a CHECKS_NOMINAL_MODEL law, in place: for runs
    whose plant.params are changed on purpose while the laws keep their design (a campaign's perturbations)."""
    blocks = parameters.get("controllers")
    if not isinstance(blocks, dict):
        return
    for block in blocks.values():
        if isinstance(block, dict) and block.get("law") in CHECKS_NOMINAL_MODEL:
            block["model_mismatch"] = True
