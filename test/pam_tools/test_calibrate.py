"""pam-identify: parameters of perturbed plants recovered from their bags alone; refusals; papers' procedures.

Each fit test records a run of a plant whose named parameters are off by +-15 % (sensor noise
on, as in the rig files), fits from the bag with the rig file's nominal values as the start,
and requires every fitted value within 3 % of the truth and within 3 of its reported standard
errors (a 1-SE band would hold for each parameter only 68 % of the time, by construction).
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pam_interfaces.rig import read_rig_file, rig_section
from pam_loop.inprocess import run_inprocess
from pam_sim.models import build_model
from pam_tools.bags.bag import BagWriter, qos_profiles
from pam_tools.bags.runs import load_run
from pam_tools.calibrate import hysteresis as identify_hysteresis
from pam_tools.calibrate import procedures
from pam_tools.calibrate import pwa as identify_pwa
from pam_tools.calibrate.cli import main as identify_main
from pam_tools.calibrate.fit import IdentifiabilityError, Problem, fit
from pam_tools.calibrate.parameters import resolve
from pam_tools.calibrate.recording import RecordingError, load_recording, write_inprocess_bag

CONFIG = Path(__file__).resolve().parents[2] / "config"
FACTORS = (1.15, 0.85, 1.15)

# rig -> (parameters fitted, in-process run seconds, restart every N ticks, sensor noise added to the true plant);
# each parameter moves the recorded outputs clearly. The dual-PAM arm's rig file has ideal sensors (a simulation
# paper): noise is switched on for its true plant. Its LQR run whips the elbow, so a pure simulation from
# start values 15 % off drifts far (local minima): it is fitted with restarts from the recorded state.
RIGS = {
    "ankle": (("force_n_per_pa", "stiffness_n_per_m", "regulator_time_constant_s"), 3.0, 0, None),
    "single_pam_horizontal": (("contractile_n_per_pa", "stiffness_n_per_m", "regulator_time_constant_s"), 4.0, 0, None),
    "cylinder_force": (("valve_b", "contact_stiffness_n_per_m", "piston_area_m2"), 2.0, 0, None),
    "dual_pam_arm": (("muscle_upper.f1", "muscle_lower.f1", "regulator_time_constant_s"), 2.0, 20, (1e-4, 100.0)),
}
SINGLE_PAM = ("spring_n_per_m[2]", "damping_inflation_n_s_per_m[2]", "regulator_time_constant_s")


def perturbed(rig_name: str, names: tuple[str, ...]) -> tuple[dict, dict, list]:
    """(nominal parameters, true parameters, FitParameters): the true plant is off by FACTORS."""
    nominal = read_rig_file(CONFIG / f"{rig_name}.yaml")
    schema = type(build_model(nominal["plant"]).params)
    fit_params = resolve([f"plant.params.{n}" for n in names], schema, nominal["plant"]["params"])
    true = copy.deepcopy(nominal)
    for p, factor in zip(fit_params, FACTORS, strict=False):
        p.set(true["plant"]["params"], p.get(nominal["plant"]["params"]) * factor)
    return nominal, true, fit_params


def record(
    tmp: Path, parameters: dict, duration_s: float, controller: str | None = None, scenario: str | None = None
) -> Path:
    rig = rig_section(parameters)
    controller = controller or rig.defaults.controller
    scenario = scenario or rig.defaults.scenario
    result = run_inprocess(parameters, controller, scenario, duration_s)
    return write_inprocess_bag(tmp, parameters, result, controller, scenario)


def assert_recovered(result, fit_params, true: dict) -> None:
    for name, value, se, p in zip(result.names, result.values, result.standard_errors, fit_params, strict=True):
        truth = p.get(true["plant"]["params"])
        assert abs(value - truth) <= 0.03 * abs(truth), (name, value, truth)
        assert abs(value - truth) <= 3.0 * se, (name, value, truth, se)
        assert se < 0.01 * abs(truth), (name, se)


@pytest.mark.parametrize("rig_name", sorted(RIGS))
@pytest.mark.slow
def test_perturbed_parameters_are_recovered_from_an_inprocess_bag(tmp_path: Path, rig_name: str) -> None:
    names, duration, restart, noise = RIGS[rig_name]
    nominal, true, fit_params = perturbed(rig_name, names)
    if noise is not None:
        true["plant"]["sensors"]["position"]["noise_std"], true["plant"]["sensors"]["pressure"]["noise_std"] = noise
    bag = record(tmp_path / "bag", true, duration)
    rig = rig_section(nominal)
    recording = load_recording(bag, rig.namespace, rig.outputs, rig.chambers, ("applied", "measured"))
    result = fit(Problem(rig, nominal["plant"], fit_params, [recording], restart_every=restart))
    assert_recovered(result, fit_params, true)
    start_error = np.abs(result.start - [p.get(true["plant"]["params"]) for p in fit_params])
    assert np.all(start_error > 0.1 * np.abs(result.start))  # the fit really moved them


@pytest.fixture(scope="module")
def graph_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """One short pam-run (graph, lockstep) of the single PAM with perturbed parameters (via --set)."""
    low, high = (int(v) for v in os.environ.get("PAM_TEST_DOMAINS", "1-100").split("-"))
    out = tmp_path_factory.mktemp("calib") / "run"
    _, true, _ = perturbed("single_pam", SINGLE_PAM)
    sets = []
    for key in ("spring_n_per_m", "damping_inflation_n_s_per_m", "regulator_time_constant_s"):
        sets += ["--set", f"plant.params.{key}={json.dumps(true['plant']['params'][key])}"]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    cmd = [
        sys.executable,
        "-m",
        "pam_tools.run.cli",
        str(CONFIG / "single_pam.yaml"),
        "--controller",
        "pid",
        "--scenario",
        "steps",
        "--duration",
        "6",
        "--out",
        str(out),
        "--quiet",
        "--domain-id",
        str(low + (os.getpid() % (high - low + 1))),
        *sets,
    ]
    result = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 0, result.stderr[-2000:]
    return out / "bag", true


@pytest.mark.graph
def test_single_pam_recovered_from_a_pam_run_bag_by_the_cli(tmp_path: Path, graph_bag, capsys) -> None:
    bag, true = graph_bag
    out = tmp_path / "fitted.yaml"
    params = ",".join(f"plant.params.{n}" for n in SINGLE_PAM)
    with pytest.raises(SystemExit) as code:
        identify_main(
            [
                "fit",
                str(CONFIG / "single_pam.yaml"),
                str(bag),
                "--params",
                params,
                "--out",
                str(out),
                "--validate",
                str(bag),
            ]
        )
    assert code.value.code == 0
    printed = capsys.readouterr().out
    assert "Correlation" in printed and "VAF" in printed and "Validation" in printed
    overlay = read_rig_file(out)["plant"]["params"]
    for key, index in (("spring_n_per_m", 2), ("damping_inflation_n_s_per_m", 2)):
        truth = true["plant"]["params"][key][index]
        assert abs(overlay[key][index] - truth) <= 0.03 * truth
        others = [v for i, v in enumerate(overlay[key]) if i != index]
        assert others == [
            v for i, v in enumerate(read_rig_file(CONFIG / "single_pam.yaml")["plant"]["params"][key]) if i != index
        ]
    tau = true["plant"]["params"]["regulator_time_constant_s"]
    assert abs(overlay["regulator_time_constant_s"] - tau) <= 0.03 * tau
    # the header's pam-run line pastes into a shell: its --set values are pam-run's own syntax, the overlay's
    import shlex

    command = shlex.split(next(line for line in out.read_text().splitlines() if line.startswith("# pam-run "))[2:])
    sets = dict(command[i + 1].split("=", 1) for i in range(len(command)) if command[i] == "--set")
    assert {k: json.loads(v) for k, v in sets.items()} == {f"plant.params.{k}": v for k, v in overlay.items()}
    report = out.with_name("fitted_report")
    assert (report / "fit.md").is_file() and len(list(report.glob("*.png"))) == 2
    # the overlay's values, applied as a copied rig file would hold them, replay the bag closely
    fitted = read_rig_file(CONFIG / "single_pam.yaml")
    fitted["plant"]["params"].update(overlay)
    rig = rig_section(fitted)
    recording = load_recording(bag, rig.namespace, rig.outputs, rig.chambers, ("applied", "measured"))
    problem = Problem(rig, fitted["plant"], [], [recording])
    error = problem.simulated(np.zeros(0), recording)[:, 0] - recording.outputs[:, 0]
    assert np.sqrt(np.mean(error**2)) < 3e-5  # m: noise 1e-5 m, resolution 1e-5 m


@pytest.mark.graph
def test_inprocess_bag_loads_like_the_pam_run_bag(tmp_path: Path, graph_bag) -> None:
    bag, true = graph_bag
    ours = record(tmp_path / "bag", true, 6.0, "pid", "steps")
    graph, inproc = load_run(bag), load_run(ours)
    for field in ("t_s", "output", "velocity", "reference", "setpoint_pa", "applied_pa", "pressure_pa"):
        np.testing.assert_array_equal(getattr(graph, field), getattr(inproc, field), err_msg=field)
    assert (graph.output_name, graph.chambers) == (inproc.output_name, inproc.chambers)
    # byte for byte, except the state's effort (RunResult does not keep it) and what only a graph has
    graph_bytes, our_bytes = _raw(bag), _raw(ours)
    for topic in ("/pam/pressure/measured", "/pam/pressure/setpoint", "/pam/pressure/applied", "/clock"):
        keys = sorted(k for k in our_bytes if k[0] == topic)
        assert keys and [graph_bytes[k] for k in keys] == [our_bytes[k] for k in keys], topic
    assert {k for k in graph_bytes if k[0] == "/pam/state"} == {k for k in our_bytes if k[0] == "/pam/state"}


def _raw(bag: Path) -> dict[tuple[str, int], bytes]:
    from mcap.reader import make_reader

    with next(bag.glob("*.mcap")).open("rb") as stream:
        return {(c.topic, m.log_time): bytes(m.data) for _, c, m in make_reader(stream).iter_messages()}


def _copy_topics(source: Path, target: Path, keep: set[str]) -> Path:
    from mcap.reader import make_reader

    writer = BagWriter(target)
    with next(source.glob("*.mcap")).open("rb") as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages():
            if channel.topic in keep:
                writer.add_topic(channel.topic, schema.name, qos_profiles(True, False, 1000))
                writer.write(channel.topic, message.log_time, message.data)
    writer.close()
    return target


def _cli_error(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as code:
        identify_main(list(argv))
    assert code.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


@pytest.mark.slow
def test_refusals_name_the_topic_the_length_and_the_parameters(tmp_path: Path, capsys) -> None:
    rig_file = str(CONFIG / "single_pam_horizontal.yaml")
    parameters = read_rig_file(rig_file)
    bag = record(tmp_path / "bag", parameters, 1.0)
    no_applied = _copy_topics(bag, tmp_path / "no_applied", {"/pam/state", "/pam/pressure/measured"})
    out = str(tmp_path / "f.yaml")
    err = _cli_error(
        capsys, "fit", rig_file, str(no_applied), "--params", "plant.params.stiffness_n_per_m", "--out", out
    )
    assert "/pam/pressure/applied" in err
    # --input measured does not need the applied pressure, and the measured pressure is there
    err = _cli_error(
        capsys,
        "fit",
        rig_file,
        str(_copy_topics(bag, tmp_path / "only_state", {"/pam/state"})),
        "--params",
        "plant.params.stiffness_n_per_m",
        "--input",
        "measured",
        "--out",
        out,
    )
    assert "/pam/pressure/measured" in err
    moved = copy.deepcopy(parameters)
    moved["rig"]["namespace"] = "/other"
    err = _cli_error(
        capsys,
        "fit",
        rig_file,
        str(record(tmp_path / "other", moved, 1.0)),
        "--params",
        "plant.params.stiffness_n_per_m",
        "--out",
        out,
    )
    assert "/pam/state" in err
    short = record(tmp_path / "short", parameters, 0.04)  # 21 ticks at 500 Hz
    err = _cli_error(capsys, "fit", rig_file, str(short), "--params", "plant.params.stiffness_n_per_m", "--out", out)
    assert "too short" in err and "21 state messages" in err
    err = _cli_error(
        capsys,
        "fit",
        rig_file,
        str(bag),
        "--params",
        "plant.params.damping_n_s_per_m,plant.params.friction_viscous_n_s_per_m,plant.params.stiffness_n_per_m",
        "--out",
        out,
    )
    assert "plant.params.damping_n_s_per_m" in err and "plant.params.friction_viscous_n_s_per_m" in err
    assert "collinear" in err and "stiffness_n_per_m," not in err
    err = _cli_error(capsys, "fit", rig_file, str(bag), "--params", "plant.params.no_such", "--out", out)
    assert "plant.params.no_such" in err
    err = _cli_error(
        capsys,
        "fit",
        rig_file,
        str(bag),
        "--params",
        "plant.params.stiffness_n_per_m",
        "--f-scale",
        "nan",
        "--out",
        out,
    )
    assert "--f-scale" in err
    err = _cli_error(
        capsys,
        "fit",
        rig_file,
        str(bag),
        "--params",
        "plant.params.stiffness_n_per_m",
        "--out",
        out,
        "--rig-out",
        rig_file,
    )
    assert "--rig-out" in err
    assert not Path(out).exists()


def test_a_parameter_without_effect_is_named(tmp_path: Path) -> None:
    nominal = read_rig_file(CONFIG / "cylinder_force.yaml")
    rig = rig_section(nominal)
    bag = record(tmp_path / "bag", nominal, 0.3)
    schema = type(build_model(nominal["plant"]).params)
    fit_params = resolve(
        ["plant.params.disturbance_frequency_hz", "plant.params.valve_b"], schema, nominal["plant"]["params"]
    )
    recording = load_recording(bag, rig.namespace, rig.outputs, rig.chambers)
    with pytest.raises(IdentifiabilityError, match="disturbance_frequency_hz has no effect"):
        fit(Problem(rig, nominal["plant"], fit_params, [recording]))
    with pytest.raises(RecordingError, match="too short"):
        load_recording(bag, rig.namespace, rig.outputs, rig.chambers, min_ticks=10_000)


def _excited(tmp: Path, rig_name: str, procedure: str, duration_s: float | None = None, **options) -> tuple[dict, Path]:
    """The excite rig file, accepted by pam-run's validation, run in-process and recorded."""
    from pam_interfaces.rig import unwrap_ros_parameters
    from pam_tools.run.cli import validate

    document, _ = procedures.excitation_rig(read_rig_file(CONFIG / f"{rig_name}.yaml"), procedure, **options)
    path = tmp / "excite.yaml"
    path.write_text(yaml.safe_dump(document))
    parameters = unwrap_ros_parameters(yaml.safe_load(path.read_text()), str(path))
    defaults = rig_section(parameters).defaults
    validate(parameters, [defaults.controller], defaults.scenario)
    return parameters, record(tmp / "bag", parameters, duration_s or defaults.duration_s)


