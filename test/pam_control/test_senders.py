"""SenderBinding: one publisher per controller name; a second live one is a conflict, a gone one is replaced."""

from __future__ import annotations

from pam_control.senders import SenderBinding

REAL, ROGUE, RESTARTED = b"real-gid", b"rogue-gid", b"new-gid"


def test_first_sender_binds_and_a_second_live_one_conflicts() -> None:
    binding = SenderBinding()
    queried = []

    def live() -> set[bytes]:
        queried.append(1)
        return {REAL, ROGUE}

    assert binding.check("pid", REAL, live) is None
    assert binding.check("pid", REAL, live) is None
    assert queried == []  # the bound sender costs one lookup, never a graph query
    assert binding.check("pid", ROGUE, live) == REAL
    assert binding.check("pid", ROGUE, live) == REAL
    assert (binding.conflicts, binding.rebinds, len(queried)) == (2, 0, 2)
    assert binding.check("pid", REAL, live) is None  # the bound one keeps its name
    assert binding.check("cftoc", ROGUE, live) is None  # another name is another binding


def test_a_sender_that_left_the_graph_is_replaced_and_reset_forgets() -> None:
    binding = SenderBinding()
    assert binding.check("pid", REAL, lambda: {REAL}) is None
    assert binding.check("pid", RESTARTED, lambda: {RESTARTED}) is None  # the controller restarted
    assert binding.rebinds == 1 and binding.bound["pid"] == RESTARTED
    assert binding.check("pid", REAL, lambda: {REAL, RESTARTED}) == RESTARTED
    binding.clear()
    assert binding.check("pid", ROGUE, lambda: {ROGUE, RESTARTED}) is None  # after reset: first one binds again
