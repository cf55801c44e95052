"""`python -m hil_sim.sil.realtime.fault_table babbler RUN_DIR...`: the babbler table of a set of
real-time runs (one row per run directory, each with its metrics.json), as markdown."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any


def _ms(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


def babbler_row(m: dict[str, Any]) -> str:
    d, f = m["details"], m["details"]["faults"]
    babblers = [a for a in f["attackers"] if a["kind"] == "babbler"]
    per_cycle = sum(a["per_cycle"] for a in babblers)
    sent = sum(a.get("sent", 0) for a in babblers)
    slots_missed = sum(a["schedule"].get("deadline_misses", 0) for a in babblers)
    cycles = round(d["sim_time_s"] / (d["world_scheduler"]["base_period_ms"] / 1e3))  # the run's periods
    ego = str(d["egos"][0])
    rt = f["runtime"][ego]
    nodes = d["nodes"]
    drops = d["bus"].get("udp_receive_buffer_drops") or {}
    node_drops = sum(v for name, ports in drops.items() if name.startswith("node-") for v in ports.values())
    total_cycles = sum(n["cycles"] + n["deadline_misses"] for n in nodes.values())
    return (f"| {per_cycle} | {sent:,} ({sent / max(cycles, 1):.0f}/cycle, {slots_missed} slots missed) "
            f"| {m['bus_load_mean']:.0f} / {m['bus_load_peak']:.0f} % "
            f"| {m['deadline_misses']} of {total_cycles} | {d['world_scheduler']['deadline_misses']} "
            f"| {_ms(m['cycle_jitter_p99_ms'])} ms "
            f"| {_ms(rt['receive_compute_ms']['p50'])} / {_ms(rt['receive_compute_ms']['p99'])} ms "
            f"| {_ms(rt['cycle_exec_ms']['p50'])} / {_ms(rt['cycle_exec_ms']['p99'])} ms "
            f"| {sum(n['tx']['sent'] for n in nodes.values()):,} / "
            f"{sum(n['rx_counter_gaps_lost_frames'] for n in nodes.values())} / {node_drops:,} "
            f"| {m['rx_rejected']:,} | {m['driving_score']:.1f} | {m['collisions']} |")


HEADER = ("| babbler frames/cycle | babbled frames sent | bus load as CAN FD mean / peak | node deadline misses "
          "| world misses | cycle jitter p99 (worst node) | ego receive task p50 / p99 | ego cycle p50 / p99 "
          "| nodes' frames sent / peer frames lost (counter gaps) / kernel drops at the nodes | frames refused "
          "| DS | collisions |\n" + "|---" * 12 + "|")


def main(argv: list[str]) -> int:
    if not argv or argv[0] != "babbler" or len(argv) < 2:
        print("usage: python -m hil_sim.sil.realtime.fault_table babbler RUN_DIR...", file=sys.stderr)
        return 2
    print(HEADER)
    for run in argv[1:]:
        print(babbler_row(json.loads((Path(run) / "metrics.json").read_text())))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
