"""Camera perception, one call per frame: detect, localize, track, calibrate.

`CameraPerception.perceive(image_bgr, ego_pose, t_s, source)` returns the tracks the tracker
reports (confirmed, and settled: their speed is known to `report_max_speed_std_mps`) as
`PerceivedObject`s. u_p is the calibrator's uncertainty of each track's reported class vector (the
smoothed one, so that u_p always describes the top-1 class the object carries; a tracker with
`class_ema_alpha=1.0` reports the latest detection's vector, which is what the calibration scores
were fitted on). Time is data: `t_s` drives the tracker; compute time is measured with a
`ComputeTimer` (perf_counter by default) and exposed as `last_timing`, never used for decisions.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from firmware_py.clock import ComputeTimer

from .camera_model import CameraModel, Pose2D
from .detector import Detection, Detector
from .localize import Localizer, LocalizerConfig, LocatedObject
from .objects import PerceivedObject
from .size_prior import SizePrior
from .tracker import Tracker, to_perceived


class Calibrator(Protocol):
    def uncertainty(self, class_conf: tuple[float, ...]) -> float: ...


@dataclass(frozen=True, slots=True)
class PerceptionTiming:
    detector_ms: float  # letterbox + inference + decode + NMS
    localize_track_ms: float  # localization + tracking + calibration
    detections: int
    located: int
    objects: int

    @property
    def total_ms(self) -> float:
        return self.detector_ms + self.localize_track_ms


@dataclass(frozen=True, slots=True)
class PerceptionFrame:
    """Everything one frame produced, for logs, benchmarks and ground-truth evaluation."""

    detections: tuple[Detection, ...]
    located: tuple[LocatedObject, ...]
    objects: tuple[PerceivedObject, ...]
    timing: PerceptionTiming


class CameraPerception:
    def __init__(self, detector: Detector, camera_model: CameraModel, calibrator: Calibrator, tracker: Tracker,
                 priors: dict[str, SizePrior] | None = None, localizer_config: LocalizerConfig | None = None,
                 timer: ComputeTimer = time.perf_counter) -> None:
        self.detector = detector
        self.camera_model = camera_model
        self.calibrator = calibrator
        self.tracker = tracker
        self.priors = priors
        self.localizer = Localizer(camera_model, priors, localizer_config)
        self._timer = timer
        self.last_frame: PerceptionFrame | None = None
        check = getattr(calibrator, "check_model", None)
        sha = getattr(detector, "model_sha256", None)
        if check is not None and sha is not None:
            check(sha, str(getattr(getattr(detector, "meta", None), "model_path", "the detector's model")))

    @property
    def last_timing(self) -> PerceptionTiming | None:
        return None if self.last_frame is None else self.last_frame.timing

    def perceive(self, image_bgr: np.ndarray, ego_pose: Pose2D, t_s: float, source: int) -> list[PerceivedObject]:
        return list(self.perceive_frame(image_bgr, ego_pose, t_s, source).objects)

    def perceive_frame(self, image_bgr: np.ndarray, ego_pose: Pose2D, t_s: float, source: int) -> PerceptionFrame:
        h, w = image_bgr.shape[:2]
        cam = self.camera_model
        if (w, h) != (cam.width_px, cam.height_px):
            raise ValueError(f"image is {w}x{h}, the camera model says {cam.width_px}x{cam.height_px}")
        t0 = self._timer()
        detections = self.detector.detect(image_bgr)
        t1 = self._timer()
        located = self.localizer.locate_all(detections, ego_pose)
        tracks = self.tracker.update(located, t_s)
        objects = tuple(to_perceived(s, self.calibrator.uncertainty(s.class_conf), source, self.priors)
                        for s in tracks)
        t2 = self._timer()
        timing = PerceptionTiming(detector_ms=(t1 - t0) * 1e3, localize_track_ms=(t2 - t1) * 1e3,
                                  detections=len(detections), located=len(located), objects=len(objects))
        self.last_frame = PerceptionFrame(tuple(detections), tuple(located), objects, timing)
        return self.last_frame
