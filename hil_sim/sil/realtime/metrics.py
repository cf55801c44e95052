"""metrics.json of a real-time run: the lock-step run's flat keys (hil_sim.metric_keys), assembled
from what each process wrote: rt/world.json (scores, collisions, distances), rt/node-ADDR.json
(each node's own scheduler and planner figures) and the parent's bus tap.

Differences from lock-step (hil_sim/sil/run_metrics.py), all from measuring instead of simulating:

* deadline_misses: the sum over the node processes' schedulers (releases each one skipped);
  cycle_jitter_p99_ms: the worst node's p99 of (cycle start - release) on the monotonic clock.
  The world process's own misses and jitter are in details.world_scheduler.
* planner_latency_p50/p99_ms: with the LLM planner, the model decisions' measured latency in the
  worker process (ego nodes); with the rules planner, the worst ego's p50 / p99 compute time of
  its plan task.
* perception_confidence: as lock-step (each road user within 50 m of an ego, the p of the ego's
  nearest fused object within 3 m, else 0; the mean), joined across processes on simulated time:
  the world records the ground truth at each tick, the ego node its fused scene for the
  perception frame of that tick (the first cycle that used it). Ticks an ego node never used
  (it missed them) are left out and counted in details.perception_ticks_missed.
* total_bandwidth_kb counts the cooperation frames the tap saw; for `images` the JPEGs are not
  accounted (lock-step accounts them), said in details.
* fault keys (issue 8): lock-step's definitions, from the nodes' fault layers, the attacker
  processes and the kills (fault_metrics.py; a killed node's counts died with it, so the sums it
  could have added to are None). details.faults as lock-step's; details.killed the kills.
"""

from __future__ import annotations

import math
import statistics
from typing import Any

from hil_sim.metric_keys import ALL_KEYS, FAULT_KEYS
from hil_sim.sil.realtime.fault_metrics import fault_figures
from hil_sim.sil.realtime.spec import RtSpec
from hil_sim.sil.run_metrics import _percentile


def _mean(values: list[float]) -> float | None:
    return statistics.fmean(values) if values else None


def perception_confidence(truth: dict[str, dict[str, list[list[float]]]],
                          nodes: dict[int, dict[str, Any]]) -> tuple[float | None, int]:
    values: list[float] = []
    missed = 0
    for ego, ticks in truth.items():
        scenes = nodes.get(int(ego), {}).get("scenes", {})
        for sim_t, users in ticks.items():
            scene = scenes.get(sim_t)
            if scene is None:
                missed += 1
                continue
            for x, y in users:
                values.append(max((p for ox, oy, p in scene if math.hypot(ox - x, oy - y) <= 3.0), default=0.0))
    return (_mean(values), missed)


def assemble(spec: RtSpec, world: dict[str, Any], nodes: dict[int, dict[str, Any]], tap: dict[str, Any],
             exit_codes: dict[str, int | None], attackers: list[dict[str, Any]] | None = None,
             killed: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """`nodes`: the stats of the nodes that wrote them (not those killed: `killed`)."""
    egos = [e for e in spec.egos if e in nodes]
    scores = list(world["scores"].values())
    node_m = {a: n["metrics"] for a, n in nodes.items()}
    latency = sorted(v for e in egos for v in nodes[e]["decisions"]["latency_ms"])
    if latency:
        p50, p99 = _percentile(latency, 50), _percentile(latency, 99)
    else:  # the rules planner: its compute time per cycle
        plan = [node_m[e]["tasks"]["plan"]["compute_time_ms"] for e in egos]
        p50 = max((p["p50"] for p in plan), default=None)
        p99 = max((p["p99"] for p in plan), default=None)
    probs = [v for e in egos for v in nodes[e]["decisions"]["probability"]]
    pmis = [v for e in egos for v in nodes[e]["decisions"]["pmi"]]
    conf, missed = perception_confidence(world.get("truth", {}), nodes)
    igs = [nodes[e]["fuser"]["perception_ig_mean_pmi"] for e in egos if "perception_ig_mean_pmi" in nodes[e]["fuser"]]
    out: dict[str, Any] = {
        "scenario": world.get("scenario", spec.scenario), "method": spec.method, "seed": spec.seed,
        "driving_score": _mean([s["driving_score"] for s in scores]),
        "route_completion": _mean([s["route_completion"] for s in scores]),
        "infraction_penalty": _mean([s["infraction_penalty"] for s in scores]),
        "collisions": world["collisions"], "min_distance_m": world["min_distance_m"],
        "total_bandwidth_kb": tap["v2x_bytes"] / 1000.0, "frames_sent": tap["v2x_frames"],
        "bus_load_mean": tap["bus_load_mean"], "bus_load_peak": tap["bus_load_peak"],
        "perception_confidence": conf,
        "perception_ig": _mean(igs) if igs and len(igs) == len(egos) else None,
        "decision_confidence": _mean(probs), "decision_ig": _mean(pmis),
        "deadline_misses": sum(m["deadline_misses"] for m in node_m.values()),
        "cycle_jitter_p99_ms": max((m["cycle_jitter_p99_ms"] or 0.0 for m in node_m.values()), default=None),
        "planner_latency_p50_ms": p50, "planner_latency_p99_ms": p99,
        "shield_overrides": sum(nodes[e]["decisions"]["override_cycles"] for e in egos),
    }
    assert tuple(out) == ALL_KEYS, "metrics.json keys drifted from hil_sim.metric_keys"
    fault_flat, fault_details = fault_figures(spec, nodes, attackers or [], killed or [])
    out.update(fault_flat)
    assert set(FAULT_KEYS) <= set(out), "fault keys drifted from hil_sim.metric_keys"
    out["details"] = {
        "mode": "realtime", "deterministic": False, "interface": spec.interface, "perception": spec.perception,
        "sim_time_s": world["sim_time_s"], "world_steps": world["steps"], "world_steps_behind": world["steps_behind"],
        "world_scheduler": world["scheduler"], "world_publish_ms": world["publish_ms"],
        "world_perception": world["perception"], "commands_received": world["commands_received"],
        "collisions": world["collision_list"], "scores": world["scores"], "egos": world["egos"],
        "bus": {**{k: tap[k] for k in ("frames_by_bus", "v2x_senders")},
                "udp_receive_buffer_drops": tap.get("udp_drops")},  # process -> port -> frames the kernel dropped
        "exit_codes": exit_codes, "killed": killed or [], "faults": fault_details,
        "perception_ticks_missed": missed,
        "image_bytes": "not accounted in real time" if spec.method == "images" else 0,
        "nodes": {str(a): {"cycles": m["cycles"], "deadline_misses": m["deadline_misses"],
                           "cycle_jitter_p99_ms": m["cycle_jitter_p99_ms"], "budget_overruns": m["budget_overruns"],
                           "release_jitter_ms": m["scheduler"]["release_jitter_ms"],
                           "cycle_exec_ms": m["scheduler"]["cycle_exec_ms"],
                           "tx": {k: m["tx"][k] for k in ("sent", "deferred", "dropped")},
                           "rx_frames": m["rx"]["frames"], "rx_rejected": m["rx"]["rejected"],
                           "rx_counter_gaps_lost_frames": m["rx"]["counter_gaps_lost_frames"],
                           "perceiver": m["stage_metrics"].get("perceiver")}
                  for a, m in sorted(node_m.items())},
    }
    return out
