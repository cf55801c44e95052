"""A fault plan (hil_sim/faults_plan.py) wired into the lock-step SIL.

* Each node's view of the cooperation bus is `plan.bus_for(address, ...)`: a `FaultyBus` where the
  plan's rx/tx faults apply to it, else the plain handle. Under it sits an `_Attributed` handle that
  the runner reads right after every sender's step (`after_sender`), so each frame is known to come
  from that sender: frames of spoofers and replayers are tagged, and the node's `rx_observer`
  reports whether it accepted each one or why not. The FaultyBus sees a frame when its node reads
  (so a delay adds to the lock-step's own latency, see `after_sender`). (A copy made by a dup or corrupt fault is not tagged; a corrupted
  copy is a different frame anyway.)
* Attackers step after the nodes each cycle, each on its own handle on the same channel, so their
  frames reach every node and the recording tap (bus.log) like any other frame.
* Kills: from `at_s` on, a killed node no longer steps (so it neither reads nor sends; its queued
  input is discarded, as a dead process's socket buffer is); the others go on, the log goes on.
* Optional `arbitration` (plan key): a model of the one bus's capacity, which the virtual bus lacks
  (`BusArbiter`: CAN arbitration order in each cycle's bus time, exact frame lengths). With it,
  every frame is delivered at the end of its cycle, so read in the next: compare a babbler run with
  the `arbitration`-only run, not with a plain one.
"""

from __future__ import annotations

import collections
import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from firmware_py.can.codec import FD_LENGTHS, Codec
from firmware_py.can.frame_bits import frame_bits, frame_time_s
from hil_sim.faults import FaultyBus
from hil_sim.faults_plan import FaultPlan

ATTRIBUTED_KINDS = ("spoofer", "replayer")  # attack frames followed to each receiver's verdict
TAG_TTL_CYCLES = 100  # a tagged frame not read by then was dropped by a fault: forget it


