"""The planner's semantic message (golden text), its buckets and compass, and the BEV image."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from firmware_py.can.messages import Bare, EgoGoal, EgoState, Zone
from firmware_py.planning.bev import CAV_BGR, VEHICLE_BGR, render_bev
from firmware_py.planning.geometry import compass16
from firmware_py.planning.scene import PlanningScene, scene_objects
from firmware_py.planning.scene_gen import perceived
from firmware_py.planning.semantic import (
    SemanticConfig,
    describe,
    distance_bucket,
    relevant_objects,
    signature,
    speed_bucket,
)


def merge_scene() -> PlanningScene:
    """Ego 1996 faces east at 10 m/s and wants the lane on its right (south); 2014 helps."""
    ego = EgoState(x_m=-222.0, y_m=240.0, heading_rad=0.0, speed_mps=10.0)
    goal = EgoGoal(goal_xy_m=(-120.0, 236.5), zone=Zone.MERGE)
    objs = (perceived(2042, -216.0, 236.6, 0.0, 12.0, 0.24, 2014),
            perceived(2027, -210.0, 240.3, 0.0, 9.0, 0.10, 1996),
            perceived(2014, -240.8, 236.4, 0.02, 11.0, 0.0, 2014),
            perceived(7, -225.0, 243.6, 0.0, 0.0, 0.3, 1996),
            perceived(8, -100.0, 240.0, 0.0, 5.0, 0.1, 1996))  # 122 m away: not relevant
    return PlanningScene(ego, goal, objs, 1996)


def intersection_scene() -> PlanningScene:
    """Ego 243 faces north, 12 m before an intersection; 234 helps."""
    ego = EgoState(x_m=10.0, y_m=-30.0, heading_rad=math.pi / 2, speed_mps=8.0)
    goal = EgoGoal(goal_xy_m=(10.0, 60.0), zone=Zone.INTERSECTION, zone_distance_m=12.0)
    objs = (perceived(41, 25.0, -10.0, math.pi, 9.0, 0.1, 234),
            perceived(42, 8.25, -10.5, 0.0, 0.0, 0.2, 243),
            perceived(43, 10.2, -24.0, math.pi / 2, 0.0, 0.05, 243, "pedestrian"),
            perceived(44, 6.5, 10.0, -math.pi / 2, 7.0, 0.33, 234))
    return PlanningScene(ego, goal, objs, 243)


MERGE_TEXT = """\
Ego Vehicle: Facing E, Speed: 10.0 m/s
Vehicle 7 (perception confidence 0.70/uncertainty 0.30): Relative direction to Ego CAV: NW, Distance: 4.7 m (very close), Facing E, Speed: 0.0 m/s (stopped) - NOTE: This vehicle is in an adjacent lane, on the left
Vehicle 2027 (perception confidence 0.90/uncertainty 0.10): Relative direction to Ego CAV: E, Distance: 12.0 m (somewhat far), Facing E, Speed: 9.0 m/s (fast) - NOTE: This vehicle is ahead in the ego lane
Vehicle 2042 (perception confidence 0.76/uncertainty 0.24): Relative direction to Ego CAV: ESE, Distance: 6.9 m (close), Facing E, Speed: 12.0 m/s (fast) - NOTE: This vehicle is in an adjacent lane, on the right
Vehicle 2014 (perception confidence 1.00/uncertainty 0.00): Relative direction to Ego CAV: W, Distance: 19.1 m (far), Facing E, Speed: 11.0 m/s (fast) - NOTE: This vehicle is in an adjacent lane, on the right
"""

INTERSECTION_TEXT = """\
Ego Vehicle: Facing N, Speed: 8.0 m/s
Pedestrian 43 (perception confidence 0.95/uncertainty 0.05): Relative direction to Ego CAV: N, Distance: 6.0 m (close), Facing N, Speed: 0.0 m/s (stopped) - NOTE: This pedestrian is ahead in the ego lane; Possible imminent collision
Vehicle 42 (perception confidence 0.80/uncertainty 0.20): Relative direction to Ego CAV: N, Distance: 19.6 m (far), Facing E, Speed: 0.0 m/s (stopped) - NOTE: This vehicle is in the intersection
Vehicle 41 (perception confidence 0.90/uncertainty 0.10): Relative direction to Ego CAV: NE, Distance: 25.0 m (far), Facing W, Speed: 9.0 m/s (fast) - NOTE: This vehicle is crossing and will reach the intersection soon
Vehicle 44 (perception confidence 0.67/uncertainty 0.33): Relative direction to Ego CAV: N, Distance: 40.2 m (far), Facing S, Speed: 7.0 m/s (fast) - NOTE: This vehicle is in an adjacent lane, on the left
"""


def test_merge_message_golden() -> None:
    assert describe(merge_scene()) == MERGE_TEXT


def test_intersection_message_golden() -> None:
    assert describe(intersection_scene()) == INTERSECTION_TEXT


def test_ego_objects_come_first_so_helper_prompts_extend_the_ego_prompt() -> None:
    scene = intersection_scene()
    ego_only = describe(scene.ego_only())
    with_helper = describe(scene)
    assert with_helper.startswith(ego_only)
    assert [o.source for o in relevant_objects(scene, SemanticConfig())] == [243, 243, 234, 234]


def test_scene_objects_accepts_fusion_results_and_plain_objects() -> None:
    objs = merge_scene().objects

    class Fused:
        def __init__(self, obj: object) -> None:
            self.obj = obj

    class Result:
        fused = tuple(Fused(o) for o in objs)

    assert scene_objects(Result()) == objs == scene_objects(list(objs)) == scene_objects(Result.fused)
    assert scene_objects(None) == ()
    with pytest.raises(TypeError, match="PerceivedObject"):
        scene_objects([1, 2])


@pytest.mark.parametrize(("angle_deg", "name"), [(0, "E"), (90, "N"), (180, "W"), (-90, "S"), (45, "NE"),
                                                  (67.5, "NNE"), (-22.5, "ESE"), (191.25, "W"), (202.5, "WSW")])
def test_compass16_is_north_up(angle_deg: float, name: str) -> None:
    assert compass16(math.radians(angle_deg)) == name


def test_buckets_follow_the_config_thresholds() -> None:
    cfg = SemanticConfig()
    assert [distance_bucket(d, cfg) for d in (0.0, 5.99, 6.0, 9.99, 10.0, 14.99, 15.0)] == [
        "very close", "very close", "close", "close", "somewhat far", "somewhat far", "far"]
    assert [speed_bucket(v, cfg) for v in (0.0, 0.99, 1.0, 4.99, 5.0, -7.0)] == [
        "stopped", "stopped", "slow", "slow", "fast", "fast"]
    wide = SemanticConfig(very_close_m=2.0, close_m=3.0, somewhat_far_m=4.0)
    assert distance_bucket(5.0, wide) == "far"


def test_max_objects_keeps_the_nearest() -> None:
    text = describe(merge_scene(), SemanticConfig(max_objects=2))
    assert "Vehicle 7 " in text and "Vehicle 2042 " in text and "Vehicle 2027 " not in text


def test_signature_ignores_exact_numbers_but_not_buckets() -> None:
    scene = merge_scene()
    moved = PlanningScene(scene.ego, scene.goal, tuple(
        perceived(o.object_id, o.x_m + 0.1, o.y_m, o.yaw_rad, o.speed_mps + 0.2, o.u_p, o.source) if o.object_id == 2014
        else o for o in scene.objects), scene.ego_address)
    assert signature(moved) == signature(scene)
    closer = PlanningScene(scene.ego, scene.goal, tuple(
        perceived(o.object_id, -230.0, o.y_m, o.yaw_rad, o.speed_mps, o.u_p, o.source) if o.object_id == 2014
        else o for o in scene.objects), scene.ego_address)
    assert signature(closer) != signature(scene)


def test_bev_draws_cavs_pink_and_vehicles_yellow() -> None:
    scene = merge_scene()
    img = render_bev(scene, {2014: Bare(source=2014, x_m=-232.0, y_m=232.0, heading_rad=0.0)})
    assert img.shape == (640, 640, 3) and img.dtype == np.uint8
    pixels = img.reshape(-1, 3)
    assert (pixels == np.array(CAV_BGR, dtype=np.uint8)).all(axis=1).sum() > 50  # ego and CAV 2014
    assert (pixels == np.array(VEHICLE_BGR, dtype=np.uint8)).all(axis=1).sum() > 50


def test_bev_report_writes_each_scenes_image_and_message(tmp_path) -> None:
    from firmware_py.planning.bev_report import write_figures

    pngs = write_figures(tmp_path, 1)
    assert [p.name for p in pngs] == ["merge-0.png", "intersection-0.png", "urban-0.png"]
    img = cv2.imread(str(pngs[0]))
    assert img is not None and img.shape == (640, 640, 3)
    assert (img.reshape(-1, 3) == np.array(CAV_BGR, dtype=np.uint8)).all(axis=1).sum() > 50  # the ego
    text = (tmp_path / "merge-0.txt").read_text()
    assert text.startswith("Ego Vehicle: Facing ") and "rules label: " in text
    with pytest.raises(ValueError, match="n must be"):
        write_figures(tmp_path, 0)
