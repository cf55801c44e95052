"""`uncap sim SCENARIO --realtime ...`: argument checks and the summary line (the flags are in
hil_sim/sil/commands.py with the rest of `uncap sim`)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from firmware_py.can.bus import BusUnavailable


def run_realtime_command(args: argparse.Namespace, options: Any, summary: Callable[[dict[str, Any]], str]) -> int:
    if not args.realtime:
        print("uncap sim: --duration and --channel are real-time options; add --realtime", file=sys.stderr)
        return 2
    if args.duration is not None and not args.duration > 0:
        print(f"uncap sim: --duration must be > 0 seconds, got {args.duration}", file=sys.stderr)
        return 2
    from hil_sim.sil import fault_cli
    try:  # --faults / --attacker / --no-auth as lock-step's (a bad key is refused with its name)
        (name, plan), = fault_cli.conditions(args)
    except ValueError as exc:
        print(f"uncap sim: {exc}", file=sys.stderr)
        return 2
    options = fault_cli.apply(options, args, name, plan)
    if args.plots:
        print("uncap sim: --plots is for lock-step runs (a real-time run writes metrics.json, bus.log, trace.json)",
              file=sys.stderr)
        return 2
    from hil_sim.sil.realtime.supervisor import RealtimeRunError, run_realtime
    out = args.out or Path("out") / "sim" / f"{Path(args.scenario).stem}-{args.method}-{args.seed}-rt"
    try:
        metrics = run_realtime(args.scenario, args.method, args.seed, out, options, interface=args.bus,
                               channel=args.channel, duration_s=args.duration)
    except (FileNotFoundError, ValueError) as exc:
        print(f"uncap sim: {exc}", file=sys.stderr)
        return 2
    except BusUnavailable as exc:
        print(f"uncap sim: {exc}", file=sys.stderr)
        return 3
    except RealtimeRunError as exc:
        print(f"uncap sim: real-time run failed: {exc}", file=sys.stderr)
        return 1
    print(summary(metrics))
    print(f"real time ({args.bus}, not deterministic): deadline misses {metrics['deadline_misses']}, "
          f"cycle jitter p99 {metrics['cycle_jitter_p99_ms']:.2f} ms, planner p50/p99 "
          f"{_ms(metrics['planner_latency_p50_ms'])}/{_ms(metrics['planner_latency_p99_ms'])} ms")
    if metrics["faults"] != "none":
        f = metrics["details"]["faults"]
        babbled = sum(a.get("sent", 0) for a in f["attackers"] if a["kind"] == "babbler")
        print(f"faults {metrics['faults']}: frames dropped {metrics['fault_frames_dropped']}, delayed "
              f"{metrics['fault_frames_delayed']}, rejected by the nodes {metrics['rx_rejected']}; attack frames "
              f"sent {metrics['attack_frames_sent']} (babbled {babbled}), delivered {metrics['attack_frames_delivered']},"
              f" accepted {metrics['attack_frames_accepted']}; killed {[k['node'] for k in f['killed']] or 'none'}")
    print(f"wrote {out}/metrics.json, {out}/bus.log, {out}/run.json (process logs in {out}/rt/)")
    return 0


def _ms(value: float | None) -> str:
    return "--" if value is None else f"{value:.2f}"
