"""Measures the committed detector on held-out renders and writes metrics.json and MODEL_CARD.md.

    .venv/bin/python -m models.detector.evaluate          # from the repository root

Runs models/detector/uncap_yolo.onnx with onnxruntime (one thread) on the held-out split (rendered
by train.py's settings, cached in models/detector/.cache/), decodes it with the small reference
decoder below (numpy + OpenCV NMS; the production decoder lives in firmware_py/perception/), and
reports COCO-style AP (101-point interpolated precision, IoU 0.50 and 0.50:0.95), per class, the
confidence against occlusion and distance, and latency.

Which objects count: visible fraction >= 0.25 and amodal box height >= 16 pixels in the 400x300
camera image (KITTI, for comparison, counts nothing under 25 pixels). Every other object is an
ignore region: a detection that matches one (same class, IoU above the threshold) is neither a
true nor a false positive; so is a detection less than 16 image pixels tall that matches nothing
(the objects that small are not asked for). The card also gives the numbers counted from 8, 12,
20, 25 and 40 pixels.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import time
from pathlib import Path

import cv2
import numpy as np

CLASSES = ("car", "truck", "pedestrian", "cyclist")
HERE = Path(__file__).resolve().parent
IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)
MIN_VIS, MIN_H_IMG = 0.25, 16.0
# 25 and 40: KITTI's Moderate/Hard and Easy minimum heights (its images have 375 rows; 20 px is 25 px
# scaled to our 300); the card's table.
MIN_HEIGHTS_REPORTED = (8.0, 12.0, 16.0, 20.0, 25.0, 40.0)


# -- reference decoder (YOLOv8 layout) -----------------------------------------------------------

def decode(output: np.ndarray, score_threshold: float, iou_threshold: float, max_det: int = 100
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One image's (4 + nc, A) output to boxes xyxy (N, 4), scores (N,), classes (N,): best
    class per anchor, score threshold, class-aware NMS, at most max_det kept."""
    scores_all = output[4:]
    cls = scores_all.argmax(0)
    score = scores_all[cls, np.arange(scores_all.shape[1])]
    keep = score > score_threshold
    if not keep.any():
        return np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64)
    cx, cy, w, h = output[:4, keep]
    boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 1)
    score, cls = score[keep], cls[keep]
    kept = cv2.dnn.NMSBoxesBatched(np.stack([cx - w / 2, cy - h / 2, w, h], 1).tolist(), score.tolist(),
                                   cls.tolist(), score_threshold, iou_threshold)
    idx = np.array(kept, dtype=np.int64).reshape(-1)
    idx = idx[np.argsort(-score[idx])][:max_det]
    return boxes[idx].astype(np.float32), score[idx].astype(np.float32), cls[idx].astype(np.int64)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(-1)
    aa = np.clip(a[:, 2:] - a[:, :2], 0, None).prod(-1)
    ab = np.clip(b[:, 2:] - b[:, :2], 0, None).prod(-1)
    return inter / (aa[:, None] + ab[None, :] - inter + 1e-9)


# -- average precision ----------------------------------------------------------------------------

def _counted(lab: np.ndarray, min_h_img: float, min_area_img: float = 0.0, scale: float = 0.8) -> np.ndarray:
    area_img = (lab[:, 3] - lab[:, 1]) * (lab[:, 4] - lab[:, 2]) / scale ** 2
    return (lab[:, 5] >= MIN_VIS) & (lab[:, 6] >= min_h_img) & (area_img >= min_area_img)


def _image_scale(lab: np.ndarray) -> float:
    """Input pixels per image pixel, from the labels (box heights in both units)."""
    h_in = lab[:, 4] - lab[:, 2]
    ok = lab[:, 6] > 2
    return float(np.median(h_in[ok] / lab[ok, 6])) if ok.any() else 0.8


def _ap101(tp: np.ndarray, scores: np.ndarray, n_gt: int) -> float:
    if n_gt == 0:
        return float("nan")
    if len(tp) == 0:
        return 0.0
    order = np.argsort(-scores, kind="stable")
    tp = tp[order]
    ctp, cfp = np.cumsum(tp), np.cumsum(1 - tp)
    recall = ctp / n_gt
    precision = ctp / np.maximum(ctp + cfp, 1e-9)
    precision = np.maximum.accumulate(precision[::-1])[::-1]  # the envelope
    points = np.linspace(0, 1, 101)
    idx = np.searchsorted(recall, points, side="left")
    return float(np.mean([precision[i] if i < len(precision) else 0.0 for i in idx]))


