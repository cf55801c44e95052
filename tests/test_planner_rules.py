"""The symbolic layer: merge gaps, yielding, time to collision, the shield and the rules planner."""

from __future__ import annotations

import math
from collections.abc import Sequence

import pytest

from firmware_py.can.messages import (
    Action,
    DecisionSource,
    EgoGoal,
    EgoState,
    LaneChange,
    Zone,
)
from firmware_py.planning.actions import ActionTargets
from firmware_py.planning.config import PlannerConfig
from firmware_py.planning.planner import LlmPlanner
from firmware_py.planning.rules import (
    Longitudinal,
    RulesConfig,
    RulesPlanner,
    evaluate,
    shield,
)
from firmware_py.planning.scene import PlanningScene
from firmware_py.planning.scene_gen import perceived
from firmware_py.stages import CycleInputs, Planner

EGO = 1


def east(zone: Zone, speed: float, objects: Sequence[tuple[float, float, float, float]], *, zone_distance: float = 0.0,
         goal_l: float = -3.5) -> PlanningScene:
    """Ego at the origin facing east; objects as (s ahead, l left, heading rel., speed)."""
    objs = tuple(perceived(10 + i, s, l, h, v, 0.1, EGO) for i, (s, l, h, v) in enumerate(objects))
    goal = EgoGoal(goal_xy_m=(100.0, goal_l), zone=zone, zone_distance_m=zone_distance)
    return PlanningScene(EgoState(speed_mps=speed), goal, objs, EGO)


class FixedScorer:
    """A stand-in model that always prefers `favourite` (log-score 0, the others -20)."""

    def __init__(self, favourite: Action) -> None:
        self.favourite = favourite

    def new_decision(self) -> None:
        pass

    def log_scores(self, scene: PlanningScene, actions: Sequence[Action]) -> tuple[float, ...]:
        return tuple(0.0 if a is self.favourite else -20.0 for a in actions)

    def reason(self, scene: PlanningScene, action: Action) -> str:
        return ""


@pytest.mark.parametrize(("s_m", "v_obj", "clear"), [
    (8.0, 20.0, False),  # right beside-ahead: occupied
    (-12.0, 20.0, False),  # behind, 7.5 m gap < 5 + 1.5 * 20
    (-40.0, 20.0, True),  # behind, 35.5 m gap >= 35 m
    (30.0, 20.0, False),  # ahead, 25.5 m gap < 5 + 1.5 * 20 (ego is the follower)
    (45.0, 20.0, True),
])
def test_merge_needs_a_clear_gap_that_grows_with_speed(s_m: float, v_obj: float, clear: bool) -> None:
    verdict = evaluate(east(Zone.MERGE, 20.0, [(s_m, -3.5, 0.0, v_obj)]))
    assert (Action.MERGE in verdict.admissible) is clear
    assert Action.NO_MERGE in verdict.admissible
    assert verdict.merge_side is LaneChange.RIGHT


def test_same_gap_is_clear_at_low_speed() -> None:
    assert Action.MERGE in evaluate(east(Zone.MERGE, 5.0, [(20.0, -3.5, 0.0, 5.0)])).admissible
    assert Action.MERGE not in evaluate(east(Zone.MERGE, 20.0, [(20.0, -3.5, 0.0, 20.0)])).admissible


def test_vehicles_in_other_lanes_do_not_block_the_merge() -> None:
    verdict = evaluate(east(Zone.MERGE, 15.0, [(2.0, 3.5, 0.0, 15.0), (25.0, 0.0, 0.0, 15.0)]))
    assert verdict.label is Action.MERGE


def test_merge_side_follows_the_goal() -> None:
    verdict = evaluate(east(Zone.MERGE, 15.0, [(2.0, 3.5, 0.0, 15.0)], goal_l=3.5))
    assert verdict.merge_side is LaneChange.LEFT and Action.MERGE not in verdict.admissible


