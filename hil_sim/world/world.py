"""The traffic world the fleet drives in: one object, stepped by the caller, time as data.

    world = World.from_scenario("hw_merge", seed=3)
    while not world.done:
        for cav_id in world.cav_ids:
            state, ctx = world.ego_state(cav_id), world.route_context(cav_id)
            world.apply_command(cav_id, command_from_node)
        world.step(0.1)
    world.collisions, world.min_distance(1), world.route_completion(1)

A step advances every agent synchronously from the state at t to t + dt: traffic decides on the
occupancy at t, CAVs on their latest command; then contacts are checked on the new state.
Nothing reads a clock; the only randomness is the scenario's draws (spawn.py) from the seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from firmware_py.can.messages import EgoState, Zone
from hil_sim.world.cav import Cavs, CavSpec, ControlLimits
from hil_sim.world.contacts import KINDS, BoxSet, Contacts, nearest_distances
from hil_sim.world.occupancy import LaneIndex, Snapshot
from hil_sim.world.pathbank import PathBank
from hil_sim.world.road import Building, Layout, Route
from hil_sim.world.spawn import ParkedSpec, Population, populate
from hil_sim.world.traffic import RouteActors, Traffic, TrafficSpec
from hil_sim.world.types import (
    CONTACT_OF,
    PARKED_ID0,
    TRAFFIC_ID0,
    WALKER_ID0,
    Collision,
    CommandLike,
    ContactKind,
    RoadUser,
    RouteContext,
    UserKind,
)
from hil_sim.world.walkers import Walkers, WalkerSpec

if TYPE_CHECKING:
    from hil_sim.scenarios import Scenario

NO_ZONE_DISTANCE_M = 409.5
DEFAULT_LIMITS = ControlLimits()
_KIND_CODE = {k: KINDS.index(k) for k in KINDS}


@dataclass(frozen=True, slots=True)
class CavView:
    id: int
    name: str
    route: Route
    state: EgoState
    crashed: bool
    finished: bool


class World:
    def __init__(self, layout: Layout, cavs: list[CavSpec], traffic: list[TrafficSpec], walkers: list[WalkerSpec],
                 parked: list[ParkedSpec], *, time_limit_s: float, egos: tuple[int, ...] = (),
                 end_s: dict[int, float] | None = None, name: str = "", seed: int = 0,
                 hazards: tuple[tuple[str, int], ...] = (), limits: ControlLimits = DEFAULT_LIMITS) -> None:
        self.layout = layout
        self.name, self.seed = name, seed
        self.time_limit_s = time_limit_s
        self.egos = tuple(egos) or tuple(c.id for c in cavs[:1])
        self.hazards = hazards
        self.bank = PathBank(list(layout.routes.values()))
        self._lanes = LaneIndex(layout.lanes)
        self._cavs = Cavs(cavs, self.bank, layout, limits)
        self._row = {c.id: i for i, c in enumerate(cavs)}
        self._zone_hidden = np.array([c.zone is Zone.NONE for c in cavs], dtype=bool)
        ends = end_s or {}
        self._end_s = np.array([min(ends.get(c.id, math.inf), self.bank.length[self.bank.index[c.route]]) for c in cavs])
        self.traffic = Traffic(traffic, self.bank, layout)
        self.walkers = Walkers(walkers)
        self.parked = parked
        self.buildings: tuple[Building, ...] = layout.buildings
        self._contacts = Contacts()
        self.t_s = 0.0
        self.steps = 0
        self._trace_t: list[float] = []
        self._trace_d: list[np.ndarray] = []
        self._min_d = np.full(len(cavs), math.inf)
        self._min_d_parked = np.full(len(cavs), math.inf)
        self._refresh()
        self._record_distances()

    @classmethod
    def from_scenario(cls, scenario: Scenario | str | Path, seed: int, **params: float) -> World:
        """Build the world of a scenario (a loaded Scenario, or a name / path to load) for `seed`."""
        from hil_sim.scenarios import load_scenario
        sc = load_scenario(scenario, **params) if isinstance(scenario, (str, Path)) else scenario
        pop: Population = populate(sc, seed)
        return cls(pop.layout, pop.cavs, pop.traffic, pop.walkers, pop.parked, time_limit_s=sc.time_limit_s,
                   egos=sc.egos, end_s=pop.end_s, name=sc.name, seed=seed,
                   hazards=tuple((h["name"], h["ego"]) for h in sc.hazards))

    # --- the loop ------------------------------------------------------------------------------
    @property
    def cav_ids(self) -> tuple[int, ...]:
        return tuple(int(i) for i in self._cavs.ids)

    def apply_command(self, cav_id: int, command: CommandLike) -> None:
        """Hand a command to a CAV's low-level control; it stands until the next one (cav.py).
        Before the CAV's `hold_until_s` the command is ignored (it keeps its initial action)."""
        row = self._row[cav_id]
        if self.t_s < self._cavs.specs[row].hold_until_s:
            return
        self._cavs.apply(row, command)

    def step(self, dt_s: float) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be positive, got {dt_s}")
        t = self.t_s
        occ = self._lanes.occupants(self._snap)
        c = self._cavs
        others = RouteActors(c.ridx, c.s_c, c.v, c.length, ~c.finished)
        self.traffic.step(t, dt_s, self._snap, self._traffic_rows, occ, others)
        self._cavs.step(dt_s)
        self._cavs.finished |= self._cavs.s_c >= self._end_s - self._cavs.lim.finish_margin_m
        self.walkers.step(t, dt_s)
        self.steps += 1
        self.t_s = round(t + dt_s, 9)  # no drift from summing binary fractions: 600 x 0.1 is 60.0
        self._refresh()
        new = self._contacts.update(self.t_s, self._boxes, self._corners)
        if new:
            for col in new:
                for actor in (col.a_id, col.b_id):
                    self._crash(actor)
            self._refresh()
        self._record_distances()

    @property
    def done(self) -> bool:
        """The time limit is reached, or every CAV has finished its route or crashed."""
        return self.t_s >= self.time_limit_s - 1e-9 or bool(np.all(self._cavs.finished | self._cavs.crashed))

    # --- what the vehicle bus carries ----------------------------------------------------------
    def ego_state(self, cav_id: int) -> EgoState:
        i = self._row[cav_id]
        c = self._cavs
        xy, yaw = c.centre()
        return EgoState(x_m=float(xy[i, 0]), y_m=float(xy[i, 1]), heading_rad=float(yaw[i]), speed_mps=float(c.v[i]),
                        accel_mps2=float(c.a[i]), yaw_rate_radps=float(c.yaw_rate[i]), stamp_s=self.t_s)

    def route_context(self, cav_id: int, lookahead_m: float = 25.0) -> RouteContext:
        i = self._row[cav_id]
        c = self._cavs
        route = self.bank.routes[c.ridx[i]]
        s = float(c.s_c[i])
        end = float(self._end_s[i])
        p, hd = self.bank.pose(c.ridx[i:i + 1], np.array([min(s + lookahead_m, end)]))
        goal = p[0] + c.d_cmd[i] * np.array([-math.sin(hd[0]), math.cos(hd[0])])
        zone = None if self._zone_hidden[i] else route.zone_at(s)
        if zone is None:
            return RouteContext((float(goal[0]), float(goal[1])), Zone.NONE, NO_ZONE_DISTANCE_M, s, end, False)
        return RouteContext((float(goal[0]), float(goal[1])), zone.kind, max(0.0, zone.entry_s_m - s), s, end,
                            zone.entry_s_m <= s < zone.exit_s_m)

    @property
    def cavs(self) -> dict[int, CavView]:
        c = self._cavs
        return {cid: CavView(cid, c.specs[i].name, self.bank.routes[c.ridx[i]], self.ego_state(cid),
                             bool(c.crashed[i]), bool(c.finished[i])) for cid, i in self._row.items()}

    # --- ground truth ----------------------------------------------------------------------------
    def road_users(self) -> list[RoadUser]:
        """Every road user now: CAVs (not finished), traffic on the road, walkers, parked vehicles."""
        u = self._users_sel
        x, y, yaw, speed = (a[u] for a in self._g_xyyaw)
        return [RoadUser(int(self._g_id[g]), str(self._g_name[g]), self._g_kind[g], float(x[k]), float(y[k]),
                         float(yaw[k]), float(self._g_length[g]), float(self._g_width[g]), float(self._g_height[g]),
                         float(speed[k]), is_cav=bool(g < self._tr0), is_static=bool(self._g_static[g]))
                for k, g in enumerate(u)]

    def occluders(self) -> tuple[Building, ...]:
        """Static occluders (buildings). Road users occlude too: parked vehicles are road users."""
        return self.buildings

    @property
    def collisions(self) -> list[Collision]:
        return list(self._contacts.collisions)

    def collisions_of(self, cav_id: int) -> list[Collision]:
        return [c for c in self._contacts.collisions if c.involves(cav_id)]

    def min_distance(self, cav_id: int, include_parked: bool = False) -> float:
        """Smallest distance (box outline to box outline, 0 in contact) from the CAV to any other
        road user over the run so far (inf if it never had company). Vehicles parked off the
        lanes (centre outside every lane) count only with `include_parked`: driving past a parked
        car 0.8 m away is normal, and would make the figure the parking strip's clearance; one
        parked in a lane is an obstacle and always counts."""
        i = self._row[cav_id]
        return float(min(self._min_d[i], self._min_d_parked[i]) if include_parked else self._min_d[i])

    def distance_trace(self, cav_id: int) -> tuple[np.ndarray, np.ndarray]:
        """Times and distances to the nearest road user (as `min_distance`, vehicles parked off
        the lanes left out) at each step, from t = 0 (nan once finished)."""
        i = self._row[cav_id]
        return np.array(self._trace_t), np.array([d[i] for d in self._trace_d])

    def route_completion(self, cav_id: int) -> float:
        """Fraction of the CAV's scored route (from its spawn point to its end) driven, in [0, 1]."""
        i = self._row[cav_id]
        c = self._cavs
        span = self._end_s[i] - c.start_s[i]
        if c.finished[i] and not c.crashed[i]:
            return 1.0
        return float(np.clip((c.progress[i] - c.start_s[i]) / max(span, 1e-9), 0.0, 1.0))

    def user_index(self) -> dict[str, int]:
        """Road-user id by name (traffic, walkers, parked; CAVs by their spec name)."""
        out = {c.name: c.id for c in self._cavs.specs}
        out.update({sp.name: TRAFFIC_ID0 + i for i, sp in enumerate(self.traffic.specs)})
        out.update({w.name: WALKER_ID0 + i for i, w in enumerate(self.walkers.specs)})
        out.update({p.name: PARKED_ID0 + i for i, p in enumerate(self.parked)})
        return out

    # --- internals -------------------------------------------------------------------------------
    def _crash(self, actor: int) -> None:
        if actor in self._row:
            self._cavs.crash(self._row[actor])
        elif TRAFFIC_ID0 <= actor < WALKER_ID0:
            self.traffic.crash(actor - TRAFFIC_ID0)
        elif WALKER_ID0 <= actor < PARKED_ID0:
            self.walkers.crash(actor - WALKER_ID0)

    def _registry(self) -> None:
        """Fixed attributes of everything that can stand in the world, in one index: CAVs,
        traffic, walkers, parked vehicles, then buildings."""
        c, tr, wk, pk, b = self._cavs, self.traffic, self.walkers, self.parked, self.buildings
        kinds = ([UserKind.CAR] * c.n + [sp.kind for sp in tr.specs] + [w.kind for w in wk.specs] + [p.kind for p in pk])
        self._g_kind = np.array(kinds + [None] * len(b), dtype=object)
        self._g_name = np.array([sp.name for sp in c.specs] + [sp.name for sp in tr.specs] + [w.name for w in wk.specs]
                                + [p.name for p in pk] + [q.id for q in b], dtype=object)
        self._g_id = np.concatenate([c.ids, TRAFFIC_ID0 + np.arange(tr.n), WALKER_ID0 + np.arange(wk.n),
                                     PARKED_ID0 + np.arange(len(pk)), -(1 + np.arange(len(b)))]).astype(np.int64)
        self._g_contact = np.array([_KIND_CODE[CONTACT_OF[k]] for k in kinds] + [_KIND_CODE[ContactKind.STATIC]] * len(b),
                                   dtype=np.int64)
        self._g_vulnerable = np.array([k in (UserKind.PEDESTRIAN, UserKind.CYCLIST) for k in kinds] + [False] * len(b))
        self._g_length = np.concatenate([c.length, tr.length, wk.length, [p.length_m for p in pk], [q.length_m for q in b]])
        self._g_width = np.concatenate([c.width, tr.width, wk.width, [p.width_m for p in pk], [q.width_m for q in b]])
        self._g_height = np.concatenate([c.height, tr.height, wk.height, [p.height_m for p in pk], [q.height_m for q in b]])
        n_users = c.n + tr.n + wk.n + len(pk)
        self._g_static = np.arange(n_users + len(b)) >= c.n + tr.n + wk.n
        self._g_user = np.arange(n_users + len(b)) < n_users
        self._g_kerbside = np.zeros(n_users + len(b), dtype=bool)  # parked off the lanes
        for k, p in enumerate(pk):
            self._g_kerbside[c.n + tr.n + wk.n + k] = not self._in_a_lane(p.x_m, p.y_m)
        self._fixed_xyyaw = (np.array([p.x_m for p in pk] + [q.x_m for q in b]), np.array([p.y_m for p in pk] + [q.y_m for q in b]),
                             np.array([p.yaw_rad for p in pk] + [q.yaw_rad for q in b]))
        self._tr0 = c.n

    def _in_a_lane(self, x: float, y: float) -> bool:
        for lane in self.layout.lanes.values():
            s, d = lane.centre.project((x, y))
            if 0.0 < float(s) < lane.length_m and abs(float(d)) < 0.5 * lane.width_m:
                return True
        return False

    def _refresh(self) -> None:
        """Rebuild the snapshot of road users and the boxes for contact checks."""
        if not hasattr(self, "_g_id"):
            self._registry()
        c, tr, wk = self._cavs, self.traffic, self.walkers
        cxy, cyaw = c.centre()
        txy, tyaw = tr.pose()
        wxy, wyaw = wk.pose()
        fx, fy, fyaw = self._fixed_xyyaw
        x = np.concatenate([cxy[:, 0], txy[:, 0], wxy[:, 0], fx])
        y = np.concatenate([cxy[:, 1], txy[:, 1], wxy[:, 1], fy])
        yaw = np.concatenate([cyaw, tyaw, wyaw, fyaw])
        speed = np.concatenate([c.v, tr.v, wk.v, np.zeros(len(fx))])
        present = np.concatenate([~c.finished, tr.active, np.ones(wk.n + len(fx), dtype=bool)])
        sel = np.nonzero(present)[0]
        users = sel[self._g_user[sel]]
        self._sel, self._users_sel = sel, users
        self._g_xyyaw = (x, y, yaw, speed)
        self._snap = Snapshot(x[users], y[users], yaw[users], speed[users], self._g_length[users], self._g_width[users],
                              self._g_vulnerable[users])
        rows = np.full(tr.n, -1, dtype=np.int64)
        on = np.nonzero(tr.active)[0]
        rows[on] = np.searchsorted(users, self._tr0 + on)
        self._traffic_rows = rows
        cav_on = np.nonzero(~c.finished)[0]
        self._cav_rows = (cav_on, np.arange(len(cav_on)))  # CAVs come first in `sel`
        self._boxes = BoxSet(self._g_id[sel], self._g_contact[sel], x[sel], y[sel], yaw[sel], self._g_length[sel],
                             self._g_width[sel], self._g_static[sel], self._g_user[sel])
        self._corners = self._boxes.corners()

    def _record_distances(self) -> None:
        cav_on, rows = self._cav_rows
        d = np.full(self._cavs.n, np.nan)
        if len(rows):
            bs = self._boxes
            d[cav_on] = nearest_distances(bs, rows, self._corners, bs.road_user & ~self._g_kerbside[self._sel])
            self._min_d[cav_on] = np.minimum(self._min_d[cav_on], d[cav_on])
            if self.parked:
                dp = nearest_distances(bs, rows, self._corners, bs.road_user & (bs.static | (np.arange(len(bs.ids)) < len(rows))))
                self._min_d_parked[cav_on] = np.minimum(self._min_d_parked[cav_on], dp)
        self._trace_t.append(self.t_s)
        self._trace_d.append(d)