def average_precision_table(dets: list[tuple[np.ndarray, np.ndarray, np.ndarray]], gts: list[np.ndarray],
                            min_h_img: float = MIN_H_IMG, scale: float | None = None,
                            min_area_img: float = 0.0) -> dict:
    """AP per class and IoU threshold over images. dets[i] = (boxes, scores, classes) in input
    pixels, gts[i] = that image's label rows (dataset.COLUMNS). `scale`: input pixels per image
    pixel (for the height rule on detections); estimated from the labels when None."""
    if scale is None:
        allg = np.concatenate([g for g in gts if len(g)]) if any(len(g) for g in gts) else np.zeros((0, 9))
        scale = _image_scale(allg) if len(allg) else 0.8
    nt = len(IOU_THRESHOLDS)
    nc = len(CLASSES)
    # Per class and IoU threshold: 1/0 for each detection that is not ignored, and its score.
    tps: list[list[list[float]]] = [[[] for _ in range(nt)] for _ in range(nc)]
    dscores: list[list[list[float]]] = [[[] for _ in range(nt)] for _ in range(nc)]
    n_gt = [0] * nc
    for (boxes, scores, classes), lab in zip(dets, gts, strict=True):
        counted = _counted(lab, min_h_img, min_area_img, scale)
        for c in range(len(CLASSES)):
            gsel = lab[:, 0] == c
            g_cnt = lab[gsel & counted, 1:5]
            g_ign = lab[gsel & ~counted, 1:5]
            n_gt[c] += len(g_cnt)
            dsel = classes == c
            db, ds = boxes[dsel], scores[dsel]
            order = np.argsort(-ds, kind="stable")
            db, ds = db[order], ds[order]
            small = (((db[:, 3] - db[:, 1]) < min_h_img * scale)
                     | ((db[:, 2] - db[:, 0]) * (db[:, 3] - db[:, 1]) < min_area_img * scale ** 2))
            iou_c = iou_matrix(db, g_cnt) if len(g_cnt) else np.zeros((len(db), 0))
            iou_i = iou_matrix(db, g_ign) if len(g_ign) else np.zeros((len(db), 0))
            for ti, t in enumerate(IOU_THRESHOLDS):
                taken = np.zeros(len(g_cnt), dtype=bool)
                for d in range(len(db)):
                    if len(g_cnt):
                        cand = np.where(~taken, iou_c[d], -1.0)
                        j = int(cand.argmax())
                        if cand[j] >= t:
                            taken[j] = True
                            tps[c][ti].append(1.0)
                            dscores[c][ti].append(float(ds[d]))
                            continue
                    if (len(g_ign) and iou_i[d].max() >= t) or small[d]:
                        continue  # ignored: neither true nor false positive
                    tps[c][ti].append(0.0)
                    dscores[c][ti].append(float(ds[d]))
    ap = np.zeros((nc, nt))
    for c in range(nc):
        for ti in range(nt):
            ap[c, ti] = _ap101(np.array(tps[c][ti]), np.array(dscores[c][ti]), n_gt[c])
    return {"map50": float(np.nanmean(ap[:, 0])), "map50_95": float(np.nanmean(ap)),
            "per_class_ap50": {CLASSES[c]: float(ap[c, 0]) for c in range(len(CLASSES))},
            "per_class_ap50_95": {CLASSES[c]: float(np.mean(ap[c])) for c in range(len(CLASSES))},
            "gt_counted": {CLASSES[c]: n_gt[c] for c in range(nc)}}


# -- confidence against occlusion and distance ----------------------------------------------------

def best_match_scores(dets: list[tuple[np.ndarray, np.ndarray, np.ndarray]], gts: list[np.ndarray]) -> np.ndarray:
    """For every ground-truth row: the highest score of a same-class detection with IoU >= 0.5
    (0 when there is none)."""
    out = []
    for (boxes, scores, classes), lab in zip(dets, gts, strict=True):
        best = np.zeros(len(lab))
        if len(lab) and len(boxes):
            iou = iou_matrix(lab[:, 1:5], boxes)
            same = lab[:, :1] == classes[None, :]
            s = np.where((iou >= 0.5) & same, scores[None, :], 0.0)
            best = s.max(1)
        out.append(best)
    return np.concatenate(out) if out else np.zeros(0)


