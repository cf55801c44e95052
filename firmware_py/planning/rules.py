"""The symbolic layer: which actions the rules admit, and the rules-only planner.

Rules (paper appendix A, made geometric; thresholds in `RulesConfig`):

* Merge: only with a clear gap ahead and behind in the target lane. The gap (bumper to bumper)
  must be at least `merge_min_gap_m + merge_time_gap_s * v_follower`: the ego is the follower of a
  vehicle ahead, the vehicle behind follows the ego, so the required gap grows with speed.
* Intersection: yield when a moving crossing road user (heading 30-150 degrees off the ego's, or a
  pedestrian or cyclist) reaches the conflict point within `yield_time_s`; the conflict point lies
  `intersection_offset_m` past the zone entry (`EgoGoal.zone_distance_m`) on the ego's heading.
* Time to collision, any zone: the nearest road user ahead in the ego lane, and any road user not
  behind the ego whose constant-velocity closest approach comes within `collision_radius_m`.
  TTC < `ttc_stop_s` (or a very close one ahead while moving) demands a stop; TTC < `ttc_slow_s`
  (or a close one, or a headway under `min_headway_s`, or one within `stop_gap_m` of a standing
  ego) forbids keeping speed or going.
* Crossing walkers, any zone: a pedestrian or cyclist in, or within `crossing_horizon_s` of
  entering, the ego's lane ahead (corridor of half a lane) while the ego's body would be at that
  point (within `crossing_margin_s`; a standing ego counts as pulling away at `crossing_pullaway_mps`)
  forbids keeping speed or going (`crossing_path.py`): a stopped ego stays stopped until she is across.
  Stopping room: how far the ego's front may still go before the conflict (the gap ahead, or
  where the closest approach puts it, less `stop_margin_m`). A slow demand whose stop within that
  room needs more than `escalate_decel_mps2` (braking model in `braking.py`: latency, jerk-limited
  build-up) is a stop demand: slowing down comfortably would not stop it in time. A stop demand
  brakes as hard as the room needs (at least the stop target's deceleration, at most the vehicle's
  `braking.max_decel_mps2`; the maximum when no braking stops it in time).

Admissible actions per zone (the rest are out, with a reason):

    URBAN, NONE   keep: no slow/stop demand; slow down: no stop demand; stop: always
    INTERSECTION  go: no conflict and no slow/stop demand; yield: always
    MERGE         merge: clear target gap and no stop demand; no merge: no stop demand

Merge commitment: once the ego's centre is `merge_commit_m` past the hold line (by
`PlanningScene.past_hold_m` from `merge_progress`), its body is over the target lane, and giving
up the merge (stopping) would leave it standing in the path of the traffic behind it; the same
holds earlier when, braking as hard as an abort may (`merge_abort_max_decel_mps2`), the ego can
neither stop short of the lane nor let a road user closing from behind pass first. Then road
users clearly behind the ego no longer block the merge (those alongside or ahead still do, and a
stop demand still stops), no merge is out, and merge speeds up towards the speed of the traffic
closing from behind (`merge_commit_accel_mps2`, at most `merge_commit_max_speed_mps`). Before
that point a merge may still be given up: no merge past the hold line stops, braking as hard as
it takes (up to `merge_abort_max_decel_mps2`) to stand before the ego is over the target lane. Without `past_hold_m` (a single scene) nothing is committed.

When nothing in the zone's set is admissible (a stop demand while merging), the rules' escape
action STOP is executed. Under a slow demand, merge and no merge keep their lane choice but take
the slow-down speed targets. The rules' own choice (the label) is the least restrictive admissible
action.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from firmware_py.can.messages import Action, DecisionSource, LaneChange, Zone
from firmware_py.perception.objects import PerceivedObject
from firmware_py.planning.actions import ActionTargets, action_set
from firmware_py.planning.braking import BrakingModel
from firmware_py.planning.geometry import lane_offset, time_to_point, to_ego_frame
from firmware_py.planning.longitudinal import (
    VULNERABLE,
    Longitudinal,
    longitudinal_demand,
)
from firmware_py.planning.merge_progress import MergeProgress
from firmware_py.planning.scene import PlanningScene, from_cycle
from firmware_py.stages import CycleInputs, Decision


@dataclass(frozen=True, slots=True)
class RulesConfig:
    lane_width_m: float = 3.5
    ego_length_m: float = 4.5
    merge_min_gap_m: float = 5.0
    merge_time_gap_s: float = 1.5
    default_merge_side: LaneChange = LaneChange.RIGHT  # when the goal does not say which side
    intersection_offset_m: float = 8.0
    conflict_radius_m: float = 6.0
    yield_time_s: float = 4.0
    crossing_min_deg: float = 30.0
    crossing_max_deg: float = 150.0
    ttc_slow_s: float = 3.0
    ttc_stop_s: float = 1.5
    stop_gap_m: float = 6.0
    slow_gap_m: float = 10.0
    min_headway_s: float = 1.0
    collision_radius_m: float = 2.5
    moving_mps: float = 1.0  # below this the ego counts as standing
    merge_pullaway_mps: float = 6.0
    merge_conflict_offset_m: float = 20.0  # merge point past the zone entry (where ramp and lane overlap)
    merge_conflict_radius_m: float = 2.1  # a path passing closer than this crosses the merge point
    merge_commit_m: float = 10.0  # ego centre this far past the hold line: its body is over the target lane
    merge_abort_max_decel_mps2: float = 8.0  # giving up a merge past the hold line brakes up to this to stop short of the lane
    merge_commit_accel_mps2: float = 3.0  # a committed merge speeds up at this (the vehicle's limit)
    merge_commit_max_speed_mps: float = 30.0
    stop_margin_m: float = 1.0  # a stop ends at least this far short of the conflict
    escalate_decel_mps2: float = 4.0  # a slow demand whose stop needs more than a normal stop (ActionTargets) is a stop demand
    braking: BrakingModel = field(default_factory=BrakingModel)
    crossing_horizon_s: float = 4.0  # a walker entering the ego's lane later than this is not yet a conflict
    crossing_margin_s: float = 1.0  # the ego passes a walker's crossing point at least this long before or after her
    crossing_pullaway_mps: float = 2.0  # a standing ego's arrival time at a crossing is taken at this speed


@dataclass(frozen=True, slots=True)
class RuleVerdict:
    zone: Zone
    action_set: tuple[Action, ...]
    admissible: tuple[Action, ...]  # in the set's order, least restrictive first
    escape: Action | None  # executed when nothing in the set is admissible
    reasons: Mapping[Action, str] = field(default_factory=dict)  # why each excluded action is out
    longitudinal: Longitudinal = Longitudinal.FREE
    merge_side: LaneChange = LaneChange.NONE
    committed: bool = False  # a merge past the point of no return (see the module docstring)
    merge_target: tuple[float, float] | None = None  # committed merge: (speed, accel) to match the traffic behind
    abort_decel_mps2: float = 0.0  # past the hold line: the braking that stops the ego short of the target lane
    brake_decel_mps2: float = 0.0  # under a stop demand: the braking that stops the ego short of the conflict

    @property
    def label(self) -> Action:
        """What the rules alone would do: the least restrictive admissible action."""
        if self.admissible:
            return self.admissible[0]
        assert self.escape is not None
        return self.escape


def merge_side(scene: PlanningScene, config: RulesConfig) -> LaneChange:
    if scene.goal is None:
        return config.default_merge_side
    gx, gy = scene.goal.goal_xy_m
    c, s = math.cos(scene.ego.heading_rad), math.sin(scene.ego.heading_rad)
    lateral = -s * (gx - scene.ego.x_m) + c * (gy - scene.ego.y_m)
    if abs(lateral) < config.lane_width_m / 2:
        return config.default_merge_side
    return LaneChange.LEFT if lateral > 0 else LaneChange.RIGHT


def conflict_point(scene: PlanningScene, config: RulesConfig) -> tuple[float, float]:
    ahead = (scene.goal.zone_distance_m if scene.goal is not None else 0.0) + config.intersection_offset_m
    return (scene.ego.x_m + ahead * math.cos(scene.ego.heading_rad),
            scene.ego.y_m + ahead * math.sin(scene.ego.heading_rad))


def is_crossing(scene: PlanningScene, obj: PerceivedObject, config: RulesConfig) -> bool:
    if obj.top_class in VULNERABLE:
        return True
    off = abs(math.degrees(to_ego_frame(scene.ego, obj).heading_diff_rad))
    return config.crossing_min_deg <= off <= config.crossing_max_deg


def clearly_behind(scene: PlanningScene, obj: PerceivedObject, config: RulesConfig) -> bool:
    """The object's front is behind the ego's rear (along the ego heading)."""
    return to_ego_frame(scene.ego, obj).s_m + obj.length_m / 2 < -config.ego_length_m / 2


def merge_committed(scene: PlanningScene, config: RulesConfig) -> bool:
    """Past the point where giving up the merge is worse than completing it (module docstring).

    Committed when the ego is over the target lane (`merge_commit_m` past the hold line), or
    when, braking at `merge_abort_max_decel_mps2`, it cannot stop short of the lane and would be
    over it before a road user closing from behind has passed (the time race of an abort)."""
    if scene.zone is not Zone.MERGE or scene.past_hold_m is None:
        return False
    room = config.merge_commit_m - scene.past_hold_m
    if room <= 0.0:
        return True
    v, a = max(scene.ego.speed_mps, 0.0), config.merge_abort_max_decel_mps2
    if v * v <= 2.0 * a * room:
        return False  # it can stop short of the lane
    t_over = (v - math.sqrt(v * v - 2.0 * a * room)) / a  # when the braking ego is over the lane
    for obj in rear_traffic(scene, config):
        s_rear = to_ego_frame(scene.ego, obj).s_m - obj.length_m / 2
        t_passed = (room + config.ego_length_m / 2 - s_rear) / obj.speed_mps
        if t_passed > t_over:
            return True
    return False


def rear_traffic(scene: PlanningScene, config: RulesConfig) -> list[PerceivedObject]:
    """Road users clearly behind the ego, going its way, on a path through the ego's place."""
    ego = scene.ego
    out = []
    for obj in scene.objects:
        f = to_ego_frame(ego, obj)
        if not clearly_behind(scene, obj, config) or abs(math.degrees(f.heading_diff_rad)) > 45.0:
            continue
        if obj.speed_mps < config.moving_mps:
            continue
        ux, uy = math.cos(obj.yaw_rad), math.sin(obj.yaw_rad)
        if abs((ego.x_m - obj.x_m) * uy - (ego.y_m - obj.y_m) * ux) < config.lane_width_m:
            out.append(obj)
    return out


