"""What the road users around the ego demand of its speed, and how hard a demanded stop brakes.

Per road user (the rules' "time to collision" and "crossing walkers", `rules.py` docstring), one
pass computes the demand, why, and the stopping room of the conflict that raised it: how far the
ego's front may still close in, less `stop_margin_m`, and at what closing speed. The room decides
the braking (`braking.BrakingModel`): a slow demand whose stop in that room needs more than
`escalate_decel_mps2` becomes a stop demand, and a stop demand brakes at what the room needs (the
vehicle's maximum when nothing stops it in time).
"""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING, NamedTuple

from firmware_py.can.messages import CLASSES
from firmware_py.perception.objects import PerceivedObject
from firmware_py.planning.crossing_path import path_crossing
from firmware_py.planning.geometry import closest_approach, lane_offset, to_ego_frame
from firmware_py.planning.scene import PlanningScene

if TYPE_CHECKING:
    from firmware_py.planning.rules import RulesConfig

VULNERABLE = frozenset({CLASSES.index("pedestrian"), CLASSES.index("cyclist")})


class Longitudinal(enum.IntEnum):
    FREE = 0
    SLOW = 1  # keeping speed or going is out
    STOP = 2  # only stopping (or yielding) is in


class Room(NamedTuple):
    distance_m: float  # how far the ego's front may still close in, less the stop margin
    closing_mps: float  # at what speed it closes in


class Demand(NamedTuple):
    level: Longitudinal
    why: str
    room: Room | None  # of the conflict that raised the demand (None when FREE)


FREE = Demand(Longitudinal.FREE, "", None)


def object_demand(scene: PlanningScene, obj: PerceivedObject, config: RulesConfig) -> Demand:
    """What one road user alone demands of the ego's speed (time to collision, gap, headway).

    The room: for a road user ahead in the lane, the bumper gap at the closing speed (a lead that
    drives on at its speed needs only that speed difference braked away); for one whose closest
    approach comes within the collision radius, where the ego's centre is then, less half of both
    bodies, at the ego's speed."""
    ego = scene.ego
    v = max(ego.speed_mps, 0.0)
    moving = v >= config.moving_mps
    f = to_ego_frame(ego, obj)
    if f.s_m > 0 and lane_offset(f.l_m, config.lane_width_m) == 0:
        gap = f.s_m - (obj.length_m + config.ego_length_m) / 2
        closing = v - f.vs_mps
        ttc = gap / closing if closing > 1e-6 else math.inf
        headway = gap / v if moving else math.inf
        why = f"object {obj.object_id} ahead: gap {gap:.1f} m, TTC {ttc:.1f} s"
        room = Room(gap - config.stop_margin_m, max(v - max(f.vs_mps, 0.0), 0.0))
        if ttc < config.ttc_stop_s or (moving and gap < config.stop_gap_m):
            return Demand(Longitudinal.STOP, why, room)
        if not moving and gap < config.stop_gap_m:
            return Demand(Longitudinal.SLOW, why, room)  # standing close behind it: do not move off into it
        if ttc < config.ttc_slow_s or (moving and gap < config.slow_gap_m) or headway < config.min_headway_s:
            return Demand(Longitudinal.SLOW, why, room)
    if f.s_m > -config.ego_length_m / 2:  # a road user closing from behind is not the ego's to brake for
        t, d = closest_approach(ego, obj)
        if d < config.collision_radius_m and t < config.ttc_slow_s:
            why = f"object {obj.object_id}: closest approach {d:.1f} m in {t:.1f} s"
            half_bodies = (config.ego_length_m + max(obj.length_m, obj.width_m)) / 2
            room = Room(v * t - half_bodies - config.stop_margin_m, v)
            return Demand(Longitudinal.STOP if t < config.ttc_stop_s else Longitudinal.SLOW, why, room)
    return FREE


def walker_crossing(scene: PlanningScene, obj: PerceivedObject, config: RulesConfig) -> Demand:
    """A pedestrian or cyclist about to be in the ego's lane where the ego would be: a slow demand
    with the room short of her crossing point, at the ego's speed (FREE otherwise)."""
    if obj.top_class not in VULNERABLE:
        return FREE
    c = path_crossing(scene.ego, obj, config.lane_width_m / 2, config.ego_length_m, config.crossing_pullaway_mps,
                      config.crossing_horizon_s)
    if c is None or not c.conflicts(config.crossing_margin_s):
        return FREE
    why = (f"object {obj.object_id} crosses the ego's lane {c.front_gap_m:.1f} m ahead of its front "
           f"(in the lane {c.t_in_s:.1f}-{c.t_out_s:.1f} s, the ego there {c.t_front_s:.1f}-{c.t_clear_s:.1f} s)")
    return Demand(Longitudinal.SLOW, why, Room(c.front_gap_m - config.stop_margin_m, max(scene.ego.speed_mps, 0.0)))


def longitudinal_demand(scene: PlanningScene, config: RulesConfig) -> tuple[Longitudinal, str, float]:
    """The strictest demand of any road user, why, and the braking a stop demand needs."""
    worst, why, brake = Longitudinal.FREE, "", 0.0
    for obj in scene.objects:
        own, walker = object_demand(scene, obj, config), walker_crossing(scene, obj, config)
        raised = [d for d in (own, walker) if d.level is not Longitudinal.FREE]
        if not raised:
            continue
        level, reason = max(d.level for d in raised), raised[0].why
        need: float | None = 0.0
        for d in raised:
            assert d.room is not None
            n = config.braking.decel_to_stop_within(d.room.closing_mps, d.room.distance_m)
            need = None if need is None or n is None else max(need, n)
        if level is Longitudinal.SLOW and (need is None or need > config.escalate_decel_mps2):
            level = Longitudinal.STOP
            reason += "; braking it away in time needs " + (
                "more than the vehicle can brake" if need is None else f"{need:.1f} m/s^2")
        if level is Longitudinal.STOP:
            brake = max(brake, config.braking.max_decel_mps2 if need is None else need)
        if level > worst:
            worst, why = level, reason
    return worst, why, brake
