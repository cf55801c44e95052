"""One attacker of a real-time run's fault plan, as a process of its own (a rogue ECU on the bus):
`python -m hil_sim.sil.realtime.attacker_proc SPEC.json INDEX` (INDEX into the plan's attackers).

It opens its own handle on the cooperation bus and steps the attacker of hil_sim/faults_attackers.py
on the monotonic clock from the go time, on a grid of `SLOTS` slots per node period (10 ms each),
with seconds since go as the attacker's time:

* babbler: its `per_cycle` frames spread over the period, a share in every slot (as a flood is,
  and as lock-step's bus model spreads them); on udp_multicast it reads the bus raw, so the frames
  it `heard` include its own looped back;
* replayer: captures in every slot and sends each frame `delay_s` after it captured it (so a
  replay is up to one slot later than asked);
* spoofer: its `per_cycle` frames once a period, half a period after the nodes' release (between
  their cycles; in lock-step it steps after them).

A slot the process is too late for is skipped and counted (`schedule.deadline_misses`), not caught
up: frames sent is what went out. At exit (SIGTERM, or its parent gone) it writes
rt/attacker-INDEX.json: the attacker's counts, its schedule, and for a spoofer or replayer the
[digest, monotonic time] of every frame sent, which the parent matches to the nodes' receive
verdicts (hil_sim/sil/realtime/attack_match.py).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can

from firmware_py.can.codec import Codec
from firmware_py.clock import MonotonicClock
from firmware_py.scheduler import Scheduler
from hil_sim.faults_plan import make_attacker
from hil_sim.sil.realtime.node_faults import frame_digest
from hil_sim.sil.realtime.spec import RtSpec, mark_ready, wait_for_go, write_json_atomic

SLOTS = 10  # per node period


class _Logged(can.BusABC):
    """The attacker's bus handle, noting each frame it sent (digest, time just before the send)."""

    def __init__(self, inner: can.BusABC, log: bool) -> None:
        self.inner, self.log = inner, log
        self.sent: list[list[Any]] = []
        super().__init__(channel=getattr(inner, "channel_info", "attacker"))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        t = time.monotonic()
        self.inner.send(msg, timeout)
        if self.log:
            self.sent.append([frame_digest(msg), t])

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


class AttackerStepper:
    def __init__(self, attacker: Any, kind: str, bus: can.BusABC, t_go: float, t0: float, slot_s: float,
                 stop: threading.Event) -> None:
        self.attacker, self.kind, self.bus = attacker, kind, bus
        self.t_go, self.t0, self.slot_s, self.stop = t_go, t0, slot_s, stop
        self.parent = os.getppid()

    def __call__(self, t_release: float) -> None:
        k = round((t_release - self.t0) / self.slot_s)
        i, t_s = k % SLOTS, t_release - self.t_go
        if self.kind == "babbler":
            n = self.attacker.per_cycle
            self.attacker.step(self.bus, t_s, n * (i + 1) // SLOTS - n * i // SLOTS)
        elif self.kind == "replayer" or i == SLOTS // 2:  # a spoofer reads what queued since its last step
            self.attacker.step(self.bus, t_s)
        if os.getppid() != self.parent:
            self.stop.set()


def main(argv: list[str]) -> int:
    spec, index = RtSpec.read(Path(argv[0])), int(argv[1])
    plan = spec.fault_plan()
    if plan is None or not 0 <= index < len(plan.attacker_specs):
        raise SystemExit(f"attacker {index}: the run's fault plan has no such attacker")
    attacker_spec = plan.attacker_specs[index]
    kind = str(attacker_spec["kind"])
    attacker = make_attacker(attacker_spec, Codec(), f"faults.attackers[{index}]")
    bus = _Logged(spec.buses.open_cooperation(raw=kind == "babbler"), log=kind != "babbler")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    clock = MonotonicClock()
    slot_s = spec.period_s / SLOTS
    scheduler: Scheduler | None = None
    try:
        mark_ready(spec, f"attacker-{index}")
        t_go = wait_for_go(spec, stop)
        if t_go is not None:
            t0 = t_go + spec.node_phase_s
            scheduler = Scheduler(clock, slot_s, t0=t0)
            scheduler.add_task(kind, AttackerStepper(attacker, kind, bus, t_go, t0, slot_s, stop), 0, budget_s=slot_s)
            scheduler.run(stop=stop)
    finally:
        sched = scheduler.stats() if scheduler is not None else None
        write_json_atomic(spec.rt_dir / f"attacker-{index}.json", {
            "name": f"{attacker.name}{index}", "kind": kind, "pid": os.getpid(), "stats": attacker.stats(),
            "slot_ms": slot_s * 1e3, "schedule": {k: v for k, v in (sched or {}).items() if k != "tasks"},
            "step_ms": (sched or {}).get("tasks", {}).get(kind, {}).get("compute_time_ms"),
            "sent_log": bus.sent if bus.log else None})
        bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
