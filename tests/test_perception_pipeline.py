"""Camera perception end to end: ONNX detector -> localization -> tracker -> calibrated objects."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from test_perception_localize import ahead, detection_of_box
from test_perception_onnx_builder import write_model_dir

from firmware_py.perception.camera_model import CameraModel, VehiclePose
from firmware_py.perception.conformal import CalibrationError, ConformalCalibrator, refit
from firmware_py.perception.detector import Detection, OnnxDetector
from firmware_py.perception.objects import PerceivedObject
from firmware_py.perception.pipeline import CameraPerception
from firmware_py.perception.tracker import Tracker

CAM = CameraModel()
CAR_SIZE = (4.5, 1.8, 1.5)


def calibrator(model_sha256=None):
    pairs = [((1.0 - s, s, 0.0, 0.0), 0) for s in np.linspace(0.0, 0.6, 61)]
    return ConformalCalibrator(refit(pairs, model="det.onnx", created="2026-01-01", model_sha256=model_sha256))


def test_onnx_model_to_perceived_objects(tmp_path):
    pose = VehiclePose(10.0, 20.0, math.radians(15.0))
    centre = ahead(pose, CAM.forward_m + 20.0)  # straight ahead: the size prior places it exactly
    det = detection_of_box(CAM, pose, centre, CAR_SIZE, pose.heading_rad)
    x1, y1, x2, y2 = (v / 2.0 for v in det.box_xyxy)  # 800 x 600 into a 300 x 400 input: scale 0.5
    conf = [0.5, 0.45, 0.02, 0.01]  # runner-up 0.45: c* = 0.55, above 5 of the 61 scores
    anchors = [[(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1, *conf],
               [(x1 + x2) / 2 + 0.5, (y1 + y2) / 2, x2 - x1, y2 - y1, 0.4, 0.1, 0.0, 0.0]]  # duplicate
    detector = OnnxDetector(write_model_dir(tmp_path, np.asarray(anchors, np.float32).T[None], (300, 400)))
    cal = calibrator(detector.model_sha256)
    perception = CameraPerception(detector, CAM, cal, Tracker())
    img = np.zeros((600, 800, 3), np.uint8)
    assert perception.perceive(img, pose, 0.0, source=0x12) == []  # first sighting: tentative
    # 20 m off its positions have about 1.2 m of modelled error: it is reported once its speed settles
    k, objs = 1, perception.perceive(img, pose, 0.1, source=0x12)
    while not objs and k < 10:
        k += 1
        objs = perception.perceive(img, pose, 0.1 * k, source=0x12)
    (obj,) = objs
    assert 2 < k < 10 and perception.tracker.snapshots()[0].settled
    assert isinstance(obj, PerceivedObject)
    assert obj.object_id == 1 and obj.source == 0x12 and obj.t_observed_s == 0.1 * k and obj.top_class == 0
    assert math.dist(obj.xy_m, centre) < 0.05
    assert obj.class_conf == pytest.approx(conf, abs=1e-6)
    assert obj.u_p == cal.uncertainty(obj.class_conf) == pytest.approx(5 / 61)
    assert obj.speed_mps == pytest.approx(0.0, abs=0.05)
    timing = perception.last_timing
    assert timing is not None and timing.detections == 1 and timing.objects == 1
    assert timing.detector_ms > 0.0 and timing.localize_track_ms > 0.0


class ProjectingDetector:
    """A perfect detector: projects the ground-truth car into the current frame."""

    def __init__(self):
        self.pose = VehiclePose(0, 0, 0)
        self.car_xy = (0.0, 0.0)

    def detect(self, image_bgr):
        return [detection_of_box(CAM, self.pose, self.car_xy, CAR_SIZE, 0.0)]


def test_moving_ego_and_target_speed_and_heading():
    det = ProjectingDetector()
    perception = CameraPerception(det, CAM, calibrator(), Tracker())
    img = np.zeros((600, 800, 3), np.uint8)
    for k in range(12):
        t = 100.0 + 0.1 * k
        det.pose = VehiclePose(5.0 * 0.1 * k, -1.0, 0.0)  # ego east at 5 m/s
        det.car_xy = (25.0 + 12.0 * 0.1 * k, 2.5)  # car east at 12 m/s, one lane to the left
        objs = perception.perceive(img, det.pose, t, source=1)
    (obj,) = objs
    assert obj.speed_mps == pytest.approx(12.0, rel=0.05)
    assert abs(obj.yaw_rad) < math.radians(3.0)
    assert math.dist(obj.xy_m, det.car_xy) < 0.5


def test_image_size_must_match_the_camera_model():
    perception = CameraPerception(ProjectingDetector(), CAM, calibrator(), Tracker())
    with pytest.raises(ValueError, match="800x600"):
        perception.perceive(np.zeros((480, 640, 3), np.uint8), VehiclePose(0, 0, 0), 0.0, 1)


def test_calibration_for_another_model_is_refused_at_start(tmp_path):
    detector = OnnxDetector(write_model_dir(tmp_path, np.zeros((1, 8, 4), np.float32), (64, 64)))
    with pytest.raises(CalibrationError, match="refit"):
        CameraPerception(detector, CAM, calibrator("0" * 64), Tracker())


def test_detections_without_a_ground_point_are_counted():
    class SkyDetector:
        def detect(self, image_bgr):
            return [Detection((100.0, 10.0, 100.0, 50.0), (0.9, 0.0, 0.0, 0.0), 0, 0.9)]  # zero width

    perception = CameraPerception(SkyDetector(), CAM, calibrator(), Tracker())
    perception.perceive(np.zeros((600, 800, 3), np.uint8), VehiclePose(0, 0, 0), 0.0, 1)
    assert perception.localizer.dropped == 1 and perception.last_timing.located == 0


def test_perception_imports_no_simulator():
    code = ("import sys, firmware_py.perception.pipeline, firmware_py.perception.refit, "
            "firmware_py.perception.reliability, firmware_py.perception.matching; "
            "bad = [m for m in sys.modules if m.split('.')[0] == 'hil_sim']; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_bench_reports_stage_times(tmp_path):
    from firmware_py.perception.bench import run

    meta = write_model_dir(tmp_path, np.zeros((1, 8, 16), np.float32), (64, 64))
    res = run(quick=True, model=meta)
    assert res["detector"]["total"]["frames"] == 30 and res["detector"]["threads"] == 1
    assert res["localize_track"]["p50_ms"] > 0.0
    assert "skipped" in run(quick=True, model=tmp_path / "missing.json")["detector"]
