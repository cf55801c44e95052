"""The node process's perception stage in a real-time run: it reads its CAV's shared-memory frame
channel, which the world process fills (hil_sim/sil/realtime/shm_payloads.py).

* `ShmSensorPerceiver`: the world's sensor-model detections, as they are.
* `ShmCameraPerceiver`: the rendered camera frame, through the vehicle's real perception stage
  (ONNX detector, ground-plane localization, tracker, conformal calibration), in this process.

Each cycle takes the newest frame; when none came since the last cycle the stage reports what it
reported then (a camera that skipped a frame), and a frame is never processed twice (the tracker
would count it twice). `metrics()` has frames read and skipped and how old frames were when used.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from firmware_py.perception.objects import PerceivedObject
from firmware_py.perception.shm_frames import ShmFrameReader
from firmware_py.sample_window import SampleWindow
from firmware_py.stages import CycleInputs
from hil_sim.sil.realtime.shm_payloads import (
    unpack_detections,
    unpack_header,
    unpack_image,
)


class _ShmPerceiver:
    def __init__(self, channel: str, address: int) -> None:
        self.reader = ShmFrameReader(channel)
        self.address = address
        self.objects: list[PerceivedObject] = []
        self.age = SampleWindow()
        self.stale_cycles = 0  # cycles with no new frame
        self.sim_t_s: float | None = None  # the world's simulated time of the frame in use

    def perceive(self, inputs: CycleInputs) -> list[PerceivedObject]:
        frame = self.reader.read_new()
        if frame is None:
            self.stale_cycles += 1
            return self.objects
        self.age.add(max(inputs.t_s - frame.t_s, 0.0))
        self.sim_t_s = float(unpack_header(frame.data)["sim_t_s"])
        self.objects = self._objects(frame.data, frame.t_s)
        return self.objects

    def _objects(self, data: bytes, t_s: float) -> list[PerceivedObject]:
        raise NotImplementedError

    def metrics(self) -> dict[str, Any]:
        return {**self.reader.stats(), "stale_cycles": self.stale_cycles,
                "frame_age_ms": self.age.summary_ms("p50", "p99", "max")}

    def close(self) -> None:
        self.reader.close()


class ShmSensorPerceiver(_ShmPerceiver):
    def _objects(self, data: bytes, t_s: float) -> list[PerceivedObject]:
        return unpack_detections(data, t_s, self.address)

    def metrics(self) -> dict[str, Any]:
        return {"kind": "sensor_model_shm", **super().metrics()}


class ShmCameraPerceiver(_ShmPerceiver):
    def __init__(self, channel: str, address: int, model: Path, scores: Path) -> None:
        from hil_sim.camera import Camera
        from hil_sim.sil.world_camera import camera_perception

        super().__init__(channel, address)
        camera = Camera()  # the same default camera the world renders with
        self.width_px, self.height_px = camera.intrinsics.width_px, camera.intrinsics.height_px
        self.pipeline = camera_perception(camera, model, scores)
        self.detector_ms = SampleWindow()

    def _objects(self, data: bytes, t_s: float) -> list[PerceivedObject]:
        from firmware_py.perception.camera_model import VehiclePose

        h = unpack_header(data)
        image = unpack_image(data, self.width_px, self.height_px)
        objects = self.pipeline.perceive(image, VehiclePose(float(h["x_m"]), float(h["y_m"]), float(h["heading_rad"])),
                                         t_s, self.address)
        timing = self.pipeline.last_timing
        if timing is not None:
            self.detector_ms.add(timing.detector_ms / 1e3)
        return objects

    def metrics(self) -> dict[str, Any]:
        return {"kind": "camera_shm", **super().metrics(), "detector_ms": self.detector_ms.summary_ms("p50", "p99", "max")}
