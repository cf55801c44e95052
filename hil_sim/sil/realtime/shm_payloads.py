"""What the world puts in each CAV's shared-memory frame channel (firmware_py.perception.shm_frames).

Every payload starts with a 32-byte header of float64s: the world's simulated time, and the CAV's
pose when the world produced the frame (x, y, heading; the camera's pose for a rendered frame).

* sensor mode: then a fixed-size record array, `MAX_OBJECTS` rows of `RECORD` (unused rows are
  not sent: the frame's length says how many there are), one row per detection of the world's
  sensor model (hil_sim/sil/world_sensor.py);
* camera mode: then the BGR image, height x width x 3 uint8, as the renderer drew it.

The frame's own timestamp (`Frame.t_s`) is the world's `time.monotonic()` at publication, the time
base the node's clock shares; detections carry it as their `t_observed_s`.
"""

from __future__ import annotations

import numpy as np

from firmware_py.can.messages import CLASSES
from firmware_py.perception.objects import PerceivedObject

HEADER = np.dtype([("sim_t_s", "<f8"), ("x_m", "<f8"), ("y_m", "<f8"), ("heading_rad", "<f8")])
RECORD = np.dtype([("object_id", "<u4"), ("class_conf", "<f4", (len(CLASSES),)), ("u_p", "<f4"), ("x_m", "<f8"),
                   ("y_m", "<f8"), ("length_m", "<f4"), ("width_m", "<f4"), ("yaw_rad", "<f4"), ("speed_mps", "<f4")])
MAX_OBJECTS = 128


def sensor_slot_bytes() -> int:
    return HEADER.itemsize + MAX_OBJECTS * RECORD.itemsize


def camera_slot_bytes(width_px: int, height_px: int) -> int:
    return HEADER.itemsize + width_px * height_px * 3


def _header(sim_t_s: float, x_m: float, y_m: float, heading_rad: float) -> bytes:
    return np.array([(sim_t_s, x_m, y_m, heading_rad)], dtype=HEADER).tobytes()


def pack_detections(sim_t_s: float, pose: tuple[float, float, float], objects: list[PerceivedObject]) -> bytes:
    """The nearest MAX_OBJECTS detections (a sensor model rarely sees that many)."""
    if len(objects) > MAX_OBJECTS:
        objects = sorted(objects, key=lambda o: (o.x_m - pose[0]) ** 2 + (o.y_m - pose[1]) ** 2)[:MAX_OBJECTS]
    rows = np.zeros(len(objects), dtype=RECORD)
    for i, o in enumerate(objects):
        rows[i] = (o.object_id, o.class_conf, o.u_p, o.x_m, o.y_m, o.length_m, o.width_m, o.yaw_rad, o.speed_mps)
    return _header(sim_t_s, *pose) + rows.tobytes()


def unpack_header(data: bytes) -> np.void:
    if len(data) < HEADER.itemsize:
        raise ValueError(f"a perception frame needs at least {HEADER.itemsize} bytes, got {len(data)}")
    return np.frombuffer(data, dtype=HEADER, count=1)[0]


def unpack_detections(data: bytes, t_observed_s: float, source: int) -> list[PerceivedObject]:
    body = len(data) - HEADER.itemsize
    if body % RECORD.itemsize:
        raise ValueError(f"a sensor frame body of {body} bytes is not a whole number of {RECORD.itemsize}-byte records")
    rows = np.frombuffer(data, dtype=RECORD, offset=HEADER.itemsize)
    return [PerceivedObject(object_id=int(r["object_id"]), class_conf=tuple(float(c) for c in r["class_conf"]),  # type: ignore[arg-type]
                            u_p=min(max(float(r["u_p"]), 0.0), 1.0), x_m=float(r["x_m"]), y_m=float(r["y_m"]),
                            length_m=float(r["length_m"]), width_m=float(r["width_m"]), yaw_rad=float(r["yaw_rad"]),
                            speed_mps=float(r["speed_mps"]), t_observed_s=t_observed_s, source=source) for r in rows]


def pack_image(sim_t_s: float, pose: tuple[float, float, float], image_bgr: np.ndarray) -> bytes:
    return _header(sim_t_s, *pose) + np.ascontiguousarray(image_bgr, dtype=np.uint8).tobytes()


def unpack_image(data: bytes, width_px: int, height_px: int) -> np.ndarray:
    need = HEADER.itemsize + width_px * height_px * 3
    if len(data) != need:
        raise ValueError(f"a {width_px}x{height_px} camera frame is {need} bytes with its header, got {len(data)}")
    return np.frombuffer(data, dtype=np.uint8, offset=HEADER.itemsize).reshape(height_px, width_px, 3)
