"""`--faults`, `--attacker` and `--no-auth` for `uncap sim` and `uncap eval`.

`--faults SPEC`: a receive-side fault string (`drop=30%`, `drop=0.3,burst=5`, `delay=100ms`; the
keys of hil_sim.faults.FaultConfig), `none`, or a plan file (`PATH.yaml`: rx, tx, nodes, attackers,
kill, arbitration; see hil_sim/faults_plan.py). On `uncap eval` it may be given several times: each
is one condition, named by the text as given (a plan file by its stem), and every scenario x method
x seed runs under each. `--attacker kind=babbler,per_cycle=200` adds an attacker to every condition.
Without `--faults` a run uses its scenario's `faults:` key, if any. `--no-auth` turns SecOC off on
every node (for the attack demonstrations).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

from hil_sim.faults import FaultConfigError
from hil_sim.faults_plan import FaultPlan


def add_arguments(p: argparse.ArgumentParser, several: bool) -> None:
    p.add_argument("--faults", action="append" if several else "store", metavar="SPEC",
                   help="bus faults: drop=30%%, drop=0.3,burst=5, delay=100ms, dup=..., reorder=..., corrupt=..., "
                        "none, or a fault plan PATH.yaml" + (" (repeat: one condition each)" if several else ""))
    p.add_argument("--attacker", action="append", metavar="SPEC",
                   help="an attacker on the bus, e.g. kind=babbler,per_cycle=200 or kind=replayer,delay_s=1,source=2")
    p.add_argument("--no-auth", action="store_true", help="SecOC off on every node (attack demonstrations)")


def condition(spec: str | None, attackers: list[str] | None) -> tuple[str, FaultPlan | None]:
    """(name, plan) for one `--faults` value; plan None: the scenario's own plan (or none)."""
    attackers = list(attackers or [])
    text = (spec or "").strip()
    if not text and not attackers:
        return "none", None
    if text == "none" and not attackers:
        return "none", FaultPlan()  # explicitly none, even where the scenario has a plan
    plan = FaultPlan.from_cli(text if text and text != "none" else None, attackers=attackers)
    name = Path(text).stem if text.endswith((".yaml", ".yml")) else (text or "none")
    if attackers:
        name += "+" + "+".join(a.split(",")[0].removeprefix("kind=") for a in attackers)
    return name, plan


def conditions(args: argparse.Namespace) -> list[tuple[str, FaultPlan | None]]:
    """Every condition the arguments name; raises FaultConfigError naming the bad key."""
    specs = args.faults if isinstance(args.faults, list) else [args.faults]
    out = [condition(spec, args.attacker) for spec in (specs or [None])]
    names = [n for n, _ in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise FaultConfigError(f"--faults: condition(s) given twice: {', '.join(dup)}")
    return out


def apply(options: Any, args: argparse.Namespace, name: str, plan: FaultPlan | None) -> Any:
    """SimOptions for one condition (and --no-auth)."""
    node = dataclasses.replace(options.node, auth=False) if getattr(args, "no_auth", False) else options.node
    return dataclasses.replace(options, node=node, faults=plan, faults_name=name if plan is not None else None)


def slug(name: str) -> str:
    """A directory name for a condition."""
    return "".join(c if c.isalnum() or c in "=.-_+%" else "_" for c in name) or "none"