def test_symbolic_layer_blocks_a_merge_into_an_occupied_gap_whatever_the_model_says() -> None:
    scene = east(Zone.MERGE, 15.0, [(-3.0, -3.5, 0.0, 16.0)])
    verdict = evaluate(scene)
    result = shield({Action.MERGE: 0.999, Action.NO_MERGE: 0.001}, verdict)
    assert result.executed is Action.NO_MERGE and result.override and "target lane" in result.reason
    planner = LlmPlanner(PlannerConfig(ego_address=EGO, temperature=1.0), scorer=FixedScorer(Action.MERGE))
    outcome = planner.plan(scene)
    assert outcome.model_action is Action.MERGE
    assert outcome.action is Action.NO_MERGE and outcome.decision.lane_change is LaneChange.NONE
    assert outcome.override and planner.overrides == 1
    assert outcome.decision.shield_override and outcome.decision.source is DecisionSource.MODEL
    assert outcome.probability == pytest.approx(math.exp(-20.0), rel=1e-6)
    assert outcome.u_d == pytest.approx(20.0, abs=1e-6)


def test_model_choice_stands_when_admissible() -> None:
    planner = LlmPlanner(PlannerConfig(ego_address=EGO), scorer=FixedScorer(Action.MERGE))
    outcome = planner.plan(east(Zone.MERGE, 15.0, []))
    assert outcome.action is Action.MERGE and not outcome.override
    assert outcome.decision.lane_change is LaneChange.RIGHT and planner.overrides == 0


def test_yield_when_a_crossing_road_user_reaches_the_conflict_point_soon() -> None:
    # Conflict point 10 + 8 m ahead; a car 20 m to its left drives towards it.
    near = east(Zone.INTERSECTION, 8.0, [(18.0, 20.0, -math.pi / 2, 10.0)], zone_distance=10.0)
    far = east(Zone.INTERSECTION, 8.0, [(18.0, 60.0, -math.pi / 2, 10.0)], zone_distance=10.0)
    parked = east(Zone.INTERSECTION, 8.0, [(18.0, 20.0, -math.pi / 2, 0.0)], zone_distance=10.0)
    assert evaluate(near).admissible == (Action.YIELD,)
    assert evaluate(far).label is Action.GO
    assert evaluate(parked).label is Action.GO
    walker = PlanningScene(EgoState(speed_mps=8.0), EgoGoal(goal_xy_m=(100.0, 0.0), zone=Zone.INTERSECTION,
                                                            zone_distance_m=10.0),
                           (perceived(5, 20.0, 6.5, -math.pi / 2, 1.2, 0.1, EGO, "pedestrian"),), EGO)
    assert evaluate(walker).label is Action.YIELD


@pytest.mark.parametrize(("gap_s", "v_lead", "label", "demand"), [
    (60.0, 10.0, Action.KEEP, Longitudinal.FREE),
    (20.0, 4.0, Action.SLOW_DOWN, Longitudinal.SLOW),  # TTC 15.5 / 8 = 1.9 s
    (12.0, 0.0, Action.STOP, Longitudinal.STOP),  # TTC 7.5 / 12 = 0.6 s
    (30.0, 0.0, Action.SLOW_DOWN, Longitudinal.SLOW),  # TTC 25.5 / 12 = 2.1 s
])
def test_time_to_collision_limits_keep(gap_s: float, v_lead: float, label: Action, demand: Longitudinal) -> None:
    verdict = evaluate(east(Zone.URBAN, 12.0, [(gap_s, 0.0, 0.0, v_lead)]))
    assert verdict.label is label and verdict.longitudinal is demand