@pytest.mark.slow
def test_cftoc_pwa_tables_from_recorded_steps_match_the_simulated_procedure(tmp_path: Path) -> None:
    parameters, bag = _excited(tmp_path, "single_pam", "pwa", hold_s=10.0, points=2)
    rig = rig_section(parameters)
    tables = procedures.pwa_from_recording(parameters, load_recording(bag, rig.namespace, rig.outputs, rig.chambers))
    assert tables["table_pressure_pa"] == [200000.0, 400000.0]
    reference = identify_pwa.identify(read_rig_file(CONFIG / "single_pam.yaml"), np.array([2e5, 4e5]), hold_s=10.0)
    for key, values in reference.items():
        # the same Eq. 22-23 on a recorded run: the regulator's slew limit and the friction state left by
        # the previous level (which the in-process tool resets) make the differences
        tolerance = 0.02 if key.startswith("spring") else 0.15
        np.testing.assert_allclose(tables[key], values, rtol=tolerance, err_msg=key)


def test_hysteresis_model_from_a_recorded_eq43_run_matches_the_inprocess_tool(tmp_path: Path) -> None:
    # the first 5 s of Eq. 43 (its switch is at 3.9 s) keep the test short; the tool records 40 s
    parameters, bag = _excited(tmp_path, "cylinder_force", "hysteresis", duration_s=5.0)
    rig = rig_section(parameters)
    config, rmse, online = procedures.hysteresis_from_recording(
        load_recording(bag, rig.namespace, rig.outputs, rig.chambers, ("measured",))
    )
    tool_config, tool_rmse = identify_hysteresis.fit(
        identify_hysteresis.record_excitation(read_rig_file(CONFIG / "cylinder_force.yaml"), 5.0),
        np.linspace(0.005, 0.06, 23),
    )
    assert config.k_h == pytest.approx(tool_config.k_h)
    assert rmse == pytest.approx(tool_rmse, rel=0.05) and rmse < 0.03  # bar; paper 0.0217 on hardware
    assert online < 0.05


