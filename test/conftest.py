"""Shared fixtures: rig files, and an isolated ROS domain per test that starts a graph."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from pam_interfaces.rig import read_rig_file

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"

_next_domain = [0]


@pytest.fixture
def single_pam_params() -> dict:
    return read_rig_file(CONFIG / "single_pam.yaml")


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    """A ROS_DOMAIN_ID of its own for this test (per xdist worker and per process), localhost only."""
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0)
    _next_domain[0] += 1
    domain = 1 + (os.getpid() * 7 + worker * 13 + _next_domain[0]) % 100
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain
