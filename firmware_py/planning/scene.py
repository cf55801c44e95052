"""What the planner plans on: the ego, its goal and zone, and the fused objects with their sources.

A `PlanningScene` is a frozen, picklable snapshot, so it can cross to the model worker as it is.
Each object's `source` is the node address of the vehicle whose view fusion kept (the ego's own
address for the ego's view), which is what planning PMI needs: "ego + helper j" is the scene with
the objects of every other helper left out. Fusion keeps one view per object, so an object that a
helper saw better than the ego counts as that helper's; the ego-only scene then lacks it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

from firmware_py.can.messages import EgoGoal, EgoState, Zone
from firmware_py.perception.objects import PerceivedObject
from firmware_py.stages import CycleInputs


@dataclass(frozen=True, slots=True)
class PlanningScene:
    ego: EgoState
    goal: EgoGoal | None
    objects: tuple[PerceivedObject, ...]
    ego_address: int | None  # None: sources are unknown, every object counts as the ego's
    t_s: float = 0.0
    past_hold_m: float | None = None  # driven past the merge zone's hold line (merge_progress); None: unknown / before it

    @property
    def zone(self) -> Zone:
        return self.goal.zone if self.goal is not None else Zone.NONE

    def is_ego(self, obj: PerceivedObject) -> bool:
        return self.ego_address is None or obj.source == self.ego_address

    def helpers(self) -> tuple[int, ...]:
        """Addresses of the helpers that contributed at least one object, ascending."""
        return tuple(sorted({o.source for o in self.objects if not self.is_ego(o)}))

    def with_helpers(self, helpers: Iterable[int]) -> PlanningScene:
        """The scene as the ego would see it with only these helpers' objects added."""
        keep = set(helpers)
        return replace(self, objects=tuple(o for o in self.objects if self.is_ego(o) or o.source in keep))

    def ego_only(self) -> PlanningScene:
        return self.with_helpers(())


def scene_objects(scene: Any) -> tuple[PerceivedObject, ...]:
    """The fused objects of whatever the fuser produced.

    Accepts a fusion result with `.fused` (FusedObject items with `.obj`), a sequence of such
    items, a sequence of PerceivedObject, or None / an empty scene.
    """
    if scene is None:
        return ()
    items: Sequence[Any] = getattr(scene, "fused", scene)
    out = []
    for item in items:
        obj = getattr(item, "obj", item)
        if not isinstance(obj, PerceivedObject):
            raise TypeError(f"planner scene items must be PerceivedObject or carry one in .obj, got {type(item).__name__}")
        out.append(obj)
    return tuple(out)


def from_cycle(inputs: CycleInputs, scene: Any, ego_address: int | None) -> PlanningScene:
    return PlanningScene(ego=inputs.ego, goal=inputs.goal, objects=scene_objects(scene),
                         ego_address=ego_address, t_s=inputs.t_s)
