"""`rig_loop`: the realtime control loop of one rig in one process, as ros2_control's controller
manager runs it: one loop thread, read -> update -> write by direct calls, no DDS hop in the period.

    ros2 run pam_rigs rig_loop [--plant sim|daq] --ros-args -r __ns:=/pam \\
        --params-file config/single_pam.yaml --params-file run.yaml -p rig.timing.mode:=realtime

(`pam-run --mode realtime` starts a run this way by default; `--layout nodes` keeps one process per
node, for a controller on another host or in a user's own process.) The process holds the plant
(`plant_sim`, or `plant_daq` with `--plant daq`), the regulator, the reference and every controller
of the run (`selector.active`, `selector.standby`, `selector.fallback` and the `selector.schedule`
targets) as ROS nodes (`pam_loop.nodes`) with their names, parameters, lifecycle, services, topics
and /diagnostics. Threads:

- the loop thread: each period `pam_loop.cycle.LoopCycle.step` (plant, reference, laws, selector,
  regulator, plant write), then hands the tick's record to the publishing thread, beats the lifeline
  the guard process watches (`pam_loop.lifeline`, `pam_loop.guard`), and sleeps to the next deadline
  (`pam_loop.pacing`); with `loop.rt_priority` N > 0 at SCHED_FIFO N, the rest of the process at its
  own priority;
- the publishing thread (`pam_ros.realtime_publisher`): every topic of every tick, in order, off the
  loop's critical path; the bag gets every tick (the recorder is matched before tick 0);
- the executor threads (`pam_ros.runner`): services, parameters, lifecycle, the start-up barriers,
  operator topics; what they change reaches the loop as a command of its next tick.

Run time `t` is the tick count times the period (the clock of the laws, the reference, the selector
and the regulator's watchdog), so the plant simulation, which advances one period per tick, runs the
numbers of the in-process loop whatever the scheduler does; the stamps of the messages are the
samples' wall times, and a sample more than 1.5 periods after the one before is a missed deadline.

Long because: `LoopProcess` owns the start and stop order of the loop thread, the publishing thread,
the guard and the nodes (start, run, fault, close), which must be read together; the tick itself is
`pam_loop.cycle`.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from std_msgs.msg import String

from pam_control.reference import load_scenario
from pam_interfaces import messages
from pam_interfaces.config import ConfigError
from pam_interfaces.rig import RigConfig, rig_section
from pam_loop import wire
from pam_loop.cycle import LOOP_REPORT, ControllerSlot, LoopCycle, LoopSource, TickRecord, make_cycle
from pam_loop.guard import GuardSpec, GuardStartError, start_guard
from pam_loop.lifeline import Lifeline
from pam_loop.nodes import LoopControllerNode, LoopPlantNode, LoopReferenceNode, LoopRegulatorNode
from pam_loop.pacing import (
    LoopGate,
    Pacer,
    TickTiming,
    pin_thread,
    raise_thread_priority,
    request_short_slice,
    tighten_timer_slack,
)
from pam_loop.param_host import ParamHost, parameter_table
from pam_ros.barrier import wait_acked
from pam_ros.diagnostics import latency_summary, percentiles
from pam_ros.params import node_parameters, parameter
from pam_ros.rclpy_private import serialized_publisher
from pam_ros.realtime_publisher import RealtimePublisher
from pam_ros.runner import NodeSpec, run_nodes

NS_PER_S = messages.NS_PER_S
PUBLISH_BACKLOG_S = 2.0  # records the publishing thread may fall behind before ticks are dropped from topics
FAULT_EXIT = 3  # the plant's exit code for a fault that put the outputs safe
# How long another thread may hold the GIL once the loop thread wants it (CPython's default: 5 ms, more
# than a 1 kHz period): the publishing and executor threads give it up within this.
GIL_SWITCH_INTERVAL_S = 1e-4
# a tick's work is 30-100 us here: publish nothing this close to a wake-up (measured, single PAM 1 kHz,
# 6 s, idle 2-core VM, 3 runs each: 26 / 66 / 148 late ticks with it, 155 / 80 / 139 without)
GATE_MARGIN_NS = 150_000
MAX_STALL_LIMIT_S = 10.0
GUARD_CHECK_TICKS = 50  # how often the loop looks whether its guard still lives (a waitpid)
# services, lifecycle transitions and timers of the loop process: at most this many a second (a stray's
# 1,000 get_state calls a second push 1 % of the ticks past their deadline at SCHED_FIFO 50; ros2 lifecycle,
# the regulator's services and the barriers need a few)
EXECUTOR_CALLBACKS_PER_S = 200.0


def process_age_s() -> float:
    """Wall seconds since this process started (Linux: /proc; elsewhere NaN)."""
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        boot = next(
            float(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines() if line.startswith("btime")
        )
    except (OSError, StopIteration, IndexError, ValueError):
        return float("nan")
    started = boot + int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22 of stat: start time in clock ticks
    return time.time() - started


def loop_options(
    rt_priority: object, cpu: object, stall_limit_s: object, stale_limit_s: float
) -> tuple[int, int, float]:
    """`loop.rt_priority` (0, or SCHED_FIFO 2-99), `loop.cpu` (-1 or a CPU of this machine) and
    `loop.stall_limit_s` (0: the rig's stale limit, else at least that and at most MAX_STALL_LIMIT_S),
    checked: a ConfigError naming the one that is not."""
    cpus = os.cpu_count() or 1
    if type(rt_priority) is not int or not (rt_priority == 0 or 2 <= rt_priority <= 99):
        raise ConfigError("loop.rt_priority", f"{rt_priority!r}: 0 (none) or a SCHED_FIFO priority 2-99")
    if type(cpu) is not int or not -1 <= cpu < cpus:
        raise ConfigError("loop.cpu", f"{cpu!r}: -1 (any) or a CPU of this machine, 0-{cpus - 1}")
    if type(stall_limit_s) is int:
        stall_limit_s = float(stall_limit_s)
    if type(stall_limit_s) is not float or not (
        stall_limit_s == 0.0 or stale_limit_s <= stall_limit_s <= MAX_STALL_LIMIT_S
    ):
        raise ConfigError(
            "loop.stall_limit_s",
            f"{stall_limit_s!r}: 0 (the rig's stale limit, {stale_limit_s:g} s) or "
            f"{stale_limit_s:g}-{MAX_STALL_LIMIT_S:g} s",
        )
    return rt_priority, cpu, stall_limit_s


def controller_names(parameters: dict[str, Any]) -> list[str]:
    """The run's controllers, active first: `selector.active`, standby, fallback, schedule targets."""
    selector = parameters.get("selector", {})
    rig = rig_section(parameters)
    names = [str(selector.get("active") or rig.defaults.controller)]
    names += [str(n) for n in selector.get("standby", []) if n]
    names += [str(selector.get("fallback") or "")]
    names += [str(r).partition("@")[0].strip() for r in selector.get("schedule", []) if r]
    return list(dict.fromkeys(n for n in names if n))


class LoopProcess:
    """The parts of the loop process and its loop thread; built from the plant node's parameters."""

    def __init__(self, plant_kind: str) -> None:
        self.plant_kind = plant_kind
        self.done = False
        self.running = False
        self.exit_code = 0
        self.fault_reason = ""
        self._stop = threading.Event()
        self._loop_starting = threading.Event()  # ends the DAQ keep-alive (`_start_keep_alive`)
        self._keep_alive: threading.Thread | None = None
        self._pending_fault = ""  # a fault reported from another thread, in case no tick applies it
        self.by_source: dict[str, int] = {}  # who drove the ticks, by the loop's own count
        self._host_lost = False
        self._pending_note = ""  # a line for the log, written by the publishing thread (not the loop's)
        self.pacer: Pacer | None = None
        self._thread: threading.Thread | None = None
        self.k = 0
        self.start_wall_ns = 0
        self.startup_s = float("nan")  # process start to tick 0 [s]
        self.from_nodes_s = float("nan")  # the first node made to tick 0 [s]
        self.nodes_started_s = 0.0
        self.loop_cpu_s = 0.0  # the loop thread's CPU time so far
        self.priority_note = ""
        self.nodes: dict[str, Node] = {}
        self.param_host: ParamHost | None = None
        self.lifeline: Lifeline | None = None
        self.guard: subprocess.Popen[bytes] | None = None
        self.controllers: dict[str, LoopControllerNode] = {}

    # --- set-up (main thread, while the nodes are made) -----------------------------------
    def build(self, node: Node) -> None:
        """Rig, source, regulator, selector, reference and the controller slots, from `node`'s parameters."""
        self.nodes_started_s = time.monotonic()  # the first node (the plant) exists
        self.param_host = ParamHost()  # its imports while this process makes its nodes
        parameters = node_parameters(node)
        self.parameters = parameters
        self.rig: RigConfig = rig_section(parameters)
        if self.rig.timing.lockstep:
            raise ConfigError("rig.timing.mode", "rig_loop runs in realtime only; lockstep: pam-run's default graph")
        timing = self.rig.timing
        self.period_ns = round(timing.period_s * NS_PER_S)
        duration = float(parameter(node, "run.duration_s", self.rig.defaults.duration_s))
        self.last_tick = round(duration / timing.period_s)
        self.rt_priority, self.cpu, self.stall_limit_s = loop_options(
            parameter(node, "loop.rt_priority", 0),
            parameter(node, "loop.cpu", -1),
            parameter(node, "loop.stall_limit_s", 0.0),
            (self.rig.watchdog.stale_periods + 1) * timing.period_s,
        )
        scenario = str(parameter(node, "run.scenario", self.rig.defaults.scenario))
        reference = load_scenario(parameters, scenario, len(self.rig.outputs))
        names = controller_names(parameters)
        selector_params = parameters.get("selector", {})
        self.source = self._make_source(parameters)
        self._start_keep_alive()
        self.cycle = make_cycle(
            self.rig,
            self.source,
            reference,
            names,
            str(selector_params.get("fallback") or ""),
            [str(r) for r in selector_params.get("schedule", []) if r],
        )
        self.slots = self.cycle.slots
        self.roles = ("plant", "regulator", "reference", *["controller"] * len(self.slots))
        self.timing = TickTiming(self.period_ns)
        backlog = max(int(PUBLISH_BACKLOG_S * timing.control_rate_hz), 16)
        self.publisher: RealtimePublisher[TickRecord] = RealtimePublisher(self.publish_tick, backlog, "pam-publish")
        # the publishing thread publishes while the loop sleeps, not within GATE_MARGIN of its wake-up
        self.publisher.on_start = self._publisher_thread_start
        self.gate = LoopGate(min(GATE_MARGIN_NS, self.period_ns // 4), 2 * self.period_ns)
        self._last_active = self.cycle.selector.active
        self._send: dict[str, Callable[[bytes], None]] = {}
        self.report_dir = Path(str(parameters.get("bag", {}).get("directory", ""))).parent

    def _start_keep_alive(self) -> None:
        """A DAQ's device watchdog is armed with the source (before its other tasks, as a cDAQ needs) and
        expires after the stale limit: until the loop's first tick, this thread resets it every half period."""
        kick = getattr(getattr(self.source, "backend", None), "kick", None)
        if kick is None:
            return
        half_period_s = self.period_ns / NS_PER_S / 2

        def keep_alive() -> None:
            while not self._loop_starting.wait(half_period_s):
                kick()

        self._keep_alive = threading.Thread(target=keep_alive, name="pam-daq-keep-alive", daemon=True)
        self._keep_alive.start()

    def _stop_keep_alive(self) -> None:
        self._loop_starting.set()
        if self._keep_alive is not None:
            self._keep_alive.join()
            self._keep_alive = None

    def _make_source(self, parameters: dict[str, Any]) -> LoopSource:
        if self.plant_kind == "daq":
            from pam_hw.daq_node import DaqSource

            return DaqSource(parameters, self.rig)
        from pam_sim.plant_node import SimulatedSource

        return SimulatedSource(parameters, self.rig)

    def specs(self) -> list[NodeSpec[Any]]:
        """The nodes of the process in start order: plant (builds the loop), regulator, reference."""
        plant_name = "plant_daq" if self.plant_kind == "daq" else "plant_sim"

        def make_plant() -> LoopPlantNode:
            node = LoopPlantNode(plant_name, self)
            self.nodes["plant"] = node
            return node

        def make_regulator() -> LoopRegulatorNode:
            node = LoopRegulatorNode(self)
            self.nodes["regulator"] = node
            return node

        def make_reference() -> LoopReferenceNode:
            node = LoopReferenceNode(self)
            self.nodes["reference"] = node
            return node

        return [
            NodeSpec(make_plant, finished=lambda _: self.done, close=lambda _: self.close()),
            NodeSpec(
                make_regulator, close=lambda n: wait_acked([n.applied_pub, n.active_pub, n.diagnostics.publisher])
            ),
            NodeSpec(make_reference, close=lambda n: wait_acked([n.pub])),
        ]

    def controller_specs(self, _: list[Node]) -> list[NodeSpec[Any]]:
        """One lifecycle node per controller slot, configured and activated (`controller.autostart`)."""
        specs: list[NodeSpec[Any]] = []
        for slot in self.slots:

            def make(slot: ControllerSlot = slot) -> LoopControllerNode:
                node = LoopControllerNode(slot.name, slot, self)
                node.result_file = str(self.report_dir / f"{slot.name}_report.yaml") if self.report_dir.name else ""
                if node.autostart:
                    if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                        raise node.config_error or ConfigError(f"controllers.{slot.name}", "configure failed")
                    node.trigger_activate()
                self.controllers[slot.name] = node
                return node

            specs.append(NodeSpec(make, close=lambda n: n.close()))
        return specs

    # --- the loop thread -------------------------------------------------------------------
    def start(self) -> None:
        """Tick 0 now (the plant's barrier opened: every reader outside the process is matched)."""
        if self._thread is not None or self.done:
            return
        self.startup_s = process_age_s()
        self.from_nodes_s = time.monotonic() - self.nodes_started_s
        self.nodes["plant"].get_logger().info(
            f"graph ready; realtime loop of {self.last_tick} periods at {self.rig.timing.control_rate_hz:g} Hz, "
            f"controllers {', '.join(s.name for s in self.slots)} in this process; tick 0 {self.startup_s:.2f} s "
            f"after the process started, {self.from_nodes_s:.2f} s after its first node"
        )
        if self.param_host is not None and (why := self.param_host.wait_ready()):
            self.nodes["plant"].get_logger().error(f"{why}: no parameter services in this run")
        self._send = self._senders()
        self._warm_up()
        self.publisher.start()
        self.running = True
        self._thread = threading.Thread(target=self._run, name="pam-loop", daemon=True)
        self._thread.start()

    def start_helpers(self) -> None:
        """The guard (watching before tick 0) and the parameter host, once every node is made: their
        start-up overlaps the barrier's, not the first ticks."""
        self.start_guard()
        self.start_param_host()

    def start_guard(self) -> None:
        """`rig_guard` on this process's lifeline; no run without it (a ConfigError naming why)."""
        timing = self.rig.timing
        stale_limit_s = (self.rig.watchdog.stale_periods + 1) * timing.period_s
        trip_after_s = self.stall_limit_s or stale_limit_s
        shm = Path("/dev/shm")
        path = (shm if shm.is_dir() else Path(tempfile.gettempdir())) / f"pam_loop_{os.getpid()}.lifeline"
        safe = [self.rig.limits.safe_pressure_pa] * len(self.rig.chambers)
        self.lifeline = Lifeline.create(path, len(safe), safe, trip_after_s)
        report = str(self.report_dir / "guard.json") if self.report_dir.name else ""
        spec = GuardSpec(
            lifeline=str(path),
            loop_pid=os.getpid(),
            trip_after_s=trip_after_s,
            poll_s=trip_after_s,  # the guard wakes at the heartbeat's deadline anyway: the cheapest, as precise
            report=report,
            **self._guard_output(),
        )
        try:
            self.guard = start_guard(spec)
        except GuardStartError as err:
            raise ConfigError("loop.guard", str(err)) from None

    def _guard_output(self) -> dict[str, Any]:
        """How the guard makes this rig safe: the lifeline's registers (simulation, or a fake DAQ without a
        device file), the fake device's AO registers, or its own AO task on the NI device."""
        config = getattr(self.source, "config", None)
        if config is None or (config.backend == "fake" and not config.fake_device):
            return {"output": "sim"}
        bridge = self.source.bridge  # type: ignore[attr-defined]  # a DaqSource
        volts = bridge.safe_volts()
        names = list(config.analog_outputs)
        channels = tuple(config.analog_outputs[name].physical for name in names)
        common = {"channels": channels, "safe_volts": tuple(float(volts[name]) for name in names)}
        if config.backend == "fake":
            return {"output": "fake_daq", "device": config.fake_device, "device_name": config.device, **common}
        return {"output": "nidaqmx", "device": config.device, **common}

    def start_param_host(self) -> None:
        """The nodes' parameter services, in a process of their own (`pam_loop.param_host`)."""
        if self.param_host is not None:
            self.param_host.serve(
                self.rig.namespace, {name: parameter_table(node) for name, node in self._all_nodes().items()}
            )

    def _all_nodes(self) -> dict[str, Node]:
        return {node.get_name(): node for node in [*self.nodes.values(), *self.controllers.values()]}

    def _publisher_thread_start(self) -> None:
        """The publishing thread: precise short waits for its turn (a short time slice for it as well was
        measured worse: 140-189 late ticks of 6000 at 1 kHz against 39-98)."""
        tighten_timer_slack()

    def _senders(self) -> dict[str, Callable[[bytes], None]]:
        """The per-tick topics' serialized publish, the GIL released while the middleware writes
        (`pam_ros.rclpy_private.serialized_publisher`): publishers that live as long as the process."""
        plant, reference, regulator = self.nodes["plant"], self.nodes["reference"], self.nodes["regulator"]
        assert isinstance(plant, LoopPlantNode) and isinstance(reference, LoopReferenceNode)
        assert isinstance(regulator, LoopRegulatorNode)
        publishers = {
            "state": plant.state_pub,
            "measured": plant.measured_pub,
            "clock": plant.clock_pub,
            "reference": reference.pub,
            "applied": regulator.applied_pub,
        }
        return {name: serialized_publisher(publisher) for name, publisher in publishers.items()}

    @staticmethod
    def _warm_up() -> None:
        """First calls that cost milliseconds (lazy imports, first-use set-up) made before tick 0, not
        between two ticks on the publishing thread, which shares the GIL with the loop."""
        latency_summary([1.0, 2.0, 3.0])
        wire.joint_state(0, ["x"], [0.0], [0.0], [0.0], "x")
        wire.reference(0, ["x"], [0.0], [0.0], [0.0])
        wire.clock(0)
        messages.time_msg(0)

    def _run(self) -> None:
        """The loop thread: ticks 0 .. last_tick on the deadline grid, each one's record to the publishing
        thread and a beat to the guard; at the end, or on any fault, the outputs safe by its own hand."""
        tighten_timer_slack()
        notes = [raise_thread_priority(self.rt_priority) if self.rt_priority else request_short_slice()]
        notes.append(pin_thread(self.cpu))
        self.priority_note = "; ".join(n for n in notes if n)
        self.pacer = pacer = Pacer(self.period_ns, gate=self.gate)
        lifeline = self.lifeline
        assert lifeline is not None  # start_guard ran before the barrier opened
        try:
            self._run_ticks(pacer, lifeline)
        finally:
            self.gate.sleeping(2**62)  # no more ticks: the publishing thread's turn for good
            self.running = False
            self.done = True

    def _run_ticks(self, pacer: Pacer, lifeline: Lifeline) -> None:
        self._stop_keep_alive()  # a DAQ's device watchdog: the ticks reset it from here on
        self.start_wall_ns = time.time_ns()
        pacer.start()
        try:
            while not self._stop.is_set() and self.k <= self.last_tick:
                stamp = time.time_ns()
                record = self.cycle.step(self.k, stamp, self.k * self.period_ns / NS_PER_S)
                lifeline.beat(record.applied_pa.tolist())
                self.timing.record(stamp, record.latency_ns)
                self.loop_cpu_s = time.thread_time()
                self.publisher.put(record)
                self.by_source[record.source] = self.by_source.get(record.source, 0) + 1
                if self.k % GUARD_CHECK_TICKS == 0:
                    self._check_helpers()
                self.k += 1
                if self.k <= self.last_tick:
                    pacer.wait()
        except RuntimeError as err:  # a DAQ fault: the source is at its safe output already
            self._end_fault(f"plant source fault, outputs safe: {err}")
        except Exception as err:  # whatever broke the loop: the outputs go safe below
            self._end_fault(f"loop error, outputs safe: {type(err).__name__}: {err}")
        if self._pending_fault and not self.fault_reason:  # queued after the last tick took commands
            self._end_fault(self._pending_fault)
        self._finish_outputs(lifeline)

    def _check_helpers(self) -> None:
        """The guard must live (no run without it: a RuntimeError ends the run safe); a parameter host that
        ended is said once (the run goes on without parameter services)."""
        if self.guard is not None and self.guard.poll() is not None:
            raise RuntimeError(f"the guard process ended (exit {self.guard.returncode}): no run without it")
        host = self.param_host
        if host is not None and not self._host_lost and host.process.poll() is not None:
            self._host_lost = True
            self._pending_note = f"the parameter host ended (exit {host.process.returncode}): no parameter services"

    def _finish_outputs(self, lifeline: Lifeline) -> None:
        """The loop's last act: outputs safe by its own hand, then the guard released (it would take the
        end of the beats for a stall). A source that cannot write any more is safe by its own fault path."""
        try:
            self.source.safe()
        except RuntimeError as err:
            self._end_fault(f"plant source fault at the end, outputs safe: {err}")
        lifeline.beat(lifeline.safe)
        lifeline.finish()

    def _end_fault(self, reason: str) -> None:
        self.fault_reason = reason
        self.exit_code = FAULT_EXIT

    def fault(self, reason: str) -> None:
        """Outputs safe and the run over, from any thread (applied by the loop at its next tick)."""
        self._pending_fault = reason

        def act(cycle: LoopCycle, t_s: float) -> None:
            cycle.emergency_stop(t_s, reason)
            self.source.safe()
            self._end_fault(reason)
            self._stop.set()

        if self.running:
            self.cycle.command(act)
        elif not self.done:
            self.source.safe()
            self._end_fault(reason)
            self.done = True
        self.nodes["plant"].get_logger().error(reason)

    def cycle_time_s(self) -> float:
        return self.k * self.period_ns / NS_PER_S

    # --- publishing (the publishing thread) -----------------------------------------------
    def publish_tick(self, record: TickRecord) -> None:
        """Every topic of one tick, as the separate graph publishes them."""
        plant, reference = self.nodes["plant"], self.nodes["reference"]
        regulator = self.nodes["regulator"]
        assert isinstance(plant, LoopPlantNode) and isinstance(regulator, LoopRegulatorNode)
        assert isinstance(reference, LoopReferenceNode)
        rig, stamp, m, turn, send = self.rig, record.stamp_ns, record.measurement, self.gate.wait_turn, self._send
        turn()
        send["state"](wire.joint_state(stamp, rig.outputs, m.position.tolist(), m.velocity.tolist(), m.effort.tolist()))
        turn()
        send["measured"](wire.pressures(stamp, rig.chambers, m.pressure_pa.tolist()))
        r = record.reference
        turn()
        send["reference"](
            wire.reference(stamp, rig.outputs, r.position.tolist(), r.velocity.tolist(), r.acceleration.tolist())
        )
        turn()
        send["applied"](wire.pressures(stamp, rig.chambers, record.applied_pa.tolist(), record.source))
        for name, setpoint in record.setpoints.items():
            publisher = getattr(self.controllers.get(name), "setpoint_pub", None)  # None: cleaned up
            if publisher is not None:  # a lifecycle publisher: rclpy's publish (it checks its handle)
                turn()
                try:
                    publisher.publish(wire.pressures(stamp, rig.chambers, setpoint.tolist(), name))
                except Exception as err:  # destroyed meanwhile by a cleanup: that message only
                    if len(self.publisher.errors) < 10:
                        self.publisher.errors.append(err)
        if record.active != self._last_active:
            self._last_active = record.active
            regulator.active_pub.publish(String(data=record.active))
            regulator.throttled.info(
                "drives", f"t={record.t_s:.3f} s: controller '{record.active}' drives the regulator"
            )
        if record.k % rig.timing.clock_every_ticks == 0:
            send["clock"](wire.clock(stamp))
        if self._pending_note:
            plant.get_logger().error(self._pending_note)
            self._pending_note = ""
        if (record.k % max(int(rig.timing.control_rate_hz), 1) == 0 and record.k > 0) or record.k == self.last_tick:
            turn()
            self.publish_diagnostics(record)

    def publish_diagnostics(self, record: TickRecord) -> None:
        """/diagnostics of plant, regulator and controllers (once a second of run time, and at the end)."""
        plant, regulator = self.nodes["plant"], self.nodes["regulator"]
        assert isinstance(plant, LoopPlantNode) and isinstance(regulator, LoopRegulatorNode)
        stamp = messages.time_msg(record.stamp_ns)
        wall = (record.stamp_ns - self.start_wall_ns) / NS_PER_S
        level, message = (2, f"fault: {self.fault_reason}") if self.fault_reason else (0, "ok")
        plant.diagnostics.publish(
            stamp,
            {
                "tick": record.k,
                "late_ticks": self.timing.late_ticks,
                "skipped_periods": self.pacer.skipped if self.pacer is not None else 0,
                "publisher_errors": len(self.publisher.errors),
                "worst_gap_ms": f"{self.timing.worst_gap_ns / 1e6:.3f}",
                "clamped_commands": self.cycle.plant_clamped,
                "publisher_dropped": self.publisher.dropped,
                "publisher_behind_max": self.publisher.most_behind,
                "loop_thread_cpu_us_per_tick": f"{self.loop_cpu_s / max(record.k + 1, 1) * 1e6:.1f}",
                "publisher_thread_cpu_us_per_tick": f"{self.publisher.cpu_s / max(record.k + 1, 1) * 1e6:.1f}",
                "sim_time_s": f"{record.t_s:.6f}",
                "wall_time_s": f"{wall:.3f}",
                "real_time_factor": f"{record.t_s / wall:.3f}" if wall > 0 else "0",
                "layout": "loop",
                "startup_s": f"{self.startup_s:.3f}",
                "startup_from_nodes_s": f"{self.from_nodes_s:.3f}",
                "loop_priority": self.priority_note
                or (f"SCHED_FIFO {self.rt_priority}" if self.rt_priority else "normal"),
            },
            level,
            message,
        )
        self._publish_regulator_diagnostics(regulator, stamp)
        for slot in self.slots:
            node = self.controllers.get(slot.name)
            if node is None or node.diagnostics is None:
                continue
            samples, slot.compute_s = np.asarray(slot.compute_s) * 1e6, []
            values: dict[str, Any] = {
                "controller": slot.name,
                "active": slot.active,
                "ticks": slot.ticks,
                "law_error": slot.error or "none",
            }
            if samples.size:
                values["compute_us_median"] = f"{percentiles(samples, 50)[0]:.1f}"
                values["compute_us_max"] = f"{samples.max():.1f}"
            node.diagnostics.publish(stamp, values, 2 if slot.error else 0, slot.error or "ok")

    def _publish_regulator_diagnostics(self, regulator: LoopRegulatorNode, stamp: Any) -> None:
        core = self.cycle.regulator
        c = core.counters
        level, message = (1, "watchdog: stale setpoints, failing safe") if core.stale else (0, "ok")
        if core.latched:
            level, message = 2, f"latched safe: {core.latched_summary()}"
        regulator.diagnostics.publish(
            stamp,
            {
                "applied_pa": core.applied.tolist(),
                "accepted": c.accepted,
                "rejected_nonfinite": c.rejected_nonfinite,
                "rejected_wrong_length": c.rejected_wrong_length,
                "rejected_out_of_order": c.rejected_out_of_order,
                "rejected_future": c.rejected_future,
                "rejected_too_old": c.rejected_too_old,
                "clipped": c.clipped,
                "slew_limited": c.slew_limited,
                "stale_events": c.stale_events,
                "watchdog": "stale" if core.stale else "ok",
                "active_controller": self.cycle.selector.active,
                "latched": core.latched_summary() or "no",
                "rejected_latched": c.rejected_latched,
                "refused_select_requests": regulator.refused_requests,
                "law_errors": self.cycle.law_errors,
                "commands_dropped": self.cycle.commands_dropped,
                **latency_summary(self.timing.take_latency_ms()),
            },
            level,
            message,
        )

    # --- the end ---------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the loop (outputs safe on a DAQ), publish what is queued, flush to the recorder."""
        self._stop.set()
        self._stop_keep_alive()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            if self._thread.is_alive():  # stuck in a tick: the guard, not this thread, makes it safe
                self.nodes["plant"].get_logger().error("the loop thread did not end; left to the guard")
                return
        self.running = False
        self.publisher.stop()
        if self.param_host is not None:
            self.param_host.stop()
        plant = self.nodes.get("plant")
        close = getattr(self.source, "close", None)
        if close is not None:
            close()  # a DAQ's outputs safe first
        self._release_guard()
        self._write_report()

        if self.fault_reason and plant is not None:
            plant.get_logger().error(self.fault_reason)
        if isinstance(plant, LoopPlantNode):
            wait_acked([plant.state_pub, plant.measured_pub, plant.clock_pub, plant.diagnostics.publisher])
            message = f"run complete: {self.k - 1} periods" if not self.fault_reason else "run ended on a fault"
            plant.get_logger().info(message)

    def _write_report(self) -> None:
        """Who drove each tick by the loop's own count, and the periods it passed over, for pam-run's
        verdict: the bag's record can hold a stray's messages under the regulator's name."""
        if not self.report_dir.name:
            return
        report = {
            "ticks": self.k,
            "skipped_periods": self.pacer.skipped if self.pacer is not None else 0,
            "ticks_by_source": self.by_source,
            "fault": self.fault_reason,
        }
        with contextlib.suppress(OSError):
            (self.report_dir / LOOP_REPORT).write_text(json.dumps(report, indent=1) + "\n")

    def _release_guard(self) -> None:
        """The outputs are safe by the loop's own hand: the guard ends without writing."""
        if self.lifeline is None:
            return
        self.lifeline.finish()
        if self.guard is not None:
            try:
                self.guard.wait(2.0)
            except subprocess.TimeoutExpired:
                self.guard.kill()
        self.lifeline.close(unlink=True)


def run_loop(plant_kind: str) -> int:
    """Run the loop process; its exit code (0 complete, 2 a configuration error, 3 a fault)."""
    loop = LoopProcess(plant_kind)
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    code = run_nodes(
        loop.specs(),
        more=loop.controller_specs,
        made=lambda _: loop.start_helpers(),
        callbacks_per_s=EXECUTOR_CALLBACKS_PER_S,
    )
    return code or loop.exit_code


def plant_option(args: list[str]) -> str:
    """`--plant sim|daq` among the arguments before `--ros-args` (default sim)."""
    import argparse

    parser = argparse.ArgumentParser(prog="rig_loop", description=__doc__.split("\n\n")[0])
    parser.add_argument("--plant", choices=("sim", "daq"), default="sim")
    return str(parser.parse_args(args).plant)


def main(run: Callable[[str], int] = run_loop) -> None:
    own = sys.argv[1 : sys.argv.index("--ros-args")] if "--ros-args" in sys.argv else sys.argv[1:]
    kind = plant_option(own)
    if kind == "daq":
        from pam_hw.daq_node import daq_exit_code

        raise SystemExit(daq_exit_code(lambda: run(kind)))
    raise SystemExit(run(kind))


if __name__ == "__main__":
    main()