def binned(values: np.ndarray, best: np.ndarray, edges: list[float], threshold: float) -> list[dict]:
    """Per bin of `values`: objects, recall at `threshold`, mean best score (0 when missed), share
    matched by any kept detection, and the mean best score of those matched."""
    rows = []
    for lo, hi in itertools.pairwise(edges):
        sel = (values >= lo) & (values < hi)
        n = int(sel.sum())
        b = best[sel]
        matched = b > 0.0  # some detection above the AP floor (0.001) overlaps it
        rows.append({"lo": lo, "hi": hi, "n": n,
                     "mean_score": float(b.mean()) if n else float("nan"),
                     "matched": float(matched.mean()) if n else float("nan"),
                     "mean_score_matched": float(b[matched].mean()) if matched.any() else float("nan"),
                     "recall": float((b >= threshold).mean()) if n else float("nan")})
    return rows


# -- running the model ----------------------------------------------------------------------------

def ort_version() -> str:
    import onnxruntime as ort
    return str(ort.__version__)


def session(path: Path, threads: int = 1):
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def latency(sess, images: np.ndarray, raw_bgr: list[np.ndarray], size: int, meta: dict) -> dict:
    from models.detector.dataset import letterbox
    name = sess.get_inputs()[0].name
    x0 = images[:1].transpose(0, 3, 1, 2).astype(np.float32) / 255.0
    for _ in range(10):
        sess.run(None, {name: x0})
    model_ms, pre_ms, post_ms = [], [], []
    for i in range(len(raw_bgr)):
        t0 = time.perf_counter()
        lb, _, _ = letterbox(cv2.cvtColor(raw_bgr[i], cv2.COLOR_BGR2RGB), size)
        x = np.ascontiguousarray(lb.transpose(2, 0, 1)[None], dtype=np.float32) / 255.0
        t1 = time.perf_counter()
        out = sess.run(None, {name: x})[0]
        t2 = time.perf_counter()
        decode(out[0], meta["score_threshold"], meta["iou_threshold"])
        t3 = time.perf_counter()
        pre_ms.append((t1 - t0) * 1e3)
        model_ms.append((t2 - t1) * 1e3)
        post_ms.append((t3 - t2) * 1e3)
    p = lambda v, q: float(np.percentile(v, q))
    total = np.array(pre_ms) + np.array(model_ms) + np.array(post_ms)
    return {"frames": len(raw_bgr), "threads": 1, "load_average_1min": os.getloadavg()[0],
            "model_ms_p50": p(model_ms, 50), "model_ms_p99": p(model_ms, 99),
            "preprocess_ms_p50": p(pre_ms, 50), "postprocess_ms_p50": p(post_ms, 50),
            "total_ms_p50": p(total, 50), "total_ms_p99": p(total, 99)}


