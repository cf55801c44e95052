"""A CAV's front camera on the world, shared by every SIL path that renders one: lock-step camera
perception, the real-time world process, and the `images` method's JPEG accounting. Also the
vehicle's perception stage for the default camera, as both SIL modes build it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from firmware_py.perception.camera_model import CameraModel, VehiclePose
from firmware_py.perception.pipeline import CameraPerception
from hil_sim.camera import Camera, Frame, Kind, Prop, Renderer
from hil_sim.camera import RoadUser as DrawnUser
from hil_sim.world.world import World


def render_cav(renderer: Renderer, world: World, cav_id: int, pose: VehiclePose,
               rng: np.random.Generator | None = None) -> Frame:
    """The frame the CAV's camera sees from `pose`: every road user but itself, buildings as props."""
    users = [DrawnUser(u.id, str(u.kind), u.x_m, u.y_m, u.yaw_rad, u.length_m, u.width_m, u.height_m)
             for u in world.road_users() if u.id != cav_id]
    props = [Prop(Kind.BUILDING, b.x_m, b.y_m, b.yaw_rad, b.length_m, b.width_m, b.height_m)
             for b in world.occluders()]
    return renderer.render(pose, users, props=props, rng=rng)


def camera_perception(camera: Camera, model: Path, scores: Path) -> CameraPerception:
    """The vehicle's perception stage (ONNX detector, localization, tracker, conformal u_p) for `camera`."""
    from firmware_py.perception.conformal import ConformalCalibrator
    from firmware_py.perception.detector import OnnxDetector
    from firmware_py.perception.tracker import Tracker

    model_cam = CameraModel.from_intrinsics_mount(camera.intrinsics, camera.mount)
    return CameraPerception(OnnxDetector(model), model_cam, ConformalCalibrator.from_file(scores), Tracker())
