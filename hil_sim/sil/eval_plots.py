"""The plots the paper shows, from the runs' trace.json files (matplotlib, Agg):

* bandwidth per tick, per method (the paper's bandwidth figure);
* distance to the nearest road user over time in the near-miss scenario, per method;
* control signals of a run: speed, commanded target speed and the action in force;
* bev.gif: a bird's-eye animation of a run's ground truth (oriented boxes, lanes), following the first ego.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.collections import PolyCollection


def _trace(run_dir: Path) -> dict[str, Any] | None:
    path = run_dir / "trace.json"
    return json.loads(path.read_text()) if path.is_file() else None


def write_run_plots(run_dir: Path, out: Path) -> list[Path]:
    trace = _trace(run_dir)
    if trace is None:
        return []
    out.mkdir(parents=True, exist_ok=True)
    written = []
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    t = trace["t_s"]
    ax1.plot(t, [b / 1000 for b in trace["v2x_bytes"]])
    ax1.set_ylabel("KB per tick")
    for ego, d in trace["distance"].items():
        ax2.plot(d["t_s"], d["distance_m"], label=f"CAV {ego}")
    ax2.set_ylabel("nearest road user (m)")
    ax2.legend()
    for ego in trace["egos"][0] if trace["egos"] else []:
        ax3.plot(t, [row[ego]["speed_mps"] for row in trace["egos"]], label=f"CAV {ego} speed")
        ax3.plot(t, [row[ego]["target_speed_mps"] for row in trace["egos"]], "--", label=f"CAV {ego} target")
    ax3.set_ylabel("m/s")
    ax3.set_xlabel("time (s)")
    ax3.legend()
    fig.tight_layout()
    path = out / "run.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    written.append(path)
    if trace.get("users"):
        written.append(write_bev_gif(trace, out / "bev.gif"))
    return written


BEV_COLOURS = {"ego": "tab:red", "cav": "tab:blue", "vehicle": "0.45", "vru": "tab:orange"}


def _boxes(rows: list[list[Any]]) -> np.ndarray:
    """(N, 4, 2) corners of the oriented boxes [id, kind, x, y, yaw, length, width]."""
    a = np.array([r[2:7] for r in rows], dtype=float).reshape(-1, 5)
    x, y, yaw, hl, hw = a[:, 0], a[:, 1], a[:, 2], a[:, 3] / 2, a[:, 4] / 2
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=float)
    lx, ly = local[None, :, 0] * hl[:, None], local[None, :, 1] * hw[:, None]
    return np.stack([x[:, None] + c[:, None] * lx - s[:, None] * ly, y[:, None] + s[:, None] * lx + c[:, None] * ly], axis=-1)


def _lane_outline(pts: np.ndarray, width_m: float) -> np.ndarray:
    """The lane's area: its centre line offset by half the width to either side (vertex normals)."""
    d = np.gradient(pts, axis=0)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
    return np.concatenate([pts + n * width_m / 2, (pts - n * width_m / 2)[::-1]])


def write_bev_gif(trace: dict[str, Any], path: Path, every: int = 2, fps: int = 5,
                  window_m: tuple[float, float] = (120.0, 60.0)) -> Path:
    """Bird's-eye animation of every `every`-th cycle of a trace with per-cycle "users"."""
    users, t = trace["users"], trace["t_s"]
    egos, cavs = set(trace.get("ego_ids", [])), set(trace.get("cavs", []))
    follow = min(egos) if egos else None
    frames = list(range(0, len(users), every))
    fig, ax = plt.subplots(figsize=(8, 4.4))
    for lane in trace.get("lanes", []):
        pts = np.asarray(lane["points"], dtype=float)
        ax.add_patch(plt.Polygon(_lane_outline(pts, lane["width_m"]), closed=True, color="0.85", lw=0, zorder=0))
        ax.plot(pts[:, 0], pts[:, 1], color="0.6", lw=0.5, ls="--", zorder=1)
    boxes = PolyCollection([], edgecolors="k", linewidths=0.5, zorder=2)
    ax.add_collection(boxes)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    labels: list[Any] = []
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in BEV_COLOURS.values()]
    ax.legend(handles, ["ego", "other CAV", "traffic", "pedestrian/cyclist"], loc="upper right", fontsize=7)

    def colour(row: list[Any]) -> str:
        if row[0] in egos:
            return BEV_COLOURS["ego"]
        if row[0] in cavs:
            return BEV_COLOURS["cav"]
        return BEV_COLOURS["vru"] if row[1] in ("pedestrian", "cyclist") else BEV_COLOURS["vehicle"]

    def draw(k: int) -> list[Any]:
        rows = users[k]
        boxes.set_verts(list(_boxes(rows)))
        boxes.set_facecolor([colour(r) for r in rows])
        centre = next((r for r in rows if r[0] == follow), rows[0] if rows else None)
        cx, cy = (centre[2], centre[3]) if centre is not None else (0.0, 0.0)
        ax.set_xlim(cx - window_m[0] / 2, cx + window_m[0] / 2)
        ax.set_ylim(cy - window_m[1] / 2, cy + window_m[1] / 2)
        for label in labels:
            label.remove()
        labels.clear()
        for r in rows:
            if abs(r[2] - cx) < window_m[0] / 2 and abs(r[3] - cy) < window_m[1] / 2:
                labels.append(ax.text(r[2], r[3] + r[6] / 2 + 0.8, str(r[0]), fontsize=6, ha="center", zorder=3))
        ax.set_title(f"t = {t[k]:.1f} s" + (f"  (following CAV {follow})" if follow is not None else ""))
        return [boxes, *labels]

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    anim.save(path, writer=PillowWriter(fps=fps), dpi=70)
    plt.close(fig)
    return path


def write_eval_plots(out: Path, runs: list[dict[str, Any]]) -> list[Path]:
    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    by_method: dict[str, list[Path]] = defaultdict(list)
    for r in runs:
        by_method[r["method"]].append(out / "runs" / f"{r['scenario']}-{r['method']}-{r['seed']}")
    written = []
    fig, ax = plt.subplots(figsize=(8, 4))
    for method, dirs in by_method.items():
        trace = next((tr for d in sorted(dirs) if (tr := _trace(d)) is not None), None)
        if trace is not None:
            ax.plot(trace["t_s"], [b / 1000 for b in trace["v2x_bytes"]], label=method)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("KB on the bus per tick")
    ax.set_title("bandwidth per tick (first run of each method)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(plots / "bandwidth_per_tick.png", dpi=90)
    plt.close(fig)
    written.append(plots / "bandwidth_per_tick.png")
    near = [(m, d) for m, dirs in by_method.items() for d in sorted(dirs) if d.name.startswith("near_miss-")]
    if near:
        fig, ax = plt.subplots(figsize=(8, 4))
        seen = set()
        for method, d in near:
            trace = _trace(d)
            if trace is None or method in seen:
                continue
            seen.add(method)
            for ego, dist in trace["distance"].items():
                ax.plot(dist["t_s"], dist["distance_m"], label=f"{method} (CAV {ego})")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("distance to nearest road user (m)")
        ax.set_title("near_miss")
        ax.legend()
        fig.tight_layout()
        fig.savefig(plots / "near_miss_distance.png", dpi=90)
        plt.close(fig)
        written.append(plots / "near_miss_distance.png")
    for method, dirs in by_method.items():
        written += write_run_plots(sorted(dirs)[0], plots / f"controls-{method}")
    return written
