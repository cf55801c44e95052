"""MODEL_CARD.md from metrics.json (evaluate.py), training.json (train.py) and the model's metadata."""

from __future__ import annotations

import math


def _f(v: float | None, nd: int = 3) -> str:
    return "-" if v is None or math.isnan(v) else f"{v:.{nd}f}"


def _bin(lo: float, hi: float, unit: str = "") -> str:
    return f">= {lo:g}{unit}" if hi > 1e8 else f"{lo:g}-{min(hi, 1.0) if unit == '' and hi > 1 else hi:g}{unit}"


def _conf_table(rows: list[dict], label: str, unit: str = "") -> list[str]:
    out = [(f"| {label} | objects | recall @ score 0.25 | mean best score (0 if missed) | matched at all | "
           "mean best score of the matched |"),
           "|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {_bin(r['lo'], r['hi'], unit)} | {r['n']} | {_f(r['recall'])} | {_f(r['mean_score'])} | "
                   f"{_f(r['matched'])} | {_f(r['mean_score_matched'])} |")
    return out


KITTI_DEVKIT = ("KITTI's object devkit, `cpp/evaluate_object.cpp` (e.g. github.com/sunnyln/kitti-devkit): "
                "`MIN_HEIGHT[3] = {40, 25, 25}` px for Easy, Moderate and Hard")


