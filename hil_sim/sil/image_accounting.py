"""What sharing camera frames would cost (the `images` method): render a CAV's front camera from
the world and JPEG-encode it with OpenCV, as a helper would before sending it."""

from __future__ import annotations

import cv2

from firmware_py.perception.camera_model import VehiclePose
from hil_sim.camera import Camera, Renderer
from hil_sim.sil.world_camera import render_cav
from hil_sim.world.world import World


class ImageAccountant:
    def __init__(self, world: World, jpeg_quality: int = 80) -> None:
        self.world = world
        self.renderer = Renderer(Camera())
        self.quality = jpeg_quality
        self.frames = 0

    def jpeg_bytes(self, cav_id: int) -> int:
        state = self.world.ego_state(cav_id)
        frame = render_cav(self.renderer, self.world, cav_id, VehiclePose(state.x_m, state.y_m, state.heading_rad))
        ok, data = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        self.frames += 1
        return len(data) if ok else 0
