"""Merge commitment: a merge well past the hold line is completed, not given up in the target lane.

hw_merge seeds 0 and 7 (sensor perception, rules planner): the helper's report of the fast car
arrived when the ego was 19-30 m past the hold line, already over the target lane; the rules then
chose no merge, which past the line means stopping, and the fast car ran into the standing ego.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from firmware_py.can.messages import Action, EgoGoal, EgoState, Zone
from firmware_py.planning.merge_progress import MergeProgress
from firmware_py.planning.rules import (
    DEFAULT_RULES,
    RulesPlanner,
    evaluate,
    merge_arrival_problem,
)
from firmware_py.planning.scene import PlanningScene
from firmware_py.planning.scene_gen import perceived
from firmware_py.stages import CycleInputs

EGO = 1


def ramp_scene(past_hold_m: float | None, fast_car_s_m: float = -21.0, *, speed: float = 14.7) -> PlanningScene:
    """Ego at the origin facing east, past the hold line (zone distance 0); a fast car closing from
    behind on a path 1.5 m to the ego's left (where the ramp meets the lane), as in hw_merge seed 0."""
    fast = perceived(1003, fast_car_s_m, 1.5, 0.0, 30.5, 0.1, 2)
    goal = EgoGoal(goal_xy_m=(25.0, -3.5), zone=Zone.MERGE, zone_distance_m=0.0)
    return PlanningScene(EgoState(speed_mps=speed), goal, (fast,), EGO, past_hold_m=past_hold_m)


def test_committed_merge_is_completed_and_speeds_up_to_the_traffic_behind() -> None:
    scene = ramp_scene(past_hold_m=19.0)
    verdict = evaluate(scene)
    assert verdict.committed
    assert verdict.label is Action.MERGE and verdict.admissible == (Action.MERGE,)
    assert "committed" in verdict.reasons[Action.NO_MERGE]
    d = RulesPlanner(ego_address=EGO).decide_scene(scene)
    assert d.action is Action.MERGE
    assert d.target_speed_mps == pytest.approx(30.0)  # the fast car's 30.5 m/s, capped at 30
    assert d.target_accel_mps2 == pytest.approx(DEFAULT_RULES.merge_commit_accel_mps2)


def test_before_the_commitment_point_the_merge_may_still_be_given_up() -> None:
    # 4 m past the line at 8 m/s: it can stop short of the lane, braking harder than a plain stop
    scene = ramp_scene(past_hold_m=4.0, speed=8.0)
    verdict = evaluate(scene)
    assert not verdict.committed and verdict.label is Action.NO_MERGE
    assert "merge point" in verdict.reasons[Action.MERGE]
    d = RulesPlanner(ego_address=EGO).decide_scene(scene)
    room = DEFAULT_RULES.merge_commit_m - 4.0
    assert d.target_speed_mps == 0.0 and d.target_accel_mps2 == pytest.approx(-8.0 ** 2 / (2 * room))


@pytest.mark.parametrize(("fast_car_s_m", "fast_car_v", "committed"), [
    (-21.0, 30.5, True),  # it reaches the ego's place only after the braking ego is over the lane: go on
    (-5.0, 35.0, False),  # close behind and faster: braking lets it pass before the ego is over the lane
])
def test_the_abort_time_race_decides_before_the_ego_is_over_the_lane(fast_car_s_m: float, fast_car_v: float,
                                                                      committed: bool) -> None:
    # 4 m past the line at 14.7 m/s: even at 8 m/s^2 the ego cannot stop within the 6 m left
    scene = ramp_scene(past_hold_m=4.0, fast_car_s_m=fast_car_s_m)
    scene = replace(scene, objects=(replace(scene.objects[0], speed_mps=fast_car_v),))
    verdict = evaluate(scene)
    assert verdict.committed is committed
    assert verdict.label is (Action.MERGE if committed else Action.NO_MERGE)


def test_a_single_scene_without_progress_is_never_committed() -> None:
    verdict = evaluate(ramp_scene(past_hold_m=None))
    assert not verdict.committed and verdict.label is Action.NO_MERGE


def test_traffic_alongside_still_blocks_a_committed_merge() -> None:
    # the fast car's front is level with the ego: speeding up does not clear it, so stop
    verdict = evaluate(ramp_scene(past_hold_m=19.0, fast_car_s_m=-3.0))
    assert verdict.committed and Action.MERGE not in verdict.admissible
    assert verdict.label is not Action.MERGE


def test_no_arrival_conflict_once_the_ego_is_past_the_merge_point() -> None:
    # the merge point lies merge_conflict_offset_m past the hold line; it does not move with the ego
    offset = DEFAULT_RULES.merge_conflict_offset_m
    assert merge_arrival_problem(ramp_scene(past_hold_m=offset - 5.0), DEFAULT_RULES) is not None
    assert merge_arrival_problem(ramp_scene(past_hold_m=offset + 1.0), DEFAULT_RULES) is None


def test_progress_counts_the_path_driven_since_the_hold_line() -> None:
    progress = MergeProgress()
    base = ramp_scene(past_hold_m=None)
    before = replace(base, goal=replace(base.goal, zone_distance_m=3.0))
    assert progress.update(before).past_hold_m is None
    xs = [0.0, 1.5, 3.0, 7.0]
    stamped = [progress.update(replace(base, ego=EgoState(x_m=x, y_m=0.0, speed_mps=14.7))).past_hold_m for x in xs]
    assert stamped == pytest.approx([0.0, 1.5, 3.0, 7.0])
    leaving = replace(base, goal=EgoGoal(goal_xy_m=(0.0, 0.0), zone=Zone.NONE, zone_distance_m=0.0))
    assert progress.update(leaving).past_hold_m is None
    assert progress.update(replace(base, ego=EgoState(x_m=50.0))).past_hold_m == 0.0  # a new merge starts at 0


def test_rules_planner_commits_over_successive_cycles() -> None:
    planner = RulesPlanner(ego_address=EGO)
    actions = []
    for k in range(12):  # 8 m/s for 1.2 s: 0 .. 8.8 m past the line; the fast car is seen throughout
        x = 0.8 * k
        scene = ramp_scene(past_hold_m=None, fast_car_s_m=-21.0)
        ego = EgoState(x_m=x, y_m=0.0, speed_mps=8.0)
        fast = replace(scene.objects[0], x_m=x - 21.0)
        inputs = CycleInputs(t_s=0.1 * k, cycle=k, ego=ego, goal=scene.goal, peers={})
        actions.append(planner.decide(inputs, (fast,)).action)
    assert actions[0] is Action.NO_MERGE  # at the line, the merge can still be given up
    assert actions[-1] is Action.MERGE  # no longer able to stop short of the lane: completed
    assert planner.progress.past_hold_m == pytest.approx(0.8 * 11)


@pytest.mark.parametrize("seed", [0, 7, 14])
def test_hw_merge_uncap_no_longer_stops_in_the_target_lane(tmp_path: Path, seed: int) -> None:
    # closed loop, lock-step, about 3 s each: the report of the fast car arrives 19 m (seed 0) and
    # 30 m (seed 7) past the hold line, or 6 m past it at 12.8 m/s (seed 14: braking then
    # merging, the earlier fix's mixed answer, collided); no_comm does not collide in these seeds
    from hil_sim.sil.runner import SimOptions, run_sim

    metrics = run_sim("hw_merge", "uncap", seed, tmp_path, SimOptions(planner="rules"))
    assert metrics["collisions"] == 0
    assert metrics["perception_ig"] > 0  # the helper's report did arrive
