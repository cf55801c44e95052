"""Markdown tables of fault runs (the README's reliability figures) from `uncap eval --faults` output.

    python -m hil_sim.sil.fault_summary degradation out/faults/degradation
    python -m hil_sim.sil.fault_summary attacks out/faults/attacks-auth out/faults/attacks-noauth
    python -m hil_sim.sil.fault_summary kill out/faults/kill
    python -m hil_sim.sil.fault_summary babbler out/faults/babbler
    python -m hil_sim.sil.fault_summary trace RUN_DIR...      # the ego's decisions over a run

Each reads every `runs/**/metrics.json` under the directories given.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

from firmware_py.can.candump_log import LogStats, read_candump


def load(dirs: list[Path]) -> list[dict[str, Any]]:
    runs = []
    for d in dirs:
        for path in sorted(d.glob("runs/**/metrics.json")):
            m = json.loads(path.read_text())
            m["_dir"] = path.parent
            runs.append(m)
    if not runs:
        raise SystemExit(f"no runs/**/metrics.json under {', '.join(map(str, dirs))}")
    return runs


def _order(runs: list[dict[str, Any]], key: str) -> list[Any]:
    return list(dict.fromkeys(r[key] for r in runs))


def _worse(u: dict[str, Any], n: dict[str, Any]) -> bool:
    """uncap worse than no_comm on the same scenario and seed: more collisions, or DS lower by over 1 point."""
    return u["collisions"] > n["collisions"] or u["driving_score"] < n["driving_score"] - 1.0


def degradation(runs: list[dict[str, Any]]) -> str:
    conds, scenarios = _order(runs, "faults"), _order(runs, "scenario")
    cell: dict[tuple[str, str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in runs:
        cell[(r["scenario"], r["faults"], r["method"])].append(r)
    out = ["| scenario | condition | DS no_comm | DS uncap | collisions no_comm | collisions uncap | "
           "min dist no_comm (m) | min dist uncap (m) | frames the fault layer dropped (uncap, per run) | "
           "seeds where uncap is worse |", "|---|---|---|---|---|---|---|---|---|---|"]
    worse_all = []
    for sc in [*scenarios, "all"]:
        for cond in conds:
            nc, uc = ([r for s in scenarios for r in cell[(s, cond, method)] if sc in ("all", s)]
                      for method in ("no_comm", "uncap"))
            if not nc or not uc:
                continue
            by_seed = {(r["scenario"], r["seed"]): r for r in nc}
            worse = [r for r in uc if (r["scenario"], r["seed"]) in by_seed and _worse(r, by_seed[(r["scenario"], r["seed"])])]
            if sc != "all":
                worse_all += [(sc, cond, r["seed"]) for r in worse]
            label = ", ".join(str(r["seed"]) for r in worse) if sc != "all" else f"{len(worse)} of {len(uc)}"
            out.append(f"| {sc} | {cond} | {_mean(nc, 'driving_score'):.1f} | {_mean(uc, 'driving_score'):.1f} | "
                       f"{sum(r['collisions'] for r in nc)} | {sum(r['collisions'] for r in uc)} | "
                       f"{_mean(nc, 'min_distance_m'):.2f} | {_mean(uc, 'min_distance_m'):.2f} | "
                       f"{_mean(uc, 'fault_frames_dropped'):.0f} | {label or '-'} |")
    return "\n".join(out) + f"\n\nuncap worse than no_comm (scenario, condition, seed): {worse_all or 'never'}\n"


def attacks(runs: list[dict[str, Any]]) -> str:
    out = ["| attack | SecOC | method | runs | sent | at the ego: delivered | accepted | rejected by reason | DS | RC | "
           "collisions |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for cond, auth, method in [(c, a, m) for c in _order(runs, "faults") for a in (True, False)
                               for m in _order(runs, "method")]:
        if True:
            mine = [r for r in runs if r["faults"] == cond and r["details"]["faults"]["auth"] is auth
                    and r["method"] == method]
            if not mine:
                continue
            ego: dict[str, int] = defaultdict(int)
            for r in mine:
                for a in r["details"]["faults"]["attackers"]:
                    for reason, n in a.get("by_receiver", {}).get("1", {}).items():
                        ego[reason] += n
            delivered = sum(ego.values())
            reasons = ", ".join(f"{k} {v}" for k, v in sorted(ego.items()) if k != "accepted") or "-"
            out.append(f"| {cond} | {'on' if auth else 'off'} | {method} | {len(mine)} | {sum(r['attack_frames_sent'] for r in mine)} | "
                       f"{delivered} | {ego['accepted']} | {reasons} | {_mean(mine, 'driving_score'):.1f} | "
                       f"{_mean(mine, 'route_completion'):.1f} | {sum(r['collisions'] for r in mine)} |")
    return "\n".join(out) + "\n"


def decisions(run_dir: Path, ego: str = "1") -> str:
    """The ego's action changes over a run (trace.json), one line."""
    trace = json.loads((run_dir / "trace.json").read_text())
    prev, parts = None, []
    for t, row in zip(trace["t_s"], trace["egos"]):
        e = row[ego]
        if e["action"] != prev:
            parts.append(f"{t:.1f} s {e['action']} ({e['speed_mps']:.1f} m/s)")
            prev = e["action"]
    return "; ".join(parts)


