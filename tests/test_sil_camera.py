"""`--perception camera` in the lock-step SIL: each CAV's frame is rendered from the world and run
through the committed ONNX detector, tracker and calibration, and the `images` method accounts JPEGs."""

from __future__ import annotations

import json

from hil_sim.sil.runner import SimOptions, run_sim


def test_a_short_camera_run_perceives_through_the_detector_and_accounts_images(tmp_path):
    m = run_sim("hw_merge", "images", 2, tmp_path, SimOptions(planner="rules", perception="camera"), max_cycles=15)
    text = json.dumps(m["details"])
    assert '"kind": "camera"' in text and '"frames": 15' in text  # every cycle rendered and detected
    assert (tmp_path / "bus.log").stat().st_size > 0
    assert m["total_bandwidth_kb"] > 0