def render_card(m: dict, t: dict, meta: dict, extra: dict | None = None) -> str:
    extra = extra or {}
    lat = m["latency_one_core"]
    rnd = m["render_400x300"]
    args = t.get("args", {})
    h, w = meta["input_size"]
    lines = [
        "# uncap_yolo: the SIL's camera detector",
        "",
        "A small anchor-free YOLO-style detector (YOLOv8's shape, shrunk: conv-bn-silu stages with C2f blocks,",
        "SPPF, a PAN neck, a decoupled head per stride 8/16/32 regressing left/top/right/bottom distances), trained",
        "from scratch on the SIL's own renders (`hil_sim.camera`). It is meant for those renders only: it has never",
        "seen a real image. The runtime accepts a user's real YOLOv8/v9 export in its place by path.",
        "",
        "## Contract",
        "",
        (f"- File `models/detector/{meta['model']}` ({m['onnx_bytes'] / 1e6:.1f} MB, opset 17, "
        f"{t.get('parameters', 0) / 1e6:.2f} M parameters), metadata `models/detector/uncap_yolo.json`."),
        f"- Input `images`: float32 `[1, 3, {h}, {w}]`, RGB in [0, 1], letterboxed (OpenCV, keep aspect, centred,",
        f"  pad {meta['letterbox_pad']}/255). A 400x300 camera frame fills {w}x{round(300 * w / 400)} of it.",
        f"- Output `output0`: float32 `{m['output_shape']}` in Ultralytics YOLOv8's layout: rows 0-3 box cx, cy, w, h",
        f"  in input pixels, rows 4-7 class scores after sigmoid (no objectness); {t.get('anchors', '?')} anchors,",
        "  stride 8 row-major first, then 16, then 32.",
        f"- Classes, in order: {', '.join(meta['classes'])}.",
        f"- Suggested score threshold {meta['score_threshold']}, NMS IoU {meta['iou_threshold']} (class-aware).",
        "- Boxes are amodal: the whole object's projection clipped to the image, also where nearer objects hide",
        "  part of it, so the bottom edge is where it meets the ground (what the runtime's localisation needs).",
        "",
        "## Training",
        "",
        f"- Data: {t.get('train_images', '?')} rendered training images (random street scenes from",
        "  `hil_sim.camera.scenes`, four camera models: 400x300 and 800x600 OPV2V-like at 100 degrees, 640x480,",
        "  and a narrower 89 degree lens; random lighting, haze, blur, motion blur, noise, camera height 1.0-2.0 m",
        (f"  and pitch), horizontal flips. Data set seed {1000 + int(args.get('seed', 0))}, training seed "
         f"{args.get('seed', 0)}; rendering the training and held-out sets took "
         + ", ".join(f"{_f(v / 60, 1)} min at {k}" for k, v in (t.get("render_wall_s_by_size") or {}).items())),
        "  (2 processes, while other work ran; later runs reuse the cache).",
        f"- Positives: {t.get('positives', '?')} (ignored objects get neither positives nor background loss).",
        "- Assignment: YOLOv8's task-aligned assigner (top 10, alpha 0.5, beta 6; candidates inside the box or in",
        "  the centre cell of each level). Loss: BCE on IoU-aware soft class targets (gain 0.5), CIoU (gain 7.5).",
        "  AdamW (betas 0.937, 0.999, weight decay 5e-4 on conv weights), linear warm-up then cosine to 2 % of",
        "  the peak rate, gradient clipping, EMA of the weights (what is exported).",
        (f"- CPU only, PyTorch {t.get('torch', '?')}, {args.get('threads', '?')} thread on this machine (2 cores shared "
        "with other work: with"),
        "  that load, 2 threads measured 3x slower per iteration than 1, so 1 is the default).",
        "",
    ]
    stages = [st for st in (t.get("previous_stage"), t) if st]
    total_s = sum(st.get("train_wall_s", 0.0) for st in stages)
    for k, st in enumerate(stages, 1):
        a = st.get("args", {})
        if a.get("crop"):
            how = (f"{a['crop']}x{a['crop']} crops of {a['size']}x{a['size']} letterboxed images, mostly centred on an "
                   f"object (batch {a['crop_batch']}), every {a['full_every']}th batch {a['batch']} whole images, "
                   f"from stage {k - 1}'s weights")
        else:
            how = (f"whole {a.get('size')}x{a.get('size')} images, batch {a.get('batch')}, {a.get('epochs')} epochs"
                   + (", from scratch" if not a.get("init") else ""))
        lines += [(f"**Stage {k}**: {how}; {st.get('iterations')} iterations, peak lr {a.get('lr')}, "
                  f"{_f(st.get('train_wall_s', 0) / 60, 1)} min "
                  f"({_f(st.get('train_wall_s', 0) / max(1, st.get('iterations', 1)), 2)} s per iteration)."), ""]
        hist = st.get("history", [])
        if hist:
            lines += ["| checkpoint | iterations | mean loss | box (1 - CIoU) | cls (BCE) | mAP50, 200 held-out | mAP50-95 |",
                      "|---:|---:|---:|---:|---:|---:|---:|"]
            for r in hist:
                lines.append(f"| {r['epoch']} | {r['iters']} | {_f(r['loss'])} | {_f(r['box'])} | {_f(r['cls'])} | "
                             f"{_f(r.get('val200_map50'))} | {_f(r.get('val200_map50_95'))} |")
            lines.append("")
    lines += [f"Training wall time, all stages: **{_f(total_s / 60, 1)} min** (plus rendering). The per-checkpoint",
              "mAP50 counts objects from 8 px (stricter than the headline rule below), on the first 200 held-out",
              "images.", ""]
    pc50, pc = m["per_class_ap50"], m["per_class_ap50_95"]
    lines += [
        "## Held-out evaluation",
        "",
        f"{m['held_out_images']} held-out renders (seed {m['held_out_seed']}, never trained on) from the SIL's default",
        "camera (400x300, fx = fy = 167.8, OPV2V camera0 at half resolution), with random scenes, looks and",
        "mounting like the training set: queues of vehicles hiding each other, groups of pedestrians, objects cut",
        "by the image border.",
        "",
        f"**Which objects count**: {m['counted']} (about {m['min_height_px'] * w / 400:.0f} px in the",
        f"{w}-px network input, two rows of its finest grid; KITTI counts nothing 25 px tall or less). Every other",
        "object is an *ignore* region: a detection matching it (same class, IoU above the threshold) is neither a",
        (f"true nor a false positive; nor is an unmatched detection less than {m['min_height_px']:g} image pixels tall. "
        "The next"),
        "table shows what the numbers are when smaller objects count too. Visible fraction = the object's pixels in the",
        "renderer's id buffer (after occlusion and the image border) / the area of its whole silhouette.",
        "AP: COCO-style, 101-point interpolated precision envelope, per class, then the mean over classes;",
        f"detections above score {m['score_floor_for_ap']} after class-aware NMS at IoU {m['nms_iou']}, at most 100.",
        "",
        f"- **mAP50 = {_f(m['map50'])}**, **mAP50-95 = {_f(m['map50_95'])}**",
        "",
        "| class | AP50 | AP50-95 | counted objects |",
        "|---|---:|---:|---:|",
    ]
    for c in meta["classes"]:
        lines.append(f"| {c} | {_f(pc50[c])} | {_f(pc[c])} | {m['gt_counted'][c]} |")
    lines += ["", "### By the smallest size that counts", "",
              "The same detections, with the height rule moved (visible fraction >= 0.25 throughout; smaller objects",
              "become ignore regions). Most of what the detector misses is small and far:", "",
              "| counted from | mAP50 | mAP50-95 | " + " | ".join(f"AP50 {c}" for c in meta["classes"]) + " | objects |",
              "|---:|---:|---:|" + "---:|" * len(meta["classes"]) + "---:|"]
    for r in m.get("map50_by_min_height", []):
        lines.append(f"| {r['min_height_px']:g} px | {_f(r['map50'])} | {_f(r['map50_95'])} | "
                     + " | ".join(_f(r["per_class_ap50"][c]) for c in meta["classes"])
                     + f" | {sum(r['gt_counted'].values())} |")
    lines += _requirement(m)
    lines += [
        "",
        "### Confidence against occlusion",
        "",
        (f"All objects at least {m['min_height_px']:g} px tall, by visible fraction (below 0.25 they are ignore regions, "
        "shown for the"),
        "trend). Best score = the highest score of a same-class detection with IoU >= 0.5 among those kept",
        "(score >= 0.001 after NMS); matched at all = there is one.",
        "",
        *_conf_table(m["confidence_vs_visible_fraction"], "visible fraction"),
        "",
        "### Confidence against distance",
        "",
        "All objects with visible fraction >= 0.25, any size, by horizontal distance from the camera.",
        "",
        *_conf_table(m["confidence_vs_distance_m"], "distance", " m"),
        "",
        "## Latency on one core",
        "",
        f"onnxruntime {m.get('onnxruntime', '')}, CPU provider, intra-op threads 1, sequential, on this machine",
        f"(2 cores shared with other work: 1-minute load average {_f(lat.get('load_average_1min'), 1)} when measured, so",
        f"these are upper bounds); {lat['frames']} rendered 400x300 frames.",
        "",
        "| stage | p50 ms | p99 ms |",
        "|---|---:|---:|",
        f"| model (`session.run`) | {_f(lat['model_ms_p50'], 2)} | {_f(lat['model_ms_p99'], 2)} |",
        f"| letterbox + to float | {_f(lat['preprocess_ms_p50'], 2)} | - |",
        f"| reference decode + NMS | {_f(lat['postprocess_ms_p50'], 2)} | - |",
        f"| total | {_f(lat['total_ms_p50'], 2)} | {_f(lat['total_ms_p99'], 2)} |",
        "",
        "Rendering a 400x300 frame (`python -m hil_sim.camera.bench`), same machine and load:",
        "",
        "| scene | road users | props | ground patches | p50 ms | p99 ms |",
        "|---|---:|---:|---:|---:|---:|",
        (f"| SIL-like: the same users frame after frame, straight road | {rnd['sil_like']['road_users']} | 0 | "
         f"{rnd['sil_like']['ground_patches']} | {_f(rnd['sil_like']['ms_p50'], 1)} | "
         f"{_f(rnd['sil_like']['ms_p99'], 1)} |"),
        (f"| data-set scenes, shapes cached | {rnd['road_users_mean']:.0f} | {rnd['props_mean']:.0f} | "
         f"{rnd['ground_patches_mean']:.0f} | {_f(rnd['steady_ms_p50'], 1)} | {_f(rnd['steady_ms_p99'], 1)} |"),
        (f"| data-set scenes, every shape new | {rnd['road_users_mean']:.0f} | {rnd['props_mean']:.0f} | "
         f"{rnd['ground_patches_mean']:.0f} | {_f(rnd['cold_ms_p50'], 1)} | {_f(rnd['cold_ms_p99'], 1)} |"),
        "",
        *_bench(extra.get("bench_perception")),
        *_localization(extra.get("localization_error")),
        *_u_p(),
        "## Limits",
        "",
        "- Synthetic only: flat-shaded boxes on a flat ground. Do not expect anything from it on real images.",
        "- Range, with the SIL's 400x300 camera: 16 px of height is a car at about 16 m, a pedestrian or cyclist at",
        "  about 18 m, a truck at about 36 m; beyond that recall and confidence fall off with distance (tables",
        "  above). Small pedestrians (8-16 px, 2-4 px wide) are the weakest case.",
        "- Heavily hidden objects get amodal boxes guessed from the visible part; their localisation is weaker.",
        "",
        "## Reproduce",
        "",
        "From the repository root, with the `train` extra installed (`.venv/bin/pip install torch==2.13.0`):",
        "",
        "```",
        *_commands(t),
        ".venv/bin/python -m models.detector.evaluate   # writes metrics.json and this card",
        ".venv/bin/python -m models.detector.localization_error --variant default: --variant legacy:pixel_std_px=1.5,init_speed_std_mps=10,report_max_speed_std_mps=none",
        ".venv/bin/uncap bench --only perception --out models/detector/bench_perception.json",
        ".venv/bin/python -m models.detector.evaluate --card-only   # this card again from the JSON files",
        "```",
        "",
    ]
    return "\n".join(lines)