@pytest.mark.slow
def test_zn_linearizer_from_a_recorded_staircase_by_the_cli(tmp_path: Path, capsys) -> None:
    from pam_interfaces.rig import unwrap_ros_parameters
    from pam_tools.calibrate.linearizer import steady_states

    excite = tmp_path / "excite.yaml"
    rig_file = str(CONFIG / "single_pam_horizontal.yaml")
    with pytest.raises(SystemExit) as code:
        identify_main(
            ["excite", rig_file, "--procedure", "linearizer", "--points", "5", "--hold", "3", "--out", str(excite)]
        )
    assert code.value.code == 0 and "calib_linearizer" in capsys.readouterr().out
    parameters = unwrap_ros_parameters(yaml.safe_load(excite.read_text()), str(excite))
    bag = record(tmp_path / "bag", parameters, rig_section(parameters).defaults.duration_s)
    with pytest.raises(SystemExit) as code:
        identify_main(["linearizer", str(excite), str(bag)])
    assert code.value.code == 0
    lines = dict(line.split(": ", 1) for line in capsys.readouterr().out.strip().splitlines())
    outputs, pressures = (json.loads(lines[k]) for k in ("linearizer_output", "linearizer_pressure_pa"))
    assert len(pressures) >= 4 and np.all(np.diff(outputs) > 0)
    expected = steady_states(read_rig_file(rig_file), np.array(pressures), 3.0)
    np.testing.assert_allclose(outputs, expected, atol=5e-4)  # m
    # a bag without held levels is refused with one line
    _cli_error(capsys, "linearizer", str(excite), str(record(tmp_path / "closed", read_rig_file(rig_file), 0.3)))