def main(argv: list[str] | None = None) -> int:
    from models.detector.dataset import EVAL_CAMERAS, Cached, Split
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=HERE / "uncap_yolo.onnx")
    ap.add_argument("--val-n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--latency-frames", type=int, default=300)
    ap.add_argument("--out", type=Path, default=HERE)
    ap.add_argument("--reuse-timing", action="store_true",
                    help="keep the latency and render figures of the existing metrics.json (measure nothing)")
    ap.add_argument("--card-only", action="store_true", help="rewrite MODEL_CARD.md from the existing JSON files")
    args = ap.parse_args(argv)
    if args.card_only:
        meta = json.loads(args.model.with_suffix(".json").read_text())
        write_card(args.out, json.loads((args.out / "metrics.json").read_text()), meta, int(meta["input_size"][0]),
                   args.val_n, args.seed)
        return 0
    meta = json.loads(args.model.with_suffix(".json").read_text())
    size = int(meta["input_size"][0])
    split = Split("val", args.val_n, 9000 + args.seed, size, EVAL_CAMERAS)
    val = Cached(split)
    sess = session(args.model)
    name = sess.get_inputs()[0].name
    out_shape = sess.get_outputs()[0].shape
    dets, gts = [], []
    for i in range(len(val)):
        x = val.images[i:i + 1].transpose(0, 3, 1, 2).astype(np.float32) / 255.0
        out = sess.run(None, {name: x})[0]
        dets.append(decode(out[0], 0.001, meta["iou_threshold"]))
        gts.append(val.labels_of(i))
    table = average_precision_table(dets, gts)
    # How the numbers move with the smallest size that counts (everything smaller: ignore regions).
    by_height = []
    for mh in MIN_HEIGHTS_REPORTED:
        tb = average_precision_table(dets, gts, min_h_img=mh)
        by_height.append({"min_height_px": mh, "map50": tb["map50"], "map50_95": tb["map50_95"],
                          "per_class_ap50": tb["per_class_ap50"], "gt_counted": tb["gt_counted"]})
    best = best_match_scores(dets, gts)
    allg = np.concatenate(gts)
    tall = allg[:, 6] >= MIN_H_IMG
    seen = allg[:, 5] >= MIN_VIS
    thr = meta["score_threshold"]
    occ = binned(allg[tall, 5], best[tall], [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0001], thr)
    dist = binned(allg[seen, 7], best[seen], [0.0, 10.0, 20.0, 30.0, 40.0, 60.0, 80.0, 1e9], thr)
    if args.reuse_timing:
        old = json.loads((args.out / "metrics.json").read_text())
        lat, rms = old["latency_one_core"], old["render_400x300"]
    else:
        lat, rms = _timing(sess, val.images, size, meta, args.latency_frames)
    metrics = {"model": args.model.name, "input_size": meta["input_size"], "output_shape": out_shape,
               "onnx_bytes": args.model.stat().st_size, "held_out_images": len(val), "held_out_seed": split.seed,
               "counted": f"visible fraction >= {MIN_VIS} and box height >= {MIN_H_IMG:g} px in the 400x300 image",
               "min_height_px": MIN_H_IMG, "min_visible_fraction": MIN_VIS,
               "nms_iou": meta["iou_threshold"], "score_floor_for_ap": 0.001, **table,
               "confidence_vs_visible_fraction": occ, "confidence_vs_distance_m": dist,
               "score_threshold_for_recall": thr, "map50_by_min_height": by_height,
               "latency_one_core": lat, "render_400x300": rms, "onnxruntime": ort_version()}
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    write_card(args.out, metrics, meta, size, args.val_n, args.seed)
    print(json.dumps({k: metrics[k] for k in ("map50", "map50_95", "per_class_ap50")}, indent=1))
    return 0


def write_card(out: Path, metrics: dict, meta: dict, size: int, val_n: int, seed: int) -> None:
    """MODEL_CARD.md from metrics.json, training.json and, when present beside them,
    localization_error.json (models/detector/localization_error.py) and bench_perception.json
    (`uncap bench --only perception --out models/detector/bench_perception.json`)."""
    from models.detector.dataset import EVAL_CAMERAS, TRAIN_CAMERAS, Split
    training = json.loads((out / "training.json").read_text()) if (out / "training.json").exists() else {}
    # Rendering time of the data sets of every input size the stages used (from the cache's records).
    sizes = sorted({size} | {int(st["args"]["size"]) for st in (training, training.get("previous_stage") or {})
                             if st.get("args")})
    render_s = {}
    for sz in sizes:
        folders = [Split("train", training.get("train_images", 6000), 1000 + seed, sz, TRAIN_CAMERAS).folder,
                   Split("val", val_n, 9000 + seed, sz, EVAL_CAMERAS).folder]
        metas = [json.loads((f / "meta.json").read_text()) for f in folders if (f / "meta.json").exists()]
        render_s[str(sz)] = round(sum(mt.get("render_wall_s", 0.0) for mt in metas), 1)
    training["render_wall_s_by_size"] = render_s
    extra = {name: json.loads((out / f"{name}.json").read_text())
             for name in ("localization_error", "bench_perception") if (out / f"{name}.json").exists()}
    from models.detector.card import render_card
    (out / "MODEL_CARD.md").write_text(render_card(metrics, training, meta, extra))


def _timing(sess, images: np.ndarray, size: int, meta: dict, n_frames: int) -> tuple[dict, dict]:
    """Latency from raw camera frames (letterbox, model, decode), as the runtime sees them; render time."""
    from hil_sim.camera import Renderer
    from hil_sim.camera.bench import measure, measure_sil
    from hil_sim.camera.scenes import random_scene
    r = Renderer()
    frames = []
    for i in range(n_frames):
        sc = random_scene(np.random.default_rng([7, i]))
        frames.append(r.render(sc.ego, sc.road_users, sc.look, sc.props, sc.ground, None, sc.mount).image)
    lat = latency(sess, images, frames, size, meta)
    rms = measure(100)
    rms["sil_like"] = measure_sil(100)
    return lat, rms


def model_card(m: dict, t: dict, meta: dict) -> str:
    from models.detector.card import render_card
    return render_card(m, t, meta)


if __name__ == "__main__":
    raise SystemExit(main())