def rear_traffic_speed(scene: PlanningScene, config: RulesConfig) -> float | None:
    """Fastest road user closing from behind on a path through the ego's place (None if none)."""
    closing = [o.speed_mps for o in rear_traffic(scene, config) if o.speed_mps > scene.ego.speed_mps]
    return max(closing) if closing else None


def merge_gap_problem(scene: PlanningScene, side: LaneChange, config: RulesConfig,
                      ignore_behind: bool = False) -> str | None:
    """Why the target lane has no clear gap, or None when it has one.

    `ignore_behind`: road users clearly behind the ego do not count (a committed merge)."""
    target = 1 if side is LaneChange.LEFT else -1
    v_ego = max(scene.ego.speed_mps, 0.0)
    for obj in scene.objects:
        f = to_ego_frame(scene.ego, obj)
        if lane_offset(f.l_m, config.lane_width_m) != target:
            continue
        if ignore_behind and clearly_behind(scene, obj, config):
            continue
        gap = abs(f.s_m) - (obj.length_m + config.ego_length_m) / 2
        follower_v = v_ego if f.s_m >= 0 else max(f.vs_mps, 0.0)
        need = config.merge_min_gap_m + config.merge_time_gap_s * follower_v
        if gap < need:
            where = "ahead" if f.s_m >= 0 else "behind"
            return f"object {obj.object_id} {where} in the target lane: gap {gap:.1f} m < {need:.1f} m"
    return None