def test_stop_demand_while_merging_escapes_to_stop() -> None:
    scene = east(Zone.MERGE, 12.0, [(8.0, 0.0, 0.0, 0.0)])
    verdict = evaluate(scene)
    assert verdict.admissible == () and verdict.escape is Action.STOP
    outcome = LlmPlanner(PlannerConfig(ego_address=EGO), scorer=FixedScorer(Action.NO_MERGE)).plan(scene)
    assert outcome.action is Action.STOP and outcome.decision.source is DecisionSource.RULES and outcome.override


def test_rules_planner_is_a_planner_and_executes_the_label() -> None:
    planner: Planner = RulesPlanner(ego_address=EGO)
    scene = east(Zone.URBAN, 12.0, [(20.0, 0.0, 0.0, 4.0)])
    inputs = CycleInputs(t_s=1.0, cycle=10, ego=scene.ego, goal=scene.goal, peers={})
    d = planner.decide(inputs, scene.objects)
    assert d.action is Action.SLOW_DOWN and d.source is DecisionSource.RULES and d.probability == 1.0
    assert d.target_speed_mps == pytest.approx(6.0) and d.target_accel_mps2 == pytest.approx(-2.0)
    nothing = planner.decide(CycleInputs(t_s=1.0, cycle=10, ego=scene.ego, goal=None, peers={}), ())
    assert nothing.action is Action.KEEP and nothing.target_speed_mps == pytest.approx(12.0)


@pytest.mark.parametrize(("action", "speed", "accel", "lane"), [
    (Action.KEEP, 10.0, 0.0, LaneChange.NONE), (Action.SLOW_DOWN, 5.0, -2.0, LaneChange.NONE),
    (Action.STOP, 0.0, -4.0, LaneChange.NONE), (Action.MERGE, 12.0, 0.0, LaneChange.RIGHT),
    (Action.NO_MERGE, 10.0, 0.0, LaneChange.NONE), (Action.GO, 10.0, 1.0, LaneChange.NONE),
    (Action.YIELD, 0.0, -2.5, LaneChange.NONE)])
def test_action_targets_table(action: Action, speed: float, accel: float, lane: LaneChange) -> None:
    assert ActionTargets().targets(action, 10.0, LaneChange.RIGHT) == (speed, accel, lane)


def test_standing_ego_is_not_told_to_brake() -> None:
    assert ActionTargets().targets(Action.STOP, 0.0, LaneChange.NONE) == (0.0, 0.0, LaneChange.NONE)


def test_rules_config_thresholds_are_used() -> None:
    scene = east(Zone.URBAN, 12.0, [(20.0, 0.0, 0.0, 4.0)])
    assert evaluate(scene, RulesConfig(ttc_slow_s=1.0, slow_gap_m=5.0, min_headway_s=0.5)).label is Action.KEEP


def test_a_standing_ego_moves_off_again() -> None:
    # the low-level control has no speed of its own: keep and merge from a standstill must ask for one
    t = ActionTargets()
    assert t.targets(Action.KEEP, 0.0, LaneChange.NONE)[0] == pytest.approx(t.resume_speed_mps)
    assert t.targets(Action.MERGE, 0.0, LaneChange.LEFT)[0] == pytest.approx(t.merge_speed_mps)


def test_no_merge_past_the_hold_line_means_stopping() -> None:
    planner = RulesPlanner(ego_address=EGO)
    scene = east(Zone.MERGE, 14.0, [(-20.0, -3.5, 0.0, 28.0)], zone_distance=0.0)
    d = planner.decide(CycleInputs(t_s=1.0, cycle=10, ego=scene.ego, goal=scene.goal, peers={}), scene.objects)
    assert d.action is Action.NO_MERGE and d.target_speed_mps == 0.0 and d.target_accel_mps2 < 0


def test_traffic_arriving_at_the_merge_point_with_the_ego_blocks_the_merge() -> None:
    # a ramp: the fast car is not beside the ego in a parallel lane, it closes from behind-left
    scene = east(Zone.MERGE, 14.0, [(-30.0, 6.0, -0.09, 28.0)], zone_distance=15.0, goal_l=0.0)  # aimed at the merge point 35 m ahead
    verdict = evaluate(scene)
    assert Action.MERGE not in verdict.admissible and "merge point" in verdict.reasons[Action.MERGE]


def _walker(s: float, l: float, heading: float, speed: float, ego_speed: float) -> PlanningScene:
    ped = perceived(20, s, l, heading, speed, 0.1, EGO, cls="pedestrian")
    goal = EgoGoal(goal_xy_m=(100.0, 0.0), zone=Zone.URBAN, zone_distance_m=0.0)
    return PlanningScene(EgoState(speed_mps=ego_speed), goal, (ped,), EGO)


def test_a_standing_ego_waits_while_a_pedestrian_crosses_in_front() -> None:
    # 10 m ahead, 2.5 m right of the ego's centre line (just off its lane), walking left across it at 1.4 m/s
    crossing = evaluate(_walker(10.0, -2.5, math.pi / 2, 1.4, 0.0))
    assert Action.KEEP not in crossing.admissible and crossing.label is Action.SLOW_DOWN
    assert "crosses the ego's lane" in crossing.reasons[Action.KEEP]
    across = evaluate(_walker(10.0, 2.5, math.pi / 2, 1.4, 0.0))  # out of the lane, walking away
    assert across.label is Action.KEEP
    waiting = evaluate(_walker(10.0, -4.0, math.pi / 2, 0.0, 0.0))  # on the kerb, standing
    assert waiting.label is Action.KEEP


def test_a_standing_ego_does_not_move_off_into_what_stands_close_ahead() -> None:
    close = evaluate(east(Zone.INTERSECTION, 0.0, [(7.0, 0.0, math.pi / 2, 0.0)]))  # a car 2.5 m ahead, across the lane
    assert Action.GO not in close.admissible and close.label is Action.YIELD
    assert evaluate(east(Zone.URBAN, 0.0, [(7.0, 0.0, 0.0, 0.0)])).label is Action.SLOW_DOWN  # stays standing
    assert evaluate(east(Zone.URBAN, 0.0, [(12.0, 0.0, 0.0, 0.0)])).label is Action.KEEP  # 7.5 m: room to move up


def test_a_car_waiting_at_its_own_stop_line_is_not_yielded_to() -> None:
    # standing 5 m left of the conflict point (inside its 6 m radius), facing it: it is not coming
    # (yielding to it deadlocked the intersection)
    waiting = evaluate(east(Zone.INTERSECTION, 8.0, [(8.0, 5.0, -math.pi / 2, 0.0)], zone_distance=0.0))
    assert waiting.label is Action.GO
    coming = evaluate(east(Zone.INTERSECTION, 8.0, [(8.0, 5.0, -math.pi / 2, 5.0)], zone_distance=0.0))
    assert coming.label is Action.YIELD


def test_a_pedestrian_stepping_out_close_ahead_is_braked_for_as_hard_as_it_takes() -> None:
    # at 10.4 m/s a pedestrian 3.7 m right of the lane centre, 15 m ahead, stepping in at 1.4 m/s:
    # a normal 4 m/s^2 stop does not stand short of her, so slowing down is out and the stop brakes harder
    scene = _walker(15.0, -3.7, math.pi / 2, 1.4, 10.4)
    verdict = evaluate(scene)
    assert verdict.longitudinal is Longitudinal.STOP and verdict.label is Action.STOP
    assert 4.0 < verdict.brake_decel_mps2 <= 8.0
    decision = RulesPlanner().decide_scene(scene)
    assert decision.target_accel_mps2 == pytest.approx(-verdict.brake_decel_mps2)
    far = evaluate(_walker(45.0, -3.7, math.pi / 2, 1.4, 10.4))  # the same 45 m ahead: nothing yet to brake hard for
    assert far.longitudinal is not Longitudinal.STOP and far.brake_decel_mps2 == 0.0
