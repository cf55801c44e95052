"""The fused scene as a bird's-eye-view image (OpenCV), like the paper's figures.

North is up, east is right, centred on the ego. Connected vehicles (the ego and the CAVs whose
BARE poses are given) are pink, other vehicles yellow, pedestrians and cyclists cyan dots; each
object is labelled with its id and perception uncertainty, and outlined in the colour of the
vehicle whose view fusion kept (white: the ego's own). Lane lines are drawn parallel to the ego
heading (the planner's straight-lane assumption). Returns a BGR uint8 array; `cv2.imwrite` saves it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from firmware_py.can.messages import CLASSES
from firmware_py.perception.camera_model import (
    Pose2D,  # one pose protocol (EgoState, Bare fit)
)
from firmware_py.planning.scene import PlanningScene

CAV_BGR = (180, 105, 255)  # pink
VEHICLE_BGR = (0, 215, 255)  # yellow
VULNERABLE_BGR = (255, 255, 0)  # cyan
EGO_VIEW_BGR = (255, 255, 255)
HELPER_VIEW_BGR = ((0, 128, 255), (0, 255, 0), (255, 0, 255), (255, 128, 0))


@dataclass(frozen=True, slots=True)
class BevConfig:
    size_px: int = 640
    px_per_m: float = 6.0
    lane_width_m: float = 3.5
    lanes_each_side: int = 2
    cav_length_m: float = 4.5
    cav_width_m: float = 1.9


def render_bev(scene: PlanningScene, cavs: Mapping[int, Pose2D] | None = None, config: BevConfig = BevConfig()) -> np.ndarray:
    img = np.full((config.size_px, config.size_px, 3), 40, dtype=np.uint8)
    ego = scene.ego
    half = config.size_px / 2

    def px(x: float, y: float) -> tuple[int, int]:
        return (round(half + (x - ego.x_m) * config.px_per_m), round(half - (y - ego.y_m) * config.px_per_m))

    reach = config.size_px / config.px_per_m
    c, s = math.cos(ego.heading_rad), math.sin(ego.heading_rad)
    for k in range(-config.lanes_each_side, config.lanes_each_side + 1):
        lo = (k + 0.5) * config.lane_width_m
        a = (ego.x_m - reach * c - lo * s, ego.y_m - reach * s + lo * c)
        b = (ego.x_m + reach * c - lo * s, ego.y_m + reach * s + lo * c)
        cv2.line(img, px(*a), px(*b), (90, 90, 90), 1, cv2.LINE_AA)

    def box(x: float, y: float, yaw: float, length: float, width: float, fill: tuple[int, int, int],
            outline: tuple[int, int, int], label: str) -> None:
        centre = px(x, y)
        size = (max(length * config.px_per_m, 3.0), max(width * config.px_per_m, 3.0))
        pts = cv2.boxPoints((centre, size, -math.degrees(yaw))).astype(np.int32)
        cv2.fillPoly(img, [pts], fill, cv2.LINE_AA)
        cv2.polylines(img, [pts], True, outline, 1, cv2.LINE_AA)
        tip = px(x + 0.6 * length * math.cos(yaw), y + 0.6 * length * math.sin(yaw))
        cv2.line(img, centre, tip, outline, 1, cv2.LINE_AA)
        cv2.putText(img, label, (centre[0] + 6, centre[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (240, 240, 240), 1,
                    cv2.LINE_AA)

    helper_colour = {h: HELPER_VIEW_BGR[i % len(HELPER_VIEW_BGR)] for i, h in enumerate(scene.helpers())}
    for obj in scene.objects:
        outline = EGO_VIEW_BGR if scene.is_ego(obj) else helper_colour[obj.source]
        label = f"{obj.object_id} u={obj.u_p:.2f}"
        if CLASSES[obj.top_class] in ("pedestrian", "cyclist"):
            centre = px(obj.x_m, obj.y_m)
            cv2.circle(img, centre, 4, VULNERABLE_BGR, -1, cv2.LINE_AA)
            cv2.circle(img, centre, 5, outline, 1, cv2.LINE_AA)
            cv2.putText(img, label, (centre[0] + 6, centre[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (240, 240, 240), 1,
                        cv2.LINE_AA)
        else:
            box(obj.x_m, obj.y_m, obj.yaw_rad, obj.length_m, obj.width_m, VEHICLE_BGR, outline, label)
    for address, pose in sorted((cavs or {}).items()):
        if address != scene.ego_address:
            box(pose.x_m, pose.y_m, pose.heading_rad, config.cav_length_m, config.cav_width_m, CAV_BGR,
                helper_colour.get(address, EGO_VIEW_BGR), f"CAV {address}")
    box(ego.x_m, ego.y_m, ego.heading_rad, config.cav_length_m, config.cav_width_m, CAV_BGR, EGO_VIEW_BGR,
        f"ego {scene.ego_address if scene.ego_address is not None else ''}".strip())
    cv2.putText(img, "N", (config.size_px - 22, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (240, 240, 240), 1, cv2.LINE_AA)
    return img
