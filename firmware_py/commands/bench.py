"""`uncap bench [--only NAME[,NAME]] --out FILE`: run benchmarks, write their figures to JSON.

Benchmarks are "module:function" entries returning a JSON-serialisable dict; the simulator adds
its own through the `uncap.benches` entry-point group.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import logging
import platform
import sys
import time
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, Callable

log = logging.getLogger(__name__)

RUNTIME_BENCHES = {
    "codec": "firmware_py.bench.codec:run",
    "receive": "firmware_py.bench.receive:run",
    "scheduler": "firmware_py.bench.scheduler:run",
    "protocol": "firmware_py.bench.protocol:run",
    "perception": "firmware_py.perception.bench:run",
    "planner": "firmware_py.planning.bench:run",
}


def available() -> dict[str, str]:
    benches = dict(RUNTIME_BENCHES)
    for ep in entry_points(group="uncap.benches"):
        benches[ep.name] = ep.value
    return benches


def _load(target: str) -> Callable[..., dict[str, Any]]:
    module, func = target.split(":")
    return getattr(importlib.import_module(module), func)


def register(sub: Any) -> None:
    p = sub.add_parser("bench", help="run benchmarks and write their figures to a JSON file")
    p.add_argument("--only", help=f"comma-separated names (default: all): {', '.join(available())}")
    p.add_argument("--out", type=Path, required=True, help="JSON file to write")
    p.add_argument("--quick", action="store_true", help="shorter runs (smoke test; figures are noisier)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    benches = available()
    names = [n.strip() for n in args.only.split(",")] if args.only else list(benches)
    unknown = [n for n in names if n not in benches]
    if unknown:
        print(f"uncap bench: unknown benchmark {', '.join(unknown)}; choose from {', '.join(benches)}", file=sys.stderr)
        return 2
    result: dict[str, Any] = {"machine": {"python": platform.python_version(), "platform": platform.platform()},
                              "started_unix_s": time.time(), "benchmarks": {}}
    for name in names:
        log.info("bench %s ...", name)
        fn = _load(benches[name])
        if "quick" in inspect.signature(fn).parameters:
            result["benchmarks"][name] = fn(quick=args.quick)
        else:  # benches with their own knobs: the quick flag shortens those that take duration_s
            result["benchmarks"][name] = fn(duration_s=3.0) if args.quick else fn()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0
