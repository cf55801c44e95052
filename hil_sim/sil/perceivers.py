"""Perceivers the SIL plugs into each node: they stand for the vehicle's own camera stage."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from firmware_py.perception.objects import PerceivedObject
from firmware_py.stages import CycleInputs
from hil_sim.opv2v_sensor import SensorModel
from hil_sim.sil.world_sensor import perceive_world
from hil_sim.world.types import RoadUser, UserKind
from hil_sim.world.world import World


class SensorPerceiver:
    """`--perception sensor`: the documented sensor model on the world's ground truth."""

    def __init__(self, world: World, address: int, seed: int, model: SensorModel | None = None,
                 record: Path | None = None) -> None:
        self.world, self.address = world, address
        self._record = open(record, "w") if record is not None else None  # what replay feeds back
        self.model = model or SensorModel(hfov_deg=100.0, seed=seed)
        self._cache: tuple[float, list[RoadUser]] | None = None
        self.detections = 0

    def _users(self) -> list[RoadUser]:
        if self._cache is None or self._cache[0] != self.world.t_s:
            self._cache = (self.world.t_s, self.world.road_users())
        return self._cache[1]

    def perceive(self, inputs: CycleInputs) -> list[PerceivedObject]:
        ego = inputs.ego
        me = RoadUser(self.address, "ego", UserKind.CAR, ego.x_m, ego.y_m, ego.heading_rad, 4.6, 1.9, 1.5,
                      ego.speed_mps, is_cav=True)
        users = [u for u in self._users() if u.id != self.address]
        out = perceive_world(me, users, self.world.occluders(), inputs.t_s, inputs.cycle, self.address, self.model)
        self.detections += len(out)
        if self._record is not None:
            self._record.write(json.dumps({"cycle": inputs.cycle, "objects": [dataclasses.astuple(o) for o in out]}) + "\n")
        return out

    def close(self) -> None:
        if self._record is not None:
            self._record.close()

    def metrics(self) -> dict[str, Any]:
        return {"kind": "sensor_model", "detections": self.detections}


class RecordedPerceiver:
    """Replay: what the node perceived in each cycle of the recorded run (perception-ADDR.jsonl)."""

    def __init__(self, path: Path) -> None:
        self.by_cycle: dict[int, list[PerceivedObject]] = {}
        with open(path) as f:
            for line in f:
                row = json.loads(line)
                self.by_cycle[row["cycle"]] = [PerceivedObject(*(tuple(v) if isinstance(v, list) else v for v in o))
                                               for o in row["objects"]]

    def perceive(self, inputs: CycleInputs) -> list[PerceivedObject]:
        return self.by_cycle.get(inputs.cycle, [])


class CameraPerceiver:
    """`--perception camera`: the CAV's front camera rendered from the world (hil_sim.camera), then
    the vehicle's real perception stage: ONNX detector, ground-plane localization, tracker and
    conformal calibration (firmware_py.perception.pipeline)."""

    def __init__(self, world: World, address: int, seed: int, model: Path, scores: Path) -> None:
        from hil_sim.camera import Camera, Renderer
        from hil_sim.sil.world_camera import camera_perception

        self.world, self.address, self.seed = world, address, seed
        self.renderer = Renderer(Camera(), noise_seed=seed * 1000 + address)
        self.pipeline = camera_perception(self.renderer.camera, model, scores)
        self.render_ms: list[float] = []
        self.frames = 0

    def perceive(self, inputs: CycleInputs) -> list[PerceivedObject]:
        import time

        import numpy as np

        from firmware_py.perception.camera_model import VehiclePose
        from hil_sim.sil.world_camera import render_cav

        ego = inputs.ego
        pose = VehiclePose(ego.x_m, ego.y_m, ego.heading_rad)
        t0 = time.perf_counter()  # render time is the simulator's cost, reported, never a core input
        frame = render_cav(self.renderer, self.world, self.address, pose,
                           rng=np.random.default_rng([self.seed, self.address, inputs.cycle]))
        self.render_ms.append((time.perf_counter() - t0) * 1e3)
        self.frames += 1
        return self.pipeline.perceive(frame.image, pose, inputs.t_s, self.address)

    def metrics(self) -> dict[str, Any]:
        timing = self.pipeline.last_timing
        return {"kind": "camera", "frames": self.frames,
                "render_ms_mean": sum(self.render_ms) / len(self.render_ms) if self.render_ms else None,
                "last_detector_ms": getattr(timing, "detector_ms", None)}
