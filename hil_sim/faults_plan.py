"""A scenario's fault plan: bus faults, attackers and node kills, from a dict (YAML) or CLI strings.

    faults:
      rx: "drop=0.3,burst=5"        # or a mapping {drop: 0.3, burst: 5}; applied per receiving node
      tx: {delay: 0.1}              # applied per sending node (every receiver sees the same)
      nodes: [2, 3]                 # only these node addresses get the faults (default: all)
      attackers:
        - {kind: babbler, per_cycle: 200, arbitration_id: 0x0}
        - {kind: spoofer, victim: 2, mode: old_mac, bare: {x_m: 40.0, y_m: 3.5, speed_mps: 0.0}}
        - {kind: spoofer, victim: 2, object: {x_m: -5.0, y_m: 0.0}}   # a phantom car in a report
        - {kind: replayer, delay_s: 2.0, source: 2}
      kill:
        - {node: 3, at_s: 5.0}
      arbitration: true             # lock-step SIL: model the bus's capacity (CAN arbitration order)

The fleet runner builds one `FaultyBus` per node with `bus_for(address, inner, now)`, steps each
of `attackers(codec)` every cycle on its own bus handle, and kills the `kill` entries' processes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import yaml

from firmware_py.can.codec import Codec
from hil_sim.faults import FaultConfig, FaultConfigError, FaultyBus
from hil_sim.faults_attackers import (
    Attacker,
    BabblingNode,
    Replayer,
    Spoofer,
    phantom_bare,
    phantom_object,
)

ATTACKER_KINDS = ("babbler", "spoofer", "replayer")


@dataclass(frozen=True)
class KillSpec:
    node: int  # node address
    at_s: float


@dataclass(frozen=True)
class FaultPlan:
    rx: FaultConfig | None = None
    tx: FaultConfig | None = None
    nodes: frozenset[int] | None = None  # None: every node
    attacker_specs: tuple[Mapping[str, Any], ...] = ()
    kills: tuple[KillSpec, ...] = ()
    arbitration: bool = False  # the lock-step SIL models the bus's capacity (hil_sim/sil/fault_wiring.py)

    def applies_to(self, address: int) -> bool:
        return self.nodes is None or address in self.nodes

    def bus_for(self, address: int, inner: can.BusABC, now: Callable[[], float], *,
                factory: type[FaultyBus] = FaultyBus, **kw: Any) -> can.BusABC:
        """The node's view of the cooperation bus: `inner` itself when no bus fault applies to it.
        `factory`: the FaultyBus class (the real-time SIL passes its thread-safe subclass)."""
        if not self.applies_to(address) or (self.rx is None and self.tx is None):
            return inner
        # each node its own random stream, reproducible from the plan's seed and the address
        def seeded(c: FaultConfig | None, salt: int) -> FaultConfig | None:
            return None if c is None else FaultConfig(**{**vars(c), "seed": c.seed * 1000 + 2 * address + salt})
        rx, tx = seeded(self.rx, 0), seeded(self.tx, 1)
        return factory(inner, rx or FaultConfig(), now, rx=rx is not None, tx=tx is not None, tx_faults=tx, **kw)

    def attackers(self, codec: Codec) -> list[Attacker]:
        return [make_attacker(spec, codec, f"faults.attackers[{i}]") for i, spec in enumerate(self.attacker_specs)]

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None, where: str = "faults") -> FaultPlan:
        values = dict(values or {})
        known = ("rx", "tx", "nodes", "attackers", "kill", "arbitration")
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise FaultConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
        arbitration = values.get("arbitration", False)
        if not isinstance(arbitration, bool):
            raise FaultConfigError(f"{where}.arbitration: true or false, got {arbitration!r}")
        nodes = values.get("nodes")
        attackers = values.get("attackers") or []
        kills = values.get("kill") or []
        if not isinstance(attackers, list) or not all(isinstance(a, Mapping) for a in attackers):
            raise FaultConfigError(f"{where}.attackers must be a list of mappings with a kind")
        for i, spec in enumerate(attackers):
            if spec.get("kind") not in ATTACKER_KINDS:
                raise FaultConfigError(f"{where}.attackers[{i}]: kind must be one of {', '.join(ATTACKER_KINDS)}")
        try:
            kill_specs = tuple(KillSpec(int(k["node"]), float(k["at_s"])) for k in kills)
        except (KeyError, TypeError, ValueError):
            raise FaultConfigError(f"{where}.kill: a list of {{node: ADDRESS, at_s: SECONDS}}") from None
        return cls(rx=_config(values.get("rx"), f"{where}.rx"), tx=_config(values.get("tx"), f"{where}.tx"),
                   nodes=frozenset(int(n) for n in nodes) if nodes is not None else None,
                   attacker_specs=tuple(dict(a) for a in attackers), kills=kill_specs, arbitration=arbitration)

    def reseeded(self, run_seed: int) -> FaultPlan:
        """The same plan with its fault randomness also drawn from a run's seed (each seed its own losses)."""
        def mix(c: FaultConfig | None) -> FaultConfig | None:
            return None if c is None else dataclasses.replace(c, seed=c.seed + 1_000_003 * run_seed)
        return dataclasses.replace(self, rx=mix(self.rx), tx=mix(self.tx))

    def short_name(self) -> str:
        """A condition name for tables: `drop=0.3,burst=5`, `tx:delay=0.1`, `spoofer`, `kill:2@5.0`, ..."""
        parts = ([self.rx.to_string()] if self.rx else []) + ([f"tx:{self.tx.to_string()}"] if self.tx else [])
        parts += [str(a.get("kind")) for a in self.attacker_specs]
        parts += [f"kill:{k.node}@{k.at_s:g}" for k in self.kills] + (["arbitration"] if self.arbitration else [])
        return "+".join(parts) or "none"

    def describe(self) -> dict[str, Any]:
        """JSON for metrics and run.json."""
        return {"rx": self.rx.to_string() if self.rx else None, "tx": self.tx.to_string() if self.tx else None,
                "nodes": sorted(self.nodes) if self.nodes is not None else None,
                "attackers": [dict(a) for a in self.attacker_specs],
                "kill": [{"node": k.node, "at_s": k.at_s} for k in self.kills], "arbitration": self.arbitration}

    @classmethod
    def from_yaml(cls, path: Path | str) -> FaultPlan:
        path = Path(path)
        try:
            doc = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise FaultConfigError(f"cannot read fault plan {path}: {exc}") from None
        if isinstance(doc, Mapping) and "faults" in doc:
            doc = doc["faults"]
        return cls.from_dict(doc, f"{path}: faults")

    @classmethod
    def from_cli(cls, faults: str | None = None, *, tx: str | None = None,
                 attackers: Sequence[str] = ()) -> FaultPlan:
        """`--faults drop=0.3,burst=5 [--tx-faults delay=0.1] [--attacker kind=spoofer,victim=2,mode=old_mac]`;
        `--faults PATH.yaml`: a whole plan from a file (its `faults:` key, or the file itself)."""
        if faults is not None and faults.strip().endswith((".yaml", ".yml")):
            if tx is not None or attackers:
                raise FaultConfigError("--faults: a plan file holds everything; give no other fault options with it")
            return cls.from_yaml(faults.strip())
        specs = []
        for text in attackers:
            spec: dict[str, Any] = {}
            for item in _top_level_items(text):
                name, sep, value = item.partition("=")
                if not sep:
                    raise FaultConfigError(f"--attacker {text!r}: NAME=VALUE items, e.g. kind=babbler,per_cycle=200")
                try:
                    spec[name.strip()] = yaml.safe_load(value.strip())
                except yaml.YAMLError:
                    raise FaultConfigError(f"--attacker {text!r}: {name.strip()}={value.strip()!r} is not a value "
                                           "(a mapping: bare={x_m: 1, y_m: 2})") from None
            specs.append(spec)
        return cls.from_dict({"rx": faults, "tx": tx, "attackers": specs}, "--faults")


