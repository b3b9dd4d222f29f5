"""`Timing.lockstep` says the mode the rig runs in."""

from __future__ import annotations

import copy

from pam_interfaces.rig import rig_section


def test_lockstep_property_follows_the_mode(single_pam_params: dict) -> None:
    assert rig_section(single_pam_params).timing.lockstep is True
    realtime = copy.deepcopy(single_pam_params)
    realtime["rig"]["timing"]["mode"] = "realtime"
    assert rig_section(realtime).timing.lockstep is False
