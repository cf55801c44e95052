"""From a 2D detection to a world position, with a covariance the tracker can weigh it by.

Main method (GROUND_RAY): the ray through the bottom centre of the box meets the ground plane
z = 0 at the nearest visible point of the object. The centre lies behind it along the ray by half
the object's extent in that direction, taken from the class's size prior and a yaw hint (by
default the observer's heading: traffic mostly runs along the road), extent = L |cos a| + W |sin a|
with a the angle between the ray and the hinted yaw.

Fallbacks, from the same size prior:
* TOP_EDGE: the bottom edge is clipped at the image border (the object is too close to see its
  ground contact) but the top is not: the ray through the top centre meets the plane at the class's
  typical height.
* BOX_HEIGHT: the ground ray is near-horizontal (its depression below `min_depression_rad`, or the
  ground point beyond `max_ground_range_m`) or the top-edge plane is degenerate: depth along the
  optical axis = fy * H / box height, along the ray through the box centre.

The covariance propagates `pixel_std_px` through the geometry of the method used (for the ground
ray, range error grows as (h^2 + r^2) / (h f) per pixel), plus the spread of the size prior, with
a floor of `min_std_m`. A box clipped at the left or right border still uses its visible bottom
centre; its lateral position is then biased towards the image, which the covariance does not show.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .camera_model import CameraModel, Pose2D, VehiclePose
from .detector import Detection
from .size_prior import SizePrior, priors_by_index

__all__ = ["CameraModel", "Localizer", "LocalizerConfig", "LocateMethod", "LocatedObject", "Pose2D", "VehiclePose"]


class LocateMethod(enum.Enum):
    GROUND_RAY = "ground_ray"
    TOP_EDGE = "top_edge"
    BOX_HEIGHT = "box_height"


@dataclass(frozen=True, slots=True)
class LocatedObject:
    """One detection placed on the map: what the tracker takes as a measurement."""

    x_m: float
    y_m: float
    cov_xy_m2: tuple[float, float, float]  # (xx, xy, yy)
    class_conf: tuple[float, ...]  # over CLASSES
    top_class: int
    range_m: float  # horizontal distance from the camera to the estimated centre
    bearing_rad: float  # direction from the camera, counter-clockwise from east
    method: LocateMethod
    yaw_hint_rad: float
    box_xyxy: tuple[float, float, float, float]

    @classmethod
    def at(cls, x_m: float, y_m: float, std_m: float, class_conf: tuple[float, ...],
           yaw_hint_rad: float = 0.0) -> LocatedObject:
        """A measurement at a known point with isotropic error (tests, replays of ground truth)."""
        top = max(range(len(class_conf)), key=lambda k: (class_conf[k], -k))
        return cls(x_m=x_m, y_m=y_m, cov_xy_m2=(std_m ** 2, 0.0, std_m ** 2), class_conf=class_conf, top_class=top,
                   range_m=math.nan, bearing_rad=math.nan, method=LocateMethod.GROUND_RAY,
                   yaw_hint_rad=yaw_hint_rad, box_xyxy=(math.nan,) * 4)  # type: ignore[arg-type]

    def cov_matrix(self) -> np.ndarray:
        xx, xy, yy = self.cov_xy_m2
        return np.array([[xx, xy], [xy, yy]])


@dataclass(frozen=True, slots=True)
class LocalizerConfig:
    pixel_std_px: float = 1.0  # fitted: the median squared Mahalanobis error of detections on renders
    min_depression_rad: float = math.radians(0.5)
    max_ground_range_m: float = 120.0
    max_range_m: float = 150.0  # beyond this a detection is not placed at all
    border_margin_px: float = 1.0  # a box edge this close to the border counts as clipped
    size_rel_std: float = 0.15  # spread of real sizes around the class prior
    min_std_m: float = 0.3


@dataclass(frozen=True, slots=True)
class _Fix:
    contact: np.ndarray  # (x, y) on the map of the visible near point
    std_range_m: float
    method: LocateMethod


class Localizer:
    def __init__(self, camera: CameraModel, priors: dict[str, SizePrior] | None = None,
                 config: LocalizerConfig | None = None) -> None:
        self.camera = camera
        self.priors = priors_by_index(priors)
        self.config = config or LocalizerConfig()
        self.dropped = 0  # detections that could not be placed (counted, not hidden)

    def ground_point(self, u: float, v: float, pose: Pose2D) -> tuple[float, float] | None:
        """Where the ray through pixel (u, v) meets z = 0, or None if it points at or above the horizon."""
        hit = self._plane_hit(u, v, pose, 0.0)
        return None if hit is None else (float(hit[0]), float(hit[1]))

    def locate_all(self, detections: Iterable[Detection], pose: Pose2D,
                   yaw_hint_rad: float | None = None) -> list[LocatedObject]:
        out = []
        for det in detections:
            loc = self.locate(det, pose, yaw_hint_rad)
            if loc is None:
                self.dropped += 1
            else:
                out.append(loc)
        return out

    def locate(self, det: Detection, pose: Pose2D, yaw_hint_rad: float | None = None) -> LocatedObject | None:
        cam, cfg = self.camera, self.config
        prior = self.priors[det.top_class]
        yaw_hint = pose.heading_rad if yaw_hint_rad is None else yaw_hint_rad
        x1, y1, x2, y2 = det.box_xyxy
        if x2 <= x1 or y2 <= y1:
            return None
        u_mid = 0.5 * (x1 + x2)
        bottom_clipped = y2 >= cam.height_px - cfg.border_margin_px
        top_clipped = y1 <= cfg.border_margin_px
        fix = None
        if not bottom_clipped:
            fix = self._ground_fix(u_mid, y2, pose)
        elif not top_clipped:
            fix = self._top_edge_fix(u_mid, y1, pose, prior.height_m)
        if fix is None:
            fix = self._box_height_fix(u_mid, 0.5 * (y1 + y2), y2 - y1, pose, prior.height_m)
        if fix is None:
            return None
        cam_xy = cam.position_world(pose)[:2]
        ray = fix.contact - cam_xy
        r_contact = float(np.hypot(*ray))
        bearing = math.atan2(ray[1], ray[0]) if r_contact > 1e-9 else pose.heading_rad + cam.yaw_rad
        a = bearing - yaw_hint
        extent = prior.length_m * abs(math.cos(a)) + prior.width_m * abs(math.sin(a))
        rng = r_contact + 0.5 * extent
        if rng > cfg.max_range_m:
            return None
        e_r = np.array([math.cos(bearing), math.sin(bearing)])
        centre = cam_xy + rng * e_r
        # Range: the method's own error, the spread of real sizes, and the yaw hint being wrong
        # (the half extent ranges over [W/2, L/2]: a uniform spread has std (L - W) / (2 sqrt 12)).
        std_r = math.hypot(fix.std_range_m, cfg.size_rel_std * 0.5 * extent,
                           abs(prior.length_m - prior.width_m) / (2.0 * math.sqrt(12.0)))
        slant = math.hypot(rng, cam.height_m)
        std_t = math.hypot(slant * cfg.pixel_std_px / cam.fx_px, 0.25 * prior.width_m)
        std_r, std_t = max(std_r, cfg.min_std_m), max(std_t, cfg.min_std_m)
        e_t = np.array([-e_r[1], e_r[0]])
        cov = std_r ** 2 * np.outer(e_r, e_r) + std_t ** 2 * np.outer(e_t, e_t)
        return LocatedObject(x_m=float(centre[0]), y_m=float(centre[1]),
                             cov_xy_m2=(float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])),
                             class_conf=det.class_conf, top_class=det.top_class, range_m=rng,
                             bearing_rad=bearing, method=fix.method, yaw_hint_rad=yaw_hint, box_xyxy=det.box_xyxy)

    def _plane_hit(self, u: float, v: float, pose: Pose2D, z_m: float) -> np.ndarray | None:
        cam = self.camera
        d = cam.ray_world(u, v, pose.heading_rad)
        c = cam.position_world(pose)
        dz = z_m - c[2]
        if d[2] == 0.0 or dz / d[2] <= 0.0:
            return None
        return (c + (dz / d[2]) * d)[:2]

    def _ground_fix(self, u: float, v: float, pose: Pose2D) -> _Fix | None:
        cam, cfg = self.camera, self.config
        d = cam.ray_world(u, v, pose.heading_rad)
        depression = math.atan2(-d[2], math.hypot(d[0], d[1]))
        if depression < cfg.min_depression_rad:
            return None
        hit = self._plane_hit(u, v, pose, 0.0)
        if hit is None:
            return None
        r = float(np.hypot(*(hit - cam.position_world(pose)[:2])))
        if r > cfg.max_ground_range_m:
            return None
        h = cam.height_m
        std = (h * h + r * r) / h * cfg.pixel_std_px / cam.fy_px
        return _Fix(hit, std, LocateMethod.GROUND_RAY)

    def _top_edge_fix(self, u: float, v: float, pose: Pose2D, height_m: float) -> _Fix | None:
        cam, cfg = self.camera, self.config
        dh = abs(height_m - cam.height_m)
        if dh < 0.3:  # the top edge lies near the camera's own height: the plane is edge-on
            return None
        hit = self._plane_hit(u, v, pose, height_m)
        if hit is None:
            return None
        r = float(np.hypot(*(hit - cam.position_world(pose)[:2])))
        if r > cfg.max_ground_range_m:
            return None
        std = math.hypot((dh * dh + r * r) / dh * cfg.pixel_std_px / cam.fy_px, r / dh * cfg.size_rel_std * height_m)
        return _Fix(hit, std, LocateMethod.TOP_EDGE)

    def _box_height_fix(self, u: float, v: float, box_h_px: float, pose: Pose2D, height_m: float) -> _Fix | None:
        cam, cfg = self.camera, self.config
        if box_h_px < 1.0:
            return None
        depth = cam.fy_px * height_m / box_h_px
        p = cam.position_world(pose) + depth * cam.ray_world(u, v, pose.heading_rad)
        r = float(np.hypot(*(p[:2] - cam.position_world(pose)[:2])))
        rel = math.hypot(cfg.size_rel_std, math.sqrt(2.0) * cfg.pixel_std_px / box_h_px)
        return _Fix(p[:2], r * rel, LocateMethod.BOX_HEIGHT)
