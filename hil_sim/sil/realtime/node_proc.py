"""One vehicle node process of a real-time run: `python -m hil_sim.sil.realtime.node_proc SPEC.json ADDR`.

The same VehicleNode as lock-step and `uncap node`, with the SIL's configuration (sil_node_config)
and the method's stages, on a real monotonic clock with its own 10 Hz scheduler and threaded
receive, on the cooperation bus and its CAV's vehicle bus (hil_sim/sil/realtime/buses.py). Its
perception reads the CAV's shared-memory channel (shm_perceivers.py). The LLM planner, if asked
for, runs in the real model-worker process (firmware_py.model_worker), not the lock-step stand-in.

A fault plan (spec.faults) puts its bus faults under the node's cooperation bus and records the
node's verdicts on frames an attacker may have sent (node_faults.py); `--no-auth` is spec.auth.

Runs from the parent's go time until SIGTERM (or until its parent is gone), then writes
rt/node-ADDR.json: node.metrics() plus the planner's decisions and the fault figures, for the
parent to merge. (A node the plan kills gets SIGKILL and writes nothing.)
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from firmware_py.clock import MonotonicClock
from firmware_py.node import VehicleNode
from firmware_py.planning.async_planner import AsyncLlmPlanner
from firmware_py.planning.config import PlannerConfig, PlannerKind
from firmware_py.planning.rules import RulesPlanner
from hil_sim.sil.methods import stages_for
from hil_sim.sil.realtime.node_faults import NodeFaults
from hil_sim.sil.realtime.shm_perceivers import ShmCameraPerceiver, ShmSensorPerceiver
from hil_sim.sil.realtime.spec import RtSpec, mark_ready, wait_for_go, write_json_atomic
from hil_sim.sil.runner import CALIBRATION, DETECTOR, SimOptions, sil_node_config


def _planner(spec: RtSpec, address: int) -> Any:
    kind = spec.planner if address in spec.egos else spec.helper_planner
    config = PlannerConfig(kind=PlannerKind(kind), ego_address=address, **({"model": spec.model} if spec.model else {}))
    if config.kind is PlannerKind.RULES:
        return RulesPlanner(config.rules, config.targets, address)
    return AsyncLlmPlanner(config)


class _Record:
    """After plan, each cycle: collects each new model outcome the planner takes up (the figures
    lock-step reads from its stand-in worker); on an ego, the fused scene for the perception frame
    in use, by the frame's simulated time (the parent scores it against the world's ground truth:
    perception_confidence); and stops the node if its parent has gone."""

    def __init__(self, planner: Any, fuser: Any, perceiver: Any, is_ego: bool, stop: threading.Event) -> None:
        self.planner, self.fuser, self.perceiver, self.is_ego, self.stop = planner, fuser, perceiver, is_ego, stop
        self.parent = os.getppid()
        self.outcomes: list[Any] = []
        self.scenes: dict[str, list[list[float]]] = {}  # sim time -> [[x, y, p], ...] of the fused objects

    def __call__(self, t: float) -> None:
        last = getattr(self.planner, "last", None)
        if last is not None and (not self.outcomes or self.outcomes[-1] is not last):
            self.outcomes.append(last)
        result = getattr(self.fuser, "last", None)
        sim_t = getattr(self.perceiver, "sim_t_s", None)
        if self.is_ego and result is not None and sim_t is not None:
            self.scenes.setdefault(f"{sim_t:.1f}", [[f.obj.x_m, f.obj.y_m, f.obj.p] for f in result.fused])
        if os.getppid() != self.parent:
            self.stop.set()

    def summary(self) -> dict[str, Any]:
        return {"latency_ms": [o.latency_s * 1e3 for o in self.outcomes],
                "probability": [o.probability for o in self.outcomes if o.probs],
                "pmi": [v for o in self.outcomes for v in o.pmi.values()],
                "override_cycles": getattr(self.planner, "override_cycles", 0)}


def main(argv: list[str]) -> int:
    spec, address = RtSpec.read(Path(argv[0])), int(argv[1])
    options = SimOptions(planner=spec.planner, perception=spec.perception, params=spec.params,
                         node=dataclasses.replace(SimOptions().node, auth=spec.auth))
    config = sil_node_config(options, address, spec.method)
    buses = spec.buses
    clock = MonotonicClock()
    faults = NodeFaults(spec.fault_plan(), address)  # the plan's bus faults on this node's cooperation bus
    v2x, vehicle = faults.wrap(buses.open_cooperation(), clock.now), buses.open_vehicle(address)
    shm = spec.shm_name(address)
    perceiver = (ShmCameraPerceiver(shm, address, DETECTOR, CALIBRATION) if spec.perception == "camera"
                 else ShmSensorPerceiver(shm, address))
    cooperation, fuser = stages_for(spec.method, address)
    planner = _planner(spec, address)
    node = VehicleNode(config, v2x, vehicle, clock, cooperation=cooperation, fuser=fuser, perceiver=perceiver,
                       planner=planner, threaded_rx=True)
    stop = threading.Event()
    decisions = _Record(planner, fuser, perceiver, address in spec.egos, stop)
    node.scheduler.add_task("sil_record", decisions, 5, budget_s=0.002)  # after plan (same order, added later)
    faults.attach(node)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        mark_ready(spec, f"node-{address}")
        t_go = wait_for_go(spec, stop)
        if t_go is not None:
            clock.sleep_until(t_go + spec.node_phase_s)
            node.run(stop=stop)
    finally:
        node.close()
        stats = {"metrics": node.metrics(), "decisions": decisions.summary(), "scenes": decisions.scenes,
                 "fuser": fuser.metrics() if hasattr(fuser, "metrics") else {}, "pid": os.getpid(),
                 "faults": faults.stats()}
        write_json_atomic(spec.rt_dir / f"node-{address}.json", stats)
        for stage in (planner, perceiver):
            close = getattr(stage, "close", None)
            if callable(close):
                close()
        for bus in (v2x, vehicle):
            bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