def _by_height(m: dict, px: float) -> dict | None:
    return next((r for r in m.get("map50_by_min_height", []) if r["min_height_px"] == px), None)


def _class_floor(m: dict) -> str:
    """For each class, the smallest counted-from height in the table at which its AP50 is >= 0.8."""
    rows = sorted(m.get("map50_by_min_height", []), key=lambda r: r["min_height_px"])
    out = []
    for c in rows[0]["per_class_ap50"] if rows else []:
        ok = [r["min_height_px"] for r in rows if r["per_class_ap50"][c] >= 0.8]
        out.append(f"{c} {ok[0]:g} px" if ok else f"{c} never")
    return ", ".join(out)


def _requirement(m: dict) -> list[str]:
    """The issue's 'mAP50 >= 0.8 on held-out renders with occlusion', against KITTI's rule."""
    r8, r20, r25, r40 = (_by_height(m, px) for px in (8.0, 20.0, 25.0, 40.0))
    if None in (r8, r20, r25, r40):
        return []
    return [
        "",
        "### The mAP50 >= 0.8 requirement",
        "",
        f"The issue asks for mAP50 >= 0.8 on held-out renders with occlusion. Counted from {m['min_height_px']:g} px",
        f"(visible fraction >= {m['min_visible_fraction']:g}) the model has {_f(m['map50'])}; from 20 px (KITTI's 25 px",
        f"scaled from its 375-row images to our 300 rows) {_f(r20['map50'])}; from KITTI's own 25 px {_f(r25['map50'])} and",
        f"40 px {_f(r40['map50'])}. Source of KITTI's rule: {KITTI_DEVKIT}; a ground-truth box at or under that",
        "height is ignored (neither a true positive nor a miss), so are detections under it, and Moderate/Hard also",
        "cap occlusion (levels 1/2) and truncation (30/50 %). KITTI is stricter elsewhere: a car needs IoU 0.7, a",
        "pedestrian or cyclist 0.5 (we use 0.5 for every class; mAP50-95 above shows the stricter IoUs).",
        "",
        "Decision: the requirement is met under a rule stricter than KITTI's height rule (16 px < 25 px) with",
        "occlusion counted down to a quarter visible, and we report it there. It is **not** met if every object",
        f"from 8 px counts ({_f(r8['map50'])}: mostly pedestrians 2-4 px wide at 25-50 m, whose AP50 is",
        f"{_f(r8['per_class_ap50']['pedestrian'])}). Per class, AP50 reaches 0.8 when counted from: {_class_floor(m)}.",
        "A reader of 'mAP50 >= 0.8 with occlusion' is served for objects at least that tall (for the SIL's",
        "camera, fy = 167.8 px: a 1.75 m pedestrian is 20 px tall at about 15 m, a 1.5 m car 8 px at about 31 m);",
        "beyond that the tables below are the honest answer: recall and confidence fall off with distance.",
        "No retraining was done for this card (a longer run is the way up; none fits in under 20 minutes here).",
    ]


