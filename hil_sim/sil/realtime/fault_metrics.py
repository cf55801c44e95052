"""The fault keys (hil_sim.metric_keys.FAULT_KEYS) of a real-time run, from what its processes wrote:
each node's fault-layer counts, stale peer expiries and attack trace (node_faults.py), each
attacker process's counts and sends (attacker_proc.py), and the parent's kills.

Definitions are lock-step's (hil_sim/sil/run_metrics.py), measured instead of simulated. A node
killed mid-run writes nothing, so its counts died with it: a flat key that sums over nodes is
None (unknown, not a smaller number) when a killed node could have added to it: rx_rejected with
any kill; fault_frames_dropped / _delayed when a killed node had bus faults;
attack_frames_delivered / _accepted / attack_fraction_rejected when a spoofer or replayer ran.
The survivors' figures are in details.faults all the same. stale_peer_max_age_periods is over
the nodes that ran to the end (a dead node's peer table goes with it; the survivors' view of the
dead node is what a kill tests).
"""

from __future__ import annotations

import collections
from typing import Any

from hil_sim.sil.realtime.attack_match import attacker_verdicts
from hil_sim.sil.realtime.spec import RtSpec

ATTRIBUTED_KINDS = ("spoofer", "replayer")  # as hil_sim/sil/fault_wiring.py
LAYER_KEYS = ("seen", "dropped", "delayed", "duplicated", "reordered", "corrupted")


def _stale(nodes: dict[int, dict[str, Any]]) -> dict[str, Any]:
    reports = [n["faults"]["stale_peers"] for n in nodes.values()]
    ages = [r["max_age_periods"] for r in reports if r["max_age_periods"] is not None]
    after = [r["invalid_after_periods_max"] for r in reports if r["invalid_after_periods_max"] is not None]
    return {"expiries": sum(r["expiries"] for r in reports), "max_age_periods": max(ages, default=None),
            "invalid_after_periods_max": max(after, default=None),
            "list": [e for r in reports for e in r["list"]][:50], "nodes": sorted(nodes)}


def fault_figures(spec: RtSpec, nodes: dict[int, dict[str, Any]], attackers: list[dict[str, Any]],
                  killed: list[dict[str, Any]]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(flat keys, details.faults)."""
    plan = spec.fault_plan()
    dead = {int(k["node"]) for k in killed}
    by_reason: collections.Counter[str] = collections.Counter()
    for n in nodes.values():
        by_reason.update(n["metrics"]["rx"]["rejected_by_reason"])
    layer = {str(a): n["faults"]["fault_layer"] for a, n in sorted(nodes.items())
             if n["faults"]["fault_layer"] is not None}
    totals: collections.Counter[str] = collections.Counter()
    for stats in layer.values():
        for side in ("rx", "tx"):
            for key in LAYER_KEYS:
                totals[key] += (stats[side] or {}).get(key, 0)
    faulty_dead = sorted(a for a in dead if plan is not None and (plan.rx or plan.tx) and plan.applies_to(a))
    traces = {a: n["faults"]["attack_trace"] for a, n in nodes.items() if n["faults"]["attack_trace"] is not None}
    entries = []
    for att in attackers:
        entry = {"name": att["name"], **att["stats"], "pid": att["pid"], "slot_ms": att["slot_ms"],
                 "schedule": att["schedule"], "step_ms": att["step_ms"]}
        if att["kind"] in ATTRIBUTED_KINDS:
            entry.update(attacker_verdicts(att["sent_log"] or [], traces))
        entries.append(entry)
    followed = [e for e in entries if "delivered_to_nodes" in e]
    delivered = sum(e["delivered_to_nodes"] for e in followed)
    accepted = sum(e["accepted_by_nodes"] for e in followed)
    lost_delivery = bool(dead) and bool(followed)
    stale = _stale(nodes)
    flat = {
        "faults": spec.faults_name,
        "rx_rejected": None if dead else sum(by_reason.values()),
        "fault_frames_dropped": None if faulty_dead else totals["dropped"],
        "fault_frames_delayed": None if faulty_dead else totals["delayed"],
        "attack_frames_sent": sum(e.get("sent", 0) for e in followed),
        "attack_frames_delivered": None if lost_delivery else delivered,
        "attack_frames_accepted": None if lost_delivery else accepted,
        "attack_fraction_rejected": None if lost_delivery or not delivered else 1.0 - accepted / delivered,
        "stale_peer_max_age_periods": stale["max_age_periods"],
    }
    details = {
        "name": spec.faults_name, "auth": spec.auth, "plan": plan.describe() if plan is not None else None,
        "arbitration": ("lock-step's bus model; not applied in real time (the real bus is what it is)"
                        if plan is not None and plan.arbitration else None),
        "rx_rejected_by_reason": dict(sorted(by_reason.items())), "fault_layer_totals": dict(totals),
        "fault_layer": layer, "attackers": entries, "killed": killed,
        "counts_lost_with": sorted(dead), "survivors": {"rx_rejected": sum(by_reason.values()),
                                                        "fault_frames_dropped": totals["dropped"],
                                                        "fault_frames_delayed": totals["delayed"],
                                                        "attack_frames_delivered": delivered,
                                                        "attack_frames_accepted": accepted},
        "stale_peers": stale,
        "runtime": {str(a): {"deadline_misses": m["deadline_misses"], "budget_overruns": m["budget_overruns"],
                             "receive_compute_ms": m["tasks"]["receive"]["compute_time_ms"],
                             "cycle_exec_ms": m["scheduler"]["cycle_exec_ms"], "rx_frames": m["rx"]["frames"]}
                    for a, m in ((a, n["metrics"]) for a, n in sorted(nodes.items()))},
    }
    return flat, details
