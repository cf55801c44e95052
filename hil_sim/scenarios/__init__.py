"""Scenario files (`hil_sim/scenarios/*.yaml`): loading and validation.

A scenario names a layout, its CAVs (with the egos whose decisions are scored), the non-connected
traffic, walkers (pedestrians, cyclists), parked vehicles, traffic flows, a time limit and the
hidden road users (`hazards`) it is built around. Any error names the file and the key:
`hw_merge.yaml: traffic[0].sped_mps: unknown key (allowed: ...)`.

Values that the seed randomises are written as ranges; every numeric field accepts:

    12.5              a fixed number
    [10.0, 14.0]      uniform in [10, 14], drawn per run from the seeded generator
    {choice: [a, b]}  one of the listed values (also for kinds: {choice: [pedestrian, cyclist]})
    $n_cavs           a parameter from `params` (overridable: load_scenario("fleet", n_cavs=64)),
                      optionally +- a constant: "$n_cavs - 1"

Sections and keys (units in the names; s = arc length along the route, from its start):

    name, description, layout, layout_params {..}, params {..}, time_limit_s, egos [ids]
    cavs:     id, route, start_s | meet | behind, speed_mps, end_s (where the scored route ends; default: route end),
              zone (none|merge|intersection|urban: the kind of the route's decision zone; none
              hides it), name, initial_action (the command in force before the node's first:
              this action at the spawn speed; default keep), hold_until_s (the vehicle ignores its
              node's commands before this time and keeps its initial action), length_m, width_m, height_m;
              meet {cav, offset_s} as for traffic (a CAV listed before); behind {of, gap_m}: start
              gap_m (centre to centre, along this route) behind where the named traffic vehicle starts
    traffic:  name, kind (car|truck), route, start_s | meet, speed_mps, desired_speed_mps,
              lane_changes, brake {at_s, decel_mps2, to_speed_mps, hold_s}, length_m, width_m, height_m
              meet {cav, offset_s}: start where it reaches the conflict point of that CAV's zone
              `offset_s` after the CAV would at its spawn speed (negative: before it)
    walkers:  name, kind (pedestrian|cyclist), path [[x, y], ...], speed_mps, start_time_s | meet,
              length_m, width_m, height_m; meet {cav, offset_s}: start walking so as to cross that
              CAV's route `offset_s` after the CAV would reach the crossing at its spawn speed
    parked:   name, kind (car|truck), x_m, y_m, yaw_rad, length_m, width_m, height_m
    flows:    routes [..], start_s, spacing_m, speed_mps, desired_speed_mps, traffic (count),
              cavs (count), cav_id0, kinds {car: w, truck: w}, lane_changes, cav_end_s
              (vehicles placed one after another along each route in turn, CAV slots chosen by the seed)
    hazards:  name (a traffic or walker name), ego (the CAV it endangers)
    faults:   a fault plan for the SIL (hil_sim/faults_plan.py: rx, tx, nodes, attackers, kill, arbitration);
              `uncap sim/eval --faults` replaces it
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

SCENARIO_DIR = Path(__file__).resolve().parent
ZONE_NAMES = ("none", "merge", "intersection", "urban")
ACTION_NAMES = ("keep", "slow_down", "stop", "merge", "no_merge", "go", "yield", "lane_change_left", "lane_change_right")
VEHICLE_KINDS = ("car", "truck")
WALKER_KINDS = ("pedestrian", "cyclist")
_PARAM = re.compile(r"^\$(\w+)\s*(?:([+-])\s*(\d+(?:\.\d+)?))?$")


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Scenario:
    name: str
    path: Path
    description: str
    layout: str
    layout_params: dict[str, Any]
    time_limit_s: float
    egos: tuple[int, ...]
    params: dict[str, float]
    cavs: list[dict[str, Any]]
    traffic: list[dict[str, Any]] = field(default_factory=list)
    walkers: list[dict[str, Any]] = field(default_factory=list)
    parked: list[dict[str, Any]] = field(default_factory=list)
    flows: list[dict[str, Any]] = field(default_factory=list)
    hazards: list[dict[str, Any]] = field(default_factory=list)
    faults: dict[str, Any] | None = None  # a fault plan (hil_sim/faults_plan.py), checked at load


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_scenario(name_or_path: str | Path, **params: float) -> Scenario:
    """Load and validate a scenario by name (a file in hil_sim/scenarios) or path; `params`
    override the file's `params`."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario (scenarios: {', '.join(list_scenarios())})")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path.name}: not valid YAML: {exc}") from exc
    return _Checker(path).scenario(doc, params)


# --- validation ------------------------------------------------------------------------------------

_NUM, _FIX, _INT, _STR, _BOOL, _KIND, _POINTS, _MAP, _LIST = "num", "fix", "int", "str", "bool", "kind", "points", "map", "list"

_SECTIONS: dict[str, dict[str, tuple[str, bool]]] = {
    "cavs": {"id": (_INT, True), "route": (_STR, True), "start_s": (_NUM, False), "meet": (_MAP, False),
             "behind": (_MAP, False),
             "speed_mps": (_NUM, True),
             "end_s": (_NUM, False), "zone": (_STR, True), "name": (_STR, False), "initial_action": (_STR, False),
             "hold_until_s": (_NUM, False), "length_m": (_NUM, False),
             "width_m": (_NUM, False), "height_m": (_NUM, False)},
    "traffic": {"name": (_STR, True), "kind": (_KIND, True), "route": (_STR, True), "start_s": (_NUM, False),
                "meet": (_MAP, False), "speed_mps": (_NUM, True), "desired_speed_mps": (_NUM, False),
                "lane_changes": (_BOOL, False), "brake": (_MAP, False), "length_m": (_NUM, False),
                "width_m": (_NUM, False), "height_m": (_NUM, False)},
    "walkers": {"name": (_STR, True), "kind": (_KIND, True), "path": (_POINTS, True), "speed_mps": (_NUM, True),
                "start_time_s": (_NUM, False), "meet": (_MAP, False), "length_m": (_NUM, False),
                "width_m": (_NUM, False), "height_m": (_NUM, False)},
    "parked": {"name": (_STR, True), "kind": (_KIND, True), "x_m": (_NUM, True), "y_m": (_NUM, True),
               "yaw_rad": (_NUM, False), "length_m": (_NUM, False), "width_m": (_NUM, False),
               "height_m": (_NUM, False)},
    "flows": {"routes": (_LIST, True), "start_s": (_NUM, True), "spacing_m": (_NUM, True), "speed_mps": (_NUM, True),
              "desired_speed_mps": (_NUM, False), "traffic": (_FIX, False), "cavs": (_FIX, False),
              "cav_id0": (_FIX, False), "kinds": (_MAP, False), "lane_changes": (_BOOL, False),
              "cav_end_s": (_NUM, False)},
    "hazards": {"name": (_STR, True), "ego": (_INT, True)},
}
_SUB: dict[str, dict[str, tuple[str, bool]]] = {
    "meet": {"cav": (_INT, True), "offset_s": (_NUM, True)},
    "behind": {"of": (_STR, True), "gap_m": (_NUM, True)},
    "brake": {"at_s": (_NUM, True), "decel_mps2": (_NUM, True), "to_speed_mps": (_NUM, False), "hold_s": (_NUM, False)},
}
_TOP = {"name": (_STR, True), "description": (_STR, False), "layout": (_STR, True), "layout_params": (_MAP, False),
        "params": (_MAP, False), "time_limit_s": (_FIX, True), "egos": (_LIST, True),
        "faults": (_MAP, False), **{k: (_LIST, k == "cavs") for k in _SECTIONS}}


class _Checker:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.params: dict[str, float] = {}

    def fail(self, key: str, msg: str) -> ScenarioError:
        return ScenarioError(f"{self.path.name}: {key}: {msg}")

    def scenario(self, doc: Any, overrides: dict[str, float]) -> Scenario:
        if not isinstance(doc, dict):
            raise self.fail("(top)", "the file must hold a mapping of keys")
        self._keys(doc, _TOP, "")
        raw_params = doc.get("params") or {}
        for k, v in raw_params.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                raise self.fail(f"params.{k}", f"must be a number, got {v!r}")
        unknown = set(overrides) - set(raw_params)
        if unknown:
            raise self.fail("params", f"unknown parameter(s) {sorted(unknown)} (declared: {sorted(raw_params)})")
        self.params = {k: float(v) for k, v in {**raw_params, **overrides}.items()}
        if doc["name"] != self.path.stem:
            raise self.fail("name", f"{doc['name']!r} differs from the file name {self.path.stem!r}")
        from hil_sim.world.layouts import BUILDERS, build_layout
        if doc["layout"] not in BUILDERS:
            raise self.fail("layout", f"unknown layout {doc['layout']!r} (layouts: {', '.join(BUILDERS)})")
        layout_params = doc.get("layout_params") or {}
        try:
            layout = build_layout(doc["layout"], **{k: self._fixed(v, f"layout_params.{k}") if not isinstance(v, list)
                                                    else v for k, v in layout_params.items()})
        except TypeError as exc:
            raise self.fail("layout_params", str(exc)) from exc
        sections = {name: [self._entry(e, name, i) for i, e in enumerate(doc.get(name) or [])] for name in _SECTIONS}
        self._cross_checks(doc, sections, layout)
        time_limit = self._fixed(doc["time_limit_s"], "time_limit_s")
        if time_limit <= 0:
            raise self.fail("time_limit_s", "must be positive")
        faults = doc.get("faults")
        if faults is not None:
            from hil_sim.faults import FaultConfigError
            from hil_sim.faults_plan import FaultPlan
            if not isinstance(faults, dict):
                raise self.fail("faults", "must be a mapping (a fault plan: rx, tx, nodes, attackers, kill)")
            try:
                FaultPlan.from_dict(faults, f"{self.path.name}: faults")
            except FaultConfigError as exc:
                raise ScenarioError(str(exc)) from None
        return Scenario(doc["name"], self.path, str(doc.get("description", "")).strip(), doc["layout"], dict(layout_params),
                        time_limit, tuple(doc["egos"]), self.params, **sections, faults=faults)

    def _keys(self, entry: Any, spec: dict[str, tuple[str, bool]], where: str) -> None:
        if not isinstance(entry, dict):
            raise self.fail(where or "(top)", f"must be a mapping, got {type(entry).__name__}")
        for k in entry:
            if k not in spec:
                raise self.fail(f"{where}{k}", f"unknown key (allowed: {', '.join(spec)})")
        for k, (_, required) in spec.items():
            if required and k not in entry:
                raise self.fail(f"{where}{k}", "missing (required)")

    def _entry(self, entry: Any, section: str, i: int) -> dict[str, Any]:
        where = f"{section}[{i}]."
        spec = _SECTIONS[section]
        self._keys(entry, spec, where)
        out: dict[str, Any] = {}
        for k, v in entry.items():
            kind, _ = spec[k]
            key = f"{where}{k}"
            if k in _SUB:
                self._keys(v, _SUB[k], f"{key}.")
                out[k] = {sk: self._value(sv, _SUB[k][sk][0], f"{key}.{sk}") for sk, sv in v.items()}
            else:
                out[k] = self._value(v, kind, key)
        return out

    def _value(self, v: Any, kind: str, key: str) -> Any:
        if kind == _NUM:
            return self._number(v, key)
        if kind == _FIX:
            return self._fixed(v, key)
        if kind == _INT:
            if isinstance(v, bool) or not isinstance(v, int):
                raise self.fail(key, f"must be an integer, got {v!r}")
            return v
        if kind == _STR:
            if not isinstance(v, str):
                raise self.fail(key, f"must be a string, got {v!r}")
            return v
        if kind == _BOOL:
            if not isinstance(v, bool):
                raise self.fail(key, f"must be true or false, got {v!r}")
            return v
        if kind == _KIND:
            if isinstance(v, dict):
                if set(v) != {"choice"} or not isinstance(v["choice"], list) or not v["choice"]:
                    raise self.fail(key, "a choice is written {choice: [a, b, ...]}")
                return {"choice": [self._value(x, _STR, key) for x in v["choice"]]}
            return self._value(v, _STR, key)
        if kind == _POINTS:
            if not isinstance(v, list) or len(v) < 2:
                raise self.fail(key, "must be a list of at least two [x, y] points")
            pts = []
            for j, p in enumerate(v):
                if not isinstance(p, list) or len(p) != 2:
                    raise self.fail(f"{key}[{j}]", f"must be an [x, y] pair, got {p!r}")
                pts.append([self._number(p[0], f"{key}[{j}][0]"), self._number(p[1], f"{key}[{j}][1]")])
            return pts
        if kind == _MAP:
            if not isinstance(v, dict):
                raise self.fail(key, f"must be a mapping, got {v!r}")
            return {mk: self._fixed(mv, f"{key}.{mk}") for mk, mv in v.items()}
        if kind == _LIST:
            if not isinstance(v, list):
                raise self.fail(key, f"must be a list, got {v!r}")
            return v
        raise AssertionError(kind)

    def _fixed(self, v: Any, key: str) -> float:
        if isinstance(v, str):
            m = _PARAM.match(v.strip())
            if not m:
                raise self.fail(key, f"must be a number or $parameter, got {v!r}")
            if m.group(1) not in self.params:
                raise self.fail(key, f"unknown parameter ${m.group(1)} (declared: {sorted(self.params)})")
            base = self.params[m.group(1)]
            if m.group(2):
                base += float(m.group(3)) * (1 if m.group(2) == "+" else -1)
            return base
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(key, f"must be a number, got {v!r}")
        return float(v)

    def _number(self, v: Any, key: str) -> Any:
        """A fixed number, or a range [lo, hi], or {choice: [...]}: kept as written (numbers resolved)."""
        if isinstance(v, list):
            if len(v) != 2:
                raise self.fail(key, f"a range is [lo, hi], got {v!r}")
            lo, hi = self._fixed(v[0], key), self._fixed(v[1], key)
            if lo > hi:
                raise self.fail(key, f"range [{lo}, {hi}] has lo > hi")
            return [lo, hi]
        if isinstance(v, dict):
            if set(v) != {"choice"} or not isinstance(v["choice"], list) or not v["choice"]:
                raise self.fail(key, "a choice is written {choice: [a, b, ...]}")
            return {"choice": [self._fixed(x, key) for x in v["choice"]]}
        return self._fixed(v, key)

    def _cross_checks(self, doc: dict[str, Any], sec: dict[str, list[dict[str, Any]]], layout: Any) -> None:
        ids = [c["id"] for c in sec["cavs"]]
        for i, c in enumerate(sec["cavs"]):
            self._route(layout, c["route"], f"cavs[{i}].route")
            if sum(k in c for k in ("start_s", "meet", "behind")) != 1:
                raise self.fail(f"cavs[{i}]", "needs exactly one of start_s, meet or behind")
            if "behind" in c and c["behind"]["of"] not in [t["name"] for t in sec["traffic"]]:
                raise self.fail(f"cavs[{i}].behind.of", f"no traffic vehicle named {c['behind']['of']!r}")
            if "meet" in c and c["meet"]["cav"] not in [e["id"] for e in sec["cavs"][:i]]:
                raise self.fail(f"cavs[{i}].meet.cav", "must name a CAV listed before this one")
            if c.get("initial_action", "keep") not in ACTION_NAMES:
                raise self.fail(f"cavs[{i}].initial_action", f"unknown action {c['initial_action']!r} "
                                f"(actions: {', '.join(ACTION_NAMES)})")
            if c["zone"] not in ZONE_NAMES:
                raise self.fail(f"cavs[{i}].zone", f"unknown zone {c['zone']!r} (zones: {', '.join(ZONE_NAMES)})")
            kinds = {z.kind.name.lower() for z in layout.route(c["route"]).zones} or {"none"}
            if c["zone"] != "none" and c["zone"] not in kinds:
                raise self.fail(f"cavs[{i}].zone", f"route {c['route']!r} has zone(s) {sorted(kinds)}, not {c['zone']!r}")
        for i, f in enumerate(sec["flows"]):
            for j, r in enumerate(f["routes"]):
                self._route(layout, r, f"flows[{i}].routes[{j}]")
            n = int(f.get("cavs", 0))
            if n:
                first = int(f.get("cav_id0", max(ids, default=0) + 1))
                ids += list(range(first, first + n))
            for k in f.get("kinds", {}):
                if k not in VEHICLE_KINDS:
                    raise self.fail(f"flows[{i}].kinds.{k}", f"unknown kind (kinds: {', '.join(VEHICLE_KINDS)})")
        if len(set(ids)) != len(ids):
            raise self.fail("cavs", f"CAV ids must be unique, got {sorted(ids)}")
        if not doc["egos"] or any(e not in ids for e in doc["egos"]):
            raise self.fail("egos", f"must list CAV ids ({sorted(ids)}), got {doc['egos']!r}")
        names: list[str] = []
        for section, allowed in (("traffic", VEHICLE_KINDS), ("walkers", WALKER_KINDS), ("parked", VEHICLE_KINDS)):
            for i, e in enumerate(sec[section]):
                listed = e["kind"]["choice"] if isinstance(e["kind"], dict) else [e["kind"]]
                for k in listed:
                    if k not in allowed:
                        raise self.fail(f"{section}[{i}].kind", f"unknown kind {k!r} (kinds: {', '.join(allowed)})")
                if "route" in e:
                    self._route(layout, e["route"], f"{section}[{i}].route")
                if section != "parked" and ("meet" in e) == (("start_s" if section == "traffic" else "start_time_s") in e):
                    start = "start_s" if section == "traffic" else "start_time_s"
                    raise self.fail(f"{section}[{i}]", f"needs exactly one of {start} or meet")
                if "meet" in e and e["meet"]["cav"] not in ids:
                    raise self.fail(f"{section}[{i}].meet.cav", f"no CAV {e['meet']['cav']} (CAVs: {sorted(ids)})")
                names.append(e["name"])
        if len(set(names)) != len(names):
            raise self.fail("names", f"traffic, walker and parked names must be unique, got {names}")
        for i, h in enumerate(sec["hazards"]):
            if h["name"] not in names:
                raise self.fail(f"hazards[{i}].name", f"no road user named {h['name']!r}")
            if h["ego"] not in doc["egos"]:
                raise self.fail(f"hazards[{i}].ego", f"{h['ego']} is not an ego ({list(doc['egos'])})")

    def _route(self, layout: Any, name: Any, key: str) -> None:
        if name not in layout.routes:
            raise self.fail(key, f"layout {layout.name!r} has no route {name!r} (routes: {', '.join(sorted(layout.routes))})")