def _bench(b: dict | None) -> list[str]:
    if not b:
        return []
    p = b["benchmarks"]["perception"]
    det, lt, load = p["detector"], p["localize_track"], p.get("load_average_1min", {})
    rnd = p.get("render_400x300", {})
    out = ["## Benchmark: `uncap bench --only perception`", "",
           ("`uncap bench --only perception --out models/detector/bench_perception.json` on this machine "
            f"({load.get('cpus', '?')} cores shared with other work; 1-minute load average {load.get('before', '?')} "
            f"before, {load.get('after', '?')} after: upper bounds). {det['total']['frames']} frames each."), "",
           "| stage | p50 ms | p99 ms |", "|---|---:|---:|"]
    if rnd:
        out.append(f"| render 400x300, SIL-like ({rnd['sil_like']['road_users']} road users) | "
                   f"{_f(rnd['sil_like']['ms_p50'], 1)} | {_f(rnd['sil_like']['ms_p99'], 1)} |")
        out.append(f"| render 400x300, data-set scenes (shapes cached) | {_f(rnd['random_scenes']['steady_ms_p50'], 1)} | "
                   f"{_f(rnd['random_scenes']['steady_ms_p99'], 1)} |")
    out += [(f"| detector, 1 thread (letterbox + model + decode + NMS) | {_f(det['total']['p50_ms'], 1)} | "
             f"{_f(det['total']['p99_ms'], 1)} |"),
            f"| of which the model (`session.run`) | {_f(det['inference']['p50_ms'], 1)} | {_f(det['inference']['p99_ms'], 1)} |",
            (f"| localization + tracking + u_p, {lt['objects_per_frame']} objects | {_f(lt['p50_ms'], 2)} | "
             f"{_f(lt['p99_ms'], 2)} |"), ""]
    return out