class BusArbiter:
    """One CAN FD bus's capacity, per cycle, in arbitration order (a model; the virtual bus has none).

    Senders queue frames during the cycle; `run_cycle` then plays the cycle's 100 ms of bus time:
    whenever the bus is idle, the released frame with the lowest ID wins (ties: first queued) and
    takes its exact length in bus time. Node and spoofer frames are released at the cycle's start
    (the nodes transmit at the end of their cycle's work, all at once in lock-step); a babbler's are
    spread evenly over the cycle, as a flood is. What has not won by the cycle's end waits for the
    next; beyond `queue_frames` per sender the newest are lost (a full transmit queue).
    Frames reach the receivers at the end of the cycle they won the bus in, so with this model every
    frame is read in the next cycle, as on a real bus, instead of in the same cycle by the nodes
    that step after its sender.
    """

    def __init__(self, period_s: float, nominal_bps: int, data_bps: int, queue_frames: int = 64) -> None:
        self.period_s, self.nominal_bps, self.data_bps = period_s, nominal_bps, data_bps
        self.queue_frames = queue_frames
        self._seq = itertools.count()
        self._backlog: list[tuple[int, int, str, int, can.Message, can.BusABC]] = []  # (id, seq, sender, cycle, ...)
        self._new: list[tuple[float, int, int, str, can.Message, can.BusABC]] = []  # (release, id, seq, sender, ...)
        self.spread: set[str] = set()  # senders whose frames are spread over the cycle (babblers)
        self._cycle = 0
        self.stats: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
        self.wait_cycles: dict[str, list[int]] = collections.defaultdict(list)
        self.busy_s: list[float] = []

    def queue(self, sender: str, frame: can.Message, out: can.BusABC) -> None:
        self.stats[sender]["queued"] += 1
        self._new.append((0.0, frame.arbitration_id, next(self._seq), sender, frame, out))

    def new_cycle(self, cycle: int) -> None:
        self._cycle = cycle

    def run_cycle(self, on_sent: Callable[[str], None]) -> None:
        per_sender: collections.Counter[str] = collections.Counter(e[3] for e in self._new)
        index: collections.Counter[str] = collections.Counter()
        timeline = []  # (release, id, seq, sender, queued cycle, frame, out)
        for _, can_id, seq, sender, frame, out in self._new:
            release = 0.0
            if sender in self.spread:
                release = self.period_s * index[sender] / per_sender[sender]
                index[sender] += 1
            timeline.append((release, can_id, seq, sender, self._cycle, frame, out))
        timeline += [(0.0, can_id, seq, sender, cycle, frame, out) for can_id, seq, sender, cycle, frame, out in self._backlog]
        self._new = []
        timeline.sort(key=lambda e: (e[0], e[1], e[2]))
        ready: list[tuple[int, int, str, int, can.Message, can.BusABC]] = []
        t, i, busy = 0.0, 0, 0.0
        while True:
            while i < len(timeline) and timeline[i][0] <= t + 1e-12:
                heapq.heappush(ready, timeline[i][1:])
                i += 1
            if not ready:
                if i >= len(timeline) or timeline[i][0] >= self.period_s:
                    break
                t = timeline[i][0]
                continue
            can_id, seq, sender, queued_at, frame, out = ready[0]
            length = self._bus_time(frame)
            if t + length > self.period_s + 1e-12:
                break  # the cycle is over: it waits
            heapq.heappop(ready)
            t += length
            busy += length
            self.stats[sender]["sent"] += 1
            waited = self._cycle - queued_at
            self.stats[sender]["waited"] += waited > 0
            self.wait_cycles[sender].append(waited)
            out.send(frame)
            on_sent(sender)
        self.busy_s.append(busy)
        left = sorted([*ready, *(e[1:] for e in timeline[i:])], key=lambda e: e[1])  # in queue order
        kept: collections.Counter[str] = collections.Counter()
        self._backlog = []
        for entry in left:
            sender = entry[2]
            if kept[sender] >= self.queue_frames:
                self.stats[sender]["lost_queue_full"] += 1
                continue
            kept[sender] += 1
            self._backlog.append(entry)

    def _bus_time(self, frame: can.Message) -> float:
        data = bytes(frame.data)
        if frame.is_fd and len(data) not in FD_LENGTHS:  # a length a corrupt fault made: its DLC's length
            data = data.ljust(min(n for n in FD_LENGTHS if n >= len(data)) if len(data) <= 64 else 64, b"\0")[:64]
        fb = frame_bits(frame.arbitration_id, data, is_extended=frame.is_extended_id, is_fd=frame.is_fd,
                        brs=frame.bitrate_switch)
        return frame_time_s(fb, self.nominal_bps, self.data_bps)

    def report(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        queued: collections.Counter[str] = collections.Counter(e[2] for e in self._backlog)
        for sender, counts in sorted(self.stats.items()):
            waits = self.wait_cycles.get(sender, [])
            out[sender] = {**counts, "still_queued": queued[sender], "max_wait_cycles": max(waits, default=0),
                           "mean_wait_cycles": sum(waits) / len(waits) if waits else 0.0}
        busy = sorted(self.busy_s)
        return {"senders": out, "bus_busy_pct_mean": 100 * sum(busy) / (len(busy) * self.period_s) if busy else 0.0,
                "bus_busy_pct_max": 100 * busy[-1] / self.period_s if busy else 0.0}


class _Attributed(can.BusABC):
    """One handle on the cooperation channel, read by the runner after each sender's step."""

    def __init__(self, inner: can.BusABC, sender: str, arbiter: BusArbiter | None, direct_rx: bool = False) -> None:
        self.inner, self.sender, self.arbiter = inner, sender, arbiter
        self.direct_rx = direct_rx  # an attacker's handle reads the channel itself
        self._queue: collections.deque[can.Message] = collections.deque()
        self.tags: dict[int, tuple[can.Message, str, int]] = {}  # id(frame) -> (frame, attacker, cycle)
        super().__init__(channel=getattr(inner, "channel_info", "attributed"))

    def collect(self, attacker: str | None, cycle: int) -> None:
        while (msg := self.inner.recv(timeout=0.0)) is not None:
            if attacker is not None:
                self.tags[id(msg)] = (msg, attacker, cycle)
            self._queue.append(msg)

    def take_tag(self, frame: can.Message) -> str | None:
        tag = self.tags.pop(id(frame), None)
        return tag[1] if tag is not None and tag[0] is frame else None

    def prune(self, cycle: int) -> None:
        for key in [k for k, (_, _, c) in self.tags.items() if cycle - c > TAG_TTL_CYCLES]:
            del self.tags[key]

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.direct_rx:
            return self.inner.recv(timeout=0.0), False
        return (self._queue.popleft() if self._queue else None), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.arbiter is not None:
            self.arbiter.queue(self.sender, msg, self.inner)
        else:
            self.inner.send(msg, timeout)

    def drain(self) -> int:
        n = len(self._queue)
        self._queue.clear()
        while self.inner.recv(timeout=0.0) is not None:
            n += 1
        return n

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


@dataclass
class _AttackerSlot:
    attacker: Any
    name: str
    kind: str
    bus: _Attributed
    verdicts: collections.Counter[str] = field(default_factory=collections.Counter)  # accepted / reason
    by_receiver: dict[int, collections.Counter[str]] = field(
        default_factory=lambda: collections.defaultdict(collections.Counter))


class FaultWiring:
    """Builds the nodes' cooperation-bus handles and the attackers of one run, and steps them."""

    def __init__(self, plan: FaultPlan | None, channel: str, now: Callable[[], float], period_s: float,
                 nominal_bps: int, data_bps: int) -> None:
        self.plan = plan or FaultPlan()
        self.channel, self.now = channel, now
        self.arbiter = (BusArbiter(period_s, nominal_bps, data_bps) if self.plan.arbitration else None)
        self._handles: dict[int, _Attributed] = {}
        self.node_buses: dict[int, can.BusABC] = {}
        self._faulty: list[FaultyBus] = []
        self.attackers: list[_AttackerSlot] = []
        self.killed: dict[int, dict[str, Any]] = {}
        self._kills = {k.node: k.at_s for k in self.plan.kills}
        self._cycle = 0
        self._attributed: set[str] = set()
        self._plain: list[can.BusABC] = []

    @property
    def active(self) -> bool:
        p = self.plan
        return bool(p.rx or p.tx or p.attacker_specs or p.kills or p.arbitration)

    def node_bus(self, address: int) -> can.BusABC:
        raw = can.Bus(interface="virtual", channel=self.channel)
        if not self.active:  # no plan: the plain handle, nothing in between
            self._plain.append(raw)
            self.node_buses[address] = raw
            return raw
        handle = _Attributed(raw, f"node{address}", self.arbiter)
        self._handles[address] = handle
        bus = self.plan.bus_for(address, handle, self.now, shutdown_inner=False)
        if isinstance(bus, FaultyBus):
            self._faulty.append(bus)
        self.node_buses[address] = bus
        return bus

    def add_attackers(self, codec: Codec) -> None:
        for i, attacker in enumerate(self.plan.attackers(codec)):
            kind = attacker.stats()["kind"]
            name = f"{attacker.name}{i}"
            handle = _Attributed(can.Bus(interface="virtual", channel=self.channel), name, self.arbiter, direct_rx=True)
            self.attackers.append(_AttackerSlot(attacker, name, kind, handle))
            if kind in ATTRIBUTED_KINDS:
                self._attributed.add(name)
            if kind == "babbler" and self.arbiter is not None:
                self.arbiter.spread.add(name)

    def observer(self, address: int) -> Callable[[str, can.Message, str | None], None] | None:
        if not self._attributed:
            return None
        handle = self._handles[address]
        by_name = {a.name: a for a in self.attackers}

        def observe(bus_name: str, frame: can.Message, reason: str | None) -> None:
            if bus_name != "v2x" or not handle.tags:
                return
            attacker = handle.take_tag(frame)
            if attacker is not None:
                slot = by_name[attacker]
                slot.verdicts[reason or "accepted"] += 1
                slot.by_receiver[address][reason or "accepted"] += 1
        return observe

    # --- stepping ----------------------------------------------------------------------------
    def new_cycle(self, cycle: int) -> None:
        self._cycle = cycle
        if self.arbiter is not None:
            self.arbiter.new_cycle(cycle)
        if cycle % 50 == 0:
            for handle in self._handles.values():
                handle.prune(cycle)

    def alive(self, address: int, t_s: float) -> bool:
        if address in self.killed:
            return False
        at = self._kills.get(address)
        if at is not None and t_s >= at - 1e-9:
            self.killed[address] = {"node": address, "at_s": at, "t_s": t_s, "cycle": self._cycle,
                                    "frames_discarded": 0}
            return False
        return True

    def discard_input(self, address: int, node: Any) -> None:
        """A killed node's input goes nowhere (its queues would otherwise grow)."""
        n = self._handles[address].drain()  # a kill makes the plan active: the node has a handle
        vehicle = node.buses.get("vehicle")
        while vehicle is not None and vehicle.recv(timeout=0.0) is not None:
            n += 1
        self.killed[address]["frames_discarded"] += n

    def after_sender(self, sender: str) -> None:
        """Called after every sender's step (node or attacker): take what arrived, tagged with its
        sender where it is an attacker we follow. The faulty buses are not polled here: a frame's
        faults (its delay) start when its receiver reads its bus, that is when it would have had
        the frame without them, so a delay d adds d to the lock-step's own latency (0 from a node
        that steps earlier in the cycle, one period from a later one) in every direction."""
        if not self.active or self.arbiter is not None:
            return  # with arbitration, frames enter the channel at the cycle's end (end_cycle)
        self._collect(sender)

    def end_cycle(self) -> None:
        """After every sender of the cycle: with arbitration, play the cycle's bus time."""
        if self.arbiter is None:
            return
        self.arbiter.run_cycle(self._collect)  # frames enter the channel one by one, from their sender

    def _collect(self, sender: str) -> None:
        tag = sender if sender in self._attributed else None
        for handle in self._handles.values():
            handle.collect(tag, self._cycle)

    def step_attackers(self, t_s: float) -> None:
        for slot in self.attackers:
            slot.attacker.step(slot.bus, t_s)
            self.after_sender(slot.name)

    # --- reporting ---------------------------------------------------------------------------
    def report(self) -> dict[str, Any]:
        layer = {str(a): bus.stats() for a, bus in self.node_buses.items() if isinstance(bus, FaultyBus)}
        totals: collections.Counter[str] = collections.Counter()
        for stats in layer.values():
            for side in ("rx", "tx"):
                for key in ("seen", "dropped", "delayed", "duplicated", "reordered", "corrupted"):
                    totals[key] += (stats[side] or {}).get(key, 0)
        attackers = []
        for slot in self.attackers:
            entry = {"name": slot.name, **slot.attacker.stats()}
            if slot.kind in ATTRIBUTED_KINDS:
                delivered = sum(slot.verdicts.values())
                entry.update(delivered_to_nodes=delivered, accepted_by_nodes=slot.verdicts["accepted"],
                             rejected_by_reason={k: v for k, v in sorted(slot.verdicts.items()) if k != "accepted"},
                             fraction_rejected=(1.0 - slot.verdicts["accepted"] / delivered) if delivered else None,
                             by_receiver={str(a): dict(sorted(c.items())) for a, c in sorted(slot.by_receiver.items())})
            attackers.append(entry)
        return {"plan": self.plan.describe(), "fault_layer_totals": dict(totals), "fault_layer": layer,
                "attackers": attackers, "killed": [self.killed[a] for a in sorted(self.killed)],
                "arbitration": self.arbiter.report() if self.arbiter is not None else None}

    def buses(self) -> list[can.BusABC]:
        return [*self._plain, *self._faulty, *self._handles.values(), *(a.bus for a in self.attackers)]
