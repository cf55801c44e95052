"""How far the ego has driven past the merge zone's hold line: the rules' memory of a merge begun.

`EgoGoal.zone_distance_m` is the distance to the zone's entry (its hold line) and stays 0 once
the ego is past it, so one scene cannot tell "at the line" from "20 m into the merge". The
planner keeps this tracker and stamps every scene with `past_hold_m`: the path length driven
since the distance first read 0 in a merge zone (None outside, or before the line). The rules use
it to place the merge point past the line and to decide when a merge can no longer be given up
(`rules.merge_committed`). Time is not needed: only positions are summed.
"""

from __future__ import annotations

import math
from dataclasses import replace

from firmware_py.can.messages import Zone
from firmware_py.planning.scene import PlanningScene


class MergeProgress:
    def __init__(self) -> None:
        self._last_xy: tuple[float, float] | None = None
        self.past_hold_m: float | None = None

    def reset(self) -> None:
        self._last_xy, self.past_hold_m = None, None

    def update(self, scene: PlanningScene) -> PlanningScene:
        """The scene with `past_hold_m` set from this and the earlier scenes."""
        goal = scene.goal
        if goal is None or goal.zone is not Zone.MERGE or goal.zone_distance_m > 0.0:
            self.reset()
            return scene
        xy = (scene.ego.x_m, scene.ego.y_m)
        if self._last_xy is None or self.past_hold_m is None:
            self.past_hold_m = 0.0
        else:
            self.past_hold_m += math.hypot(xy[0] - self._last_xy[0], xy[1] - self._last_xy[1])
        self._last_xy = xy
        return replace(scene, past_hold_m=self.past_hold_m)