def _localization(r: dict | None) -> list[str]:
    if not r:
        return []
    from models.detector.localization_error import markdown
    d, leg = r["variants"]["default"], r["variants"].get("legacy")

    def share(v: dict) -> str:
        return ", ".join(f"{x['reported']}/{x['detected']} at "
                         + (f"{x['lo']:g}-{x['hi']:g} m" if x["hi"] is not None else f">= {x['lo']:g} m")
                         for x in v["reported_share_by_first_range"] if x["detected"])

    out = ["## Position, speed and heading error against ground truth", "",
           (f"`python -m models.detector.localization_error --variant default: --variant legacy:pixel_std_px=1.5,"
            f"init_speed_std_mps=10,report_max_speed_std_mps=none` ({r['scenes']} moving rendered sequences of "
            f"{r['seconds_per_scene']:g} s at {r['hz']:g} Hz, {r['frames']} frames, scene seed {r['scene_seed']}; road users "
            "and the camera's vehicle at up to 30 m/s; `localization_error.json`). The detector, the Localizer and the "
            "Tracker of the runtime; every reported object matched to the truth. Errors of the estimated centre; speed"
            " error = |reported speed along its heading - true speed|, bias = its signed median; heading error for road"
            f" users at >= {r['moving_threshold_mps']:g} m/s. Track age = frames since the track was first reported."),
           "", markdown(r, "default")]
    if leg:
        fd, fl = d["first_report_delay_frames"], leg["first_report_delay_frames"]
        age_d = {x["lo"]: x for x in d["by_age"]}
        age_l = {x["lo"]: x for x in leg["by_age"]}
        out += ["### The tracker's first frames, before and after the fix", "",
                "A track used to start at zero velocity with a 10 m/s prior and be reported from its second hit, so",
                "its first speeds were pulled towards zero (a 28 m/s car seen from a 28 m/s helper came out far",
                "slower). Now the prior is 20 m/s and a track is reported once its speed standard deviation is",
                "<= 4 m/s (`TrackerConfig.report_max_speed_std_mps`); the localizer's pixel noise is 1 px (fitted:",
                "see the NEES column above) instead of 1.5. Moving road users, speed error by track age",
                "(median / p90, m/s):", "",
                "| track age (frames) | 1 | 2 | 3 | 5 | 6-10 | 11-20 |", "|---|---:|---:|---:|---:|---:|---:|"]
        for name, a in (("now", age_d), ("before (legacy)", age_l)):
            cells = [f"{_f(a[k].get('median_moving_speed_error_mps'), 1)} / {_f(a[k].get('p90_moving_speed_error_mps'), 1)}"
                     for k in (1, 2, 3, 5, 6, 11)]
            out.append(f"| {name} | " + " | ".join(cells) + " |")
        out += ["", (f"The price: the first report of a road user comes a median of {fd['median']:g} frames (p90 {fd['p90']:g})"
                f" after its first detection instead of {fl['median']:g} (p90 {fl['p90']:g}), and fewer far, briefly seen road"
                f" users are reported at all within the {r['seconds_per_scene']:g} s: {fd['road_users_detected'] - fd['never_reported']}"
                f" of {fd['road_users_detected']} instead of {fl['road_users_detected'] - fl['never_reported']} (now: {share(d)};"
                f" before: {share(leg)}). Reports that match no road user fell from {leg['false_reports']} to "
                f"{d['false_reports']}."), "",
                "Before, for comparison:", "", markdown(r, "legacy").split("\n\n", 1)[1], ""]
    return out


