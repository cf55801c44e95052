"""What a SIL run records while it runs, and the flat metrics.json it ends with (hil_sim.metric_keys).

Definitions (all for the scored ego CAVs unless said otherwise):

* driving_score, route_completion, infraction_penalty: CARLA leaderboard 1.0 (hil_sim.scoring), in
  percent, mean over the egos.
* collisions: collisions involving an ego; min_distance_m: the smallest box-to-box distance from an
  ego to any other road user over the run.
* total_bandwidth_kb: payload bytes of every cooperation frame on the bus / 1000 (plus, for the
  `images` method, the JPEG bytes that would have been shared); frames_sent: cooperation frames;
  bus_load_mean / bus_load_peak: percent of the 500 k/2 M bus, whole run and worst 100 ms window,
  from exact frame lengths.
* perception_confidence: for every road user within `relevant_m` of the ego in every cycle, the
  calibrated confidence p of the ego's fused object for it (nearest within 3 m), 0 if the ego's
  scene lacks it; the mean. perception_ig: mean perception PMI over received detections.
* decision_confidence / decision_ig: mean p of the executed action and mean planning PMI over
  helpers, over the model's decisions (None with the rules planner, or without helpers for IG).
* deadline_misses: sum over all nodes; cycle_jitter_p99_ms: worst node (0 in lock-step, where
  time is simulated; real-time runs measure it). planner_latency_*: measured compute time per
  model decision (per rules decision for the rules planner). shield_overrides: cycles in which the
  rules overrode the model's choice.

Fault figures (issue 8; the flat keys of hil_sim.metric_keys.FAULT_KEYS, details under `faults`):

* faults: the condition's name ("none" without a fault plan).
* rx_rejected: frames rejected by all nodes, both buses (by reason, summed over nodes, in
  details.faults.rx_rejected_by_reason).
* fault_frames_dropped / fault_frames_delayed: frames the fault layer dropped / delayed, over every
  node's receive and transmit side (a tx drop is one frame every receiver misses).
* attack_frames_sent: frames the spoofers and replayers sent (a babbler's are in details);
  attack_frames_delivered: those frames as received by nodes (one per receiving node);
  attack_frames_accepted: deliveries a node accepted (passed SecOC and the codec);
  attack_fraction_rejected = 1 - accepted / delivered (None without such attackers).
* stale_peer_max_age_periods: over every peer stream (BARE) that went invalid at some node, the
  largest age, in periods since its last accepted frame, at which the node still treated it as
  valid (the node's rule: a frame received in cycle c is valid up to c + validity_periods, so this
  is at most 10, and the stream is marked invalid in the next cycle); None if no stream expired.
  Ages count from reception: a fault-layer delay d adds d to the age since sending.
* frames_sent, total_bandwidth_kb and bus load count every frame on the cooperation bus, attackers'
  included.
* details.faults.runtime per node: the measured compute time of each whole node cycle
  (`cycle_compute_ms`, wall clock around node.step()) and the cycles over one period
  (`cycles_over_period`: in real time each would be a deadline miss; lock-step time never misses),
  the receive task's compute time, and frames received.
"""

from __future__ import annotations

import collections
import math
import statistics
from dataclasses import dataclass, field
from typing import Any

import can

from firmware_py.can.busload import BusLoadMeter
from firmware_py.can.candump_log import CandumpWriter
from firmware_py.clock import SimulatedClock
from firmware_py.node import VehicleNode
from hil_sim.scoring import score_cav
from hil_sim.sil.image_accounting import ImageAccountant
from hil_sim.world.world import World


