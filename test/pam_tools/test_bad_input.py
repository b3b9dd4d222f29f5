"""Bad input to the tools: one line naming the problem, exit 2, no traceback, nothing written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import typing
from pathlib import Path

import numpy as np
import pytest
import yaml

from pam_interfaces.config import MAX_PARAMETER_FILE_BYTES, ConfigError, load_yaml_text, read_parameter_text
from pam_tools.bags.bag import BagWriter, qos_profiles

ROOT = Path(__file__).resolve().parents[2]
RIG = ROOT / "config" / "single_pam.yaml"


def tool(module: str, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def assert_one_line_refusal(result: subprocess.CompletedProcess[str], *words: str, code: int = 2) -> None:
    lines = result.stderr.strip().splitlines()
    assert result.returncode == code, result.stderr
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    for word in words:
        assert word in lines[0], lines[0]


def in_process(
    main: typing.Callable[[list[str]], None], argv: list[str], capsys: pytest.CaptureFixture[str]
) -> subprocess.CompletedProcess[str]:
    """A tool's main() run here (no interpreter start-up): its exit code and output."""
    capsys.readouterr()
    sigterm = signal.getsignal(signal.SIGTERM)  # pam-run's main() installs its own
    try:
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
    finally:
        signal.signal(signal.SIGTERM, sigterm)
    captured = capsys.readouterr()
    return subprocess.CompletedProcess(argv, exit_info.value.code, captured.out, captured.err)


def rig_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = RIG.read_text()
    assert old in text
    path = tmp_path / "variant.yaml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_rig_files_that_are_not_small_utf8_text_are_refused(tmp_path: Path) -> None:
    utf16 = tmp_path / "utf16.yaml"
    utf16.write_bytes(RIG.read_text().encode("utf-16"))
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(Path(sys.executable).read_bytes()[:4096])
    latin1 = tmp_path / "latin1.yaml"
    latin1.write_bytes("rig: {name: r\xe9sum\xe9}\n".encode("latin-1"))
    huge = tmp_path / "huge.yaml"
    huge.write_text("# padding\n" * (MAX_PARAMETER_FILE_BYTES // 10 + 1))
    for path, words in (
        (utf16, "NUL bytes"),
        (binary, "NUL bytes"),
        (latin1, "not UTF-8"),
        (huge, "larger than"),
        (Path("/dev/zero"), "not a regular file"),
        (tmp_path, "cannot read"),
        (tmp_path / "missing.yaml", "No such file"),
    ):
        with pytest.raises(ConfigError, match=words):
            read_parameter_text(path)
    out = tmp_path / "run"
    started = time.monotonic()
    result = tool("pam_tools.run.cli", "/dev/zero", "--out", str(out))
    assert_one_line_refusal(result, "/dev/zero", "not a regular file")
    assert time.monotonic() - started < 20.0  # was read without limit (killed after 23 s)
    assert_one_line_refusal(tool("pam_tools.run.cli", str(utf16), "--out", str(out)), "utf16.yaml", "UTF-8")
    assert not out.exists()


def test_numbers_are_typed_as_ros2_types_them() -> None:
    """PyYAML's YAML 1.1 reads 600_000.0 as a float and 1:30 as 90; ROS 2's parser reads strings."""
    document = load_yaml_text("a: 600_000.0\nb: '1:30'\nc: 1:30\nd: 3.0e6\ne: 1e-5\nf: 42\ng: 0.5\n", "t")
    assert document == {"a": "600_000.0", "b": "1:30", "c": "1:30", "d": 3.0e6, "e": 1e-5, "f": 42, "g": 0.5}
    assert isinstance(document["d"], float) and isinstance(document["f"], int)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--duration", "inf"), ("--duration", "'inf'")),
        (("--duration", "nan"), ("--duration", "'nan'")),
        (("--duration", "600_000.0"), ("--duration", "600_000.0")),
        (("--duration", "1:30"), ("--duration", "1:30")),
        (("--duration", "-1"), ("--duration",)),
        (("--duration", "1e12"), ("--duration", "ticks")),
        (("--set", "rig.limits.pressure_max_pa=600_000.0"), ("rig.limits.pressure_max_pa", "expected a number")),
        (("--set", "rig.watchdog.stale_periods=1:30"), ("rig.watchdog.stale_periods", "expected a number")),
        (
            ("--set", "rig.timing.integration_step_s=1e-9"),
            ("rig.timing.integration_step_s", "steps per control period"),
        ),
        (
            (
                "--set",
                "rig.timing.control_rate_hz=10000",
                "--set",
                "rig.timing.integration_step_s=1e-4",
                "--duration",
                "1e5",
            ),
            ("--duration", "ticks"),
        ),
        (("--set", "rig.limits.pressure_max_pa=[1"), ("--set rig.limits.pressure_max_pa", "not valid YAML")),
        (("--controller", "nope"), ("nope",)),
    ],
)
def test_pam_run_refuses_bad_numbers_before_start(
    tmp_path: Path, args: tuple[str, ...], words: tuple[str, ...], capsys: pytest.CaptureFixture[str]
) -> None:
    from pam_tools.run.cli import main

    out = tmp_path / "run"
    assert_one_line_refusal(in_process(main, [str(RIG), *args, "--out", str(out)], capsys), *words)
    assert not out.exists()  # no half-written run directory