def test_measured_pressure_input_recovers_the_muscle_without_the_regulator(tmp_path: Path) -> None:
    nominal, true, fit_params = perturbed("single_pam_horizontal", ("contractile_n_per_pa", "stiffness_n_per_m"))
    true["plant"]["params"]["regulator_time_constant_s"] *= 1.3  # not in the fit: bypassed by the measured input
    bag = record(tmp_path / "bag", true, 3.0)
    rig = rig_section(nominal)
    recording = load_recording(bag, rig.namespace, rig.outputs, rig.chambers, ("measured",))
    problem = Problem(rig, nominal["plant"], fit_params, [recording], input_kind="measured")
    assert problem.channel_names() == ["contraction"]
    result = fit(problem)
    for value, p in zip(result.values, fit_params, strict=True):
        truth = p.get(true["plant"]["params"])
        # the measured pressure held over each 2 ms period stands for the lagging true pressure: 3 %, no SE claim
        assert abs(value - truth) <= 0.03 * truth


def test_realtime_bag_replays_the_applied_pressure_in_arrival_order(tmp_path: Path) -> None:
    """A realtime plant holds the last applied pressure that arrived; a late one counts a period later."""
    from mcap.reader import make_reader

    parameters = read_rig_file(CONFIG / "single_pam.yaml")
    rig = rig_section(parameters)
    lockstep = record(tmp_path / "lockstep", parameters, 1.0)
    period_ns = round(rig.timing.period_s * 1e9)
    late = {10, 11, 12}
    writer = BagWriter(tmp_path / "realtime")
    with next(lockstep.glob("*.mcap")).open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            if channel.topic not in ("/pam/state", "/pam/pressure/measured", "/pam/pressure/applied"):
                continue
            k = message.log_time // period_ns
            offset = 0.1 if channel.topic != "/pam/pressure/applied" else (1.5 if k in late else 0.2)
            writer.add_topic(channel.topic, schema.name, qos_profiles(True, False, 1000))
            writer.write(channel.topic, message.log_time + round(offset * period_ns), message.data)
    writer.close()
    by_stamp = load_recording(lockstep, rig.namespace, rig.outputs, rig.chambers)
    arrival = load_recording(tmp_path / "realtime", rig.namespace, rig.outputs, rig.chambers)
    assert arrival.realtime and not by_stamp.realtime
    expected = by_stamp.applied_pa.copy()
    expected[10] = by_stamp.applied_pa[9]
    expected[11] = by_stamp.applied_pa[10]
    expected[12] = by_stamp.applied_pa[11]
    # the late command of tick 12 arrives after the one of tick 13 and overwrites it, as in the plant node
    expected[13] = by_stamp.applied_pa[12]
    assert not np.array_equal(expected, by_stamp.applied_pa)
    np.testing.assert_array_equal(arrival.applied_pa, expected)


