"""The world side of perception in a real-time run: what it writes into each CAV's shared-memory
channel once per tick (the payloads: hil_sim/sil/realtime/shm_payloads.py).

* `SensorPublisher`: the sensor model (hil_sim/sil/world_sensor.py, the lock-step SensorPerceiver's
  model with the same seed) on the world's ground truth, from each CAV's true pose.
* `CameraPublisher`: each CAV's front camera rendered by hil_sim.camera (the lock-step
  CameraPerceiver's renderer, noise seed and props); the node runs the detector on it.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from firmware_py.perception.shm_frames import ShmFrameWriter
from hil_sim.opv2v_sensor import SensorModel
from hil_sim.sil.realtime.shm_payloads import (
    camera_slot_bytes,
    pack_detections,
    pack_image,
    sensor_slot_bytes,
)
from hil_sim.sil.world_sensor import perceive_world
from hil_sim.world.types import RoadUser, UserKind
from hil_sim.world.world import World


class SensorPublisher:
    def __init__(self, world: World, seed: int, cavs: tuple[int, ...]) -> None:
        self.world, self.cavs = world, cavs
        self.model = SensorModel(hfov_deg=100.0, seed=seed)
        self.detections = 0

    @staticmethod
    def slot_bytes() -> int:
        return sensor_slot_bytes()

    def publish(self, writers: dict[int, ShmFrameWriter], cycle: int, t_s: float) -> None:
        w = self.world
        users = w.road_users()
        for address in self.cavs:  # a finished CAV still sees, as in lock-step (SensorPerceiver)
            s = w.ego_state(address)
            me = RoadUser(address, "ego", UserKind.CAR, s.x_m, s.y_m, s.heading_rad, 4.6, 1.9, 1.5, s.speed_mps,
                          is_cav=True)
            seen = perceive_world(me, [u for u in users if u.id != address], w.occluders(), t_s, cycle, address,
                                  self.model)
            self.detections += len(seen)
            writers[address].write(pack_detections(w.t_s, (s.x_m, s.y_m, s.heading_rad), seen), t_s)

    def metrics(self) -> dict[str, Any]:
        return {"kind": "sensor_model", "detections": self.detections}


class CameraPublisher:
    def __init__(self, world: World, seed: int, cavs: tuple[int, ...]) -> None:
        from hil_sim.camera import Camera, Renderer

        self.world, self.cavs, self.seed = world, cavs, seed
        self.renderers = {a: Renderer(Camera(), noise_seed=seed * 1000 + a) for a in cavs}
        self.render_s: list[float] = []

    @staticmethod
    def slot_bytes() -> int:
        from hil_sim.camera import Camera

        k = Camera().intrinsics
        return camera_slot_bytes(k.width_px, k.height_px)

    def publish(self, writers: dict[int, ShmFrameWriter], cycle: int, t_s: float) -> None:
        from firmware_py.perception.camera_model import VehiclePose
        from hil_sim.sil.world_camera import render_cav

        w = self.world
        for address in self.cavs:
            s = w.ego_state(address)
            t0 = time.perf_counter()
            frame = render_cav(self.renderers[address], w, address, VehiclePose(s.x_m, s.y_m, s.heading_rad),
                               rng=np.random.default_rng([self.seed, address, cycle]))
            self.render_s.append(time.perf_counter() - t0)
            writers[address].write(pack_image(w.t_s, (s.x_m, s.y_m, s.heading_rad), frame.image), t_s)

    def metrics(self) -> dict[str, Any]:
        r = sorted(self.render_s)
        return {"kind": "camera", "frames": len(r), "render_ms_p50": r[len(r) // 2] * 1e3 if r else None,
                "render_ms_max": r[-1] * 1e3 if r else None}


def make_publisher(perception: str, world: World, seed: int, cavs: tuple[int, ...]) -> SensorPublisher | CameraPublisher:
    if perception == "camera":
        return CameraPublisher(world, seed, cavs)
    if perception == "sensor":
        return SensorPublisher(world, seed, cavs)
    raise ValueError(f"unknown perception mode {perception!r}; choose sensor or camera")


def slot_bytes(perception: str) -> int:
    return CameraPublisher.slot_bytes() if perception == "camera" else SensorPublisher.slot_bytes()