@dataclass
class RunRecorder:
    scenario: str
    method: str
    seed: int
    world: World
    nodes: dict[int, VehicleNode]
    writer: CandumpWriter
    taps: dict[str, can.BusABC]
    buses: list[can.BusABC]
    clock: SimulatedClock
    options: Any
    wiring: Any = None  # hil_sim.sil.fault_wiring.FaultWiring
    faults_name: str = "none"
    relevant_m: float = 50.0
    meter: BusLoadMeter = field(default_factory=BusLoadMeter)
    v2x_frames: int = 0
    v2x_bytes: int = 0
    image_bytes: int = 0
    _conf: list[float] = field(default_factory=list)
    cycles: int = 0
    _camera: Any = None
    trace: dict[str, list[Any]] = field(default_factory=lambda: {"t_s": [], "v2x_bytes": [], "egos": [], "users": []})
    stale: StalePeers = field(default_factory=lambda: StalePeers())
    node_compute_s: dict[int, list[float]] = field(default_factory=dict)  # measured time of each node.step()

    def after_nodes(self) -> None:
        t = self.clock.now()
        cycle_bytes = 0
        for name, tap in self.taps.items():
            while (frame := tap.recv(timeout=0.0)) is not None:
                self.writer.write(t, name, frame)
                if name == "vcan0":
                    self.v2x_frames += 1
                    self.v2x_bytes += len(frame.data)
                    cycle_bytes += len(frame.data)
                    self.meter.add(t, frame.arbitration_id, bytes(frame.data), frame.is_extended_id, frame.is_fd,
                                   frame.bitrate_switch, "v2x")
        if self.method == "images":
            cycle_bytes += self._account_images()
        self.cycles += 1
        self.trace["t_s"].append(round(t, 6))
        self.trace["v2x_bytes"].append(cycle_bytes)
        self.trace["egos"].append({str(e): self._ego_row(e) for e in self.world.egos})
        self._record_users()
        self._record_perception()
        killed = self.wiring.killed if self.wiring is not None else {}
        self.stale.update({a: n for a, n in self.nodes.items() if a not in killed})

    def _record_users(self) -> None:
        """Ground truth for the BEV animation: per cycle [id, kind, x, y, yaw, length, width] of every
        road user; once, the CAVs, the egos and the lane centre lines."""
        if "lanes" not in self.trace:
            self.trace["cavs"] = list(self.world.cav_ids)
            self.trace["ego_ids"] = list(self.world.egos)
            self.trace["lanes"] = [{"id": lane.id, "width_m": lane.width_m,
                                    "points": [[round(float(x), 2), round(float(y), 2)] for x, y in lane.centre.points]}
                                   for lane in self.world.layout.lanes.values()]
        self.trace["users"].append([[u.id, str(u.kind), round(u.x_m, 2), round(u.y_m, 2), round(u.yaw_rad, 3),
                                     round(u.length_m, 2), round(u.width_m, 2)] for u in self.world.road_users()])

    def _account_images(self) -> int:
        """The `images` method: each selected helper's camera frame, JPEG-encoded, counted, not sent
        (the bus cannot carry it: see hil_sim/sil/methods.py)."""
        if self._camera is None:
            self._camera = ImageAccountant(self.world)
        total = 0
        for ego in self.world.egos:
            for helper in getattr(self.nodes[ego].cooperation, "selected", []):
                total += self._camera.jpeg_bytes(helper)
        self.image_bytes += total
        return total

    def _ego_row(self, ego: int) -> dict[str, Any]:
        d = self.nodes[ego].decision
        return {"speed_mps": round(self.world.ego_state(ego).speed_mps, 3), "target_speed_mps": round(d.target_speed_mps, 3),
                "target_accel_mps2": round(d.target_accel_mps2, 3), "action": d.action.name.lower(),
                "source": d.source.name.lower()}

    def distance_traces(self) -> dict[str, dict[str, list[float]]]:
        out = {}
        for ego in self.world.egos:
            t, d = self.world.distance_trace(ego)
            out[str(ego)] = {"t_s": [round(float(x), 6) for x in t],
                             "distance_m": [None if not math.isfinite(float(x)) else round(float(x), 4) for x in d]}
        return out

    def _record_perception(self) -> None:
        users = self.world.road_users()
        for ego in self.world.egos:
            node = self.nodes[ego]
            result = getattr(node.fuser, "last", None)
            if result is None:
                continue
            fused = [f.obj for f in result.fused]
            me = self.world.ego_state(ego)
            for u in users:
                if u.id == ego or math.hypot(u.x_m - me.x_m, u.y_m - me.y_m) > self.relevant_m:
                    continue
                near = [o for o in fused if math.hypot(o.x_m - u.x_m, o.y_m - u.y_m) <= 3.0]
                self._conf.append(max((o.p for o in near), default=0.0))

    def _decisions(self, ego: int) -> list[Any]:
        worker = getattr(self.nodes[ego].planner, "worker", None)
        return list(getattr(worker, "outcomes", []))

    def finish(self) -> dict[str, Any]:
        egos = self.world.egos
        scores = [score_cav(self.world, e) for e in egos]
        load = self.meter.report(t_start_s=0.0, t_end_s=max(self.clock.now(), 0.1))
        outcomes = [o for e in egos for o in self._decisions(e)]
        probs = [o.probability for o in outcomes if o.probs]
        pmis = [v for o in outcomes for v in o.pmi.values()]
        latency = sorted(o.latency_s * 1e3 for o in outcomes)
        if not outcomes:  # the rules planner: its own compute time per cycle
            latency = sorted(self.nodes[e].scheduler.stats()["tasks"]["plan"]["compute_time_ms"]["p50"] for e in egos)
        fusers = [self.nodes[e].fuser.metrics() for e in egos if hasattr(self.nodes[e].fuser, "metrics")]
        node_metrics = {a: n.metrics() for a, n in self.nodes.items()}
        overrides = sum(getattr(self.nodes[e].planner, "override_cycles", 0) for e in egos)
        faults, fault_flat = self._faults(node_metrics)
        return {
            "scenario": self.scenario, "method": self.method, "seed": self.seed,
            "driving_score": statistics.fmean(s.driving_score for s in scores),
            "route_completion": statistics.fmean(s.route_completion for s in scores),
            "infraction_penalty": statistics.fmean(s.infraction_penalty for s in scores),
            "collisions": sum(len(self.world.collisions_of(e)) for e in egos),
            "min_distance_m": min(self.world.min_distance(e) for e in egos),
            "total_bandwidth_kb": (self.v2x_bytes + self.image_bytes) / 1000.0,
            "frames_sent": self.v2x_frames,
            "bus_load_mean": load["load_mean_pct"], "bus_load_peak": load["load_peak_pct"],
            "perception_confidence": statistics.fmean(self._conf) if self._conf else None,
            "perception_ig": (statistics.fmean(f["perception_ig_mean_pmi"] for f in fusers)
                              if fusers and all("perception_ig_mean_pmi" in f for f in fusers) else None),
            "decision_confidence": statistics.fmean(probs) if probs else None,
            "decision_ig": statistics.fmean(pmis) if pmis else None,
            "deadline_misses": sum(m["deadline_misses"] for m in node_metrics.values()),
            "cycle_jitter_p99_ms": max(m["cycle_jitter_p99_ms"] or 0.0 for m in node_metrics.values()),
            "planner_latency_p50_ms": _percentile(latency, 50), "planner_latency_p99_ms": _percentile(latency, 99),
            "shield_overrides": overrides,
            "details": {"cycles": self.cycles, "sim_time_s": self.world.t_s, "egos": list(egos),
                        "image_bytes": self.image_bytes, "model_decisions": len(outcomes),
                        "collisions": [vars_of(c) for c in self.world.collisions],
                        "scores": {str(e): vars_of(s) for e, s in zip(egos, scores)},
                        "nodes": {str(a): _node_summary(m) for a, m in node_metrics.items()},
                        "faults": faults},
            **fault_flat,
        }

    def _faults(self, node_metrics: dict[int, dict[str, Any]]) -> tuple[dict[str, Any], dict[str, Any]]:
        by_reason: collections.Counter[str] = collections.Counter()
        for m in node_metrics.values():
            by_reason.update(m["rx"]["rejected_by_reason"])
        wiring = self.wiring.report() if self.wiring is not None else {}
        totals = wiring.get("fault_layer_totals", {})
        followed = [a for a in wiring.get("attackers", []) if "delivered_to_nodes" in a]
        delivered = sum(a["delivered_to_nodes"] for a in followed)
        accepted = sum(a["accepted_by_nodes"] for a in followed)
        stale = self.stale.report()
        details = {"name": self.faults_name, "auth": all(n.config.auth for n in self.nodes.values()),
                   "rx_rejected_by_reason": dict(sorted(by_reason.items())), **wiring, "stale_peers": stale,
                   "runtime": {str(a): {"deadline_misses": m["deadline_misses"], "budget_overruns": m["budget_overruns"],
                                        "receive_compute_ms": m["tasks"]["receive"]["compute_time_ms"],
                                        "cycle_compute_ms": _summary_ms(self.node_compute_s.get(a, [])),
                                        "cycles_over_period": sum(x > self.nodes[a].config.period_s
                                                                  for x in self.node_compute_s.get(a, [])),
                                        "rx_frames": m["rx"]["frames"]} for a, m in node_metrics.items()}}
        flat = {"faults": self.faults_name, "rx_rejected": sum(by_reason.values()),
                "fault_frames_dropped": totals.get("dropped", 0), "fault_frames_delayed": totals.get("delayed", 0),
                "attack_frames_sent": sum(a.get("sent", 0) for a in followed),
                "attack_frames_delivered": delivered, "attack_frames_accepted": accepted,
                "attack_fraction_rejected": (1.0 - accepted / delivered) if delivered else None,
                "stale_peer_max_age_periods": stale["max_age_periods"]}
        return details, flat

    def close(self) -> None:
        self.writer.close()
        for node in self.nodes.values():
            for stage in (node.planner, node.perceiver):
                close = getattr(stage, "close", None)
                if callable(close):
                    close()
            node.close()
        for bus in self.buses:
            bus.shutdown()