def test_unwritable_outputs_are_refused_before_the_fit(tmp_path: Path, capsys) -> None:
    """--out, --report, --rig-out checked first: one line naming the option, nothing written anywhere."""
    rig_file, a_file = str(CONFIG / "single_pam.yaml"), tmp_path / "a_file"
    a_file.write_text("")
    fit_args = ("fit", rig_file, str(tmp_path / "no_bag"), "--params", "plant.params.regulator_time_constant_s")
    for option, extra in (
        ("--out", ("--out", str(a_file / "f.yaml"))),
        ("--out", ("--out", str(tmp_path))),
        ("--report", ("--out", str(tmp_path / "o" / "f.yaml"), "--report", str(a_file))),
        ("--rig-out", ("--out", str(tmp_path / "o" / "f.yaml"), "--rig-out", str(a_file / "rig.yaml"))),
    ):
        assert f"'{option}'" in _cli_error(capsys, *fit_args, *extra)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]
    rig_copy = tmp_path / "rig.yaml"
    rig_copy.write_text((CONFIG / "single_pam.yaml").read_text())
    bag = record(tmp_path / "bag", read_rig_file(rig_copy), 0.6)
    fit_args = ("fit", str(rig_copy), str(bag), "--params", "plant.params.regulator_time_constant_s")
    for option, extra, text in (
        ("--out", ("--out", str(rig_copy)), "rig file itself"),
        ("--out", ("--out", str(bag / "metadata.yaml")), "inside a bag directory"),
        ("--rig-out", ("--out", str(tmp_path / "f.yaml"), "--rig-out", str(tmp_path / "f.yaml")), "--out file"),
    ):
        err = _cli_error(capsys, *fit_args, *extra)
        assert f"'{option}'" in err and text in err, err
    assert rig_copy.read_text() == (CONFIG / "single_pam.yaml").read_text()