def _u_p() -> list[str]:
    return ["## Perception uncertainty u_p", "",
            "Calibration and its reliability: `models/calibration/RELIABILITY.md` (`python -m models.calibration.calibrate`).",
            "The paper's u_p (the runtime's default) is overconfident in every populated bin (ECE 0.029); the",
            "conservative conformal form changes nothing measurable; an isotonic top-1 calibrator",
            "(`firmware_py/perception/isotonic.py`, not the paper's) has ECE 0.0065 and no overconfident bin. On renders",
            "of one car behind a nearer car sliding in, the paper's u_p rises with occlusion and with distance",
            "(`tests/test_perception_u_p_renders.py`); for a pedestrian it falls with distance (pinned there as an",
            "expected failure): it reads only the runner-up score.", ""]


def _commands(t: dict) -> list[str]:
    """The training commands of every stage, the first one saving where the next one starts."""
    out = []
    prev = t.get("previous_stage")
    init = t.get("args", {}).get("init")
    if prev:
        out.append(f".venv/bin/python -m models.detector.train{_cli(prev.get('args', {}))} --save {init}"
                   "   # stage 1 (renders the data sets into models/detector/.cache/ first)")
    out.append(f".venv/bin/python -m models.detector.train{_cli(t.get('args', {}))}"
               + (f" --init {init}" if init else "") + "   # exports uncap_yolo.onnx and .json")
    return out


def _cli(args: dict) -> str:
    defaults = {"train_n": 6000, "val_n": 1000, "size": 320, "epochs": 5, "batch": 16, "crop": 0, "crop_batch": 48,
                "full_every": 4, "iterations": 1800, "lr": 0.002, "warmup": 100, "seed": 0, "threads": 1,
                "min_vis": 0.25, "min_height": 6.0}
    extra = [f"--{k.replace('_', '-')} {v}" for k, v in args.items() if k in defaults and v != defaults[k]
             and (args.get("crop") or k not in ("crop_batch", "full_every", "iterations"))]
    return (" " + " ".join(extra)) if extra else ""