def merge_arrival_problem(scene: PlanningScene, config: RulesConfig, ignore_behind: bool = False) -> str | None:
    """Traffic that reaches the merge conflict point close to the ego's own arrival there.

    Needed besides the lane-gap check because on an on-ramp the target lane is neither beside the
    ego nor parallel to it until the very end: what matters is who arrives at the merge point when.
    The merge point lies `merge_conflict_offset_m` past the zone entry, on the ego's heading; an object counts if it
    moves towards that point in roughly the ego's direction and its path passes within
    `merge_conflict_radius_m` of it; it conflicts if the two arrival times are closer than the merge time gap plus
    the time the object needs to cover the minimum gap. A standing ego is taken to pull away at no
    less than `merge_pullaway_mps` on average, so a stop does not make every arrival look distant.
    Past the hold line the point stays where it is (`past_hold_m` driven since); once the ego is at
    or past it, nobody arrives there after the ego any more. `ignore_behind`: road users clearly
    behind the ego do not count (a committed merge)."""
    if scene.goal is None:
        return None
    ahead = scene.goal.zone_distance_m + config.merge_conflict_offset_m - (scene.past_hold_m or 0.0)
    if ahead <= 0.0:
        return None
    cx = scene.ego.x_m + ahead * math.cos(scene.ego.heading_rad)
    cy = scene.ego.y_m + ahead * math.sin(scene.ego.heading_rad)
    t_ego = ahead / max(scene.ego.speed_mps, config.merge_pullaway_mps)
    for obj in scene.objects:
        if scene.is_ego(obj) and obj.source is None:
            continue
        off = abs(math.degrees(to_ego_frame(scene.ego, obj).heading_diff_rad))
        if off > 45.0 or obj.speed_mps < config.moving_mps:
            continue
        ux, uy = math.cos(obj.yaw_rad), math.sin(obj.yaw_rad)
        along = (cx - obj.x_m) * ux + (cy - obj.y_m) * uy
        miss = abs((cx - obj.x_m) * uy - (cy - obj.y_m) * ux)
        if along <= -obj.length_m or miss > config.merge_conflict_radius_m:
            continue
        if ignore_behind and clearly_behind(scene, obj, config):
            continue
        t_obj = max(along, 0.0) / obj.speed_mps
        margin = config.merge_time_gap_s + config.merge_min_gap_m / obj.speed_mps
        if abs(t_obj - t_ego) < margin:
            return (f"object {obj.object_id} reaches the merge point in {t_obj:.1f} s, the ego in {t_ego:.1f} s "
                    f"(< {margin:.1f} s apart)")
    return None


