"""Shared fixtures: rig files, and an isolated ROS domain per test that starts a graph."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from pam_interfaces.rig import read_rig_file

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"

_next_domain = [0]


def domain_range() -> tuple[int, int]:
    """Domains this test session may use: `PAM_TEST_DOMAINS=low-high` (default 1-100), so that
    test sessions started side by side on one machine (e.g. in two work trees) never share one."""
    text = os.environ.get("PAM_TEST_DOMAINS", "1-100")
    try:
        low, high = (int(part) for part in text.split("-"))
    except ValueError:
        raise pytest.UsageError(f"PAM_TEST_DOMAINS={text!r}: expected low-high, e.g. 10-29") from None
    # Fast DDS's UDP ports are 7400 + 250 x domain, plus 2 per participant: domains 0-101 lie below Linux's
    # default ephemeral ports (32768-60999, which any socket may hold), 215-232 above them
    if not (0 <= low <= high <= 101 or 215 <= low <= high <= 232):
        raise pytest.UsageError(f"PAM_TEST_DOMAINS={text!r}: need low-high inside 0-101 or 215-232")
    return low, high


def module_domain(offset: int = 0) -> int:
    """A domain for a module-scoped fixture (which cannot use `ros_domain`), inside `domain_range()`."""
    low, high = domain_range()
    return low + (os.getpid() + offset) % (high - low + 1)


@pytest.fixture
def single_pam_params() -> dict:
    return read_rig_file(CONFIG / "single_pam.yaml")


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    """A ROS_DOMAIN_ID of its own for this test (per xdist worker and per process), localhost only."""
    low, high = domain_range()
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0)
    _next_domain[0] += 1
    domain = low + (os.getpid() * 7 + worker * 13 + _next_domain[0]) % (high - low + 1)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain
