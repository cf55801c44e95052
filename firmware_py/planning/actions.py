"""Action sets per decision zone, the words the model is scored on, and the targets each action means.

Action set by zone (EgoGoal.zone), each ordered from the least to the most restrictive:

    MERGE         merge, no merge
    INTERSECTION  go, yield
    URBAN, NONE   keep, slow down, stop

Targets handed to low-level control (`ActionTargets`, v = current ego speed):

    action     target speed              target accel          lane change
    KEEP       v (resume_speed_mps below  0 (+go_accel_mps2     none
               it: move off again)       below it)
    SLOW_DOWN  v * slow_factor           -slow_decel_mps2      none
    STOP       0                         -stop_decel_mps2      none   (the rules may brake harder)
    MERGE      v                         0                     toward the target lane
    NO_MERGE   v                         0                     none
    GO         max(v, go_speed_mps)      +go_accel_mps2        none
    YIELD      0 (before the conflict)   -yield_decel_mps2     none

A decelerating target is 0 when the ego already stands (nothing to brake).
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_py.can.messages import Action, DecisionSource, LaneChange, Zone
from firmware_py.stages import Decision

ACTION_SETS: dict[Zone, tuple[Action, ...]] = {
    Zone.MERGE: (Action.MERGE, Action.NO_MERGE),
    Zone.INTERSECTION: (Action.GO, Action.YIELD),
    Zone.URBAN: (Action.KEEP, Action.SLOW_DOWN, Action.STOP),
    Zone.NONE: (Action.KEEP, Action.SLOW_DOWN, Action.STOP),
}

# The continuation the model is scored on, after "action:" (leading space: one word, as written).
ACTION_WORDS: dict[Action, str] = {
    Action.MERGE: "merge", Action.NO_MERGE: "no merge", Action.GO: "go", Action.YIELD: "yield",
    Action.KEEP: "keep", Action.SLOW_DOWN: "slow down", Action.STOP: "stop",
}


def action_set(zone: Zone) -> tuple[Action, ...]:
    return ACTION_SETS[zone]


@dataclass(frozen=True, slots=True)
class ActionTargets:
    slow_factor: float = 0.5
    slow_decel_mps2: float = 2.0
    stop_decel_mps2: float = 4.0
    yield_decel_mps2: float = 2.5
    go_speed_mps: float = 8.0
    go_accel_mps2: float = 1.0
    merge_speed_mps: float = 12.0  # merge from a standstill at the hold line: the low-level control has no speed of its own
    resume_speed_mps: float = 8.0  # keep below this (after a stop or a yield): speed up to it again

    def targets(self, action: Action, speed_mps: float, merge_side: LaneChange) -> tuple[float, float, LaneChange]:
        v = max(speed_mps, 0.0)
        moving = v > 0.0
        if action is Action.SLOW_DOWN:
            return v * self.slow_factor, -self.slow_decel_mps2 if moving else 0.0, LaneChange.NONE
        if action is Action.STOP:
            return 0.0, -self.stop_decel_mps2 if moving else 0.0, LaneChange.NONE
        if action is Action.YIELD:
            return 0.0, -self.yield_decel_mps2 if moving else 0.0, LaneChange.NONE
        if action is Action.GO:
            return max(v, self.go_speed_mps), self.go_accel_mps2, LaneChange.NONE
        if action is Action.MERGE:
            return max(v, self.merge_speed_mps), 0.0, merge_side
        if action is Action.LANE_CHANGE_LEFT:
            return v, 0.0, LaneChange.LEFT
        if action is Action.LANE_CHANGE_RIGHT:
            return v, 0.0, LaneChange.RIGHT
        if action is Action.KEEP and v < self.resume_speed_mps:
            # moving off again after a stop or a yield: keeping a crawl of 1 m/s would be no keep at all
            return self.resume_speed_mps, self.go_accel_mps2, LaneChange.NONE
        return v, 0.0, LaneChange.NONE  # KEEP, NO_MERGE, NONE

    def decision(self, action: Action, speed_mps: float, merge_side: LaneChange, *, probability: float,
                 uncertainty: float, source: DecisionSource, override: bool, helpers_used: int) -> Decision:
        speed, accel, lane = self.targets(action, speed_mps, merge_side)
        return Decision(action, target_speed_mps=speed, target_accel_mps2=accel, lane_change=lane,
                        probability=probability, decision_uncertainty=uncertainty, source=source,
                        shield_override=override, helpers_used=helpers_used)
