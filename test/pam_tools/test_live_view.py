"""The live view's plain parts (no ROS): display units, signals, operator checks, layouts, CLI refusals;
and the plots' axes in the rig's units."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pam_interfaces import topics
from pam_interfaces.display_units import UNITS, channel_kind, display_unit
from pam_interfaces.rig import read_rig_file, rig_section
from pam_tools.bags.runs import RecordedRun, run_figure
from pam_tools.live.layout import layout_json, rig_files
from pam_tools.live.view import (
    OperatorError,
    RateLimiter,
    decode_json_payload,
    diagnostic_values,
    forwarded_topics,
    operator_topic,
    operator_value,
    signals_message,
    signals_schema,
    validate_selection,
)

CONFIG = Path(__file__).resolve().parents[2] / "config"
CONTROLLERS = ("pid", "cftoc")


@pytest.mark.parametrize(
    ("rig", "units"),
    [
        ("single_pam", ["mm"]),
        ("single_pam_horizontal", ["mm"]),
        ("ankle", ["deg"]),
        ("dual_pam_arm", ["deg", "deg", "mm", "mm"]),
        ("cylinder_force", ["N", "mm"]),
    ],
)
def test_every_shipped_output_has_its_display_unit(rig: str, units: list[str]) -> None:
    outputs = rig_section(read_rig_file(CONFIG / f"{rig}.yaml")).outputs
    assert [display_unit(name).unit for name in outputs] == units


def test_display_scales_and_unknown_channels() -> None:
    assert display_unit("contraction").show(0.0123) == pytest.approx(12.3)
    assert display_unit("ankle").show(math.pi / 2) == pytest.approx(90.0)
    assert UNITS["pressure"].show(250_000.0) == pytest.approx(2.5)
    assert display_unit("contraction").rate_unit == "mm/s"
    assert channel_kind("wrist_angle") == "angle" and channel_kind("load_force") == "force"
    assert display_unit("mystery").unit == "as recorded"  # labelled as such, never "SI"


def test_signals_are_in_display_units_with_nulls_for_what_is_missing() -> None:
    message = signals_message(
        1.5, ["contraction"], [0.05], [0.06], ["muscle"], [300_000.0], None, [float("nan")], "pid"
    )
    out = message["outputs"]["contraction"]
    assert out["value"] == pytest.approx(50.0) and out["reference"] == pytest.approx(60.0)
    assert out["error"] == pytest.approx(10.0)
    assert message["pressures_bar"]["muscle"] == {"setpoint": pytest.approx(3.0), "applied": None, "measured": None}
    assert message["units"] == {"contraction": "mm"}
    json.dumps(message, allow_nan=False)  # valid JSON: no NaN
    schema = signals_schema(["contraction"], ["muscle"])
    assert set(schema["properties"]["outputs"]["properties"]) == {"contraction"}


def test_every_contract_topic_is_forwarded_in_the_namespace() -> None:
    forwarded = {t.name: t for t in forwarded_topics("/rig2")}
    assert set(forwarded) == {topics.resolve("/rig2", t.name) for t in topics.GRAPH}
    assert forwarded["/rig2/state"].stamped and not forwarded["/rig2/active_controller"].stamped
    assert "/clock" in forwarded and "/diagnostics" in forwarded


@pytest.mark.parametrize("text", ["pid", "cftoc@2.5", "pid@0"])
def test_valid_selections_pass(text: str) -> None:
    assert validate_selection(text, CONTROLLERS) == text


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("lqr", "'lqr' is not a controller of this rig (cftoc, pid)"),
        ("pid@soon", "not a number"),
        ("pid@-1", ">= 0"),
        ("pid@nan", "finite"),
        ("", "'' is not a controller"),
    ],
)
def test_bad_selections_are_refused_naming_the_culprit(text: str, named: str) -> None:
    with pytest.raises(OperatorError, match=named.replace("(", r"\(").replace(")", r"\)")):
        validate_selection(text, CONTROLLERS)


def test_operator_topics_only_in_the_runs_namespace() -> None:
    assert operator_topic("/pam", "/pam/select_controller") == topics.SELECT_CONTROLLER
    assert operator_topic("/pam", "emergency_stop") == topics.EMERGENCY_STOP
    for bad in ("/other/select_controller", "/pam/state", "/pam/pressure/setpoint", "/emergency_stop"):
        with pytest.raises(OperatorError, match="only /pam/select_controller, /pam/emergency_stop"):
            operator_topic("/pam", bad)


def test_operator_payloads_are_checked() -> None:
    assert decode_json_payload("emergency_stop", b'{"data": true}') is True
    with pytest.raises(OperatorError, match="not JSON"):
        decode_json_payload("emergency_stop", b"\xff")
    with pytest.raises(OperatorError, match="expected"):
        decode_json_payload("emergency_stop", b"[1]")
    assert operator_value(topics.EMERGENCY_STOP, True, CONTROLLERS) is True
    with pytest.raises(OperatorError, match="true or false"):
        operator_value(topics.EMERGENCY_STOP, "yes", CONTROLLERS)
    with pytest.raises(OperatorError, match="must be a string"):
        operator_value(topics.SELECT_CONTROLLER, 3, CONTROLLERS)


def test_rate_limiter_lets_through_at_most_the_rate() -> None:
    now = [0.0]
    limiter = RateLimiter(10.0, clock=lambda: now[0])
    passed = 0
    for _ in range(1000):  # 1000 requests over 1 s
        passed += limiter.ready()
        now[0] += 0.001
    assert passed == 10
    with pytest.raises(ValueError, match="> 0 Hz"):
        RateLimiter(0.0)


def test_diagnostic_values_become_numbers_where_they_are() -> None:
    entry = diagnostic_values(
        1, "watchdog", [("clipped", "3"), ("latency_ms_p99", "1.250"), ("watchdog", "stale"), ("odd", "nan")]
    )
    assert entry == {
        "level": 1,
        "message": "watchdog",
        "clipped": 3.0,
        "latency_ms_p99": 1.25,
        "watchdog": "stale",
        "odd": "nan",
    }


def _layout_paths(node: object) -> list[str]:
    if isinstance(node, dict):
        found = [
            v
            for k, v in node.items()
            if k in ("value", "path", "topicPath") and isinstance(v, str) and v.startswith("/")
        ]
        return found + [p for v in node.values() for p in _layout_paths(v)]
    if isinstance(node, list):
        return [p for v in node for p in _layout_paths(v)]
    return []


@pytest.mark.parametrize("rig_file", rig_files(CONFIG), ids=lambda p: p.stem)
def test_committed_layout_is_generated_and_names_served_fields(rig_file: Path) -> None:
    committed = CONFIG / "foxglove" / f"{rig_file.stem}.json"
    assert committed.read_text() == layout_json(rig_file), "run python -m pam_tools.live.layout"
    layout = json.loads(committed.read_text())
    rig = rig_section(read_rig_file(rig_file))
    served = {t.name for t in forwarded_topics(rig.namespace)}
    signals = f"{rig.namespace}/live/signals"
    paths = _layout_paths(layout)
    assert len(paths) >= 8
    for path in paths:
        if path.startswith(signals + "."):
            _, group, channel, field = path.split(".")
            names = rig.outputs if group == "outputs" else rig.chambers
            assert channel in names and field in ("value", "reference", "error", "setpoint", "applied", "measured")
        elif not path.startswith(f"{rig.namespace}/live/diagnostics."):
            assert path.rsplit(".", 1)[0] in served, path
    text = committed.read_text()
    for action in (
        f"{rig.namespace}/regulator/emergency_stop",
        f"{rig.namespace}/regulator/reset",
        f"{rig.namespace}/regulator/release_stop",
        f"{rig.namespace}/select_controller",
    ):
        assert action in text


def test_plot_axes_are_in_the_rigs_units() -> None:
    t = np.linspace(0.0, 1.0, 11)
    run = RecordedRun(
        t_s=t,
        output=np.full(11, math.radians(10.0)),
        velocity=np.zeros(11),
        reference=np.full(11, math.radians(12.0)),
        setpoint_pa=np.full((11, 2), 2e5),
        applied_pa=np.full((11, 2), 2e5),
        pressure_pa=np.full((11, 2), 3e5),
        output_name="ankle",
        chambers=["biceps", "triceps"],
    )
    import matplotlib.pyplot as plt

    fig = run_figure(run, "ankle")
    labels = [ax.get_ylabel() for ax in fig.axes] + [ax.get_xlabel() for ax in fig.axes]
    tracking = fig.axes[0]
    measured = tracking.get_lines()[1].get_ydata()
    pressure = fig.axes[2].get_lines()[1].get_ydata()
    plt.close(fig)
    assert "ankle (deg)" in labels and "error (deg)" in labels and "pressure (bar)" in labels
    assert "rate (deg/s)" in labels
    assert not any("SI" in label for label in labels)
    assert measured == pytest.approx(np.full(11, 10.0))
    assert pressure == pytest.approx(np.full(11, 3.0))


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["no_such_rig.yaml"], "no_such_rig.yaml: no such rig file"),
        (["config/single_pam.yaml", "--port", "70000"], "port must be 0-65535, got 70000"),
        (
            ["config/single_pam.yaml", "--hold-for-client", "5"],
            "'live.hold_for_client_s': needs a run that waits for live",
        ),
    ],
)
def test_pam_live_refuses_bad_input_in_one_line(argv: list[str], named: str, ros_domain: int) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "pam_tools.live.node", *argv],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        cwd=CONFIG.parent,
    )
    assert result.returncode == 2
    assert named in result.stderr
    assert "Traceback" not in result.stderr


def test_pam_run_refuses_a_bad_live_port_before_anything_starts(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "pam_tools.run.cli", str(CONFIG / "single_pam.yaml"), "--live", "x", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 2 and "port must be a number, got 'x'" in result.stderr
    assert not out.exists()


def test_a_live_role_counts_as_a_subscriber_of_every_topic_in_the_barrier() -> None:
    roles = topics.ROLES
    assert topics.expected_subscribers(topics.STATE, roles, lockstep=True) == 4
    assert topics.expected_subscribers(topics.STATE, (*roles, "live"), lockstep=True) == 5
    assert topics.expected_subscribers(topics.STATE, (*roles, "live"), lockstep=False) == 4  # no regulator
    assert topics.expected_subscribers(topics.DIAGNOSTICS, (*roles, "live"), lockstep=True) == 2
