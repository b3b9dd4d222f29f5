"""Unit factors of the contract: the graph carries SI (Pa), the papers, valves and displays speak bar."""

from __future__ import annotations

PA_PER_BAR = 1e5  # the one definition: every module that converts Pa <-> bar imports it
