"""From a validated scenario and a seed to concrete road users: every random draw happens here.

Each entry draws from its own generator, `default_rng([seed, section, index])`, in a fixed key
order, so a run depends only on (scenario, seed), and editing one entry leaves the others' draws
alone. Sizes default by kind:

    kind        length  width  height (m)   wheelbase
    car         4.6     1.9    1.5          2.8
    truck       10.0    2.5    3.5          6.0
    pedestrian  0.5     0.6    1.75
    cyclist     1.8     0.6    1.7
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_py.can.messages import Action, Zone
from hil_sim.scenarios import Scenario, ScenarioError
from hil_sim.world.cav import CavSpec
from hil_sim.world.layouts import build_layout
from hil_sim.world.polyline import Polyline, segment_intersections
from hil_sim.world.road import Layout
from hil_sim.world.traffic import TrafficSpec
from hil_sim.world.types import UserKind
from hil_sim.world.walkers import WalkerSpec

SIZES: dict[str, tuple[float, float, float]] = {"car": (4.6, 1.9, 1.5), "truck": (10.0, 2.5, 3.5),
                                                "pedestrian": (0.5, 0.6, 1.75), "cyclist": (1.8, 0.6, 1.7)}
WHEELBASE_M: dict[str, float] = {"car": 2.8, "truck": 6.0}
_SECTION_CODE = {"cavs": 1, "flows": 2, "traffic": 3, "walkers": 4, "parked": 5}


@dataclass(frozen=True)
class ParkedSpec:
    name: str
    kind: UserKind
    x_m: float
    y_m: float
    yaw_rad: float
    length_m: float
    width_m: float
    height_m: float


@dataclass(frozen=True)
class Population:
    layout: Layout
    cavs: list[CavSpec]
    end_s: dict[int, float]  # CAV id -> where its scored route ends
    traffic: list[TrafficSpec]
    walkers: list[WalkerSpec]
    parked: list[ParkedSpec]


def draw(v: Any, rng: np.random.Generator) -> Any:
    if isinstance(v, list):
        return float(rng.uniform(v[0], v[1]))
    if isinstance(v, dict):
        return v["choice"][int(rng.integers(len(v["choice"])))]
    return v


def _rng(seed: int, section: str, i: int) -> np.random.Generator:
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, _SECTION_CODE[section], i])


def _size(e: dict[str, Any], kind: str, rng: np.random.Generator) -> tuple[float, float, float]:
    base = SIZES[kind]
    return (float(draw(e.get("length_m", base[0]), rng)), float(draw(e.get("width_m", base[1]), rng)),
            float(draw(e.get("height_m", base[2]), rng)))


def populate(sc: Scenario, seed: int) -> Population:
    layout = build_layout(sc.layout, **sc.layout_params)
    cavs: list[CavSpec] = []
    end_s: dict[int, float] = {}
    later: list[tuple[int, dict[str, Any]]] = []  # CAVs placed behind a traffic vehicle, once that one is
    for i, c in enumerate(sc.cavs):
        if "behind" in c:
            later.append((i, c))
            continue
        rng = _rng(seed, "cavs", i)
        v0 = float(draw(c["speed_mps"], rng))
        if "meet" in c:
            ego = next(e for e in cavs if e.id == c["meet"]["cav"])
            s0 = _meet_start(sc, layout, ego, c["route"], v0, float(draw(c["meet"]["offset_s"], rng)), f"cavs[{i}].meet")
        else:
            s0 = float(draw(c["start_s"], rng))
        cavs.append(_cav(c, layout, s0, v0, rng, end_s))
    traffic: list[TrafficSpec] = []
    for i, f in enumerate(sc.flows):
        _flow(sc, layout, f, i, _rng(seed, "flows", i), cavs, end_s, traffic, next_cav_id=max([c.id for c in cavs], default=0) + 1)
    by_id = {c.id: c for c in cavs}
    for i, t in enumerate(sc.traffic):
        rng = _rng(seed, "traffic", i)
        kind = str(draw(t["kind"], rng))
        v = float(draw(t["speed_mps"], rng))
        v0 = float(draw(t.get("desired_speed_mps", v), rng))
        length, width, height = _size(t, kind, rng)
        if "meet" in t:
            s = _meet_start(sc, layout, by_id[t["meet"]["cav"]], t["route"], v, float(draw(t["meet"]["offset_s"], rng)),
                            f"traffic[{i}].meet")
        else:
            s = float(draw(t["start_s"], rng))
        b = t.get("brake", {})
        brake = {k: float(draw(b[k], rng)) for k in ("at_s", "decel_mps2", "to_speed_mps", "hold_s") if k in b}
        traffic.append(TrafficSpec(t["name"], UserKind(kind), t["route"], s, v, v0, length, width, height,
                                   bool(t.get("lane_changes", False)), brake.get("at_s", math.inf),
                                   brake.get("decel_mps2", 0.0), brake.get("to_speed_mps", 0.0),
                                   brake.get("hold_s", math.inf)))
    for i, c in later:
        rng = _rng(seed, "cavs", i)
        v0 = float(draw(c["speed_mps"], rng))
        lead = next(t for t in traffic if t.name == c["behind"]["of"])
        at = layout.route(lead.route).path.point_at(lead.start_s_m)
        s0 = float(layout.route(c["route"]).path.project(at)[0]) - float(draw(c["behind"]["gap_m"], rng))
        if s0 < 0.0:
            raise ScenarioError(f"{sc.path.name}: cavs[{i}].behind: the CAV would start before its route begins")
        cavs.insert(i, _cav(c, layout, s0, v0, rng, end_s))
    walkers: list[WalkerSpec] = []
    for i, w in enumerate(sc.walkers):
        rng = _rng(seed, "walkers", i)
        kind = str(draw(w["kind"], rng))
        path = Polyline([[float(draw(x, rng)), float(draw(y, rng))] for x, y in w["path"]])
        v = float(draw(w["speed_mps"], rng))
        length, width, height = _size(w, kind, rng)
        if "meet" in w:
            ego = by_id[w["meet"]["cav"]]
            hits = [(sw, se) for sw, se in segment_intersections(path, layout.route(ego.route).path) if se > ego.start_s_m]
            if not hits:
                raise ScenarioError(f"{sc.path.name}: walkers[{i}].path: does not cross CAV {ego.id}'s route ahead of it")
            sw, se = hits[0]
            t_cross = (se - ego.start_s_m) / max(ego.speed_mps, 0.1) + float(draw(w["meet"]["offset_s"], rng))
            start = max(0.0, t_cross - sw / v)
        else:
            start = float(draw(w["start_time_s"], rng))
        walkers.append(WalkerSpec(w["name"], UserKind(kind), path, v, start, length, width, height))
    parked: list[ParkedSpec] = []
    for i, p in enumerate(sc.parked):
        rng = _rng(seed, "parked", i)
        kind = str(draw(p["kind"], rng))
        x, y, yaw = float(draw(p["x_m"], rng)), float(draw(p["y_m"], rng)), float(draw(p.get("yaw_rad", 0.0), rng))
        length, width, height = _size(p, kind, rng)
        parked.append(ParkedSpec(p["name"], UserKind(kind), x, y, yaw, length, width, height))
    return Population(layout, cavs, end_s, traffic, walkers, parked)


def _cav(c: dict[str, Any], layout: Layout, s0: float, v0: float, rng: np.random.Generator,
         end_s: dict[int, float]) -> CavSpec:
    length, width, height = _size(c, "car", rng)
    route = layout.route(c["route"])
    end_s[c["id"]] = float(draw(c.get("end_s", route.length_m), rng))
    return CavSpec(c["id"], c.get("name", f"cav{c['id']}"), c["route"], s0, v0, length, width, height,
                   WHEELBASE_M["car"], Zone[c["zone"].upper()], Action[c.get("initial_action", "keep").upper()],
                   float(c.get("hold_until_s", 0.0)))


def _meet_start(sc: Scenario, layout: Layout, ego: CavSpec, route_name: str, speed: float, offset_s: float,
                key: str) -> float:
    """Where to start a vehicle so that it reaches the conflict point of `ego`'s zone `offset_s`
    after the ego would (at its spawn speed, not stopping). The conflict is the zone's first one
    on this vehicle's route; a route that has none of them passes abreast of the first conflict
    (its nearest point)."""
    ego_route = layout.route(ego.route)
    zone = ego_route.zone_at(ego.start_s_m)
    if zone is None or not zone.conflicts:
        raise ScenarioError(f"{sc.path.name}: {key}: CAV {ego.id}'s route has no zone conflict ahead to meet at")
    route = layout.route(route_name)
    hits = [(c, route.route_s(c.lane, c.lane_s_m)) for c in zone.conflicts]
    c, s_here = next(((c, s) for c, s in hits if s is not None), (zone.conflicts[0], None))
    if s_here is None:
        s_here = float(route.path.project(ego_route.path.point_at(c.route_s_m))[0])
    t_ego = (c.route_s_m - ego.start_s_m) / max(ego.speed_mps, 0.1)
    start = s_here - speed * (t_ego + offset_s)
    if start < 0.0:
        raise ScenarioError(f"{sc.path.name}: {key}: the vehicle would start {-start:.1f} m before its route "
                            f"{route_name!r} begins; shorten the CAV's approach or the offset")
    return start


def _flow(sc: Scenario, layout: Layout, f: dict[str, Any], i: int, rng: np.random.Generator, cavs: list[CavSpec],
          end_s: dict[int, float], traffic: list[TrafficSpec], next_cav_id: int) -> None:
    n_tr, n_cav = int(f.get("traffic", 0)), int(f.get("cavs", 0))
    total = n_tr + n_cav
    cav_slots = set(rng.permutation(total)[:n_cav].tolist()) if total else set()
    kinds = f.get("kinds", {"car": 1.0})
    names, weights = list(kinds), np.array(list(kinds.values()), dtype=np.float64)
    weights = weights / weights.sum()
    pos = {r: float(draw(f["start_s"], rng)) for r in f["routes"]}
    cav_id = int(f.get("cav_id0", next_cav_id))
    for k in range(total):
        r = f["routes"][k % len(f["routes"])]
        v = float(draw(f["speed_mps"], rng))
        v0 = float(draw(f.get("desired_speed_mps", v), rng))
        s = pos[r]
        if s > layout.route(r).length_m - 10.0:
            raise ScenarioError(f"{sc.path.name}: flows[{i}]: vehicle {k + 1} of {total} would start at s {s:.0f} m, "
                                f"past the end of route {r!r}; lengthen the road or tighten spacing_m")
        if k in cav_slots:
            length, width, height = SIZES["car"]
            route = layout.route(r)
            zones = {z.kind for z in route.zones}
            zone = next(iter(zones)) if len(zones) == 1 else Zone.NONE
            cavs.append(CavSpec(cav_id, f"cav{cav_id}", r, s, v, length, width, height, WHEELBASE_M["car"], zone))
            end_s[cav_id] = float(draw(f.get("cav_end_s", route.length_m), rng))
            cav_id += 1
        else:
            kind = names[int(rng.choice(len(names), p=weights))]
            length, width, height = SIZES[kind]
            traffic.append(TrafficSpec(f"flow{i}_{k}", UserKind(kind), r, s, v, v0, length, width, height,
                                       bool(f.get("lane_changes", False))))
        pos[r] = s + float(draw(f["spacing_m"], rng))