@pytest.mark.slow
def test_numbers_in_the_rig_file_itself(tmp_path: Path) -> None:
    for old, new, key in (
        ("pressure_max_pa: 600000.0", "pressure_max_pa: 600_000.0", "pressure_max_pa"),
        ("control_rate_hz: 100.0", "control_rate_hz: 1:40", "control_rate_hz"),
    ):
        out = tmp_path / "run"
        result = tool("pam_tools.run.cli", str(rig_variant(tmp_path, old, new)), "--out", str(out))
        assert_one_line_refusal(result, key, "expected a number")
        assert not out.exists()


def test_out_that_is_a_file_or_cannot_be_written(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pam_tools.run.cli import main

    a_file = tmp_path / "a_file"
    a_file.write_text("keep me\n")
    assert_one_line_refusal(in_process(main, [str(RIG), "--out", str(a_file)], capsys), "--out", "not a directory")
    assert_one_line_refusal(
        in_process(main, [str(RIG), "--out", str(a_file / "run")], capsys), "--out", "not a directory"
    )
    assert_one_line_refusal(in_process(main, [str(RIG), "--out", "/proc/1/pam_run"], capsys), "--out", "cannot write")
    assert a_file.read_text() == "keep me\n"


def test_run_directory_lock_admits_one_writer(tmp_path: Path) -> None:
    from pam_tools.run.cli import LOCK_NAME, claim_run_directory

    out = tmp_path / "run"
    first = claim_run_directory(out)
    try:
        with pytest.raises(ConfigError, match="in use by another pam-run"):
            claim_run_directory(out)
    finally:
        os.close(first)
    second = claim_run_directory(out)  # released (also by the kernel when pam-run is killed)
    os.close(second)
    (out / "bag").mkdir()
    with pytest.raises(ConfigError, match="already holds a bag"):
        claim_run_directory(out)
    assert (out / LOCK_NAME).is_file()


def small_bag(directory: Path, ticks: int = 50, compression: str = "zstd") -> Path:
    """A complete rosbag2/MCAP directory (state, applied, emergency stop) written without DDS."""
    from pam_interfaces import messages

    writer = BagWriter(directory, compression, 4096, {"controller": "test"})
    stream = qos_profiles(reliable=True, transient_local=False, depth=1000)
    writer.add_topic("/pam/state", "sensor_msgs/msg/JointState", stream)
    writer.add_topic("/pam/pressure/applied", "sensor_msgs/msg/JointState", stream)
    writer.add_topic("/pam/emergency_stop", "std_msgs/msg/Bool", stream)
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Bool

    for k in range(ticks):
        stamp = (k + 1) * 10_000_000
        state = messages.state_msg(stamp, ["x"], np.array([0.001 * k]), np.zeros(1), np.zeros(1))
        writer.write("/pam/state", stamp, serialize_message(state))
        applied = messages.state_msg(stamp, ["p"], np.zeros(1), np.zeros(1), np.array([1000.0 * k]))
        writer.write("/pam/pressure/applied", stamp, serialize_message(applied))
    writer.write("/pam/emergency_stop", ticks * 10_000_000, serialize_message(Bool(data=True)))
    writer.close()
    return directory


def test_replay_input_checks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pam_tools.bags.replay import ReplayError, main, parse_remaps, plan

    recorded = ["/clock", "/pam/emergency_stop", "/pam/pressure/applied", "/pam/pressure/setpoint", "/pam/state"]
    chosen, skipped = plan(recorded, [], {})
    assert chosen == ["/clock", "/pam/state"]
    assert skipped == ["/pam/emergency_stop", "/pam/pressure/applied", "/pam/pressure/setpoint"]
    for wanted, remaps, words in (
        (["/pam/pressure/applied"], {}, "command topic"),
        (["/pam/pressure/applied"], {"/pam/pressure/applied": "/pam/other/applied"}, "out of /pam"),
        (["/pam/emergency_stop"], {"/pam/emergency_stop": "/pam/emergency_stop"}, "command topic"),
        (["/nope"], {}, "--topics /nope"),
        ([], {"/nope": "/x"}, "not in the bag"),
        ([], {"/pam/state": "relative/name"}, "absolute"),
        # a non-command topic of the same type remapped onto a command topic (measured -> applied)
        (["/pam/state"], {"/pam/state": "/pam/pressure/applied"}, "is a command topic name"),
        ([], {"/pam/state": "/pam/pressure/setpoint"}, "is a command topic name"),
        ([], {"/clock": "/sim/emergency_stop"}, "is a command topic name"),
    ):
        with pytest.raises(ReplayError, match=words):
            plan(recorded, wanted, remaps)
    chosen, skipped = plan(recorded, ["/pam/pressure/applied"], {"/pam/pressure/applied": "/replay/applied"})
    assert chosen == ["/pam/pressure/applied"] and skipped == []
    with pytest.raises(ReplayError, match="absolute ROS topic name"):
        plan(recorded, [], {"/pam/state": "/replay/state\n"})  # rclpy would raise on it after start
    for bad in ("nope", "/a:=", ":=/b", "a:=/b", "/pam/state\n:=/x"):
        with pytest.raises(ReplayError, match="FROM:=TO"):
            parse_remaps([bad])
    bag = small_bag(tmp_path / "bag")
    for args, words in (
        (("--rate", "0"), ("--rate",)),
        (("--rate", "inf"), ("--rate",)),
        (("--topics", "/nope"), ("/nope",)),
        (("--remap", "bad"), ("--remap",)),
        (("--topics", "/pam/pressure/applied"), ("command topic",)),
    ):
        assert_one_line_refusal(in_process(main, ["play", str(bag), *args], capsys), *words)


def test_truncated_bag_is_refused_by_analyze_and_replay(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pam_tools.bags import analyze, replay

    bag = small_bag(tmp_path / "bag", ticks=400)
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    out = tmp_path / "analysis"
    assert_one_line_refusal(
        in_process(analyze.main, [str(bag), "--out", str(out)], capsys), "truncated", "pam-bag repair"
    )
    assert not out.exists()
    assert_one_line_refusal(in_process(replay.main, ["play", str(bag)], capsys), "truncated")
    assert_one_line_refusal(
        in_process(replay.main, ["openloop", str(bag), str(RIG), "--controller", "pid"], capsys), "truncated"
    )
    assert_one_line_refusal(in_process(analyze.main, [str(tmp_path / "nope")], capsys), "not a bag directory")


@pytest.mark.slow
def test_rig_files_a_node_would_refuse_are_refused_before_start(tmp_path: Path) -> None:
    """FIFO (no hang), deep nesting, aliases, and values rcl's parameter parser refuses or mistypes."""
    from pam_interfaces.rig import read_rig_file

    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    started = time.monotonic()
    with pytest.raises(ConfigError, match="not a regular file"):
        read_parameter_text(fifo)  # a FIFO: opened, it would wait for a writer forever
    assert time.monotonic() - started < 1.0
    deep = tmp_path / "deep.yaml"
    deep.write_text("a: " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ConfigError, match="nested too deeply"):
        read_rig_file(deep)
    bomb = "\n".join(["    x0: &a0 {k: 1.0}"] + [f"    x{i}: &a{i} [*a{i - 1}, *a{i - 1}]" for i in range(1, 30)])
    for extra, words in (
        (bomb, "cannot use YAML aliases"),
        ("    junk: [1, 2.5]", "'junk': mixes double and integer"),
        ("    junk: [1, abc]", "'junk': mixes integer and string"),
        ("    junk: []", "'junk': is an empty array"),
        ("    junk: {}", "'junk': is an empty section"),
        ("    junk: null", "'junk': is null"),
        ("    junk: [[1.0], [2.0]]", "'junk': arrays hold only"),
        ("    junk: [{a: 1}]", "'junk': arrays hold only"),
    ):
        path = tmp_path / "variant.yaml"
        path.write_text(RIG.read_text().rstrip() + "\n" + extra + "\n")
        with pytest.raises(ConfigError, match=words):
            read_rig_file(path)
    for name in sorted((ROOT / "config").glob("*.yaml")):  # every shipped rig passes
        read_rig_file(name)


def test_set_values_a_node_would_refuse(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pam_tools.run import cli as run

    result = in_process(run.main, [str(RIG), "--out", str(tmp_path / "out"), "--duration", "1e-300"], capsys)
    assert_one_line_refusal(result, "--duration", "less than one control period")  # was a 0-period run, exit 0
    assert not (tmp_path / "out").exists()
    for value, words in (("[]", "empty array"), ("", "is null"), ("[1, 2.5]", "mixes")):
        out = tmp_path / "out"
        result = in_process(
            run.main, [str(RIG), "--out", str(out), "--set", f"rig.limits.pressure_max_pa={value}"], capsys
        )
        assert_one_line_refusal(result, "--set rig.limits.pressure_max_pa", *words.split(" "))
        assert not out.exists()


def test_crafted_bags_give_one_line_not_a_traceback(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A broken metadata.yaml, undecodable messages with valid CRCs, a FIFO as the .mcap."""
    from pam_tools.bags import analyze, replay
    from pam_tools.bags import tools as bag_tools

    for index, text in enumerate(("[]\n", "rosbag2_bagfile_information: {topics_with_message_count: 5}\n")):
        bag = small_bag(tmp_path / f"meta{index}")
        (bag / "metadata.yaml").write_text(text)
        result = in_process(bag_tools.main, ["info", str(bag)], capsys)
        assert result.returncode == 1 and "metadata.yaml is damaged" in result.stdout, result
        assert "Traceback" not in result.stdout + result.stderr
        assert_one_line_refusal(
            in_process(analyze.main, [str(bag), "--out", str(tmp_path / "a")], capsys), "metadata.yaml is damaged"
        )
        assert_one_line_refusal(in_process(replay.main, ["play", str(bag)], capsys), "metadata.yaml is damaged")
        repaired = in_process(bag_tools.main, ["repair", str(bag)], capsys)  # rewrites it from the MCAP
        assert repaired.returncode == 0 and "verified" in repaired.stdout, repaired
    garbage = tmp_path / "garbage"
    writer = BagWriter(garbage, "zstd", 4096, {"controller": "test"})
    writer.add_topic(
        "/pam/state", "sensor_msgs/msg/JointState", qos_profiles(reliable=True, transient_local=False, depth=10)
    )
    for k in range(5):
        writer.write("/pam/state", (k + 1) * 10_000_000, b"\x00\x01\x00\x00garbage!")
    writer.close()
    for main, argv in (
        (analyze.main, [str(garbage), "--out", str(tmp_path / "g")]),
        (replay.main, ["openloop", str(garbage), str(RIG), "--controller", "pid"]),
    ):
        result = in_process(main, argv, capsys)
        errors = [line for line in result.stderr.splitlines() if "error" in line]
        assert result.returncode == 2 and len(errors) == 1 and "Could not deserialize" in errors[0], result
        assert "Traceback" not in result.stderr
    fifo_bag = tmp_path / "fifo"
    fifo_bag.mkdir()
    os.mkfifo(fifo_bag / "bag_0.mcap")
    result = in_process(bag_tools.main, ["info", str(fifo_bag)], capsys)  # read, it would block forever
    assert result.returncode == 1 and "not a regular file" in result.stdout, result


def test_a_bag_is_never_overwritten_nor_repaired_while_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], ros_domain: int
) -> None:
    """A second recorder on an existing bag directory (e.g. `ros2 launch` twice, bag_directory `bag`)
    refuses and leaves the bag as it was; `pam-bag repair` refuses a bag a recorder is writing."""
    from pam_tools.bags import tools as bag_tools

    bag = small_bag(tmp_path / "bag")
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(FileExistsError, match="already holds a bag"):
        BagWriter(bag)
    recorder = subprocess.run(
        [
            sys.executable,
            "-m",
            "pam_tools.bags.recorder_node",
            "--ros-args",
            "-r",
            "__ns:=/pam",
            "--params-file",
            str(RIG),
            "-p",
            f"bag.directory:={bag}",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(ros_domain)},
    )
    errors = [line for line in recorder.stderr.splitlines() if line.startswith("error:")]
    assert recorder.returncode == 2 and len(errors) == 1 and "already holds a bag" in errors[0], recorder.stderr
    assert "Traceback" not in recorder.stderr
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before
    live = BagWriter(tmp_path / "live")  # a recorder writing, no summary yet
    live.add_topic(
        "/pam/state", "sensor_msgs/msg/JointState", qos_profiles(reliable=True, transient_local=False, depth=10)
    )
    live.write("/pam/state", 10_000_000, b"\x00\x01\x00\x00" + bytes(40))
    live.flush()
    assert_one_line_refusal(in_process(bag_tools.main, ["repair", str(tmp_path / "live")], capsys), "is in use")
    assert sorted(p.name for p in (tmp_path / "live").iterdir()) == ["live_0.mcap"]
    live.close()
    with bag_tools.exclusive(tmp_path / "live"):  # released by close()
        pass


def test_a_planted_lock_symlink_is_not_written_through(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pam_tools.run import cli as run

    precious = tmp_path / "precious.txt"
    precious.write_text("precious data\n")
    out = tmp_path / "out"
    out.mkdir()
    (out / run.LOCK_NAME).symlink_to(precious)
    result = in_process(run.main, [str(RIG), "--out", str(out), "--duration", "0.1"], capsys)
    assert_one_line_refusal(result, "--out", "symbolic link")
    assert precious.read_text() == "precious data\n"
    assert sorted(p.name for p in out.iterdir()) == [run.LOCK_NAME]


def test_repair_never_writes_through_planted_symlinks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pam_tools.bags import tools as bag_tools

    bag = small_bag(tmp_path / "bag", ticks=400)
    (bag / "metadata.yaml").unlink()
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    precious = tmp_path / "precious.txt"
    precious.write_text("precious data\n")
    for name in (f"{mcap.name}.repairing", "metadata.yaml.repairing"):  # as a killed repair or a prank leaves them
        (bag / name).symlink_to(precious)
    result = in_process(bag_tools.main, ["repair", str(bag)], capsys)
    assert result.returncode == 0 and "verified" in result.stdout, result
    assert precious.read_text() == "precious data\n"
    assert not any(p.is_symlink() for p in bag.iterdir())


@pytest.mark.slow
def test_run_names_a_node_would_choke_on(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--switch NAME@nan/-5/'', a standby twice or equal to the controller, a role `y`, --domain-id out of range."""
    from pam_tools.run import cli as run

    out = tmp_path / "out"
    for args, words in (
        (["--standby", "pid_fallback", "--switch", "pid_fallback@nan"], ("--switch", "finite")),
        (["--standby", "pid_fallback", "--switch", "pid_fallback@-5"], ("--switch", ">= 0")),
        (["--standby", "pid_fallback", "--switch", "pid_fallback@"], ("--switch",)),
        (["--standby", "pid"], ("--standby", "share a name")),
        (["--standby", "pid_fallback,pid_fallback"], ("--standby", "share a name")),
        (["--wait-for", "x,,y"], ("--wait-for", "'y'")),
        (["--wait-for", "Bad-Role"], ("--wait-for",)),
        (["--domain-id", "999"], ("--domain-id", "0-232")),
        (["--domain-id", "-1"], ("--domain-id", "0-232")),
    ):
        result = in_process(run.main, [str(RIG), "--out", str(out), "--duration", "0.5", *args], capsys)
        assert_one_line_refusal(result, *words)
        assert not out.exists()


def test_run_params_strings_stay_strings_for_rcl(tmp_path: Path) -> None:
    """`y`/`n` are booleans for rcl's parser: run_params.yaml quotes them (a node died on them)."""
    import rclpy
    from rclpy.parameter import Parameter

    from pam_tools.run.cli import RosParamDumper

    path = tmp_path / "run_params.yaml"
    path.write_text(
        yaml.dump({"/**": {"ros__parameters": {"k": "y", "l": ["a", "n"], "m": "N"}}}, Dumper=RosParamDumper)
    )
    context = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=context)
    try:
        node = rclpy.create_node("dump_check", context=context, automatically_declare_parameters_from_overrides=True)
        values = {name: node.get_parameter(name) for name in ("k", "l", "m")}
        assert [(p.type_, p.value) for p in values.values()] == [
            (Parameter.Type.STRING, "y"),
            (Parameter.Type.STRING_ARRAY, ["a", "n"]),
            (Parameter.Type.STRING, "N"),
        ]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.slow
def test_pam_run_tells_an_old_controller_name_its_new_one(tmp_path: Path) -> None:
    """A rig YAML (or --controller) with an old block name (RENAMED_CONTROLLERS): one line naming the new name."""
    old_rig = tmp_path / "my_rig.yaml"
    old_rig.write_text(
        RIG.read_text()
        .replace("\n      pid:\n", "\n      zn_pi:\n")
        .replace("controller: pid\n", "controller: zn_pi\n")
    )
    assert_one_line_refusal(
        tool("pam_tools.run.cli", str(old_rig), "--out", str(tmp_path / "a")), "controllers.zn_pi", "renamed to 'pid'"
    )
    assert_one_line_refusal(
        tool("pam_tools.run.cli", str(RIG), "--controller", "zn_pi", "--out", str(tmp_path / "b")),
        "controllers.zn_pi",
        "renamed to 'pid'",
    )
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_stray_setpoint_of_the_wrong_length_does_not_break_the_run_table(tmp_path: Path) -> None:
    """A setpoint with three pressures on a one-chamber rig (any node can publish one; the regulator
    refuses it) is left out of the run's table and counted, and the tick keeps the good setpoint."""
    from rclpy.serialization import serialize_message

    from pam_interfaces import messages
    from pam_tools.bags.runs import load_run

    writer = BagWriter(tmp_path / "bag", "zstd", 4096, {"controller": "test"})
    stream = qos_profiles(reliable=True, transient_local=False, depth=1000)
    for topic in ("/pam/state", "/pam/pressure/setpoint", "/pam/pressure/applied"):
        writer.add_topic(topic, "sensor_msgs/msg/JointState", stream)
    for k in range(20):
        stamp = (k + 1) * 10_000_000
        writer.write(
            "/pam/state",
            stamp,
            serialize_message(messages.state_msg(stamp, ["x"], np.zeros(1), np.zeros(1), np.zeros(1))),
        )
        good = messages.state_msg(stamp, ["p"], np.zeros(1), np.zeros(1), np.array([1000.0 * k]))
        writer.write("/pam/pressure/setpoint", stamp, serialize_message(good))
        writer.write("/pam/pressure/applied", stamp, serialize_message(good))
        if k in (5, 6):
            stray = messages.state_msg(stamp, ["a", "b", "c"], np.zeros(3), np.zeros(3), np.full(3, 9.0e5))
            writer.write("/pam/pressure/setpoint", stamp + 1, serialize_message(stray))
    writer.close()
    run = load_run(tmp_path / "bag")
    assert run.wrong_length == 2
    assert run.setpoint_pa.shape == (20, 1)
    assert run.setpoint_pa[6, 0] == 6000.0 and run.applied_pa[19, 0] == 19000.0


@pytest.mark.parametrize("value", ["fast", "", "Events", " events", "split\n"])
def test_a_bad_pam_executor_is_refused_before_any_node_starts(
    tmp_path: Path, value: str, ros_domain: int, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """$PAM_EXECUTOR reaches every node; a bad one is refused by pam-run itself: one line, exit 2, nothing
    made (not by the first node to read it: exit 1, "reference exited with code 2", a half-made run)."""
    from pam_tools.run.cli import main

    monkeypatch.setenv("PAM_EXECUTOR", value)
    out = tmp_path / "run"
    result = in_process(main, [str(RIG), "--out", str(out), "--domain-id", str(ros_domain)], capsys)
    assert_one_line_refusal(result, "$PAM_EXECUTOR", repr(value), "split, events, single_threaded")
    assert not out.exists()


def test_openloop_on_a_bag_without_the_runs_commands_names_what_is_missing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A bag of states and applied pressures only (e.g. a plant_daq excitation run): one line naming
    the topics openloop needs and the bag lacks (not a bare KeyError: '/pam/pressure/setpoint')."""
    from pam_tools.bags import replay

    bag = small_bag(tmp_path / "bag")
    result = in_process(replay.main, ["openloop", str(bag), str(RIG), "--controller", "pid"], capsys)
    assert_one_line_refusal(result, "/pam/pressure/measured", "/pam/reference", "/pam/pressure/setpoint")
    assert "/pam/state," not in result.stderr  # the bag has states: not named
