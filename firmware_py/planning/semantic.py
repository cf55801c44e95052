"""The planner's structured input: the fused scene as the paper's semantic message (appendix A).

    Ego Vehicle: Facing E, Speed: 10.0 m/s
    Vehicle 2042 (perception confidence 0.76/uncertainty 0.24): Relative direction to Ego CAV: SSE,
    Distance: 6.4 m (close), Facing E, Speed: 12.0 m/s (fast) - NOTE: This vehicle is in an adjacent
    lane, on the right

(one line per object). Directions are 16-point compass names, north up. Distance buckets: very
close < 6 m, close < 10 m, somewhat far < 15 m, far; speed buckets: stopped < 1 m/s, slow < 5 m/s,
fast. Notes: ahead in the ego lane, in an adjacent lane (with its side; for vehicles only when
parallel or opposite to the ego, within 30 degrees), in the intersection,
crossing and reaching the intersection within the rules' yield time, and possible imminent
collision (the object alone demands a stop under the rules' TTC limits). The notes carry the
rules' geometry on purpose: the model reads them, the rules check the numbers.

Only relevant objects are listed: within `relevant_range_m`, the nearest `max_objects`. They are
written the ego's own first, then each helper's in address order, nearest first within each group,
so "ego + helper j" extends the text of "ego only" and shares its evaluated prefix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.can.messages import CLASSES, Zone
from firmware_py.perception.objects import PerceivedObject
from firmware_py.planning.geometry import (
    bearing_to,
    compass16,
    lane_offset,
    time_to_point,
    to_ego_frame,
)
from firmware_py.planning.longitudinal import Longitudinal, object_demand
from firmware_py.planning.rules import (
    DEFAULT_RULES,
    RulesConfig,
    conflict_point,
    is_crossing,
)
from firmware_py.planning.scene import PlanningScene

_NOUN = {"car": "Vehicle", "truck": "Vehicle", "pedestrian": "Pedestrian", "cyclist": "Cyclist"}


@dataclass(frozen=True, slots=True)
class SemanticConfig:
    very_close_m: float = 6.0
    close_m: float = 10.0
    somewhat_far_m: float = 15.0
    stopped_mps: float = 1.0
    slow_mps: float = 5.0
    relevant_range_m: float = 60.0
    max_objects: int = 8
    intersection_radius_m: float = 10.0  # around the conflict point: "in the intersection"


DEFAULT_SEMANTIC = SemanticConfig()


@dataclass(frozen=True, slots=True)
class ObjectDescription:
    obj: PerceivedObject
    noun: str
    direction: str
    distance_m: float
    distance_bucket: str
    facing: str
    speed_bucket: str
    notes: tuple[str, ...]

    def line(self) -> str:
        o = self.obj
        text = (f"{self.noun} {o.object_id} (perception confidence {o.p:.2f}/uncertainty {o.u_p:.2f}): "
                f"Relative direction to Ego CAV: {self.direction}, Distance: {self.distance_m:.1f} m "
                f"({self.distance_bucket}), Facing {self.facing}, Speed: {max(o.speed_mps, 0.0):.1f} m/s "
                f"({self.speed_bucket})")
        return text + (" - NOTE: " + "; ".join(self.notes) if self.notes else "")

    def signature(self) -> tuple[object, ...]:
        """What the text says in buckets, without the exact numbers (decision points compare it)."""
        o = self.obj
        return (o.source, o.object_id, self.noun, round(o.p, 1), self.direction, self.distance_bucket,
                self.facing, self.speed_bucket, self.notes)


def distance_bucket(d_m: float, config: SemanticConfig) -> str:
    if d_m < config.very_close_m:
        return "very close"
    if d_m < config.close_m:
        return "close"
    if d_m < config.somewhat_far_m:
        return "somewhat far"
    return "far"


def speed_bucket(v_mps: float, config: SemanticConfig) -> str:
    v = abs(v_mps)
    if v < config.stopped_mps:
        return "stopped"
    return "slow" if v < config.slow_mps else "fast"


def _notes(scene: PlanningScene, obj: PerceivedObject, config: SemanticConfig, rules: RulesConfig) -> tuple[str, ...]:
    notes = []
    f = to_ego_frame(scene.ego, obj)
    lane = lane_offset(f.l_m, rules.lane_width_m)
    this = "This " + ("vehicle" if _NOUN[CLASSES[obj.top_class]] == "Vehicle" else CLASSES[obj.top_class])
    off_deg = abs(math.degrees(f.heading_diff_rad))
    in_lanes = this != "This vehicle" or off_deg < 30.0 or off_deg > 150.0  # a crossing car is in no lane of ours
    if in_lanes and lane == 0 and f.s_m > 0:
        notes.append(f"{this} is ahead in the ego lane")
    elif in_lanes and abs(lane) == 1:
        notes.append(f"{this} is in an adjacent lane, on the {'left' if lane > 0 else 'right'}")
    if scene.zone is Zone.INTERSECTION:
        cx, cy = conflict_point(scene, rules)
        if math.hypot(obj.x_m - cx, obj.y_m - cy) <= config.intersection_radius_m:
            notes.append(f"{this} is in the intersection")
        if is_crossing(scene, obj, rules):
            t = time_to_point(obj, (cx, cy), rules.conflict_radius_m)
            if t is not None and 0.0 < t < rules.yield_time_s:
                notes.append(f"{this} is crossing and will reach the intersection soon")
    if object_demand(scene, obj, rules).level is Longitudinal.STOP:
        notes.append("Possible imminent collision")
    return tuple(notes)


def relevant_objects(scene: PlanningScene, config: SemanticConfig) -> list[PerceivedObject]:
    ego = scene.ego
    near = [o for o in scene.objects if math.hypot(o.x_m - ego.x_m, o.y_m - ego.y_m) <= config.relevant_range_m]
    dist = {id(o): math.hypot(o.x_m - ego.x_m, o.y_m - ego.y_m) for o in near}
    near.sort(key=lambda o: dist[id(o)])
    chosen = near[:config.max_objects]
    return sorted(chosen, key=lambda o: (not scene.is_ego(o), o.source, dist[id(o)], o.object_id))


def describe_objects(scene: PlanningScene, config: SemanticConfig = DEFAULT_SEMANTIC,
                     rules: RulesConfig = DEFAULT_RULES) -> list[ObjectDescription]:
    out = []
    for obj in relevant_objects(scene, config):
        d = math.hypot(obj.x_m - scene.ego.x_m, obj.y_m - scene.ego.y_m)
        out.append(ObjectDescription(obj=obj, noun=_NOUN[CLASSES[obj.top_class]],
                                     direction=compass16(bearing_to(scene.ego, obj)), distance_m=d,
                                     distance_bucket=distance_bucket(d, config), facing=compass16(obj.yaw_rad),
                                     speed_bucket=speed_bucket(obj.speed_mps, config),
                                     notes=_notes(scene, obj, config, rules)))
    return out


def ego_line(scene: PlanningScene) -> str:
    return f"Ego Vehicle: Facing {compass16(scene.ego.heading_rad)}, Speed: {max(scene.ego.speed_mps, 0.0):.1f} m/s"


def describe(scene: PlanningScene, config: SemanticConfig = DEFAULT_SEMANTIC, rules: RulesConfig = DEFAULT_RULES) -> str:
    """The semantic message: the ego line, then one line per relevant object, newline-terminated."""
    lines = [ego_line(scene)] + [d.line() for d in describe_objects(scene, config, rules)]
    return "".join(line + "\n" for line in lines)


def signature(scene: PlanningScene, config: SemanticConfig = DEFAULT_SEMANTIC,
              rules: RulesConfig = DEFAULT_RULES) -> tuple[object, ...]:
    """The bucketed content of the message: equal signatures say the same thing to the model."""
    ego = (compass16(scene.ego.heading_rad), speed_bucket(scene.ego.speed_mps, config))
    return (ego, tuple(d.signature() for d in describe_objects(scene, config, rules)))
