"""Render time per frame: `python -m hil_sim.camera.bench [--frames N] [--scale 1.0]`.

Renders random data-set scenes (seeded; about 19 road users, 28 props, 113 ground patches) twice:
`cold` builds every object's shape (a data set's case), `steady` renders them again with shapes
cached. And a SIL-like case: the same 20 road users on a straight road, frame after frame.

`perception(quick)` is `uncap bench --only perception` where the simulator is installed (entry
point group `uncap.benches`, pyproject.toml): the runtime's own perception bench
(firmware_py.perception.bench: detector and localization + tracking) plus these render figures and
the machine's load average, so that one command gives the issue's three figures. A vehicle
without the simulator runs the runtime's bench alone.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hil_sim.camera.geometry import Intrinsics, Pose2D
from hil_sim.camera.look import Look
from hil_sim.camera.renderer import Camera, Renderer, RoadUser
from hil_sim.camera.scenes import random_scene, sample_dims, straight_road


def sil_like(rng: np.random.Generator, n_users: int = 20) -> tuple[list[RoadUser], tuple]:
    """What the SIL draws: road users on and beside a straight road, no props."""
    classes = ["car"] * 10 + ["truck"] * 3 + ["pedestrian"] * 4 + ["cyclist"] * 3
    users = []
    for i in range(n_users):
        cls = classes[i % len(classes)]
        users.append(RoadUser(i + 1, cls, float(rng.uniform(3, 80)), float(rng.uniform(-9, 9)),
                              float(rng.choice([0.0, np.pi]) + rng.normal(0, 0.1)), *sample_dims(cls, rng)))
    return users, straight_road(-30.0, 0.0, 0.0, 250.0, lanes_fwd=2, lanes_back=2)


def measure_sil(frames: int = 100, scale: float = 1.0, seed: int = 12) -> dict:
    """20 road users on a straight road, the same users frame after frame (shapes cached)."""
    r = Renderer(Camera(Intrinsics.default().scaled(scale)))
    users, ground = sil_like(np.random.default_rng(seed))
    look = Look()
    ts = []
    for i in range(frames + 5):
        moved = [u._replace(x_m=u.x_m + 0.1 * i) for u in users]
        t0 = time.perf_counter()
        r.render(Pose2D(0.1 * i, 0.0, 0.0), moved, look, ground=ground, rng=np.random.default_rng(i))
        ts.append((time.perf_counter() - t0) * 1e3)
    ts = ts[5:]
    return {"road_users": len(users), "ground_patches": len(ground), "ms_p50": float(np.percentile(ts, 50)),
            "ms_p99": float(np.percentile(ts, 99))}


def measure(frames: int = 100, scale: float = 1.0, seed: int = 11) -> dict:
    r = Renderer(Camera(Intrinsics.default().scaled(scale)))
    scenes = [random_scene(np.random.default_rng([seed, i])) for i in range(frames)]
    out: dict = {"width_px": r.camera.intrinsics.width_px, "height_px": r.camera.intrinsics.height_px,
                 "frames": frames, "road_users_mean": float(np.mean([len(s.road_users) for s in scenes])),
                 "props_mean": float(np.mean([len(s.props) for s in scenes])),
                 "ground_patches_mean": float(np.mean([len(s.ground) for s in scenes]))}
    for label in ("cold", "steady"):
        ts = []
        for sc in scenes:
            t0 = time.perf_counter()
            r.render(sc.ego, sc.road_users, sc.look, sc.props, sc.ground, None, sc.mount)
            ts.append((time.perf_counter() - t0) * 1e3)
        out[f"{label}_ms_p50"] = float(np.percentile(ts, 50))
        out[f"{label}_ms_p99"] = float(np.percentile(ts, 99))
        out[f"{label}_ms_mean"] = float(np.mean(ts))
    return out


def perception(quick: bool = False) -> dict:
    """The runtime's perception bench, the render time of a 400x300 frame, and the load it ran under."""
    import os

    from firmware_py.perception.bench import run as runtime_bench

    load_before = os.getloadavg()[0]
    out = runtime_bench(quick=quick)
    frames = 20 if quick else 100
    out["render_400x300"] = {"sil_like": measure_sil(frames), "random_scenes": measure(frames)}
    out["load_average_1min"] = {"before": round(load_before, 2), "after": round(os.getloadavg()[0], 2),
                                "cpus": os.cpu_count()}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--scale", type=float, default=1.0, help="of the default 400x300 camera (2.0: 800x600)")
    args = ap.parse_args(argv)
    print(json.dumps({"random_scenes": measure(args.frames, args.scale),
                      "sil_like": measure_sil(args.frames, args.scale)}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
