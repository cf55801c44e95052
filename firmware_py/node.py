"""The vehicle node: one fixed-rate cycle per vehicle, on a cooperation bus and a vehicle bus.

Cycle order (DESIGN.md section 1): receive, perceive, BARE, SPARE, fuse, plan, act, health, then
transmit under the frame budget. Ego state arrives and commands leave on the vehicle bus
(dbc/vehicle.dbc), so the node runs the same against the SIL or a bench. Stages are plugged in
(firmware_py.stages); the node itself knows nothing of the simulator.

Receive: in real time one python-can Notifier per bus queues frames, and the receive task drains
the queue; in lock-step (`threaded_rx=False`) the receive task reads the buses itself, so a run is
deterministic. Vehicle-bus frames (ego state, goal) are handled first. Every frame is logged and
counted in the bus time, then goes through the acceptance filter (firmware_py/can/rx_filter.py: by
ID alone, unknown IDs and frames for other nodes cost no CMAC and no decode); at most
`rx_max_frames_per_cycle` of those it passes are verified and decoded per cycle, the rest are
dropped as `rx_overflow`. A rejected frame is counted by reason and updates nothing. Peer and ego
streams are invalid after `validity_periods` missed periods.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import queue
import time
from collections.abc import Sequence
from typing import Any

import can

from firmware_py.bus_time import RollingBusTime
from firmware_py.can.candump_log import CandumpWriter
from firmware_py.can.codec import Codec
from firmware_py.can.counters import CounterTracker, TxCounters
from firmware_py.can.keys import KeyRing, require_keys
from firmware_py.can.messages import (Bare, CooperationMessage, EgoGoal, EgoState, NodeHealth, ObjectReport,
                                      PlanIntent, SpareRequest, TextAnnounce, TextData, VehicleCommand, WorkerState)
from firmware_py.can.rejection import RejectReason, Rejection
from firmware_py.can.rx_filter import AcceptanceFilter, Verdict
from firmware_py.can.secoc import Authenticator, Verified, Verifier, trailer_layouts
from firmware_py.can.tx_whitelist import TxWhitelist
from firmware_py.clock import Clock
from firmware_py.config import NodeConfig
from firmware_py.scheduler import CycleResult, Scheduler
from firmware_py.stages import (CycleInputs, Decision, KeepSpeedPlanner, NoCooperation, NoObjectsPerceiver,
                                OwnObjectsOnlyFuser, fallback_decision)
from firmware_py.stream_table import StreamTable
from firmware_py.tx_budget import TxBudget

log = logging.getLogger(__name__)

V2X, VEHICLE = "v2x", "vehicle"


class _QueueListener(can.Listener):
    def __init__(self, bus_name: str, q: "queue.SimpleQueue[tuple[str, can.Message]]") -> None:
        self.bus_name, self.q = bus_name, q

    def on_message_received(self, msg: can.Message) -> None:
        self.q.put((self.bus_name, msg))


class VehicleNode:
    def __init__(self, config: NodeConfig, v2x_bus: can.BusABC, vehicle_bus: can.BusABC | None, clock: Clock, *,
                 log_writer: CandumpWriter | None = None, perceiver: Any = None, cooperation: Any = None,
                 fuser: Any = None, planner: Any = None, threaded_rx: bool = False,
                 compute_timer: Any = time.perf_counter, keys: KeyRing | None = None) -> None:
        self.config = config
        self.address = config.address
        self.clock = clock
        self.buses: dict[str, can.BusABC] = {V2X: v2x_bus}
        if vehicle_bus is not None:
            self.buses[VEHICLE] = vehicle_bus
        self.channel_names = {V2X: config.v2x_channel_name, VEHICLE: config.vehicle_channel_name}
        self.log_writer = log_writer
        self.codec = Codec(counters=CounterTracker(max_gap=config.counter_max_gap))
        # SecOC: raises MissingKeyError (the node refuses to start) when auth is on and there is no key
        ring = (keys.restricted_to(config.address) if keys is not None else
                require_keys(True, config.key_file, sil_seed=config.sil_key_seed, address=config.address)) \
            if config.auth else None
        layouts = trailer_layouts(self.codec.v2x_db)
        self.keys = ring
        self.authenticator = Authenticator(ring, clock, layouts=layouts) if ring is not None else None
        self.verifier = Verifier(ring, clock, layouts=layouts) if ring is not None else None
        self.tx_whitelist = TxWhitelist(config.role, config.address)
        self._command_id = self.codec.dbc_message(VehicleCommand).frame_id
        self.rx_filter = AcceptanceFilter(self.codec, config.address, own_vehicle_ids=(self._command_id,))
        self.perceiver = perceiver or NoObjectsPerceiver()
        self.cooperation = cooperation or NoCooperation()
        self.fuser = fuser or OwnObjectsOnlyFuser()
        self.planner = planner or KeepSpeedPlanner()
        n = config.validity_periods
        self.peers: StreamTable[Bare] = StreamTable(n)
        self.peer_intents: StreamTable[PlanIntent] = StreamTable(n)
        self.peer_health: StreamTable[NodeHealth] = StreamTable(10 * n)
        self.ego_state: StreamTable[EgoState] = StreamTable(n)
        self.ego_goal: StreamTable[EgoGoal] = StreamTable(n)
        self.tx = TxBudget(config.tx)
        self.tx_counters = TxCounters()
        self.bus_time = RollingBusTime(config.nominal_bitrate, config.data_bitrate,
                                       max(1, round(config.cycle_hz)), config.period_s)
        self.rx_counts: collections.Counter[str] = collections.Counter()
        self.rx_rejected: collections.Counter[str] = collections.Counter()
        self.rx_overflow_cycles = 0  # cycles in which the receive budget dropped frames
        self.rx_admitted_max = 0  # most frames past the acceptance filter in one cycle (budget or not)
        # optional: called with (bus name, frame, reject reason or None) for every frame received;
        # the SIL uses it to attribute attack frames (hil_sim/sil/fault_wiring.py)
        self.rx_observer: Any = None
        self._rejected_as: str | None = None
        self.tx_errors = 0
        self.fallback_cycles = 0
        self._requests: list[SpareRequest] = []
        self._inputs: CycleInputs | None = None
        self._own: Sequence[Any] = ()
        self._scene: Any = ()
        self.decision: Decision = fallback_decision(0.0, config.fallback_decel_mps2)
        self._decision_seq = 0
        self._t0: float | None = None
        self._cycle = 0
        self._rx_queue: "queue.SimpleQueue[tuple[str, can.Message]]" = queue.SimpleQueue()
        self._notifiers = ([can.Notifier(bus, [_QueueListener(name, self._rx_queue)], timeout=0.05)
                            for name, bus in self.buses.items()] if threaded_rx else [])
        self.scheduler = Scheduler(clock, config.period_s, compute_timer=compute_timer)
        budgets = config.task_budgets_ms
        for order, (name, fn, period) in enumerate([
                ("receive", self._task_receive, 1), ("perceive", self._task_perceive, 1),
                ("bare", self._task_bare, 1), ("spare", self._task_spare, 1), ("fuse", self._task_fuse, 1),
                ("plan", self._task_plan, 1), ("act", self._task_act, 1),
                ("health", self._task_health, config.health_period_cycles), ("transmit", self._task_transmit, 1)]):
            self.scheduler.add_task(name, fn, order, period, budget_s=budgets.get(name, 10.0) / 1e3)

    # --- running ------------------------------------------------------------------------------
    def step(self) -> CycleResult:
        return self.scheduler.run_cycle()

    def run(self, n_cycles: int | None = None, stop: Any = None) -> int:
        return self.scheduler.run(n_cycles, stop)

    def close(self) -> None:
        for notifier in self._notifiers:
            notifier.stop()
        if self.log_writer is not None:
            self.log_writer.flush()

    @property
    def cycle(self) -> int:
        """The node's current cycle number (0 at its first cycle)."""
        return self._cycle

    @property
    def stage_names(self) -> dict[str, str]:
        return {"perceiver": type(self.perceiver).__name__, "cooperation": type(self.cooperation).__name__,
                "fuser": type(self.fuser).__name__, "planner": type(self.planner).__name__}

    # --- receive ------------------------------------------------------------------------------
    def _frames(self) -> list[tuple[str, can.Message]]:
        """Everything waiting, vehicle bus first: a flood on the cooperation bus never delays ego state."""
        vehicle: list[tuple[str, can.Message]] = []
        v2x: list[tuple[str, can.Message]] = []
        if self._notifiers:
            while True:
                try:
                    item = self._rx_queue.get_nowait()
                except queue.Empty:
                    break
                (vehicle if item[0] == VEHICLE else v2x).append(item)
        else:
            for name, out in ((VEHICLE, vehicle), (V2X, v2x)):
                bus = self.buses.get(name)
                while bus is not None and (msg := bus.recv(timeout=0.0)) is not None:
                    out.append((name, msg))
        vehicle.extend(v2x)
        return vehicle

    def _task_receive(self, t: float) -> None:
        if self._t0 is None:
            self._t0 = t
        self._cycle = round((t - self._t0) / self.config.period_s)
        self._requests = []
        room = self.config.rx_max_frames_per_cycle
        admitted = 0
        for bus_name, frame in self._frames():
            self._rejected_as = None
            if self._admit(bus_name, frame):
                admitted += 1
                if admitted <= room:
                    self._process(bus_name, frame, t)
                else:
                    self._reject(RejectReason.RX_OVERFLOW)
            if self.rx_observer is not None:
                self.rx_observer(bus_name, frame, self._rejected_as)
        self.rx_admitted_max = max(self.rx_admitted_max, admitted)
        self.rx_overflow_cycles += admitted > room
        ego = self.ego_state.get(-1, self._cycle)
        self._inputs = None if ego is None else CycleInputs(
            t_s=t, cycle=self._cycle, ego=ego, goal=self.ego_goal.get(-1, self._cycle),
            peers={k: v for k, v in self.peers.valid(self._cycle).items() if k != self.address})

    def _log(self, bus_name: str, frame: can.Message) -> None:
        if self.log_writer is not None:
            self.log_writer.write(self.clock.now(), self.channel_names[bus_name], frame)

    def _reject(self, reason: RejectReason) -> None:
        self.rx_rejected[reason.value] += 1
        self._rejected_as = reason.value

    def _handle(self, bus_name: str, frame: can.Message, t: float) -> None:
        """One frame, whole (no receive budget): what the fuzz target and the benchmarks drive."""
        if self._admit(bus_name, frame):
            self._process(bus_name, frame, t)

    def _admit(self, bus_name: str, frame: can.Message) -> bool:
        """Log, bus time, and the acceptance filter by ID: True for a frame to verify and decode."""
        self._log(bus_name, frame)
        if bus_name == V2X:
            self.bus_time.add(frame, own=False)  # a refused frame took bus time too
        self.rx_counts["frames"] += 1
        verdict = (self.rx_filter.v2x if bus_name == V2X else self.rx_filter.vehicle)(
            frame.arbitration_id, frame.is_extended_id)
        if verdict is Verdict.ACCEPT:
            return True
        if verdict is Verdict.NOT_FOR_US:
            self.rx_counts["not_for_us"] += 1  # between two others: not verified, not decoded, no error
            self._rejected_as = verdict.value  # what the SIL's attack attribution sees; not a rejection
        else:
            self._reject(verdict)
        return False

    def _process(self, bus_name: str, frame: can.Message, t: float) -> None:
        checked = None
        if bus_name == V2X and self.verifier is not None:
            checked = self.verifier.check(frame, t)
            if isinstance(checked, Rejection):
                return self._reject(checked.reason)
        result = self.codec.decode_frame(frame)
        if isinstance(result, Rejection):
            return self._reject(result.reason)
        if isinstance(checked, Verified) and self.verifier is not None:
            self.verifier.commit(checked)  # only a frame every check accepted moves the freshness table
        self.rx_counts[result.DBC_NAME] += 1
        cycle = self._cycle
        if isinstance(result, Bare):
            self.peers.update(result.source, result, cycle, t)
        elif isinstance(result, SpareRequest):
            self._requests.append(result)
        elif isinstance(result, (ObjectReport, TextAnnounce, TextData)):
            self.cooperation.received(t, cycle, result)
        elif isinstance(result, PlanIntent):
            self.peer_intents.update(result.source, result, cycle, t)
        elif isinstance(result, NodeHealth):
            self.peer_health.update(result.source, result, cycle, t)
        elif isinstance(result, EgoState):
            self.ego_state.update(-1, result, cycle, t)
        elif isinstance(result, EgoGoal):
            self.ego_goal.update(-1, result, cycle, t)
        return None

    # --- the stages ---------------------------------------------------------------------------
    def _queue(self, msg: CooperationMessage) -> None:
        if self.tx_whitelist.check(msg.DBC_NAME, msg.source) is not None:
            return  # counted in tx_whitelist.refused (metrics "tx_refused")
        counted = dataclasses.replace(msg, counter=self.tx_counters.next(msg.DBC_NAME))
        self.tx.queue(self.codec.encode(counted), msg.DBC_NAME, self._cycle)

    def _task_perceive(self, t: float) -> None:
        self._own = self.perceiver.perceive(self._inputs) if self._inputs is not None else ()

    def _task_bare(self, t: float) -> None:
        if self._inputs is None:  # no current ego state: broadcasting an old position would mislead
            return
        ego, goal = self._inputs.ego, self._inputs.goal
        self._queue(Bare(source=self.address, x_m=ego.x_m, y_m=ego.y_m, heading_rad=ego.heading_rad,
                         speed_mps=max(ego.speed_mps, 0.0), goal_xy_m=goal.goal_xy_m if goal else None))

    def _task_spare(self, t: float) -> None:
        if self._inputs is None:
            return
        for request in self.cooperation.requests(self._inputs, self._own):
            self._queue(request)
        mine = [r for r in self._requests if r.destination == self.address]
        for report in self.cooperation.answers(self._inputs, mine, self._own) if mine else ():
            self._queue(report)

    def _task_fuse(self, t: float) -> None:
        if self._inputs is not None:
            self._scene = self.fuser.fuse(self._inputs, self._own, self.cooperation.collected(self._inputs))

    def _task_plan(self, t: float) -> None:
        if self._inputs is None:
            self.decision = fallback_decision(self.decision.target_speed_mps, self.config.fallback_decel_mps2)
        else:
            new = self.planner.decide(self._inputs, self._scene)
            if new.action != self.decision.action or new.source != self.decision.source:
                self._decision_seq = (self._decision_seq + 1) % 256
            self.decision = new
        if not self.decision.valid:
            self.fallback_cycles += 1
        d = self.decision
        self._queue(PlanIntent(source=self.address, action=d.action, decision_source=d.source,
                               shield_override=d.shield_override, probability=min(max(d.probability, 0.0), 1.0),
                               decision_uncertainty=max(d.decision_uncertainty, 0.0), decision_seq=self._decision_seq,
                               helpers_used=d.helpers_used))

    def _task_act(self, t: float) -> None:
        bus = self.buses.get(VEHICLE)
        if bus is None or self.tx_whitelist.check("VEHICLE_COMMAND") is not None:
            return
        d = self.decision
        cmd = VehicleCommand(target_speed_mps=min(max(d.target_speed_mps, 0.0), 655.35),
                             target_accel_mps2=min(max(d.target_accel_mps2, -32.0), 32.0), lane_change=d.lane_change,
                             action=d.action, decision_valid=d.valid, counter=self.tx_counters.next("VEHICLE_COMMAND"))
        self._send(VEHICLE, self.codec.encode(cmd))

    def _task_health(self, t: float) -> None:
        s = self.scheduler.stats()
        tx = self.tx.totals()
        self._queue(NodeHealth(source=self.address, cycles=s["cycles"], deadline_misses=s["deadline_misses"],
                               budget_overruns=s["budget_overruns"], bus_load_pct=self.bus_time.load_pct(),
                               own_bus_share_pct=self.bus_time.own_share_pct(),
                               cycle_jitter_p99_ms=s["cycle_jitter_p99_ms"] or 0.0, tx_deferred=tx.deferred,
                               tx_dropped=tx.dropped, rx_rejected=sum(self.rx_rejected.values()),
                               worker_state=self._worker_state(), worker_restarts=self._worker_restarts()))

    def _task_transmit(self, t: float) -> None:
        for frame in self.tx.select(self._cycle):
            if self.authenticator is not None:
                self.authenticator.protect(frame, t)  # at send time: freshness rises in send order
            if self._send(V2X, frame):
                self.bus_time.add(frame, own=True)
        self.bus_time.end_cycle()

    def _send(self, bus_name: str, frame: can.Message) -> bool:
        try:
            self.buses[bus_name].send(frame)
        except (can.CanError, OSError) as exc:  # a full queue or a bus-off must not stop the cycle
            self.tx_errors += 1
            if self.tx_errors == 1 or self.tx_errors % 100 == 0:
                log.warning("node %d: send on %s failed (%d so far): %s", self.address, bus_name, self.tx_errors, exc)
            return False
        self._log(bus_name, frame)
        return True

    # --- reporting ----------------------------------------------------------------------------
    def _worker_state(self) -> WorkerState:
        state = getattr(self.planner, "worker_state", None)
        return state() if callable(state) else WorkerState.NONE

    def _worker_restarts(self) -> int:
        stats = getattr(self.planner, "worker_stats", None)
        return int(stats().get("restarts", 0)) if callable(stats) else 0

    def metrics(self) -> dict[str, Any]:
        s = self.scheduler.stats()
        worker = getattr(self.planner, "worker_stats", None)
        return {
            "address": self.address,
            "cycles": s["cycles"],
            "deadline_misses": s["deadline_misses"],
            "budget_overruns": s["budget_overruns"],
            "cycle_jitter_p99_ms": s["cycle_jitter_p99_ms"],
            "tasks": s["tasks"],
            "scheduler": {k: v for k, v in s.items() if k != "tasks"},
            "tx": {**self.tx.stats(), "send_errors": self.tx_errors},
            "tx_refused": dict(self.tx_whitelist.refused),
            "secoc": ({**self.verifier.stats(), "protected": dict(self.authenticator.protected)}
                      if self.verifier is not None and self.authenticator is not None else None),
            "rx": {"frames": self.rx_counts["frames"], "rejected": sum(self.rx_rejected.values()),
                   "budget_per_cycle": self.config.rx_max_frames_per_cycle,
                   "admitted_max_per_cycle": self.rx_admitted_max,
                   "overflow": self.rx_rejected[RejectReason.RX_OVERFLOW.value],
                   "overflow_cycles": self.rx_overflow_cycles,
                   "rejected_by_reason": dict(sorted(self.rx_rejected.items())),
                   "by_message": {k: v for k, v in sorted(self.rx_counts.items()) if k != "frames"},
                   "counter_gaps_lost_frames": self.codec.counters.lost_frames if self.codec.counters else 0},
            "bus": self.bus_time.stats(),
            "peers": {"seen": sorted(k for k in self.peers._entries), "valid": sorted(self.peers.valid(self._cycle)),
                      "invalidations": self.peers.invalidations},
            "fallback_cycles": self.fallback_cycles,
            "worker": worker() if callable(worker) else None,
            "stages": self.stage_names,
            "stage_metrics": {name: stage.metrics() for name, stage in
                              (("perceiver", self.perceiver), ("cooperation", self.cooperation),
                               ("fuser", self.fuser), ("planner", self.planner)) if hasattr(stage, "metrics")},
        }
