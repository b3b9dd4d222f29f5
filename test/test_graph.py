"""The real multi-process graph over DDS, in lockstep: bounded error, a readable bag, and the
same numbers on every run and as the in-process loop."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pam_loop.inprocess import run_inprocess
from pam_tools.bags.bag import bag_context, iter_counts
from pam_tools.bags.runs import load_run
from test.conftest import module_domain

CONFIG = Path(__file__).resolve().parents[1] / "config"
DURATION = 3.0
TICKS = 301  # 0 .. 300


def pam_run(out: Path, domain: int, *extra: str, rig: Path = CONFIG / "single_pam.yaml") -> subprocess.CompletedProcess:
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(rig),
        "--controller",
        "pid",
        "--scenario",
        "steps",
        "--duration",
        str(DURATION),
        "--out",
        str(out),
        "--domain-id",
        str(domain),
        *extra,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("graph")
    outs = []
    for i in range(2):
        out = base / f"run{i}"
        result = pam_run(out, module_domain(i))
        assert result.returncode == 0, result.stderr + result.stdout
        outs.append(out)
    return outs[0], outs[1]


@pytest.mark.graph
def test_graph_run_tracks_and_records(two_runs: tuple[Path, Path]) -> None:
    out, _ = two_runs
    counts = dict(iter_counts(out / "bag"))
    for topic in ("/pam/state", "/pam/pressure/measured", "/pam/pressure/setpoint", "/pam/pressure/applied"):
        assert counts[topic] == TICKS, topic
    assert counts["/clock"] == (TICKS - 1) // 5 + 1  # ticks 0, 5, ...: clock_period_s 0.05 s at 100 Hz
    assert counts["/pam/reference"] == TICKS + 1  # the reference runs one tick ahead
    assert counts["/pam/active_controller"] == 1  # latched, from the selector
    run = load_run(out / "bag")
    assert len(run.t_s) == TICKS
    assert run.t_s[-1] == pytest.approx(DURATION)
    settled = run.t_s >= 2.0
    assert np.max(np.abs(run.reference[settled] - run.output[settled])) < 1e-3  # within 1 mm after 2 s
    context = bag_context(out / "bag")
    assert context["controller"] == "pid"
    assert context["scenario"] == "steps"
    assert "single_pam" in context["rig_yaml"]
    for artefact in ("metrics.json", "metrics.md", "plot.png"):
        assert (out / artefact).stat().st_size > 0


@pytest.mark.graph
def test_graph_is_deterministic_and_equals_the_inprocess_loop(
    two_runs: tuple[Path, Path], single_pam_params: dict
) -> None:
    a, b = (load_run(out / "bag") for out in two_runs)
    for field in ("output", "reference", "setpoint_pa", "applied_pa", "pressure_pa"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    local = run_inprocess(single_pam_params, "pid", "steps", DURATION)
    assert np.array_equal(a.output, local.position[:, 0])
    assert np.array_equal(a.applied_pa, local.applied_pa)
    assert np.array_equal(a.setpoint_pa, local.setpoint_pa)


def test_bad_yaml_fails_before_anything_starts(tmp_path: Path, ros_domain: int) -> None:
    rig = tmp_path / "broken.yaml"
    rig.write_text((CONFIG / "single_pam.yaml").read_text().replace("mass_kg: 0.84", "mass_kg: -0.84"))
    out = tmp_path / "out"
    result = pam_run(out, ros_domain, rig=rig)
    assert result.returncode == 2
    assert "plant.params.mass_kg" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.graph
@pytest.mark.parametrize("rig", ["single_pam_horizontal", "ankle", "dual_pam_arm", "cylinder_force"])
def test_every_rig_runs_in_the_graph_as_in_process(rig: str, tmp_path: Path, ros_domain: int) -> None:
    """Each rig YAML runs through plant_sim with its default controller; same numbers as in-process."""
    from pam_interfaces.rig import read_rig_file

    path = CONFIG / f"{rig}.yaml"
    params = read_rig_file(path)
    defaults = params["rig"]["defaults"]
    duration = 0.5
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(path),
        "--duration",
        str(duration),
        "--out",
        str(tmp_path / "run"),
        "--domain-id",
        str(ros_domain),
        "--quiet",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    run = load_run(tmp_path / "run" / "bag")
    local = run_inprocess(params, defaults["controller"], defaults["scenario"], duration)
    assert len(run.t_s) == len(local.t_s)
    assert np.array_equal(run.output, local.position[:, 0])
    assert np.array_equal(run.applied_pa, local.applied_pa)


@pytest.mark.graph
def test_grouped_rig_side_gives_the_same_run(tmp_path: Path, ros_domain: int) -> None:
    """plant, regulator and reference as nodes of one process (rig_host): same nodes, same numbers."""
    from pam_interfaces.rig import read_rig_file

    path = CONFIG / "cylinder_force.yaml"
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(path),
        "--duration",
        "0.5",
        "--out",
        str(tmp_path / "run"),
        "--domain-id",
        str(ros_domain),
        "--quiet",
        "--group",
        "plant,regulator,reference",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    logs = sorted(p.name for p in (tmp_path / "run" / "logs").iterdir())
    assert "rig_host.log" in logs and "plant_sim.log" not in logs and "regulator.log" not in logs
    params = read_rig_file(path)
    defaults = params["rig"]["defaults"]
    run = load_run(tmp_path / "run" / "bag")
    local = run_inprocess(params, defaults["controller"], defaults["scenario"], 0.5)
    assert np.array_equal(run.output, local.position[:, 0])
    assert np.array_equal(run.applied_pa, local.applied_pa)


@pytest.mark.graph
def test_default_split_executor_in_every_process(two_runs: tuple[Path, Path]) -> None:
    """The default `executor: split` (the data loop; rclpy's EventsExecutor queues without bound under
    a stray flood: test/pam_ros/test_runner_executor.py): nobody says it kept the split spinner."""
    out, _ = two_runs
    for log in ("plant_sim", "regulator", "pid", "reference", "recorder"):
        assert "kept the split spinner" not in (out / "logs" / f"{log}.log").read_text()


@pytest.mark.graph
def test_events_executor_gives_the_same_bits_as_in_process(
    tmp_path: Path, ros_domain: int, single_pam_params: dict
) -> None:
    """`PAM_EXECUTOR=events`: the recorder on rclpy's EventsExecutor (/clock, timers, the bag), plant,
    regulator, reference and controller on the split spinner (their sender checks take message info:
    `pam_ros.provenance`), said in their logs; the same numbers as in-process, and a clean shutdown."""
    import os

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "pam_tools.run.cli", str(CONFIG / "single_pam.yaml"), "--controller", "pid"]
    cmd += ["--scenario", "steps", "--duration", "1.0", "--out", str(out), "--domain-id", str(ros_domain), "--quiet"]
    env = {**os.environ, "PAM_EXECUTOR": "events"}
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False, env=env)
    assert result.returncode == 0, result.stderr + result.stdout
    for log in ("plant_sim", "regulator", "pid", "reference"):
        assert "executor 'events': kept the split spinner" in (out / "logs" / f"{log}.log").read_text()
    assert "kept the split spinner" not in (out / "logs" / "recorder.log").read_text()
    run = load_run(out / "bag")
    local = run_inprocess(single_pam_params, "pid", "steps", 1.0)
    assert len(run.t_s) == 101
    assert np.array_equal(run.output, local.position[:, 0])
    assert np.array_equal(run.applied_pa, local.applied_pa)
    assert np.array_equal(run.setpoint_pa, local.setpoint_pa)


@pytest.mark.parametrize(
    ("option", "value", "named"),
    [
        ("--rt-priority", "120", "2-99"),
        ("--group", "plant,controller", "'controller'"),
    ],
)
def test_bad_run_option_is_refused_before_anything_starts(tmp_path: Path, option: str, value: str, named: str) -> None:
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(CONFIG / "single_pam.yaml"),
        "--out",
        str(tmp_path / "o"),
        option,
        value,
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    assert option in result.stderr and named in result.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.graph
def test_switch_pid_to_computed_torque_pid_mid_run_on_the_ankle(tmp_path: Path, ros_domain: int) -> None:
    """Two controllers up, one drives; the switch at 1 s is bumpless and as in-process."""
    from pam_interfaces.rig import read_rig_file

    rig = CONFIG / "ankle.yaml"
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(rig),
        "--controller",
        "pid",
        "--standby",
        "computed_torque_pid",
        "--switch",
        "computed_torque_pid@1.0",
        "--scenario",
        "sinusoid_0p5hz",
        "--duration",
        "2.0",
        "--out",
        str(tmp_path / "run"),
        "--domain-id",
        str(ros_domain),
        "--quiet",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    run = load_run(tmp_path / "run" / "bag")
    local = run_inprocess(
        read_rig_file(rig),
        "pid",
        "sinusoid_0p5hz",
        2.0,
        standby=("computed_torque_pid",),
        schedule=("computed_torque_pid@1.0",),
    )
    assert np.array_equal(run.applied_pa, local.applied_pa)
    k = int(np.searchsorted(run.t_s, 1.0))
    assert abs(run.applied_pa[k, 0] - run.applied_pa[k - 1, 0]) < 2000.0
    from pam_tools.bags.bag import read_topics

    active = read_topics(tmp_path / "run" / "bag", ["/pam/active_controller"])["/pam/active_controller"]
    assert [m.data for m in active.messages] == ["pid", "computed_torque_pid"]


@pytest.mark.graph
def test_analyze_compares_two_runs(two_runs: tuple[Path, Path], tmp_path: Path) -> None:
    import csv

    out = tmp_path / "report"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pam_tools.bags.analyze",
            str(two_runs[0] / "bag"),
            str(two_runs[1] / "bag"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader((out / "comparison.csv").open()))
    assert len(rows) == 2
    assert rows[0]["rmse"] == rows[1]["rmse"]  # deterministic runs compare equal
    assert (out / "run1_pid.png").stat().st_size > 0
    # who drove, by pam-run's rule: the same figures as pam-run's metrics.json
    control = json.loads((two_runs[0] / "metrics.json").read_text())["control"]
    assert float(rows[0]["controlled_pct"]) == control["controlled_pct"] == 100.0
    assert float(rows[0]["steady_state_ticks"]) == control["steady_state_ticks"] == TICKS
    assert float(rows[0]["watchdog_ticks"]) == float(rows[0]["emergency_stop_ticks"]) == 0.0
    assert float(rows[0]["startup_delay_s"]) == control["startup_delay_s"] == 0.0


@pytest.mark.graph
def test_plant_daq_with_the_fake_backend_matches_plant_sim(
    tmp_path: Path, ros_domain: int, single_pam_params: dict
) -> None:
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pam_tools.run.cli",
            str(CONFIG / "single_pam.yaml"),
            "--plant",
            "daq",
            "--set",
            "daq.backend=fake",
            "--duration",
            "1.0",
            "--out",
            str(tmp_path / "run"),
            "--domain-id",
            str(ros_domain),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    run = load_run(tmp_path / "run" / "bag")
    local = run_inprocess(single_pam_params, "pid", "steps", 1.0)
    assert np.allclose(run.output, local.position[:, 0], atol=1e-12)  # volts round trip only
    assert np.allclose(run.applied_pa, local.applied_pa, atol=1e-3)


@pytest.mark.graph
def test_openloop_replay_reproduces_the_recorded_commands(two_runs: tuple[Path, Path]) -> None:
    """The same law fed the recorded measurements gives the recorded commands; another law differs."""
    from pam_tools.bags.replay import openloop

    same = openloop(two_runs[0] / "bag", CONFIG / "single_pam.yaml", "pid", None)
    assert same["ticks"] == TICKS
    assert same["max_abs_pa"] == 0.0
    other = openloop(two_runs[0] / "bag", CONFIG / "single_pam.yaml", "pid_fallback", None)
    assert other["rmse_pa"] > 1000.0


@pytest.mark.graph
def test_play_publishes_a_bag_into_a_live_graph(two_runs: tuple[Path, Path], tmp_path: Path, ros_domain: int) -> None:
    """Replayed state messages reach a live recorder, remapped."""
    import signal

    from pam_tools.bags.bag import iter_counts

    bag = tmp_path / "replayed"
    recorder = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pam_tools.bags.recorder_node",
            "--ros-args",
            "--params-file",
            str(CONFIG / "single_pam.yaml"),
            "-p",
            f"bag.directory:={bag}",
            "-p",
            "graph.roles:=[recorder]",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(2.0)
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "pam_tools.bags.replay",
                "play",
                str(two_runs[0] / "bag"),
                "--rate",
                "4.0",
                "--topics",
                "/pam/state",
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert result.returncode == 0, result.stderr
    finally:
        recorder.send_signal(signal.SIGINT)
        recorder.wait(30)
    assert dict(iter_counts(bag))["/pam/state"] == TICKS