@dataclass
class StalePeers:
    """Follows every node's peer BARE streams from outside (side-effect-free reads): when one goes
    from valid to invalid, how old its last accepted frame was."""

    _state: dict[tuple[int, int], tuple[int, int]] = field(default_factory=dict)  # (node, peer) -> (last frame, last valid cycle)
    expiries: list[dict[str, int]] = field(default_factory=list)

    def update(self, nodes: dict[int, VehicleNode]) -> None:
        for address, node in nodes.items():
            cycle = node.cycle
            for peer in node.peers.stream_keys():
                if peer == address:
                    continue
                last = node.peers.last_cycle(peer)
                assert last is not None
                key = (address, peer)
                if node.peers.get(peer, cycle) is not None:
                    self._state[key] = (last, cycle)
                elif key in self._state:
                    last_frame, last_valid = self._state.pop(key)
                    self.expiries.append({"node": address, "peer": peer, "last_frame_cycle": last_frame,
                                          "last_valid_cycle": last_valid, "invalid_at_cycle": cycle,
                                          "max_age_periods": last_valid - last_frame})

    def report(self) -> dict[str, Any]:
        ages = [e["max_age_periods"] for e in self.expiries]
        return {"expiries": len(self.expiries), "max_age_periods": max(ages) if ages else None,
                "invalid_after_periods_max": max((e["invalid_at_cycle"] - e["last_frame_cycle"] for e in self.expiries),
                                                 default=None),
                "list": self.expiries[:50]}


def _summary_ms(samples_s: list[float]) -> dict[str, float | None]:
    ms = sorted(1e3 * x for x in samples_s)
    return {"p50": _percentile(ms, 50), "p99": _percentile(ms, 99), "max": ms[-1] if ms else None}


def _percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    k = (len(values) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return values[lo] + (values[hi] - values[lo]) * (k - lo)


def vars_of(obj: Any) -> dict[str, Any]:
    out = {}
    for name in getattr(obj, "__dataclass_fields__", {}):
        value = getattr(obj, name)
        out[name] = value if isinstance(value, (int, float, str, bool, type(None))) else str(value)
    return out


def _node_summary(m: dict[str, Any]) -> dict[str, Any]:
    return {"tx": {k: m["tx"][k] for k in ("sent", "bytes", "deferred", "dropped", "superseded")},
            "rx_rejected": m["rx"]["rejected"], "stages": m["stages"], "stage_metrics": m["stage_metrics"],
            "fallback_cycles": m["fallback_cycles"]}