def crossing_conflict(scene: PlanningScene, config: RulesConfig) -> str | None:
    """A crossing road user that reaches the conflict point within `yield_time_s`. One standing
    (below `moving_mps`) does not: a car waiting at its own stop line next to the conflict point
    is not coming, and yielding to it deadlocked the intersection (it waited for the ego too); one
    standing in the ego's path is the longitudinal demand's to stop for."""
    point = conflict_point(scene, config)
    for obj in scene.objects:
        if not is_crossing(scene, obj, config) or obj.speed_mps < config.moving_mps:
            continue
        t = time_to_point(obj, point, config.conflict_radius_m)
        if t is not None and t < config.yield_time_s:
            return f"crossing object {obj.object_id} reaches the conflict point in {t:.1f} s"
    return None


def evaluate(scene: PlanningScene, config: RulesConfig | None = None) -> RuleVerdict:
    config = config or DEFAULT_RULES
    zone = scene.zone
    actions = action_set(zone)
    demand, demand_why, brake = longitudinal_demand(scene, config)
    out: dict[Action, str] = {}
    side = LaneChange.NONE
    committed, merge_target, abort_decel = False, None, 0.0
    if zone is Zone.MERGE:
        side = merge_side(scene, config)
        committed = merge_committed(scene, config)
        gap = merge_gap_problem(scene, side, config, ignore_behind=committed)
        if gap is not None:
            out[Action.MERGE] = gap
        arrival = merge_arrival_problem(scene, config, ignore_behind=committed)
        if arrival is not None:
            out.setdefault(Action.MERGE, arrival)
        if demand is Longitudinal.STOP:
            out.setdefault(Action.MERGE, demand_why)
            out[Action.NO_MERGE] = demand_why
        if committed and Action.MERGE not in out:
            out[Action.NO_MERGE] = (f"committed: {scene.past_hold_m:.1f} m past the hold line at "
                                    f"{scene.ego.speed_mps:.1f} m/s, stopping would leave the ego in the target lane")
            rear = rear_traffic_speed(scene, config)
            if rear is not None:
                merge_target = (min(rear, config.merge_commit_max_speed_mps), config.merge_commit_accel_mps2)
        if scene.past_hold_m is not None and not committed:
            room = config.merge_commit_m - scene.past_hold_m
            abort_decel = min(max(scene.ego.speed_mps, 0.0) ** 2 / (2.0 * room), config.merge_abort_max_decel_mps2)
    elif zone is Zone.INTERSECTION:
        conflict = crossing_conflict(scene, config)
        if conflict is not None:
            out[Action.GO] = conflict
        elif demand is not Longitudinal.FREE:
            out[Action.GO] = demand_why
    else:
        if demand is not Longitudinal.FREE:
            out[Action.KEEP] = demand_why
        if demand is Longitudinal.STOP:
            out[Action.SLOW_DOWN] = demand_why
    admissible = tuple(a for a in actions if a not in out)
    return RuleVerdict(zone=zone, action_set=actions, admissible=admissible,
                       escape=None if admissible else Action.STOP, reasons=out, longitudinal=demand,
                       merge_side=side, committed=committed, merge_target=merge_target,
                       abort_decel_mps2=abort_decel, brake_decel_mps2=brake)


