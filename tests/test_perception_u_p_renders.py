"""u_p on real renders through the committed detector and the committed calibration scores: it rises
as a car is hidden by a nearer one, and as it stands farther off (the issue's Tests list).

A controlled scene: a car straight ahead on an empty straight road, rendered with several looks
(seeds); for occlusion, a nearer car at half the distance slides in from the side. u_p is that of the
detection matched to the car (IoU >= 0.5); the means over the seeds are compared. Not for every
class: for a pedestrian, u_p falls with distance (the runner-up score falls with the top one, and the
paper's u_p reads only the runner-up); that is pinned below as an expected failure, so that a
change shows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from firmware_py.perception.conformal import ConformalCalibrator
from firmware_py.perception.detector import OnnxDetector
from firmware_py.perception.matching import GroundTruthBox, match
from hil_sim.camera import Look, Pose2D, Renderer, RoadUser
from hil_sim.camera.scenes import straight_road

REPO = Path(__file__).resolve().parents[1]
SEEDS = range(6)
DIMS = {"car": (4.5, 1.85, 1.5), "pedestrian": (0.4, 0.55, 1.75)}


@pytest.fixture(scope="module")
def stage():
    det = OnnxDetector(REPO / "models" / "detector" / "uncap_yolo.json")
    cal = ConformalCalibrator.from_file(REPO / "models" / "calibration" / "scores.json")
    cal.check_model(det.model_sha256, "uncap_yolo.onnx")
    return det, cal, Renderer(), straight_road(-30.0, 1.75, 0.0, 250.0, lanes_fwd=2, lanes_back=2)


def _u_p(stage, cls: str, dist_m: float, occluder_left_m: float | None, seed: int) -> tuple[float, float | None]:
    """(visible fraction, u_p of the matched detection or None if missed) of the target."""
    det, cal, renderer, ground = stage
    rng = np.random.default_rng(seed)
    users = [RoadUser(1, cls, dist_m, 0.0, 0.0, *DIMS[cls], colour_seed=seed)]
    if occluder_left_m is not None:
        users.append(RoadUser(2, "car", 0.5 * dist_m, occluder_left_m, 0.0, *DIMS["car"], colour_seed=seed + 7))
    frame = renderer.render(Pose2D(0.0, 0.0, 0.0), users, Look.sample(rng), ground=ground, rng=rng)
    truth = next(o for o in frame.objects if o.object_id == 1)
    hits = [m for m in match(det.detect(frame.image), [GroundTruthBox.from_truth(o) for o in frame.objects])
            if m.truth.object_id == 1]
    return truth.visible_fraction, (cal.uncertainty(hits[0].detection.class_conf) if hits else None)


def _mean_u_p(stage, cls, dist_m, occluder_left_m):
    rows = [_u_p(stage, cls, dist_m, occluder_left_m, s) for s in SEEDS]
    us = [u for _, u in rows if u is not None]
    assert len(us) >= len(rows) - 1, f"{cls} at {dist_m} m missed in {len(rows) - len(us)} of {len(rows)} looks"
    return float(np.mean([v for v, _ in rows])), float(np.mean(us))


def test_u_p_rises_as_a_nearer_car_hides_the_car(stage):
    levels = [_mean_u_p(stage, "car", 12.0, left) for left in (None, 1.5, 1.0)]  # visible about 1.0, 0.9, 0.65
    vis = [v for v, _ in levels]
    us = [u for _, u in levels]
    assert vis[0] > 0.95 and 0.8 < vis[1] < 0.97 and 0.5 < vis[2] < 0.8, vis
    assert us[0] < us[1] < us[2], us
    assert us[2] > 3 * us[0]
    assert all(0.0 <= u <= 1.0 for u in us)


def test_u_p_rises_with_distance(stage):
    us = [_mean_u_p(stage, "car", d, None)[1] for d in (8.0, 25.0, 35.0)]
    assert us[0] < us[1] < us[2], us


@pytest.mark.xfail(strict=True, reason="u_p reads only the runner-up score, which falls with the pedestrian's top score")
def test_u_p_rises_with_distance_for_a_pedestrian(stage):
    us = [_mean_u_p(stage, "pedestrian", d, None)[1] for d in (8.0, 15.0)]
    assert us[0] < us[1], us