def _rewritten(source: Path, target: Path, change) -> Path:
    """A copy of a lockstep bag with change(topic, tick, msg) -> [(topic, log_ns, msg), ...] applied."""
    from mcap.reader import make_reader
    from rosbags.typesys import Stores, get_typestore

    store, writer, added = get_typestore(Stores.ROS2_KILTED), BagWriter(target), set()
    with next(source.glob("*.mcap")).open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            msg = store.deserialize_cdr(message.data, schema.name)
            for topic, log_ns, out in change(channel.topic, message.log_time, msg):
                if topic not in added:
                    writer.add_topic(topic, schema.name, qos_profiles(True, False, 1000))
                    added.add(topic)
                writer.write(topic, log_ns, bytes(store.serialize_cdr(out, schema.name)))
    writer.close()
    return target


def get_string_bag(directory: Path) -> Path:
    """A bag with the contract's topic names but std_msgs/String messages on them."""
    from rosbags.typesys import Stores, get_typestore

    store, writer = get_typestore(Stores.ROS2_KILTED), BagWriter(directory)
    data = bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    for topic in ("/pam/state", "/pam/pressure/applied", "/pam/pressure/measured"):
        writer.add_topic(topic, "std_msgs/msg/String", qos_profiles(True, False, 1000))
    for k in range(60):
        for topic in ("/pam/state", "/pam/pressure/applied", "/pam/pressure/measured"):
            writer.write(topic, k * 10_000_000, data)
    writer.close()
    return directory


