"""`regulator`: the pressure-regulator driver node, backend `sim`, with the controller selector.

Takes pressure/setpoint, lets through only the active controller's (`pam_control.selector`),
applies `pam_control.regulator.PressureRegulator` (stamps judged on the regulator's own
clock, NaN/inf rejected, clamp, slew, watchdog) and publishes pressure/applied with the
setpoint's stamp and source; the simulated plant consumes it (its model holds the
regulator's lag).

The own clock: in lockstep the tick being served (the latest `state` stamp, from the
plant, the graph's clock source); a setpoint of the next tick that overtakes its state
waits for it (one per tick). In realtime the wall time at which a setpoint is received; there
the regulator has no `state` subscription (`topics.GRAPH`: it reads `state` in lockstep only,
one delivery fewer per period) and its /diagnostics come on a 1 s wall timer.
Each tick (lockstep: each state; realtime: the node's own timer) first applies due
controller switches (`select_controller`, `selector.schedule`), then the watchdog: a
command older than `stale_periods` periods on the own clock makes it publish the safe (or
held) pressure itself, with source `watchdog`. In lockstep every tick gets one applied
pressure: a tick the active controller missed (the plant held its pressure until its
lockstep timeout) is closed on the next state with the pressure held, source `held`, so the
record has no gap and standby controllers (which run a tick on the applied pressure of the
tick before) keep computing. A tick has exactly one applied pressure: a setpoint that comes
after its tick was closed (held, watchdog, emergency stop) is judged (so a controller one tick
behind the watchdog catches up) but not published, and counted (`late_not_published`): the
plant had already applied the first one. The clock is the plant's:
the states of the plant on `state` (`pam_ros.provenance`: the node of the plant's name, else the
first sender; a second one, a stray node or a replayed bag, is ignored and counted,
`foreign_states`: else one forged state made the regulator close the plant's current tick as
`held`, which the plant took as its command). When the fallback
takes over (lockstep), the watchdog watches it from its own last good setpoint
(`PressureRegulator.hand_over`; finite and stamped in the window, a refused one does not
count): a live fallback's command is the next one applied, deterministically; realtime has
no hand-over (its watchdog runs from the last accepted command, as before).

Emergency stop: `emergency_stop` (std_msgs/Bool; `true` held until `false`) or the
`regulator/emergency_stop` service (std_srvs/Trigger, answered once the safe pressure is
published and acknowledged). `regulator/reset` clears it only once the stop has been released:
a topic stop by `false` on the topic, a service stop by the `regulator/release_stop` service (a bare
reset, from anyone on the domain, leaves a service stop in force); it says what it cleared and who
publishes on `emergency_stop`. Parameters are read-only for the run (`pam_ros.params`).

Senders: each controller name (`header.frame_id`) is bound to the publisher that first used
it (`pam_control.senders`); a second live publisher claiming the same name latches the safe
pressure and names both nodes (a spoofer with stamps just ahead of the own clock would
otherwise drive the rig and lock the real controller out). Reset forgets the bindings.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.subscription import MessageInfo
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from pam_control.regulator import PressureRegulator
from pam_control.selector import Selector
from pam_control.senders import SenderBinding
from pam_interfaces import messages, topics
from pam_interfaces.rig import rig_section
from pam_ros.barrier import GraphBarrier, wait_acked
from pam_ros.diagnostics import Diagnostics, latency_summary
from pam_ros.endpoints import role_endpoints, wall_timer
from pam_ros.logs import ThrottledLog
from pam_ros.params import node_kwargs, node_parameters, parameter, parameter_service
from pam_ros.provenance import RunPublisher
from pam_ros.runner import NodeSpec, run_nodes

NS_PER_S = messages.NS_PER_S
PENDING_MAX = 16  # lockstep: setpoints of the next tick kept until its state arrives
LATENCY_SAMPLES_MAX = 100_000  # per diagnostics report; a flood of setpoints cannot grow memory
REALTIME_CHECKS_PER_PERIOD = 2
ESTOP_ACK_TIMEOUT_S = 0.2  # blocks the node (latched safe anyway); acks come with DDS heartbeats
DIAGNOSTICS_PERIOD_S = 1.0  # wall; realtime /diagnostics (lockstep: every control_rate_hz ticks, 1 s of sim time)


class RegulatorNode(Node):
    """Adapts the regulator core to setpoint/applied topics and the plant tick."""

    def __init__(self, *, plant_direct: bool = False) -> None:
        """`plant_direct`: the plant node of this process (`pam_sim.rig_side_node`) takes each applied
        pressure by a direct call (`applied_listener`), not over DDS: the barrier waits for no plant
        reader of `pressure/applied`."""
        super().__init__("regulator", **node_kwargs())
        self.throttled = ThrottledLog(self.get_logger())  # per-message lines: cheap when suppressed
        parameters = node_parameters(self)
        self.rig = rig_section(parameters)
        self.lockstep = self.rig.timing.lockstep
        # realtime: the watchdog checks every half period, so a command may come up to half a period late
        # without a trip and the safe pressure still comes within stale_periods + 1 periods
        self.watch_period_s = self.rig.timing.period_s / (1 if self.lockstep else REALTIME_CHECKS_PER_PERIOD)
        self.regulator = PressureRegulator(
            self.rig.limits,
            self.rig.watchdog,
            len(self.rig.chambers),
            self.rig.timing.period_s,
            check_period_s=self.watch_period_s,
        )
        period = self.rig.timing.period_s
        schedule = [str(r) for r in parameter(self, "selector.schedule", [""]) if r]
        standby = [str(n) for n in parameter(self, "selector.standby", [""]) if n]
        known = {*standby, *(r.partition("@")[0].strip() for r in schedule)}
        self.selector = Selector(
            active=str(parameter(self, "selector.active", self.rig.defaults.controller)),
            fallback=str(parameter(self, "selector.fallback", "")),
            stale_after_s=self.rig.watchdog.stale_periods * period,
            known=frozenset(known),
        )
        for request in schedule:
            self.selector.request(request, 0.0)
        self.now_s = 0.0
        self.standby = 0
        self.foreign = 0  # setpoints whose frame_id is no controller of this run
        self.refused_requests = 0
        self._pending: list[tuple[JointState, np.ndarray]] = []  # lockstep: next tick's setpoints
        self._estop_held = False  # a `true` on emergency_stop not yet followed by `false`
        self._service_stop_held = False  # a regulator/emergency_stop not yet followed by regulator/release_stop
        self.senders = SenderBinding()
        self._good_heard_s: dict[str, float] = {}  # lockstep: own time of each controller's last good setpoint
        self.late = 0  # lockstep: setpoints accepted for a tick already closed, not published
        self._conflicting: set[bytes] = set()  # publishers found claiming a bound name (until reset)
        self._active_answered = False  # lockstep: the active sent a finite, not future setpoint since the last state
        self._active_heard_s: float | None = None  # lockstep: own time of the active's last such setpoint
        self.waited_for_controller = 0  # lockstep: held ticks that waited for an answering controller (serve_tick)
        self.waits_in_vain = 0  # lockstep: of those, ticks the controller did not answer in time (closed as held)
        self._waited_ns: int | None = None  # lockstep: the tick last waited for
        self._may_wait = True  # lockstep: False from a wait in vain until a command is accepted (or a switch)
        ns = self.rig.namespace
        callbacks: dict[str, Callable[..., None]] = {topics.SETPOINT: self.on_setpoint}
        if self.lockstep:  # the clock; realtime: the wall clock, no state subscription (topics.GRAPH)
            callbacks[topics.STATE] = self.on_tick
        callbacks |= {topics.SELECT_CONTROLLER: self.on_select, topics.EMERGENCY_STOP: self.on_emergency_stop}
        self.endpoints = role_endpoints(self, "regulator", ns, callbacks, lockstep=self.lockstep)
        self.applied_listener: Callable[[JointState], None] | None = None  # the fused plant's input
        self.applied_pub = self.endpoints.publishers[topics.APPLIED]
        self.active_pub = self.endpoints.publishers[topics.ACTIVE_CONTROLLER]
        self.setpoint_sub = self.endpoints.subscriptions[topics.SETPOINT]
        self.state_topic = topics.resolve(ns, topics.STATE)
        # lockstep: the one publisher whose states count (the plant: pam_ros.provenance), the clock
        self.clock_source = (
            RunPublisher(self, self.state_topic, topics.STATE, ns, "ignored: the regulator's clock is the plant's")
            if self.lockstep
            else None
        )
        self.estop_sub = self.endpoints.subscriptions[topics.EMERGENCY_STOP]
        self.reset_srv = self.create_service(Trigger, topics.resolve(ns, topics.RESET_SERVICE), self.on_reset)
        self.estop_srv = self.create_service(
            Trigger, topics.resolve(ns, topics.EMERGENCY_STOP_SERVICE), self.on_emergency_stop_service
        )
        self.release_srv = self.create_service(
            Trigger, topics.resolve(ns, topics.RELEASE_STOP_SERVICE), self.on_release_stop
        )
        self.diagnostics = Diagnostics(self, "regulator")
        self.barrier = GraphBarrier(
            self,
            "regulator",
            ns,
            lockstep=self.lockstep,
            direct=("plant",) if plant_direct else (),
            # the plant, before its first tick
            on_ready=self.clock_source.graph_started if self.clock_source is not None else None,
        )
        self.barrier.watch(self.endpoints)
        self.active_pub.publish(String(data=self.selector.active))
        self.ticks = 0
        self._tick_ns: int | None = None  # lockstep: the tick being served
        self._served_ns = -1  # lockstep: the latest tick an applied pressure was published for
        self.malformed = 0
        self._latency_ms: list[float] = []
        if not self.lockstep:
            wall_timer(self, self.watch_period_s, self.on_wall_tick, data=True)
            # on the data loop: serialized with the setpoints, whose latency samples it summarises
            wall_timer(self, DIAGNOSTICS_PERIOD_S, self.on_wall_diagnostics, data=True)
        # every parameter read-only, undeclared names refused, requests bounded (pam_ros.params): counted there
        self.parameter_service = parameter_service(self)

    def own_now_s(self) -> float:
        """The regulator's clock: the tick it serves (lockstep), the wall time now (realtime)."""
        return self.now_s if self.lockstep else time.time_ns() / NS_PER_S

    def on_setpoint(self, msg: JointState, info: MessageInfo | None) -> None:
        now = self.own_now_s()
        t_ns = messages.stamp_ns(msg.header.stamp)
        if not self.lockstep and len(self._latency_ms) < LATENCY_SAMPLES_MAX:
            self._latency_ms.append(now * 1e3 - t_ns / 1e6)  # the state's sample time to this arrival
        try:
            setpoint = messages.pressures_of(msg, self.rig.chambers)
        except ValueError as err:
            self.malformed += 1
            self.throttled.error("malformed", f"rejected pressure/setpoint: {err}")
            return
        if msg.header.frame_id not in self.selector.known:
            self.foreign += 1
            self.throttled.error(
                "foreign", f"ignored pressure/setpoint from {msg.header.frame_id[:64]!r}: not a controller of this run"
            )
            return
        if not self.sender_may_speak(msg.header.frame_id, info):
            return
        stamp = t_ns / NS_PER_S
        if self.lockstep and msg.header.frame_id == self.selector.active:
            # an answer to this or an older tick (too old is fine: it is catching up); NaN or ahead is not
            finite = all(math.isfinite(v) for v in msg.effort)
            if finite and self.regulator.out_of_window(stamp, now) != "future":
                self._active_answered = True
                self._active_heard_s = now
        if self.lockstep and stamp > now + 1e-12 and self.regulator.admit(stamp, now) is None:
            if len(self._pending) < PENDING_MAX:  # the next tick's, ahead of its state: judged on that tick
                self._pending.append((msg, setpoint))
            return
        self.judge(msg, setpoint, stamp, now)

    def sender_may_speak(self, name: str, info: Mapping[str, Any] | None) -> bool:
        """False (and the safe pressure latched) if another live publisher already speaks for `name`."""
        gid = (info or {}).get("publisher_gid")
        if not gid:  # no sender id from this middleware: nothing to check against
            return True
        sender = bytes(gid["data"])
        if sender in self._conflicting:
            self.senders.conflicts += 1
            return False
        other = self.senders.check(name, sender, self._setpoint_publishers)
        if other is None:
            return True
        self._conflicting.add(sender)
        names = self._setpoint_publishers()
        who = " and ".join(sorted({names.get(other, "a node that left"), names.get(sender, "an unnamed node")}))
        self.stop_now(f"two publishers claim controller {name[:64]!r}: {who}", "claim")
        return False

    def _setpoint_publishers(self) -> dict[bytes, str]:
        """The publishers on pressure/setpoint now: endpoint id -> node name with its namespace."""
        return self._publishers_on(self.setpoint_sub.topic_name)

    def _publishers_on(self, topic: str) -> dict[bytes, str]:
        return {
            bytes(i.endpoint_gid): f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            for i in self.get_publishers_info_by_topic(topic)
        }

    def state_from_clock_source(self, info: dict | None) -> bool:
        """True if this state comes from the plant, the clock (`pam_ros.provenance.RunPublisher`:
        the node of the plant's name, else the first sender; a new one only once that left the graph).
        Any other is ignored, counted (`foreign_states`) and logged once per publisher with both names.
        Lockstep only (realtime: no state subscription)."""
        assert self.clock_source is not None, "the regulator reads state in lockstep only"
        return self.clock_source.accepts(info)

    def judge(self, msg: JointState, setpoint: np.ndarray, stamp: float, now: float) -> None:
        """Selector, then the regulator core on the own clock; publish what it let through.

        Lockstep: a setpoint for a tick already closed (held, watchdog, emergency stop) is still judged
        (a controller one tick behind the watchdog catches up so) but not published, and it leaves the
        output as the plant has it (`PressureRegulator.apply_closed`): the plant had applied the first
        pressure of that tick, a second one would put a pressure the plant never had in the record (the
        one a bag reader and the standby controllers would keep), and the next command's slew step would
        start from it (twice slew x period from what the plant had)."""
        if self.lockstep and np.all(np.isfinite(setpoint)) and self.regulator.out_of_window(stamp, now) is None:
            self._good_heard_s[msg.header.frame_id] = now  # what a hand-over may count as heard
        if not self.selector.accepts(msg.header.frame_id, now):  # alive on the own clock (arrival)
            self.standby += 1
            return
        closed = self.lockstep and messages.stamp_ns(msg.header.stamp) <= self._served_ns
        applied = (self.regulator.apply_closed if closed else self.regulator.apply)(setpoint, stamp, now)
        decision = self.regulator.decision
        if decision == "accepted":
            self._may_wait = True  # the active drives (or catches up) again: worth waiting for
        if decision == "accepted" and closed:
            self.late += 1
            self.throttled.warning(
                "late",
                f"pressure/setpoint from {msg.header.frame_id!r} stamped {stamp:.6f} s came at "
                f"{now:.6f} s, after its tick was closed: taken by the watchdog, not published",
            )
            return
        if decision == "accepted":
            self.publish_applied(messages.stamp_ns(msg.header.stamp), applied, msg.header.frame_id)
            return
        self.throttled.error(
            f"rejected {decision}",  # one key per reason: a nonfinite is not hidden by a second of too_old
            f"rejected pressure/setpoint from {msg.header.frame_id!r} stamped {stamp:.6f} s at {now:.6f} s: {decision}",
        )
        if (
            self.lockstep
            and decision in ("nonfinite", "wrong_length", "latched")
            and abs(stamp - now) < 1e-12
            and not closed
        ):
            # this tick's command is bad or refused: the plant gets the held (safe) pressure, labelled so
            self.publish_applied(messages.stamp_ns(msg.header.stamp), applied, self.hold_source())

    def hold_source(self) -> str:
        """Label of a pressure the regulator holds itself: emergency_stop, watchdog, or held (a bad setpoint)."""
        latched = self.regulator.latched
        if latched is not None:
            return "watchdog" if latched.startswith("stale") else "emergency_stop"
        return "watchdog" if self.regulator.stale else "held"

    def stop_now(self, via: str, kind: str) -> None:
        """Emergency stop: safe pressure published at once and latched.

        Lockstep: if this tick's pressure is already out (the plant applied it, or will: it takes the first
        of a tick), the stop is stamped the next tick, which the plant applies as soon as it gets there;
        stamped this tick it was ignored by the plant and recorded as if the rig had been safe a period
        early (the tick's second applied pressure, the one a bag reader keeps)."""
        now = self.own_now_s()
        t_ns = round(now * NS_PER_S)
        if self.lockstep and t_ns <= self._served_ns:
            t_ns = max(self._served_ns, t_ns + round(self.rig.timing.period_s * NS_PER_S))
        self.publish_applied(
            t_ns, self.regulator.emergency_stop(now, f"emergency stop ({via}, t={now:.3f} s)"), "emergency_stop"
        )
        self.throttled.error(  # one key per kind: a flood of topic stops cannot hide a claim's stop
            f"emergency_stop {kind}", f"EMERGENCY STOP via {via}: safe pressure, latched until regulator/reset"
        )

    def on_emergency_stop(self, msg: Bool) -> None:
        if msg.data:
            self._estop_held = True
            self.stop_now("emergency_stop topic", "topic")
        elif self._estop_held:
            self._estop_held = False
            self.throttled.warning("released", "emergency_stop released; regulator/reset may now clear the stop")

    def on_emergency_stop_service(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Stop, then answer once the subscribers (the plant) acknowledged the safe pressure.

        Fused rig side (`applied_listener`): the plant took it by a direct call already, and no wait: the
        wait holds the node lock, which the plant's tick shares there, so one reliable subscriber that
        acknowledges nothing (a paused process) kept the safe pressure from the plant's source for the
        whole ESTOP_ACK_TIMEOUT_S (20 periods at 100 Hz; test/test_review_fused_rate.py)."""
        self._service_stop_held = True
        self.stop_now("regulator/emergency_stop service", "service")
        fused = self.applied_listener is not None
        acked = self.applied_pub.wait_for_all_acked(Duration(seconds=0 if fused else ESTOP_ACK_TIMEOUT_S))
        response.success = True
        response.message = (
            f"safe pressure {self.regulator.applied.tolist()} Pa applied, held until regulator/release_stop, "
            "then latched until regulator/reset; "
            f"{'handed to the plant of this process; ' if fused else ''}"
            f"{'acknowledged by' if acked else 'NOT yet acknowledged by'} "
            f"{self.applied_pub.get_subscription_count()} subscribers of pressure/applied"
        )
        return response

    def on_release_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Release a service stop, so that `regulator/reset` may clear it: a reset alone (a stray's, a
        second tool's) leaves the rig stopped. The safe pressure stays latched until that reset."""
        response.success = self._service_stop_held
        response.message = (
            "service stop released; regulator/reset may now clear it"
            if self._service_stop_held
            else "no service stop was held"
        )
        self._service_stop_held = False
        self.throttled.warning("release_stop", f"regulator/release_stop: {response.message}")
        return response

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        who = (
            ", ".join(
                sorted(
                    {
                        f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                        for i in self.get_publishers_info_by_topic(self.estop_sub.topic_name)
                    }
                )
            )
            or "none"
        )
        if self._estop_held or self._service_stop_held:
            response.success = False
            release = "publish false on emergency_stop" if self._estop_held else "call regulator/release_stop"
            response.message = (
                f"refused: {'emergency_stop' if self._estop_held else 'the service stop'} is still held "
                f"({release} first); latched: {self.regulator.latched_summary()}; emergency_stop publishers: {who}"
            )
        else:
            # lockstep: the watchdog's age restarts, so the tick after the reset waits for the controller,
            # if the active was heard in the last period (a dead one: the tick waited the plant's
            # lockstep_timeout_s for nothing, at every reset, and a stray may reset); realtime as before (a
            # restart there left the applied stream without a message for 1.5-2 periods after a reset with
            # no controller: the plant's own watchdog took it for a dead regulator)
            heard = self._active_heard_s
            live = heard is not None and self.now_s - heard <= self.rig.timing.period_s + 1e-9
            was = self.regulator.reset(self.now_s if self.lockstep and live else None)
            self.senders.clear()
            self._conflicting.clear()
            response.success = True
            response.message = f"cleared: {was}; emergency_stop publishers: {who}" if was else "nothing was latched"
        self.throttled.warning("reset", f"regulator reset ({response.message})")
        return response

    def on_select(self, msg: String) -> None:
        try:
            when, name = self.selector.request(msg.data, self.own_now_s())
        except ValueError as err:
            self.refused_requests += 1
            self.throttled.error("select", f"ignored select_controller: {err}")
            return
        self.throttled.info("switch", f"switch requested: {name} at t={when:.3f} s")

    def on_tick(self, msg: JointState, info: dict | None) -> None:
        """Lockstep (the only mode with a state subscription): a state of the plant (the clock source)
        only; a missed last tick is closed as held; the own clock advances to this state's tick; the
        pending setpoints of it are judged, then the watchdog: a stale tick gets the fail-safe pressure."""
        if self.state_from_clock_source(info):  # a stray's states are no ticks of the plant
            self.serve_tick(msg)

    def serve_tick(self, msg: JointState) -> None:
        """One state of the plant (the clock source), lockstep; see `on_tick`. /diagnostics once per
        second of sim time (every control_rate_hz ticks)."""
        self.ticks += 1
        t_ns = messages.stamp_ns(msg.header.stamp)
        if self._tick_ns is not None and self._served_ns < self._tick_ns < t_ns:
            # the active controller missed the last tick (the plant held its pressure): close that
            # tick in the record, so every tick has one applied pressure and the standby
            # controllers, which run a tick on the applied pressure of the one before, keep up
            self.publish_applied(self._tick_ns, self.regulator.applied, self.hold_source())
            if self._waited_ns == self._tick_ns:  # waited for the controller there, in vain
                self.waits_in_vain += 1
                self._may_wait = False
        self._tick_ns = t_ns if self._tick_ns is None else max(self._tick_ns, t_ns)
        self.now_s = max(self.now_s, t_ns / NS_PER_S)
        self.advance_selector(self.now_s)
        pending, self._pending = self._pending, []
        for setpoint_msg, setpoint in pending:
            stamp = messages.stamp_ns(setpoint_msg.header.stamp) / NS_PER_S
            if stamp > self.now_s + 1e-12:
                self._pending.append((setpoint_msg, setpoint))
            else:
                self.judge(setpoint_msg, setpoint, stamp, self.now_s)
        holding = self.regulator.stale or self.regulator.latched is not None  # the plant has the hold pressure
        answering, self._active_answered = self._active_answered, False
        if self.regulator.check_stale(self.now_s):
            if holding and answering and self._may_wait:
                # the active controller answered since the last state (an older tick: it is behind),
                # so it gets this tick like any other: a hold published now let the plant run on
                # without it, and a controller slower than the plant-regulator round trip stayed out
                # of the admitted window for the rest of the run (a CI run: only watchdog pressures
                # for the last 3.6 s after an emergency stop's reset). The plant holds the hold
                # pressure it already has, so waiting changes no pressure; a tick the controller
                # misses is closed as held on the next state, as any tick. Once per accepted command:
                # a controller that answers only ticks too old to take (a constant lag, duplicates, a
                # stray that took a departed controller's name) made every tick wait the plant's
                # lockstep_timeout_s (2 s on the shipped rigs) for the rest of the run; after one wait
                # in vain the hold is published at once again until a command of it is accepted.
                self.waited_for_controller += 1
                self._waited_ns = t_ns
            else:  # the trip itself (the safe pressure at once), or a controller silent since the last state
                self.publish_applied(t_ns, self.regulator.applied, self.hold_source())
        if self.ticks % max(int(self.rig.timing.control_rate_hz), 1) == 0:
            self.publish_diagnostics(msg.header.stamp)

    def advance_selector(self, t_s: float) -> None:
        """Apply the switches due at t_s (own clock only: a stamp never moves the selector)."""
        if self.selector.tick(t_s):
            heard = self._good_heard_s.get(self.selector.active)
            if self.lockstep and heard is not None and self.selector.active == self.selector.fallback:
                self.regulator.hand_over(heard, t_s)  # the watchdog now watches the fallback
            self._may_wait = True  # a new active controller: it gets its wait
            self.throttled.info("drives", f"t={t_s:.3f} s: controller '{self.selector.active}' drives the regulator")
            self.active_pub.publish(String(data=self.selector.active))

    def on_wall_diagnostics(self) -> None:
        """Realtime: /diagnostics once a second (wall), stamped with the wall time."""
        self.publish_diagnostics(messages.time_msg(time.time_ns()))

    def on_wall_tick(self) -> None:
        now = self.own_now_s()
        self.advance_selector(now)
        if self.regulator.check_stale(now):
            self.publish_applied(round(now * NS_PER_S), self.regulator.applied, self.hold_source())

    def publish_applied(self, t_ns: int, applied: np.ndarray, source: str) -> None:
        self._served_ns = max(self._served_ns, t_ns)
        msg = messages.pressures_msg(t_ns, self.rig.chambers, applied, source)
        self.applied_pub.publish(msg)
        if self.applied_listener is not None:
            self.applied_listener(msg)

    def publish_diagnostics(self, stamp: Time) -> None:
        c = self.regulator.counters
        level, message = (1, "watchdog: stale setpoints, failing safe") if self.regulator.stale else (0, "ok")
        if self.regulator.latched:
            level, message = 2, f"latched safe: {self.regulator.latched_summary()}"
        self.diagnostics.publish(
            stamp,
            {
                "applied_pa": self.regulator.applied.tolist(),
                "accepted": c.accepted,
                "rejected_nonfinite": c.rejected_nonfinite,
                "rejected_wrong_length": c.rejected_wrong_length,
                "rejected_out_of_order": c.rejected_out_of_order,
                "rejected_future": c.rejected_future,
                "rejected_too_old": c.rejected_too_old,
                "foreign_setpoints": self.foreign,
                "refused_select_requests": self.refused_requests,
                "malformed": self.malformed,
                "clipped": c.clipped,
                "slew_limited": c.slew_limited,
                "stale_events": c.stale_events,
                "watchdog": "stale" if self.regulator.stale else "ok",
                "active_controller": self.selector.active,
                "standby_setpoints_dropped": self.standby,
                "latched": self.regulator.latched_summary() or "no",
                "rejected_latched": c.rejected_latched,
                "rejected_second_sender": self.senders.conflicts,
                "sender_rebinds": self.senders.rebinds,
                "refused_parameter_changes": self.parameter_service.refused,
                "parameter_requests_too_large": self.parameter_service.too_large,
                "parameter_requests_too_frequent": self.parameter_service.too_frequent,
                **self._lockstep_counters(),
                **self._latency_summary(),
            },
            level,
            message,
        )

    def _lockstep_counters(self) -> dict[str, int]:
        """What only lockstep counts: ticks closed late or waited for, and a stray's states on the clock.
        Realtime has no tick to close or wait for and no state subscription: none reported, not a 0."""
        if self.clock_source is None:  # realtime: made in lockstep only
            return {}
        return {
            "late_not_published": self.late,
            "held_ticks_waited_for_controller": self.waited_for_controller,
            "held_ticks_waited_in_vain": self.waits_in_vain,
            "foreign_states": self.clock_source.dropped,
        }

    def _latency_summary(self) -> dict[str, str]:
        """Realtime: p50 / p99 / max of the sensor-to-command latency since the last report [ms]."""
        summary = latency_summary(self._latency_ms)
        self._latency_ms.clear()
        return summary

    def close(self) -> None:
        """Final counters to /diagnostics (what arrived after the last tick counts too), then flush."""
        self.publish_diagnostics(messages.time_msg(round(self.own_now_s() * NS_PER_S)))
        wait_acked([self.applied_pub, self.active_pub, self.diagnostics.publisher])


NODE_SPEC = NodeSpec(RegulatorNode, close=lambda n: n.close())


def main() -> None:
    raise SystemExit(run_nodes([NODE_SPEC]))


if __name__ == "__main__":
    main()
