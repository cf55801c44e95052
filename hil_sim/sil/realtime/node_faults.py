"""A fault plan inside a real-time node process: its cooperation bus under a `FaultyBus`, the record
of frames an attacker may have sent, and the node's stale peer streams.

* `RealtimeFaultyBus`: hil_sim.faults.FaultyBus on the node's monotonic clock, made safe for two
  threads (the node's python-can Notifier thread reads the bus, the node's own thread sends), and
  made to let a held frame out when it is due: while it holds a delayed or reordered frame (or,
  with tx faults, an own frame not yet sent), it never waits on the inner bus longer than
  `hold_poll_s` (5 ms). So a delayed frame reaches the node's receive queue at most about 5 ms
  after it is due, and the node reads it at its next receive task like any other frame: a
  delay d means "received d later", quantised to the node's 100 ms cycle as every frame is.
  The delay counts from when the Notifier thread takes the frame off the socket (its arrival).
* `AttackTrace`: the node's receive verdict (accepted, or the reason it refused) for each
  cooperation frame whose source a spoofer claims or a replayer records, by frame content and
  time; the parent matches these to the frames the attacker processes sent
  (hil_sim/sil/realtime/attack_match.py). Frames are not objects shared between processes, so
  content is what identifies them.
* Stale peers: lock-step's `StalePeers`, updated every cycle from the node's own peer table.
"""

from __future__ import annotations

import hashlib
import threading
import time
from typing import Any

import can

from hil_sim.faults import FaultyBus
from hil_sim.faults_plan import FaultPlan

HOLD_POLL_S = 0.005


class RealtimeFaultyBus(FaultyBus):
    hold_poll_s = HOLD_POLL_S

    def __init__(self, *args: Any, **kw: Any) -> None:
        self._lock = threading.Lock()
        super().__init__(*args, **kw)

    def _holding(self) -> bool:
        return bool((self.rx.pending if self.rx else 0) + (self.tx.pending if self.tx else 0))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with self._lock:
            super().send(msg, timeout)

    def stats(self) -> dict[str, Any]:
        # one consistent snapshot: the Notifier thread may be moving a frame from the socket
        # into the layer (seen + 1, pending + 1) between the counters and the queue lengths
        with self._lock:
            return super().stats()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        with self._lock:
            self._flush_tx()
            if self.rx is not None:
                self._pull(0.0)
            if self._out:
                return self._out.popleft(), False
            wait = timeout
            if self._holding():
                wait = self.hold_poll_s if timeout is None else min(timeout, self.hold_poll_s)
        msg = self.inner.recv(wait)  # not under the lock: the node's thread may send meanwhile
        with self._lock:
            if self.rx is None:
                self._flush_tx()
                return msg, False
            if msg is not None:
                self.rx.push(msg, self.now())
            self._pull(0.0)  # anything else queued behind it, and what has come due
            self._flush_tx()
            return (self._out.popleft() if self._out else None), False


def frame_digest(frame: can.Message) -> str:
    """A frame's identity across processes: its ID and bytes."""
    return hashlib.blake2b(frame.arbitration_id.to_bytes(4, "big") + bytes(frame.data), digest_size=8).hexdigest()


def watched_sources(plan: FaultPlan | None) -> frozenset[int] | None:
    """Source addresses whose frames an attacker may imitate (None: every source; empty: none)."""
    if plan is None:
        return frozenset()
    sources: set[int] = set()
    for spec in plan.attacker_specs:
        if spec.get("kind") == "spoofer":
            sources.add(int(spec["victim"]))
        elif spec.get("kind") == "replayer":
            if spec.get("source") is None:
                return None
            sources.add(int(spec["source"]))
    return frozenset(sources)


class AttackTrace:
    """The node's rx_observer: [digest, monotonic time, verdict] of each watched cooperation frame."""

    def __init__(self, sources: frozenset[int] | None) -> None:
        self.sources = sources
        self.rows: list[list[Any]] = []

    def __call__(self, bus_name: str, frame: can.Message, reason: str | None) -> None:
        if bus_name != "v2x" or not frame.is_extended_id:
            return
        if self.sources is not None and frame.arbitration_id & 0xFF not in self.sources:
            return
        self.rows.append([frame_digest(frame), time.monotonic(), reason or "accepted"])


class NodeFaults:
    """What a node process of a real-time run does for the run's fault plan."""

    def __init__(self, plan: FaultPlan | None, address: int) -> None:
        from hil_sim.sil.run_metrics import StalePeers
        self.plan, self.address = plan, address
        self.stale = StalePeers()
        sources = watched_sources(plan)
        self.trace = AttackTrace(sources) if sources is None or sources else None
        self.bus: FaultyBus | None = None

    def wrap(self, inner: can.BusABC, now: Any) -> can.BusABC:
        if self.plan is None:
            return inner
        bus = self.plan.bus_for(self.address, inner, now, factory=RealtimeFaultyBus)
        self.bus = bus if isinstance(bus, FaultyBus) else None
        return bus

    def attach(self, node: Any) -> None:
        """The node's observer and a per-cycle task after plan (as lock-step, from outside the node)."""
        if self.trace is not None:
            node.rx_observer = self.trace
        node.scheduler.add_task("sil_faults", lambda t: self.stale.update({self.address: node}), 9, budget_s=0.002)

    def stats(self) -> dict[str, Any]:
        """Call after the node's Notifier threads have stopped."""
        return {"fault_layer": self.bus.stats() if self.bus is not None else None,
                "stale_peers": self.stale.report(), "attack_trace": self.trace.rows if self.trace is not None else None}
