"""Position, speed and heading error of the camera stage against ground truth, by range and track age.

    .venv/bin/python -m models.detector.localization_error [--scenes 40] [--seconds 3] [--seed 0]
        [--variant NAME:key=value,...] [--out models/detector/localization_error.json]

Renders moving sequences with hil_sim.camera (scene i from `default_rng([8000 + seed, i])`, apart
from every other split: training 1000, calibration 5000/6000/7000, held-out 9000): a random street
scene in which every road user moves at constant velocity along its yaw (cars 0-30 m/s, trucks
0-25, cyclists 1-6, pedestrians 0-1.8; a quarter of the vehicles stand) and the camera's vehicle
drives on at 0-30 m/s (highway speeds: the SIL's helpers drive at 26-30), at 10 Hz. Each frame
runs the runtime's stage: the committed ONNX detector, the Localizer (with the frame's camera
model) and a Tracker per variant, then `to_perceived`, as
`firmware_py.perception.pipeline.CameraPerception` does. The detections are computed once per
frame and fed to every variant, so the variants see the same frames. A variant is
`NAME:key=value,...` over the fields of TrackerConfig and LocalizerConfig (`default:` = the
runtime's defaults).

Compared with the truth:
* detections: every detection matched to a ground-truth box (IoU >= 0.5) placed by the Localizer
  (its default configuration): position error of the estimated centre, by range, and the median of
  its squared Mahalanobis distance under the Localizer's covariance (1.39 if that covariance fits);
* objects reported in a frame (tracks with a hit in that frame, coasting ones left out): matched to
  the road users that reach into the frame, one to one (`linear_sum_assignment` on distance, a pair
  kept within max(4 m, 0.3 x range)); position error, speed error (reported speed along the
  reported heading minus the true speed; its median is the bias), velocity error (vector), heading
  error (road users moving at >= 2 m/s only; a negative reported speed turns the heading by pi, as
  the wire does), by range and by the track's age (frames since it was first reported: 1-5 against
  6 and more); reported tracks that match no road user are counted as false;
* the delay of the first report: frames from the first frame in which a road user is detected to
  the first frame in which a reported track matches it; and how many of the road users detected
  at all are ever reported, by their range when first detected.

Range: horizontal distance from the camera to the road user's true centre.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from firmware_py.perception.camera_model import CameraModel, VehiclePose
from firmware_py.perception.conformal import ConformalCalibrator
from firmware_py.perception.detector import OnnxDetector
from firmware_py.perception.localize import Localizer, LocalizerConfig
from firmware_py.perception.matching import GroundTruthBox, match
from firmware_py.perception.tracker import Tracker, TrackerConfig, to_perceived
from hil_sim.camera import Camera, Renderer, RoadUser
from hil_sim.camera.geometry import Pose2D
from hil_sim.camera.scenes import random_scene

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
RANGE_EDGES = [0.0, 10.0, 20.0, 40.0, 70.0, 1e9]
AGE_GROUPS = {"first 5 frames": (1, 5), "6+ frames": (6, 10 ** 9)}
AGE_EDGES = [1, 2, 3, 4, 5, 6, 11, 21, 10 ** 9]
SPEEDS = {"car": (0.0, 30.0), "truck": (0.0, 25.0), "pedestrian": (0.0, 1.8), "cyclist": (1.0, 6.0)}
MOVING_MPS = 2.0


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclasses.dataclass(frozen=True)
class Variant:
    tracker: TrackerConfig = dataclasses.field(default_factory=TrackerConfig)
    localizer: LocalizerConfig = dataclasses.field(default_factory=LocalizerConfig)


def _parse_variant(text: str) -> tuple[str, Variant]:
    """NAME:key=value,... with keys of TrackerConfig or LocalizerConfig ("none" for None)."""
    name, _, kvs = text.partition(":")
    tf = {f.name for f in dataclasses.fields(TrackerConfig)}
    lf = {f.name for f in dataclasses.fields(LocalizerConfig)}
    tv: dict[str, Any] = {}
    lv: dict[str, Any] = {}
    for kv in filter(None, kvs.split(",")):
        key, _, val = kv.partition("=")
        if key not in tf | lf:
            raise SystemExit(f"--variant {text!r}: neither TrackerConfig nor LocalizerConfig has a field {key!r}")
        value = None if val == "none" else (int(val) if key in ("confirm_hits", "report_after_hits") else float(val))
        (tv if key in tf else lv)[key] = value
    return name, Variant(TrackerConfig(**tv), LocalizerConfig(**lv))


def _scene_speeds(scene: Any, rng: np.random.Generator) -> dict[int, float]:
    out = {}
    for u in scene.road_users:
        lo, hi = SPEEDS[u.class_name]
        stands = u.class_name in ("car", "truck") and rng.random() < 0.25
        out[u.object_id] = 0.0 if stands else float(rng.uniform(lo, hi))
    return out


def _moved(u: RoadUser, speed: float, t: float) -> RoadUser:
    return u._replace(x_m=u.x_m + speed * math.cos(u.yaw_rad) * t, y_m=u.y_m + speed * math.sin(u.yaw_rad) * t)


def run(detector: OnnxDetector, calibrator: ConformalCalibrator, variants: dict[str, Variant],
        n_scenes: int, seconds: float, seed: int, hz: float = 10.0) -> dict[str, Any]:
    renderer = Renderer(Camera(), noise_seed=8000 + seed)
    k_intr = renderer.camera.intrinsics
    det_rows: list[dict[str, float]] = []
    trk_rows: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
    false_tracks: dict[str, list[float]] = {v: [] for v in variants}
    delays: dict[str, list[int]] = {v: [] for v in variants}
    never: dict[str, int] = {v: 0 for v in variants}
    seen_range: dict[str, list[tuple[float, bool]]] = {v: [] for v in variants}  # (range at first detection, reported)
    frames = 0
    n_frames = round(seconds * hz) + 1
    for i in range(n_scenes):
        rng = np.random.default_rng([8000 + seed, i])
        scene = random_scene(rng)
        speeds = _scene_speeds(scene, rng)
        ego_speed = float(rng.uniform(0.0, 30.0))
        cam = CameraModel.from_intrinsics_mount(k_intr, scene.mount)
        loc = Localizer(cam)
        locs = {v: Localizer(cam, config=cfg.localizer) for v, cfg in variants.items()}
        trackers = {v: Tracker(cfg.tracker) for v, cfg in variants.items()}
        first_report: dict[str, dict[int, int]] = {v: {} for v in variants}  # track id -> first frame reported
        first_seen_truth: dict[int, int] = {}
        first_seen_range: dict[int, float] = {}
        first_matched: dict[str, dict[int, int]] = {v: {} for v in variants}
        h = scene.ego.heading_rad
        for f in range(n_frames):
            t = f / hz
            ego = Pose2D(scene.ego.x_m + ego_speed * math.cos(h) * t, scene.ego.y_m + ego_speed * math.sin(h) * t, h)
            users = {u.object_id: _moved(u, speeds[u.object_id], t) for u in scene.road_users}
            frame = renderer.render(ego, list(users.values()), scene.look, scene.props, scene.ground, rng, scene.mount)
            frames += 1
            pose = VehiclePose(ego.x_m, ego.y_m, h)
            cx, cy = cam.position_world(pose)[:2]
            detections = detector.detect(frame.image)
            for m in match(detections, [GroundTruthBox.from_truth(o) for o in frame.objects]):
                u = users[m.truth.object_id]
                first_seen_truth.setdefault(u.object_id, f)
                first_seen_range.setdefault(u.object_id, math.hypot(u.x_m - cx, u.y_m - cy))
                placed = loc.locate(m.detection, pose)
                if placed is not None:
                    e = np.array([placed.x_m - u.x_m, placed.y_m - u.y_m])
                    det_rows.append({"range_m": math.hypot(u.x_m - cx, u.y_m - cy), "pos_error_m": float(np.hypot(*e)),
                                     "nees": float(e @ np.linalg.solve(placed.cov_matrix(), e))})
            in_frame = [users[o.object_id] for o in frame.objects]
            for v, tracker in trackers.items():
                objs = [to_perceived(s, calibrator.uncertainty(s.class_conf), 1)
                        for s in tracker.update(locs[v].locate_all(detections, pose), t)]
                objs = [o for o in objs if abs(o.t_observed_s - t) < 1e-9]  # seen in this frame
                for o in objs:
                    first_report[v].setdefault(o.object_id, f)
                pairs = _associate(objs, in_frame, cx, cy)
                matched_objs = set()
                for oi, ui in pairs:
                    o, u = objs[oi], in_frame[ui]
                    matched_objs.add(oi)
                    first_matched[v].setdefault(u.object_id, f)
                    trk_rows[v].append(_errors(o, u, speeds[u.object_id], cx, cy,
                                               age=f - first_report[v][o.object_id] + 1))
                false_tracks[v].extend(math.hypot(o.x_m - cx, o.y_m - cy)
                                       for j, o in enumerate(objs) if j not in matched_objs)
        for v in variants:
            for uid, f0 in first_seen_truth.items():
                seen_range[v].append((first_seen_range[uid], uid in first_matched[v]))
                if uid in first_matched[v]:
                    delays[v].append(max(first_matched[v][uid] - f0, 0))
                else:
                    never[v] += 1
    out: dict[str, Any] = {"frames": frames, "scenes": n_scenes, "seconds_per_scene": seconds, "hz": hz,
                           "scene_seed": 8000 + seed, "moving_threshold_mps": MOVING_MPS,
                           "detections_by_range": _binned(det_rows, "range_m", RANGE_EDGES), "variants": {}}
    for v, cfg in variants.items():
        rows = trk_rows[v]
        by_range_age = []
        for label, (lo, hi) in AGE_GROUPS.items():
            for r in _binned([r for r in rows if lo <= r["age"] <= hi], "range_m", RANGE_EDGES):
                by_range_age.append({"age": label, **r})
        d = np.asarray(delays[v], dtype=float)
        out["variants"][v] = {
            "tracker": dataclasses.asdict(cfg.tracker), "localizer": dataclasses.asdict(cfg.localizer),
            "matched_reports": len(rows),
            "false_reports": len(false_tracks[v]),
            "by_range": _binned(rows, "range_m", RANGE_EDGES),
            "by_range_and_age": by_range_age,
            "by_age": _binned(rows, "age", AGE_EDGES),
            "first_report_delay_frames": {
                "road_users_detected": int(d.size + never[v]), "never_reported": never[v],
                "median": None if not d.size else float(np.median(d)),
                "p90": None if not d.size else float(np.percentile(d, 90)),
                "mean": None if not d.size else round(float(d.mean()), 2)},
            "reported_share_by_first_range": [
                {"lo": lo, "hi": hi if hi < 1e8 else None, "detected": len(sel := [ok for r, ok in seen_range[v] if lo <= r < hi]),
                 "reported": int(sum(sel))} for lo, hi in itertools.pairwise(RANGE_EDGES)],
        }
    return out


def _associate(objs: list, users: list[RoadUser], cx: float, cy: float) -> list[tuple[int, int]]:
    if not objs or not users:
        return []
    cost = np.array([[math.hypot(o.x_m - u.x_m, o.y_m - u.y_m) for u in users] for o in objs])
    gate = np.array([[max(4.0, 0.3 * math.hypot(u.x_m - cx, u.y_m - cy)) for u in users] for _ in objs])
    big = 1e9
    rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, big))
    return [(int(r), int(c)) for r, c in zip(rows, cols) if cost[r, c] <= gate[r, c]]


def _errors(o: Any, u: RoadUser, speed: float, cx: float, cy: float, age: int) -> dict[str, Any]:
    yaw, spd = o.yaw_rad, o.speed_mps
    vx, vy = spd * math.cos(yaw), spd * math.sin(yaw)
    if spd < 0.0:
        yaw, spd = yaw + math.pi, -spd
    moving = speed >= MOVING_MPS
    return {"range_m": math.hypot(u.x_m - cx, u.y_m - cy), "age": age,
            "pos_error_m": math.hypot(o.x_m - u.x_m, o.y_m - u.y_m),
            "speed_error_mps": abs(o.speed_mps - speed),  # a negative speed is the opposite direction
            "speed_bias_mps": o.speed_mps - speed,
            "velocity_error_mps": math.hypot(vx - speed * math.cos(u.yaw_rad), vy - speed * math.sin(u.yaw_rad)),
            "heading_error_deg": abs(math.degrees(_wrap(yaw - u.yaw_rad))) if moving else None,
            "moving_speed_error_mps": abs(o.speed_mps - speed) if moving else None}


def _binned(rows: list[dict[str, Any]], key: str, edges: list[float]) -> list[dict[str, Any]]:
    res = []
    present = set(rows[0]) if rows else set()
    for lo, hi in itertools.pairwise(edges):
        sel = [r for r in rows if lo <= r[key] < hi]
        row: dict[str, Any] = {"lo": lo, "hi": hi if hi < 1e8 else None, "count": len(sel)}
        for f in ("pos_error_m", "speed_error_mps", "moving_speed_error_mps", "velocity_error_mps",
                  "heading_error_deg"):
            if f not in present:
                continue
            vals = [r[f] for r in sel if r.get(f) is not None]
            row[f"median_{f}"] = None if not vals else round(float(np.median(vals)), 2)
            row[f"p90_{f}"] = None if not vals else round(float(np.percentile(vals, 90)), 2)
            if f in ("heading_error_deg",):
                row["moving_count"] = len(vals)
        if sel and "nees" in present:  # squared Mahalanobis error, 2 dof: its median is 1.39 if the covariance fits
            row["median_nees"] = round(float(np.median([r["nees"] for r in sel])), 2)
        if sel and "speed_bias_mps" in present:
            row["median_speed_bias_mps"] = round(float(np.median([r["speed_bias_mps"] for r in sel])), 2)
        res.append(row)
    return res


def markdown(rep: dict[str, Any], variant: str) -> str:
    """The model card's tables for one variant (and the detections' localization)."""
    def rng(r: dict[str, Any], unit: str = " m") -> str:
        return f">= {r['lo']:g}{unit}" if r["hi"] is None else f"{r['lo']:g}-{r['hi']:g}{unit}"

    def f(v: Any) -> str:
        return "-" if v is None else f"{v:g}"

    lines = ["| range | matched detections | median position error (m) | p90 (m) | median NEES (1.39 if the covariance fits) |",
             "|---|---:|---:|---:|---:|"]
    for r in rep["detections_by_range"]:
        lines.append(f"| {rng(r)} | {r['count']} | {f(r.get('median_pos_error_m'))} | {f(r.get('p90_pos_error_m'))} | "
                     f"{f(r.get('median_nees'))} |")
    v = rep["variants"][variant]
    lines += ["", (f"Reported objects, tracker `{variant}` ({v['matched_reports']} matched reports, "
                   f"{v['false_reports']} reports matching no road user):"), "",
              ("| track age | range | reports | position error median / p90 (m) | speed error median / p90 (m/s) | "
               "speed bias median (m/s) | moving: speed error median / p90 (m/s) | moving: heading error median / p90 (deg) |"),
              "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in v["by_range_and_age"]:
        lines.append(f"| {r['age']} | {rng(r)} | {r['count']} | {f(r.get('median_pos_error_m'))} / "
                     f"{f(r.get('p90_pos_error_m'))} | {f(r.get('median_speed_error_mps'))} / "
                     f"{f(r.get('p90_speed_error_mps'))} | {f(r.get('median_speed_bias_mps'))} | "
                     f"{f(r.get('median_moving_speed_error_mps'))} / {f(r.get('p90_moving_speed_error_mps'))} | "
                     f"{f(r.get('median_heading_error_deg'))} / {f(r.get('p90_heading_error_deg'))} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, default=HERE / "uncap_yolo.json")
    ap.add_argument("--scores", type=Path, default=REPO / "models" / "calibration" / "scores.json")
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variant", action="append", default=[],
                    help="NAME:field=value,... of TrackerConfig (repeatable; default: the runtime's default)")
    ap.add_argument("--out", type=Path, default=HERE / "localization_error.json")
    args = ap.parse_args(argv)
    variants = dict(_parse_variant(v) for v in args.variant) or {"default": Variant()}
    t0 = time.perf_counter()
    rep = run(OnnxDetector(args.model), ConformalCalibrator.from_file(args.scores), variants, args.scenes,
              args.seconds, args.seed)
    rep["wall_s"] = round(time.perf_counter() - t0, 1)
    rep["command"] = " ".join(["python -m models.detector.localization_error",
                               *(sys.argv[1:] if argv is None else argv)])
    args.out.write_text(json.dumps(rep, indent=1) + "\n")
    for v in variants:
        print(f"## {v}\n\n{markdown(rep, v)}\nfirst report delay (frames): {rep['variants'][v]['first_report_delay_frames']}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