@dataclass(frozen=True, slots=True)
class ShieldResult:
    executed: Action
    model_choice: Action
    override: bool  # the rules changed the model's choice
    reason: str  # why the model's choice was out ("" when not overridden)


def shield(probs: Mapping[Action, float], verdict: RuleVerdict) -> ShieldResult:
    """The executed action: the most probable admissible one (the escape action if none is)."""
    model_choice = max(verdict.action_set, key=lambda a: probs.get(a, 0.0))
    if verdict.admissible:
        executed = max(verdict.admissible, key=lambda a: probs.get(a, 0.0))
    else:
        assert verdict.escape is not None
        executed = verdict.escape
    override = executed != model_choice
    return ShieldResult(executed, model_choice, override, verdict.reasons.get(model_choice, "") if override else "")


def to_decision(action: Action, scene: PlanningScene, verdict: RuleVerdict, targets: ActionTargets, *,
                probability: float, uncertainty: float, source: DecisionSource, override: bool,
                helpers_used: int) -> Decision:
    """Map an action to targets; a slow demand caps the speed of merge / no merge."""
    d = targets.decision(action, scene.ego.speed_mps, verdict.merge_side, probability=probability,
                         uncertainty=uncertainty, source=source, override=override, helpers_used=helpers_used)
    if action in (Action.STOP, Action.YIELD) and d.target_accel_mps2 < 0.0 and verdict.brake_decel_mps2 > -d.target_accel_mps2:
        # a stop demand: brake as hard as it takes to stand short of the conflict
        return dataclasses.replace(d, target_accel_mps2=-verdict.brake_decel_mps2)
    if action is Action.NO_MERGE and scene.goal is not None and scene.goal.zone_distance_m <= 0.0:
        # at or past the hold line the low-level control no longer waits there by itself:
        # not merging now means stopping on the ramp, as hard as needed (up to the abort limit)
        # to stop before the ego is over the target lane
        speed, accel, _ = targets.targets(Action.STOP, scene.ego.speed_mps, verdict.merge_side)
        if accel < 0.0:
            accel = -max(-accel, verdict.abort_decel_mps2)
        return dataclasses.replace(d, target_speed_mps=speed, target_accel_mps2=accel)
    if verdict.longitudinal is Longitudinal.SLOW and action in (Action.MERGE, Action.NO_MERGE):
        speed, accel, _ = targets.targets(Action.SLOW_DOWN, scene.ego.speed_mps, verdict.merge_side)
        return dataclasses.replace(d, target_speed_mps=speed, target_accel_mps2=accel)
    if action is Action.MERGE and verdict.merge_target is not None and verdict.merge_target[0] > d.target_speed_mps:
        # a committed merge with traffic closing from behind: get up to its speed
        return dataclasses.replace(d, target_speed_mps=verdict.merge_target[0], target_accel_mps2=verdict.merge_target[1])
    return d


DEFAULT_RULES = RulesConfig()
DEFAULT_TARGETS = ActionTargets()


class RulesPlanner:
    """The symbolic layer alone, no model: executes the rules' label. Baseline and fallback."""

    def __init__(self, rules: RulesConfig = DEFAULT_RULES, targets: ActionTargets = DEFAULT_TARGETS,
                 ego_address: int | None = None, reason: str = "") -> None:
        self.rules, self.targets, self.ego_address = rules, targets, ego_address
        self.reason = reason  # why this planner runs instead of a model (empty when chosen on purpose)
        self.last_verdict: RuleVerdict | None = None
        self.progress = MergeProgress()

    def decide(self, inputs: CycleInputs, scene: Any) -> Decision:
        return self.decide_scene(self.progress.update(from_cycle(inputs, scene, self.ego_address)))

    def metrics(self) -> dict[str, Any]:
        """The node's stage metrics: the rules alone, and why (empty when chosen on purpose)."""
        return {"kind": "rules", "fallback_reason": self.reason}

    def decide_scene(self, scene: PlanningScene) -> Decision:
        verdict = evaluate(scene, self.rules)
        self.last_verdict = verdict
        return to_decision(verdict.label, scene, verdict, self.targets, probability=1.0, uncertainty=0.0,
                           source=DecisionSource.RULES, override=False, helpers_used=0)