def kill(runs: list[dict[str, Any]]) -> str:
    out = ["| scenario | seed | killed (node, s) | cycles run: ego / killed | ego's peer 2: valid up to age, invalid at | "
           "log lines / malformed | last frame (s) | DS |", "|---|---|---|---|---|---|---|---|"]
    for r in runs:
        f = r["details"]["faults"]
        if not f["killed"]:
            continue
        k = f["killed"][0]
        stats = LogStats()
        last = 0.0
        for frame in read_candump(r["_dir"] / "bus.log", stats):
            last = frame.timestamp
        exp = [e for e in f["stale_peers"]["list"] if e["node"] == 1 and e["peer"] == k["node"]]
        age = f"{exp[0]['max_age_periods']}, +{exp[0]['invalid_at_cycle'] - exp[0]['last_frame_cycle']}" if exp else "-"
        out.append(f"| {r['scenario']} | {r['seed']} | {k['node']} @ {k['at_s']:g} | "
                   f"{r['details']['cycles']} / {k['cycle']} | {age} | {stats.lines} / {stats.malformed_lines} | "
                   f"{last:.1f} | {r['driving_score']:.1f} |")
    return "\n".join(out) + "\n"


def babbler(runs: list[dict[str, Any]]) -> str:
    out = ["| condition | runs | bus load mean / peak (%) | nodes' frames queued / sent / lost / waited | "
           "receive compute p50 / p99 (ms, ego) | ego's cycle compute p50 / p99 (ms) | ego cycles over 100 ms | DS | collisions |",
           "|---|---|---|---|---|---|---|---|---|"]
    for cond in _order(runs, "faults"):
        mine = [r for r in runs if r["faults"] == cond]
        q = s = lost = waited = 0
        for r in mine:
            arb = r["details"]["faults"]["arbitration"] or {"senders": {}}
            for name, st in arb["senders"].items():
                if name.startswith("node"):
                    q, s = q + st.get("queued", 0), s + st.get("sent", 0)
                    lost, waited = lost + st.get("lost_queue_full", 0), waited + st.get("waited", 0)
        rt = [r["details"]["faults"]["runtime"]["1"] for r in mine]
        out.append(f"| {cond} | {len(mine)} | {_mean(mine, 'bus_load_mean'):.1f} / {max(r['bus_load_peak'] for r in mine):.1f} | "
                   f"{q} / {s} / {lost} / {waited} | "
                   f"{statistics.median(x['receive_compute_ms']['p50'] for x in rt):.2f} / "
                   f"{max(x['receive_compute_ms']['p99'] for x in rt):.2f} | "
                   f"{statistics.median(x['cycle_compute_ms']['p50'] for x in rt):.1f} / "
                   f"{max(x['cycle_compute_ms']['p99'] for x in rt):.1f} | "
                   f"{sum(x['cycles_over_period'] for x in rt)} | "
                   f"{_mean(mine, 'driving_score'):.1f} | {sum(r['collisions'] for r in mine)} |")
    return "\n".join(out) + "\n"


def _mean(runs: list[dict[str, Any]], key: str) -> float:
    values = [r[key] for r in runs if r.get(key) is not None]
    return statistics.fmean(values) if values else float("nan")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil_sim.sil.fault_summary", description=__doc__.splitlines()[0])
    p.add_argument("table", choices=("degradation", "attacks", "kill", "babbler", "trace"))
    p.add_argument("dirs", nargs="+", type=Path, help="eval directories (trace: run directories)")
    args = p.parse_args(argv)
    if args.table == "trace":
        for d in args.dirs:
            m = json.loads((d / "metrics.json").read_text())
            print(f"- {d}: {decisions(d)}; collisions {m['details']['collisions'] or 'none'}")
        return 0
    runs = load(args.dirs)
    print({"degradation": degradation, "attacks": attacks, "kill": kill, "babbler": babbler}[args.table](runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