@pytest.mark.slow
def test_malformed_bags_are_refused_naming_the_problem(tmp_path: Path, capsys) -> None:
    """NaN/inf, wrong lengths, duplicate or backward stamps, another rate, missing lockstep ticks: one line."""
    parameters = read_rig_file(CONFIG / "single_pam.yaml")
    rig = rig_section(parameters)
    good = record(tmp_path / "good", parameters, 1.0)  # 101 ticks at 100 Hz
    period = 10_000_000

    def at_tick(topic: str, ticks: range, edit):
        def change(t: str, log_ns: int, msg):
            if t == topic and log_ns // period in ticks:
                return edit(log_ns, msg)
            return [(t, log_ns, msg)]

        return change

    def setattr_(name, value):
        def edit(log_ns, msg):
            setattr(msg, name, value)
            return [(topic_of[id(edit)], log_ns, msg)]

        return edit

    def restamp(shift_ns: int, log_too: bool):
        def edit(log_ns, msg):
            t = log_ns + shift_ns
            msg.header.stamp.sec, msg.header.stamp.nanosec = t // 10**9, t % 10**9
            return [("/pam/state", t if log_too else log_ns, msg)]

        return edit

    topic_of: dict = {}
    cases = {
        "nan_state": ("/pam/state", range(50, 52), ("position", np.array([np.nan])), "2 message(s) with a NaN"),
        "inf_applied": ("/pam/pressure/applied", range(70, 71), ("effort", np.array([np.inf])), "infinite pressure"),
        "long_effort": ("/pam/pressure/measured", range(30, 31), ("effort", np.array([1.0, 2.0])), "2 effort value"),
        "no_position": ("/pam/state", range(30, 31), ("position", np.zeros(0)), "one position per channel"),
    }
    expected = {}
    for name, (topic, ticks, (field, value), text) in cases.items():
        edit = setattr_(field, value)
        topic_of[id(edit)] = topic
        expected[name] = (_rewritten(good, tmp_path / name, at_tick(topic, ticks, edit)), f"{topic}: ", text)
    dup = at_tick("/pam/state", range(40, 45), lambda log_ns, msg: [("/pam/state", log_ns, msg)] * 2)
    expected["dup"] = (_rewritten(good, tmp_path / "dup", dup), "/pam/state", "5 duplicate stamp(s)")
    back = at_tick("/pam/state", range(40, 41), restamp(-20 * period, log_too=False))
    expected["back"] = (_rewritten(good, tmp_path / "back", back), "/pam/state", "backward stamp(s)")
    gap = at_tick("/pam/state", range(60, 101), restamp(5 * period, log_too=True))
    expected["gap"] = (_rewritten(good, tmp_path / "gap", gap), "/pam/state", "5 tick(s) missing")
    string = get_string_bag(tmp_path / "string")
    expected["string"] = (string, "/pam/state is std_msgs/msg/String", "not sensor_msgs/msg/JointState")
    for name, (bag, topic, text) in expected.items():
        with pytest.raises(RecordingError) as err:
            load_recording(bag, rig.namespace, rig.outputs, rig.chambers, ("applied", "measured"), 50, 0.01)
        assert topic in str(err.value) and text in str(err.value), (name, str(err.value))
    # a bag of another rate (the horizontal rig's 500 Hz, same channel names) through the CLI
    other = record(tmp_path / "horizontal", read_rig_file(CONFIG / "single_pam_horizontal.yaml"), 0.3)
    out = tmp_path / "o" / "f.yaml"
    err = _cli_error(
        capsys,
        "fit",
        str(CONFIG / "single_pam.yaml"),
        str(other),
        "--params",
        "plant.params.mass_kg",
        "--out",
        str(out),
    )
    assert "2 ms apart" in err and "10 ms" in err and not out.parent.exists()
    # the untouched bag passes the same checks
    assert (
        load_recording(good, rig.namespace, rig.outputs, rig.chambers, ("applied", "measured"), 50, 0.01).ticks == 101
    )


