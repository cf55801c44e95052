"""The world process of a real-time run: `python -m hil_sim.sil.realtime.world_proc SPEC.json`.

It steps the traffic world at 10 Hz on the real monotonic clock (its own firmware_py Scheduler, so
its deadline misses and jitter are counted like a node's). At release k it: applies each CAV's
newest VEHICLE_COMMAND from its vehicle bus; steps the world from the last release to this one (one
0.1 s step per release that passed, so simulated time keeps up with real time even after a late
tick); then publishes each CAV's EGO_STATE and EGO_GOAL on its vehicle bus and its perception input
into its shared-memory channel (sensor-model detections, or the rendered camera frame). A node's
cycle runs `node_phase_s` after the release, so a command decided on the state of release k is
applied at release k+1 for the step k -> k+1, as in lock-step, when the node keeps its deadline.

It stops when the scenario is over (time limit, or every CAV done), after `duration_s` of simulated
time, or on SIGTERM, and writes rt/world.json (scores, collisions, distances, its schedule stats).
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from firmware_py.clock import MonotonicClock
from firmware_py.perception.shm_frames import ShmFrameWriter
from firmware_py.scheduler import Scheduler
from hil_sim.scenarios import load_scenario
from hil_sim.scoring import score_cav
from hil_sim.sil.realtime.publishers import make_publisher
from hil_sim.sil.realtime.spec import RtSpec, mark_ready, wait_for_go, write_json_atomic
from hil_sim.sil.run_metrics import vars_of
from hil_sim.sil.vehicle_link import VehicleLink
from hil_sim.world.world import World

RELEVANT_M = 50.0  # as hil_sim.sil.run_metrics.RunRecorder.relevant_m


class RealtimeWorld:
    def __init__(self, spec: RtSpec) -> None:
        self.spec = spec
        self.world = World.from_scenario(load_scenario(spec.scenario, **spec.params), spec.seed)
        self.links = {a: VehicleLink(spec.buses.open_vehicle(a, raw=True)) for a in spec.cavs}
        self.writers = {a: ShmFrameWriter(spec.shm_name(a)) for a in spec.cavs}
        self.publisher = make_publisher(spec.perception, self.world, spec.seed, spec.cavs)
        self.stop = threading.Event()
        self._k_last: int | None = None
        self.t_go = 0.0
        self.steps_behind = 0  # extra world steps taken to catch up after late releases
        self.publish_s: list[float] = []
        self.truth: dict[str, dict[str, list[list[float]]]] = {str(e): {} for e in self.world.egos}

    def tick(self, t_release: float) -> None:
        period = self.spec.period_s
        k = round((t_release - self.t_go) / period)
        world = self.world
        if self._k_last is not None:
            for address, link in self.links.items():
                command = link.read_commands()
                if command is not None:
                    world.apply_command(address, command)
            end = self.spec.duration_s if self.spec.duration_s is not None else float("inf")
            for _ in range(k - self._k_last):
                if world.done or world.t_s >= end - 1e-9:
                    break
                world.step(period)
            self.steps_behind += max(0, k - self._k_last - 1)
        self._k_last = k
        t0 = time.perf_counter()
        for address, link in self.links.items():
            state, ctx = world.ego_state(address), world.route_context(address)
            link.publish(world.t_s, state.x_m, state.y_m, state.heading_rad, state.speed_mps, state.accel_mps2,
                         state.yaw_rate_radps, ctx.goal_xy_m, ctx.zone, ctx.zone_distance_m)
        self.publisher.publish(self.writers, k, time.monotonic())
        self.publish_s.append(time.perf_counter() - t0)
        self._record_truth()
        if world.done or (self.spec.duration_s is not None and world.t_s >= self.spec.duration_s - 1e-9):
            self.stop.set()

    def _record_truth(self, relevant_m: float = RELEVANT_M) -> None:
        users = self.world.road_users()
        for ego in self.world.egos:
            me = self.world.ego_state(ego)
            self.truth[str(ego)][f"{self.world.t_s:.1f}"] = [
                [u.x_m, u.y_m] for u in users
                if u.id != ego and math.hypot(u.x_m - me.x_m, u.y_m - me.y_m) <= relevant_m]

    def run(self) -> Scheduler:
        clock = MonotonicClock()
        t_go = wait_for_go(self.spec, self.stop)
        self.t_go = t_go if t_go is not None else clock.now()
        scheduler = Scheduler(clock, self.spec.period_s, t0=self.t_go)
        scheduler.add_task("world", self.tick, 0, budget_s=self.spec.period_s)
        if t_go is not None:
            scheduler.run(stop=self.stop)
        return scheduler

    def result(self, scheduler: Scheduler) -> dict[str, Any]:
        w = self.world
        egos = w.egos
        scores = {e: score_cav(w, e) for e in egos}
        stats = scheduler.stats()
        publish = sorted(self.publish_s)
        return {
            "sim_time_s": w.t_s, "steps": w.steps, "done": bool(w.done), "egos": list(egos),
            "scores": {str(e): vars_of(s) for e, s in scores.items()},
            "collisions": sum(len(w.collisions_of(e)) for e in egos),
            "collision_list": [vars_of(c) for c in w.collisions],
            "min_distance_m": min(w.min_distance(e) for e in egos),
            "scheduler": {k: v for k, v in stats.items() if k != "tasks"},
            "steps_behind": self.steps_behind,
            "publish_ms": {"p50": publish[len(publish) // 2] * 1e3 if publish else None,
                           "max": publish[-1] * 1e3 if publish else None},
            "perception": self.publisher.metrics(),
            "commands_received": {str(a): link.commands_received for a, link in self.links.items()},
            "commands_rejected": {str(a): link.rejected for a, link in self.links.items()},
            "truth": self.truth,
        }

    def close(self) -> None:
        for writer in self.writers.values():
            writer.close()
        for link in self.links.values():
            link.bus.shutdown()


def main(argv: list[str]) -> int:
    spec = RtSpec.read(Path(argv[0]))
    rt = RealtimeWorld(spec)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: rt.stop.set())
    try:
        mark_ready(spec, "world")
        scheduler = rt.run()
        write_json_atomic(spec.rt_dir / "world.json", rt.result(scheduler))
        trace = {str(e): [list(map(float, a)) for a in rt.world.distance_trace(e)] for e in rt.world.egos}
        (Path(spec.out_dir) / "trace.json").write_text(json.dumps({"distance": trace}).replace("NaN", "null") + "\n")
    finally:
        rt.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
