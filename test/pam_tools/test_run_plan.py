"""pam-run's plan: `args -> RunPlan` decided without starting a process.

Every value a run's nodes will see is asserted here: run_params.yaml, the command of each
node (start order, remaps, use_sim_time, chrt prefix), the domain, the output paths; and bad
input gives a one-line ConfigError, with nothing written.
"""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from pathlib import Path

import pytest

from pam_interfaces.config import ConfigError
from pam_tools.run.cli import parse_args
from pam_tools.run.directory import run_context
from pam_tools.run.plan import STOP_TIMEOUT_S, RunPlan, apply_overrides, plan_run
from pam_tools.run.supervise import STOP_ORDER

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "config" / "single_pam.yaml"
ANKLE = ROOT / "config" / "ankle.yaml"


@pytest.fixture(autouse=True)
def roomy_socket_buffers(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """The default transport `auto` reads the kernel's buffer limits: pinned to 4 MiB here (UDP alone),
    so the plan does not depend on the machine (`test_transport.py` covers the other case)."""
    limits = tmp_path_factory.mktemp("limits")
    for name in ("rmem_max", "wmem_max"):
        (limits / name).write_text("4194304\n")
    monkeypatch.setattr("pam_tools.run.transport.KERNEL_LIMITS", (limits / "rmem_max", limits / "wmem_max"))


def plan(tmp_path: Path, *options: str, rig: Path = RIG) -> RunPlan:
    return plan_run(parse_args([str(rig), "--out", str(tmp_path / "run"), "--domain-id", "37", *options]))


def by_name(run_plan: RunPlan) -> dict[str, list[str]]:
    return {node.name: node.command("python") for node in run_plan.nodes}


def test_default_plan_of_the_single_pam_rig(tmp_path: Path) -> None:
    p = plan(tmp_path)
    out = tmp_path / "run"
    assert (p.controller, p.scenario, p.duration_s, p.mode, p.plant) == ("pid", "steps", 30.0, "lockstep", "sim")
    assert (p.out, p.bag_dir, p.logs_dir) == (out, out / "bag", out / "logs")
    assert (p.run_params_file, p.context_file) == (out / "run_params.yaml", out / "context.json")
    assert p.domain == "37" and p.env["ROS_DOMAIN_ID"] == "37"
    assert p.env["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4" and p.env["PYTHONUNBUFFERED"] == "1"
    assert p.stop_timeout_s == STOP_TIMEOUT_S == 10.0
    assert dict(p.run_params) == {
        "run.duration_s": 30.0,
        "run.scenario": "steps",
        "run.context_file": str(out / "context.json"),
        "graph.roles": ["plant", "regulator", "reference", "controller", "recorder"],
        "bag.directory": str(out / "bag"),
        "bag.compression": "zstd",
        "rig.timing.mode": "lockstep",
        "selector.active": "pid",
        "selector.fallback": "",
        "selector.standby": [""],
        "selector.schedule": [""],
    }
    base = ["-r", "__ns:=/pam", "--params-file", str(RIG), "--params-file", str(out / "run_params.yaml")]
    sim_time = ["-p", "use_sim_time:=true"]
    assert by_name(p) == {
        "recorder": ["python", "-m", "pam_tools.bags.recorder_node", "--ros-args", *base, *sim_time],
        "regulator": ["python", "-m", "pam_control.regulator_node", "--ros-args", *base, *sim_time],
        "reference": ["python", "-m", "pam_control.reference_node", "--ros-args", *base, *sim_time],
        "pid": [
            "python",
            "-m",
            "pam_control.controller_node",
            "--ros-args",
            *base,
            *sim_time,
            "-r",
            "__node:=pid",
            "-p",
            "controller.name:=pid",
            "-p",
            f"controller.result_file:={out / 'pid_report.yaml'}",
        ],
        "plant_sim": ["python", "-m", "pam_sim.plant_node", "--ros-args", *base],  # it publishes /clock
    }
    assert [n.role for n in p.nodes] == ["recorder", "regulator", "reference", "controller", "plant"]
    assert p.nodes[0].command()[:3] == [sys.executable, "-m", "pam_tools.bags.recorder_node"]
    assert STOP_ORDER[0] == "plant" and STOP_ORDER[-1] == "recorder"  # the recorder sees everything end


def test_realtime_mode_and_scenario_duration_controller(tmp_path: Path) -> None:
    p = plan(
        tmp_path,
        "--mode",
        "realtime",
        "--controller",
        "pid_fallback",
        "--scenario",
        "pulse",
        "--duration",
        "2.5",
        "--compression",
        "lz4",
        "--transport",
        "shm",
    )
    assert (p.controller, p.scenario, p.duration_s, p.mode) == ("pid_fallback", "pulse", 2.5, "realtime")
    assert p.run_params["rig.timing.mode"] == "realtime" and p.run_params["run.duration_s"] == 2.5
    assert p.run_params["bag.compression"] == "lz4" and p.env["FASTDDS_BUILTIN_TRANSPORTS"] == "DEFAULT"
    assert p.run_params["selector.active"] == "pid_fallback"
    commands = by_name(p)
    assert p.layout == "loop" and sorted(commands) == ["recorder", "rig_loop"]  # the realtime default
    for name in ("recorder", "rig_loop"):
        assert commands[name][commands[name].index("use_sim_time:=false") - 1] == "-p"
    assert commands["rig_loop"][commands["rig_loop"].index("loop.rt_priority:=0") - 1] == "-p"
    nodes = by_name(plan(tmp_path, "--mode", "realtime", "--layout", "nodes", "--controller", "pid_fallback"))
    for name in ("recorder", "regulator", "reference", "pid_fallback"):
        assert nodes[name][nodes[name].index("use_sim_time:=false") - 1] == "-p"
    assert not any("use_sim_time" in arg for arg in nodes["plant_sim"])


def test_the_layout_is_refused_where_other_options_contradict_it(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"--layout.*realtime only \(mode lockstep"):
        plan(tmp_path, "--layout", "loop")
    with pytest.raises(ConfigError, match=r"--layout.*--external-controllers needs --layout nodes"):
        plan(tmp_path, "--mode", "realtime", "--layout", "loop", "--external-controllers")
    with pytest.raises(ConfigError, match=r"--layout.*--group/--fused needs --layout nodes"):
        plan(tmp_path, "--mode", "realtime", "--layout", "loop", "--fused")
    assert plan(tmp_path, "--mode", "realtime", "--fused").layout == "nodes"
    assert plan(tmp_path).layout == "nodes"  # lockstep


def test_standby_fallback_and_switch_add_nodes_and_selector_parameters(tmp_path: Path) -> None:
    """On the ankle rig (three cheap controller blocks; single_pam's others are CFTOC, slow to build)."""
    options = (
        "--controller",
        "pid",
        "--standby",
        "computed_torque_pid,computed_torque_pid_no_compensation",
        "--fallback",
        "computed_torque_pid_no_compensation",
    )
    p = plan(
        tmp_path,
        *options,
        "--switch",
        "computed_torque_pid@1.5",
        "--switch",
        "pid",
        "--wait-for",
        "operator",
        rig=ANKLE,
    )
    assert (
        p.standby == ("computed_torque_pid", "computed_torque_pid_no_compensation")
        and p.fallback == "computed_torque_pid_no_compensation"
    )
    assert p.run_params["selector.active"] == "pid"
    assert p.run_params["selector.standby"] == ["computed_torque_pid", "computed_torque_pid_no_compensation"]
    assert p.run_params["selector.fallback"] == "computed_torque_pid_no_compensation"
    assert p.run_params["selector.schedule"] == ["computed_torque_pid@1.5", "pid"]
    # one graph_ready per started controller, and the extra role waited for
    assert p.run_params["graph.roles"] == [
        "plant",
        "regulator",
        "reference",
        "controller",
        "recorder",
        "controller",
        "controller",
        "operator",
    ]
    controllers = [n.name for n in p.nodes_of("controller")]
    assert controllers == ["pid", "computed_torque_pid", "computed_torque_pid_no_compensation"]
    assert [n.name for n in p.nodes] == ["recorder", "regulator", "reference", *controllers, "plant_sim"]
    for name in controllers:
        assert by_name(p)[name][-6:] == [
            "-r",
            f"__node:={name}",
            "-p",
            f"controller.name:={name}",
            "-p",
            f"controller.result_file:={tmp_path / 'run' / f'{name}_report.yaml'}",
        ]
    external = plan(tmp_path, *options, "--external-controllers", rig=ANKLE)
    assert external.nodes_of("controller") == [] and external.run_params["selector.standby"] == [
        "computed_torque_pid",
        "computed_torque_pid_no_compensation",
    ]
    assert external.run_params["graph.roles"].count("controller") == 3  # the plant still waits for all three


@pytest.mark.parametrize(
    "key", ["plant.params.mass_kgs", "plant.param.mass_kg", "plant.params.mass_kg.x", "rig.nope.pressure_max_pa"]
)
def test_a_set_key_the_rig_lacks_is_refused_naming_it(tmp_path: Path, key: str) -> None:
    """A misspelt --set key would run the rig as it is: one line naming the key, nothing written."""
    with pytest.raises(ConfigError, match=rf"^config key '{re.escape(key)}': is not a parameter of this rig$"):
        plan(tmp_path, "--set", f"{key}=1.0")
    assert not (tmp_path / "run").exists()


def test_apply_overrides_sets_existing_keys_on_a_copy_and_creates_only_the_named_new_ones() -> None:
    params = {"plant": {"params": {"mass_kg": 0.84, "spring": [1.0, 2.0]}, "seed": 1}}
    result = apply_overrides(params, {"plant.params.mass_kg": 1.0, "plant.params.spring": [3.0]})
    assert result == {"plant": {"params": {"mass_kg": 1.0, "spring": [3.0]}, "seed": 1}}
    assert params["plant"]["params"] == {"mass_kg": 0.84, "spring": [1.0, 2.0]}  # the input untouched
    new = {"plant.sensors.position.delay_periods": 2}
    with pytest.raises(ConfigError, match=r"^config key 'plant\.sensors\.position\.delay_periods': is not a parameter"):
        apply_overrides(params, new)
    created = apply_overrides(params, new, new_keys=set(new))
    assert created["plant"]["sensors"] == {"position": {"delay_periods": 2}} and "sensors" not in params["plant"]
    with pytest.raises(ConfigError, match=r"^config key 'plant\.seed\.x': is not a parameter"):  # not through a value
        apply_overrides(params, {"plant.seed.x": 1}, new_keys={"plant.seed.x"})


def test_set_overrides_land_in_the_rig_and_the_run_parameters(tmp_path: Path) -> None:
    p = plan(
        tmp_path,
        "--set",
        "rig.limits.pressure_max_pa=500000.0",
        "--set",
        "plant.seed=7",
        "--set",
        "rig.timing.mode=realtime",
    )
    assert dict(p.overrides) == {"rig.limits.pressure_max_pa": 500000.0, "plant.seed": 7, "rig.timing.mode": "realtime"}
    assert p.rig.limits.pressure_max_pa == 500000.0
    assert p.run_params["rig.limits.pressure_max_pa"] == 500000.0 and p.run_params["plant.seed"] == 7
    assert p.seed == 7 and p.mode == "realtime"  # the rig's own mode after --set, no --mode given
    assert p.run_params["rig.timing.mode"] == "realtime"
    p = plan(tmp_path, "--set", "rig.timing.control_rate_hz=50.0", "--duration", "1")
    assert p.rig.timing.control_rate_hz == 50.0 and p.rig.timing.period_s == pytest.approx(0.02)


@pytest.mark.slow
def test_plant_daq_group_live_and_rt_prefix(tmp_path: Path) -> None:
    daq = plan(tmp_path, "--plant", "daq", "--set", "daq.backend=fake")
    assert daq.nodes[-1].name == "plant_daq" and daq.nodes[-1].module == "pam_hw.daq_node"
    assert daq.nodes[-1].role == "plant" and daq.run_params["daq.backend"] == "fake"
    grouped = plan(tmp_path, "--group", "plant,regulator,reference", "--live", "9001")
    host = grouped.nodes[0]
    assert (host.role, host.name, host.module, host.module_args) == (
        "plant",
        "rig_host",
        "pam_tools.run.compose",
        ("--roles", "plant,regulator,reference"),
    )
    assert "use_sim_time:=true" in host.ros_args  # the grouped nodes other than the plant need /clock
    assert [n.name for n in grouped.nodes] == ["rig_host", "recorder", "pam-live", "pid"]
    live = grouped.nodes[2]
    assert live.role == "live" and live.ros_args[-2:] == ("-p", "live.port:=9001")
    recorder_host = plan(tmp_path, "--group", "regulator,reference")
    assert recorder_host.nodes[0].role == "regulator"  # supervised as its first role
    assert recorder_host.nodes[-1].name == "plant_sim"


def test_rt_priority_prefixes_the_loop_processes_only(tmp_path: Path) -> None:
    import subprocess

    if subprocess.run(["chrt", "--fifo", "1", "true"], capture_output=True, check=False).returncode != 0:
        with pytest.raises(ConfigError, match="--rt-priority"):  # refused before anything starts
            plan(tmp_path, "--rt-priority", "5")
        return
    p = plan(tmp_path, "--rt-priority", "5")
    prefixed = {n.name for n in p.nodes if n.prefix == ("chrt", "--fifo", "5")}
    assert prefixed == {"regulator", "pid", "plant_sim"}
    # recorder and reference just above ordinary processes (which starved them: bags short of states, a
    # reference seconds old), below the loop
    assert {n.name: n.prefix for n in p.nodes if n.prefix and n.name not in prefixed} == {
        "recorder": ("chrt", "--fifo", "1"),
        "reference": ("chrt", "--fifo", "1"),
    }
    assert all(not n.prefix for n in plan(tmp_path, "--duration", "2").nodes)  # no --rt-priority: none


def test_the_context_holds_the_plan(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the transport's record depends on these of the shell (pam_tools.run.transport.describe)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("FASTDDS_DEFAULT_PROFILES_FILE", raising=False)
    p = plan(tmp_path, "--standby", "pid_fallback", "--switch", "pid_fallback@2", "--duration", "3")
    context = run_context(p, "1.2.3", "abc123", "2026-12-13T15:00:00+0000")
    assert list(context) == [
        "rig_file",
        "rig_yaml",
        "controller",
        "scenario",
        "duration_s",
        "mode",
        "standby",
        "switch_schedule",
        "seed",
        "package_version",
        "git_describe",
        "wall_start_time",
        "ros_domain_id",
        "fastdds_transports",
        "run_parameters_json",
    ]
    assert context["rig_yaml"] == RIG.read_text() and context["duration_s"] == "3.0"
    assert (context["standby"], context["switch_schedule"], context["seed"]) == (
        "pid_fallback",
        "pid_fallback@2",
        "1",
    )
    assert (context["ros_domain_id"], context["fastdds_transports"]) == (
        "37",
        "UDPv4 on the loopback (pam-rigs profile)",
    )
    assert json.loads(context["run_parameters_json"]) == dict(p.run_params)


def test_the_plan_is_frozen(tmp_path: Path) -> None:
    p = plan(tmp_path)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.controller = "cftoc"  # type: ignore[misc]
    with pytest.raises(TypeError):
        p.run_params["selector.active"] = "cftoc"  # type: ignore[index]
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.nodes[0].module = "os"  # type: ignore[misc]


def test_the_domain_comes_from_the_option_then_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", "41")
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    args = parse_args([str(RIG), "--out", str(tmp_path / "run")])
    assert plan_run(args).domain == "41"
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert 1 <= int(plan_run(args).domain) <= 100  # random, as before


RT_RANGE = "--rt-priority: must be 2-99 (SCHED_FIFO; recorder and reference run at 1, below the loop)"


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (("--duration", "1e-300"), "--duration: 1e-300 s is less than one control period (0.01 s at 100 Hz)"),
        (("--duration", "1e12"), "--duration: 1e+12 s at 100 Hz is 1e+14 ticks; at most 1e+08 per run"),
        (
            ("--standby", "pid"),
            "--standby: 'pid': each controller once, and not the active one ('pid'); two nodes would share a name",
        ),
        (("--switch", "cftoc@1"), "--switch: 'cftoc@1' names 'cftoc', which is not started (add it to --standby)"),
        (
            ("--standby", "cftoc", "--switch", "cftoc@-5"),
            "--switch: 'cftoc@-5': the time after @ must be a finite number of seconds >= 0",
        ),
        (
            ("--standby", "cftoc", "--switch", "cftoc@100", "--duration", "0.3"),
            "--switch: 'cftoc@100': 100 s is after the run's end (--duration 0.3), so it would not happen",
        ),
        (
            ("--wait-for", "y"),
            "--wait-for: 'y' is not a role name (lower-case letters, digits, _; starting with a letter; not y or n)",
        ),
        (
            ("--group", "plant", "--plant", "daq"),
            "--group: 'plant' cannot be grouped (recorder, regulator, reference, plant; the plant only with sim)",
        ),
        (
            (
                "--group",
                "live",
            ),
            "--group: 'live' cannot be grouped (recorder, regulator, reference, plant; the plant only with sim)",
        ),
        (("--set", "rig.nope=1"), "rig.nope: is not a parameter of this rig"),
        (("--set", "novalue"), "--set: expected KEY=VALUE, got 'novalue'"),
        (
            ("--set", "rig.timing.integration_step_s=1e-9"),
            "rig.timing.integration_step_s: 1e-09 s is 10000000 steps per control period; at most 1000",
        ),
        (("--rt-priority", "100"), f"{RT_RANGE}, got 100"),
        (("--rt-priority", "1"), f"{RT_RANGE}, got 1"),  # the loop level with recorder and reference
        (
            ("--require-rate",),
            "--require-rate: the rate check runs in realtime only (mode lockstep: sim time keeps no rate)",
        ),
    ],
)
def test_bad_input_gives_the_same_one_line_errors(tmp_path: Path, options: tuple[str, ...], message: str) -> None:
    """`message` is `key: problem`; pam-run prints it as `pam-run: error: config key 'key': problem`."""
    with pytest.raises(ConfigError) as error:
        plan(tmp_path, *options)
    assert f"{error.value.key}: {error.value.problem}" == message
    assert not (tmp_path / "run").exists()  # planning writes nothing


def test_out_that_is_a_file_is_refused_before_the_rig_is_built(tmp_path: Path) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("keep\n")
    with pytest.raises(ConfigError, match=f"'--out': {a_file} exists and is not a directory"):
        # a bad controller too: --out is checked first, before the slow in-process build
        plan_run(parse_args([str(RIG), "--out", str(a_file), "--controller", "nope"]))
    assert a_file.read_text() == "keep\n"


def test_ankle_rig_plans_its_own_namespace_and_defaults(tmp_path: Path) -> None:
    p = plan(
        tmp_path,
        "--controller",
        "pid",
        "--standby",
        "computed_torque_pid",
        "--switch",
        "computed_torque_pid@1.0",
        rig=ANKLE,
    )
    assert p.rig.name == "ankle" and p.nodes[0].ros_args[:2] == ("-r", f"__ns:={p.rig.namespace}")
    assert [n.name for n in p.nodes_of("controller")] == ["pid", "computed_torque_pid"]
    assert all(str(ANKLE) in n.ros_args for n in p.nodes)


def test_a_grouped_recorder_is_supervised_as_its_group(tmp_path: Path) -> None:
    """`--group plant,recorder`: pam-run looks for the recorder's exit in the group's process."""
    grouped = plan(tmp_path, "--group", "plant,recorder")
    assert grouped.supervised_as("recorder") == "plant" and grouped.supervised_as("regulator") == "regulator"
    assert plan(tmp_path / "b", "--group", "recorder,regulator").supervised_as("recorder") == "recorder"


def test_fused_rig_side_is_one_rig_host_process_in_realtime_only(tmp_path: Path) -> None:
    """`--fused`: plant, regulator (wired directly) and reference in one rig_host; refused where it cannot run."""
    fused = plan(tmp_path, "--fused", "--mode", "realtime")
    host = fused.nodes[0]
    assert (host.name, host.module) == ("rig_host", "pam_tools.run.compose")
    assert host.module_args == ("--roles", "plant,regulator,reference", "--fused", "--plant", "sim")
    assert [n.name for n in fused.nodes] == ["rig_host", "recorder", "pid"]
    assert fused.supervised_as("regulator") == "plant"
    only_rig_side = plan(tmp_path / "b", "--fused", "--mode", "realtime", "--group", "plant,regulator")
    assert only_rig_side.nodes[0].module_args == ("--roles", "plant,regulator", "--fused", "--plant", "sim")
    daq = plan(tmp_path / "d", "--fused", "--mode", "realtime", "--plant", "daq")  # plant_daq in the fused pair
    assert daq.nodes[0].module_args[-2:] == ("--plant", "daq") and "plant_daq" not in [n.name for n in daq.nodes]
    assert "reference" in [n.name for n in only_rig_side.nodes]
    for options, message in (
        (("--fused",), "--fused: plant and regulator are fused in realtime only (mode lockstep); see rig_side"),
        (("--fused", "--mode", "realtime", "--group", "plant,reference"), "--fused: needs plant and regulator in"),
    ):
        with pytest.raises(ConfigError) as error:
            plan(tmp_path / "c", *options)
        assert f"{error.value.key}: {error.value.problem}".startswith(message)