@pytest.mark.slow
def test_standard_errors_match_the_scatter_over_noise_seeds() -> None:
    """The reported standard errors are the spread of the fitted values over independent sensor noise.

    8 seeds of the same single-PAM run (noise and 10 um / 1 mbar quantisation as in the rig file):
    the sample standard deviation of the fits over the mean reported SE was 0.50 (S) and 0.80 (tau)
    when measured; the band 0.3-2 is the 99.8 % range of that ratio for 7 degrees of freedom, and
    catches an SE off by a factor 4 or more either way (which the recovery tests above do not, upwards).
    """
    nominal = read_rig_file(CONFIG / "single_pam.yaml")
    rig = rig_section(nominal)
    schema = type(build_model(nominal["plant"]).params)
    names = [f"plant.params.{n}" for n in ("spring_n_per_m[2]", "regulator_time_constant_s")]
    fit_params = resolve(names, schema, nominal["plant"]["params"])
    values, errors = [], []
    for seed in range(8):
        true = copy.deepcopy(nominal)
        true["plant"]["seed"] = 1000 + seed
        result = run_inprocess(true, "pid", "steps", 3.0)
        recording = _recording_of(result, true, rig)
        fitted = fit(Problem(rig, nominal["plant"], fit_params, [recording]), check=False)
        values.append(fitted.values)
        errors.append(fitted.standard_errors)
    ratio = np.std(values, axis=0, ddof=1) / np.mean(errors, axis=0)
    assert np.all((ratio > 0.3) & (ratio < 2.0)), ratio


def _recording_of(result, parameters: dict, rig):
    import tempfile

    with tempfile.TemporaryDirectory() as directory:
        bag = write_inprocess_bag(Path(directory) / "bag", parameters, result, "pid", "steps")
        return load_recording(bag, rig.namespace, rig.outputs, rig.chambers, ("applied", "measured"))


def test_bad_validation_bags_excite_options_and_a_closed_loop_pwa_bag_are_one_line(tmp_path: Path, capsys) -> None:
    """A bad --validate bag is refused before the fit writes anything; excite checks --hold and
    --points; `pwa` on a bag that is not the excitation says so (it raised a ValueError before)."""
    rig_file = str(CONFIG / "single_pam.yaml")
    parameters = read_rig_file(rig_file)
    good = record(tmp_path / "good", parameters, 1.0)
    short = record(tmp_path / "short", parameters, 0.2)
    out = tmp_path / "o" / "f.yaml"
    params = ("--params", "plant.params.regulator_time_constant_s", "--out", str(out))
    err = _cli_error(capsys, "fit", rig_file, str(good), *params, "--validate", str(short))
    assert "short" in err and "too short" in err and not out.parent.exists()
    for option, value in (("--hold", "nan"), ("--hold", "-1"), ("--points", "0"), ("--points", "100000")):
        err = _cli_error(capsys, "excite", rig_file, "--procedure", "linearizer", option, value, "--out", str(out))
        assert option in err and value in err
    assert not out.parent.exists()
    assert "no complete step sequence" in _cli_error(capsys, "pwa", rig_file, str(good))
