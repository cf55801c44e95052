"""`uncap sim` and `uncap eval`: one closed-loop run, or the paper's evaluation over scenarios,
methods and seeds (parallel processes, a progress line, results.json and table.md)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from hil_sim.metric_keys import METHODS
from hil_sim.sil import fault_cli

SCENARIOS = ("hw_merge", "intersection", "occluded_urban", "near_miss")


def _params(items: list[str] | None) -> dict[str, float]:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--param expects KEY=VALUE, got {item!r}")
        out[key] = float(value)
    return out


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--planner", choices=("llm", "rules"), default="llm",
                   help="the ego's planner: the GGUF model bounded by the rules, or the rules alone")
    p.add_argument("--model", help="GGUF path or known model name (default: the planner's default)")
    p.add_argument("--model-latency", type=float, default=1.0, help="lock-step: seconds until a model decision acts")
    p.add_argument("--perception", choices=("sensor", "camera"), default="sensor",
                   help="sensor: the documented sensor model on the world's ground truth; camera: rendered "
                        "front camera + the ONNX detector, tracker and conformal calibration")
    p.add_argument("--param", action="append", help="scenario parameter KEY=VALUE (e.g. n_cavs=16 for fleet)")


def _options(args: argparse.Namespace) -> Any:
    from hil_sim.sil.runner import SimOptions
    return SimOptions(planner=args.planner, model=args.model, model_latency_s=args.model_latency,
                      perception=args.perception, params=_params(args.param))


def register(sub: Any) -> None:
    p = sub.add_parser("sim", help="run one closed-loop scenario (lock-step)")
    p.add_argument("scenario", help="a scenario name in hil_sim/scenarios or a yaml path")
    p.add_argument("--method", choices=METHODS, default="uncap")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path)
    p.add_argument("--plots", action="store_true", help="also write OUT/plots/")
    p.add_argument("--realtime", action="store_true", help="one process per node and one for the world, on a real "
                   "bus, real clock (hil_sim/sil/realtime); not deterministic")
    p.add_argument("--bus", choices=("udp_multicast", "socketcan"), default="udp_multicast",
                   help="real-time: udp_multicast (inside vcan_setup/netns-run.sh) or socketcan (vcan0 + vcan1..N)")
    p.add_argument("--channel", help="real-time: the cooperation bus (multicast group, or vcan0)")
    p.add_argument("--duration", type=float, help="real-time: seconds to run (default: the scenario's own end)")
    _add_common(p)
    fault_cli.add_arguments(p, several=False)
    p.set_defaults(func=run_sim_command)
    e = sub.add_parser("eval", help="evaluate methods over scenarios and seeds (the paper's tables)")
    e.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    e.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    e.add_argument("--seeds", default="0-4", help="A-B (inclusive) or a comma list")
    e.add_argument("--jobs", type=int, default=1)
    e.add_argument("--out", type=Path, default=Path("out/eval"))
    _add_common(e)
    fault_cli.add_arguments(e, several=True)
    e.set_defaults(func=run_eval_command)


def run_sim_command(args: argparse.Namespace) -> int:
    if args.realtime or args.duration is not None or args.channel is not None:
        from hil_sim.sil.realtime.command import run_realtime_command
        return run_realtime_command(args, _options(args), _summary)
    from hil_sim.sil.runner import run_sim
    out = args.out or Path("out") / "sim" / f"{Path(args.scenario).stem}-{args.method}-{args.seed}"
    try:
        (name, plan), = fault_cli.conditions(args)
        options = fault_cli.apply(_options(args), args, name, plan)
        metrics = run_sim(args.scenario, args.method, args.seed, out, options, plots=args.plots)
    except (FileNotFoundError, ValueError) as exc:  # a bad --faults too (FaultConfigError names the key)
        print(f"uncap sim: {exc}", file=sys.stderr)
        return 2
    print(_summary(metrics))
    print(f"wrote {out}/metrics.json, {out}/bus.log" + (f", {out}/plots/" if args.plots else ""))
    return 0


def _summary(m: dict[str, Any]) -> str:
    def f(key: str, fmt: str) -> str:
        return "--" if m.get(key) is None else format(m[key], fmt)
    return (f"{m['scenario']} {m['method']} seed {m['seed']}: DS {f('driving_score', '.1f')} % "
            f"RC {f('route_completion', '.1f')} % IP {f('infraction_penalty', '.0f')} % collisions {m['collisions']} "
            f"min dist {f('min_distance_m', '.2f')} m TB {f('total_bandwidth_kb', '.1f')} KB "
            f"bus {f('bus_load_mean', '.1f')}/{f('bus_load_peak', '.1f')} %")


def _seeds(text: str) -> list[int]:
    if "-" in text and "," not in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def _one(job: tuple[str, str, int, str, Any]) -> dict[str, Any]:
    scenario, method, seed, out, options = job
    from hil_sim.sil.runner import run_sim
    return run_sim(scenario, method, seed, Path(out), options)


def _describe(job: tuple[str, str, int, str, Any]) -> str:
    return f"{job[0]} {job[1]} seed {job[2]} ({job[3]})"


def run_eval_command(args: argparse.Namespace) -> int:
    from hil_sim.eval_report import aggregate, table_markdown
    from hil_sim.sil.eval_pool import EvalWorkerDied, run_jobs
    from hil_sim.sil.eval_plots import write_eval_plots
    try:
        conditions = fault_cli.conditions(args)
    except ValueError as exc:
        print(f"uncap eval: {exc}", file=sys.stderr)
        return 2
    runs_dir = {name: args.out / "runs" / fault_cli.slug(name) if args.faults else args.out / "runs"
                for name, _ in conditions}
    jobs = [(sc, m, s, str(runs_dir[name] / f"{sc}-{m}-{s}"), fault_cli.apply(_options(args), args, name, plan))
            for name, plan in conditions for sc in args.scenarios for m in args.methods for s in _seeds(args.seeds)]
    runs: list[dict[str, Any]] = []
    t0 = time.monotonic()
    try:
        for i, metrics in enumerate(run_jobs(_one, jobs, args.jobs, describe=_describe), start=1):
            runs.append(metrics)
            elapsed = time.monotonic() - t0
            bar = "#" * int(30 * i / len(jobs))
            print(f"\r[{bar:<30}] {i}/{len(jobs)} runs, {elapsed:.0f} s, last: {metrics['scenario']} "
                  f"{metrics['method']} seed {metrics['seed']}", end="", file=sys.stderr, flush=True)
    except EvalWorkerDied as exc:
        print(f"\nuncap eval: {exc}; {len(runs)} of {len(jobs)} runs finished, nothing written", file=sys.stderr)
        return 1
    print(file=sys.stderr)
    order = [name for name, _ in conditions]
    runs.sort(key=lambda r: (order.index(r["faults"]) if r["faults"] in order else len(order), r["scenario"],
                             METHODS.index(r["method"]), r["seed"]))
    results = aggregate([{k: v for k, v in r.items() if k != "details"} for r in runs])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out / "table.md").write_text(table_markdown(results))
    write_eval_plots(args.out, runs)
    print(table_markdown(results))
    print(f"wrote {args.out}/results.json, {args.out}/table.md, {args.out}/plots/")
    return 0