def _top_level_items(text: str) -> list[str]:
    """`kind=spoofer,victim=2,bare={x_m: 1, y_m: 2}` split at the commas outside braces and brackets."""
    items, depth, start = [], 0, 0
    for i, c in enumerate(text):
        depth += (c in "{[") - (c in "}]")
        if c == "," and depth == 0:
            items.append(text[start:i])
            start = i + 1
    return [*items, text[start:]]


def _config(value: Any, where: str) -> FaultConfig | None:
    if value is None:
        return None
    if isinstance(value, str):
        return FaultConfig.parse(value, where)
    if isinstance(value, Mapping):
        return FaultConfig.from_dict(value, where)
    raise FaultConfigError(f"{where}: a fault string (drop=0.3,...) or a mapping")


def make_attacker(spec: Mapping[str, Any], codec: Codec, where: str = "attacker") -> Attacker:
    kind = spec.get("kind")
    args = {k: v for k, v in spec.items() if k != "kind"}
    try:
        if kind == "babbler":
            return BabblingNode(**args)
        if kind == "replayer":
            keys = args.pop("message_keys", None)
            return Replayer(message_keys=frozenset(int(k) for k in keys) if keys is not None else None, **args)
        if kind == "spoofer":
            if "bare" in args and "object" in args:
                raise ValueError("give bare or object, not both")
            factory = phantom_object(**args.pop("object")) if "object" in args else phantom_bare(**args.pop("bare", {}))
            return Spoofer(victim=int(args.pop("victim")), make_message=factory, codec=codec, **args)
    except (TypeError, ValueError, KeyError) as exc:
        raise FaultConfigError(f"{where} ({kind}): {exc}") from None
    raise FaultConfigError(f"{where}: kind must be one of {', '.join(ATTACKER_KINDS)}")

