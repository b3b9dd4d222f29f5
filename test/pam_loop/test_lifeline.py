"""The lifeline file: its fixed layout, a beat, finish, the guard's records, and refused files."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from pam_loop.lifeline import GUARD_TRIPPED, TRIP_STALL, Lifeline, LifelineError


def test_layout_is_the_documented_one(tmp_path: Path) -> None:
    path = tmp_path / "l"
    loop = Lifeline.create(path, 3, [1.0, 2.0, 3.0], 0.002)
    raw = path.read_bytes()
    assert len(raw) == 144 + 16 * 3
    magic, version, n, trip_after_ns, pid = struct.unpack_from("<8sIIqq", raw, 0)
    assert (magic, version, n, trip_after_ns) == (b"PAMLIFE\0", 1, 3, 2_000_000)
    assert pid == loop.loop_pid > 0
    assert struct.unpack_from("<3d", raw, 144) == (1.0, 2.0, 3.0)  # outputs start safe
    assert struct.unpack_from("<3d", raw, 168) == (1.0, 2.0, 3.0)  # the safe values
    before = loop.last_beat_ns
    loop.beat([4.0, 5.0, 6.0])
    loop.beat((7.0, 8.0, 9.0))
    raw = path.read_bytes()
    counter, beat_ns = struct.unpack_from("<Qq", raw, 128)
    assert counter == 2
    assert beat_ns > before
    assert struct.unpack_from("<3d", raw, 144) == (7.0, 8.0, 9.0)
    loop.close()


def test_the_guards_view_follows_the_loop(tmp_path: Path) -> None:
    loop = Lifeline.create(tmp_path / "l", 2, [0.0, 0.5], 0.004)
    guard = Lifeline.attach(tmp_path / "l")
    assert (guard.n, guard.safe, guard.trip_after_s, guard.state) == (2, (0.0, 0.5), 0.004, "running")
    loop.beat([1.0, 2.0])
    assert (guard.counter, guard.outputs, guard.last_beat_ns) == (1, (1.0, 2.0), loop.last_beat_ns)
    guard.write_outputs(guard.safe)
    guard.record_trip(TRIP_STALL, 10, 20, 1, 5)
    assert loop.outputs == (0.0, 0.5)
    assert loop.state == "tripped (stall)"
    assert loop.guard_state == GUARD_TRIPPED
    report = loop.trip_report
    assert report is not None
    assert report.time_to_safe_s == pytest.approx(15e-9)
    loop.finish()
    assert guard.finished
    guard.close()
    loop.close(unlink=True)
    assert not (tmp_path / "l").exists()


def test_refused_files_name_the_problem(tmp_path: Path) -> None:
    with pytest.raises(LifelineError, match="no such lifeline"):
        Lifeline.attach(tmp_path / "none")
    (tmp_path / "short").write_bytes(b"PAMLIFE\0")
    with pytest.raises(LifelineError, match="shorter than the lifeline header"):
        Lifeline.attach(tmp_path / "short")
    (tmp_path / "other").write_bytes(b"OTHERMAG" + bytes(200))
    with pytest.raises(LifelineError, match="not a version-1 lifeline"):
        Lifeline.attach(tmp_path / "other")
    with pytest.raises(LifelineError, match="2 outputs but 1 safe values"):
        Lifeline.create(tmp_path / "l", 2, [0.0], 0.002)
    with pytest.raises(LifelineError, match="trip_after_s must be > 0"):
        Lifeline.create(tmp_path / "l", 1, [0.0], 0.0)
