"""`uncap bench --only fleet [--quick] --out FILE`: how the fleet SIL scales on this machine.

* lock-step: simulated seconds per wall second of `uncap sim fleet` (method uncap, rules planner,
  sensor perception) with 4, 16 and 64 CAVs, over a shortened run (the fleet scenario with its time
  limit cut to `lockstep_sim_s`); wall time from the first cycle, build and write-out excluded.
* real time: deadline misses and cycle-jitter p99 of the node processes with 2, 4 and 8 CAVs, on
  udp_multicast in a private network namespace (if this process is not in one, the real-time
  half re-runs itself inside vcan_setup/netns-run.sh); the world process's own figures beside them.

The figures depend on the machine and on whatever else runs on it; the result says how many CPUs
there were and the load average before each run.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from firmware_py.can.bus import DEFAULT_MULTICAST_GROUP, multicast_route_device
from hil_sim.scenarios import SCENARIO_DIR

REPO = Path(__file__).resolve().parents[3]
LOCKSTEP_CAVS = (4, 16, 64)
REALTIME_CAVS = (2, 4, 8)


def _short_fleet(folder: Path, sim_s: float) -> Path:
    doc = yaml.safe_load((SCENARIO_DIR / "fleet.yaml").read_text())
    doc["time_limit_s"] = sim_s
    path = folder / "short" / "fleet.yaml"  # a scenario file is named after its scenario
    path.parent.mkdir(exist_ok=True)
    path.write_text(yaml.safe_dump(doc))
    return path


def _options(n: int) -> Any:
    from hil_sim.sil.runner import SimOptions
    return SimOptions(planner="rules", perception="sensor", params={"n_cavs": float(n)})


def lockstep(n: int, sim_s: float, folder: Path) -> dict[str, Any]:
    from hil_sim.sil.runner import build, step_cycle
    scenario = _short_fleet(folder, sim_s)
    sim = build(str(scenario), "uncap", 0, folder / f"lockstep-{n}", _options(n))
    world = sim.world
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    try:
        cycle = 0
        while not world.done:  # runner.run_sim's loop, timed without the build and the write-out
            step_cycle(sim, cycle)
            cycle += 1
        wall = time.perf_counter() - t0
        frames = sim.recorder.v2x_frames
    finally:
        sim.recorder.close()
    return {"n_cavs": n, "sim_s": world.t_s, "wall_s": round(wall, 3), "sim_s_per_wall_s": round(world.t_s / wall, 3),
            "wall_ms_per_cycle": round(wall / max(world.steps, 1) * 1e3, 2), "v2x_frames": frames,
            "loadavg_1min_before": round(load, 2)}


def realtime(n: int, duration_s: float, folder: Path) -> dict[str, Any]:
    from hil_sim.sil.realtime.supervisor import run_realtime
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    m = run_realtime("fleet", "uncap", 0, folder / f"realtime-{n}", _options(n), interface="udp_multicast",
                     duration_s=duration_s)
    d = m["details"]
    nodes = d["nodes"]
    return {"n_cavs": n, "duration_s": duration_s, "processes": n + 2, "deadline_misses": m["deadline_misses"],
            "cycles": sum(v["cycles"] for v in nodes.values()),
            "cycle_jitter_p99_ms": round(m["cycle_jitter_p99_ms"], 3),
            "per_node_jitter_p99_ms": {a: round(v["cycle_jitter_p99_ms"], 3) for a, v in nodes.items()},
            "node_cycle_exec_p99_ms_max": round(max(v["cycle_exec_ms"]["p99"] for v in nodes.values()), 3),
            "world_deadline_misses": d["world_scheduler"]["deadline_misses"],
            "world_jitter_p99_ms": round(d["world_scheduler"]["cycle_jitter_p99_ms"], 3),
            "world_cycle_exec_p99_ms": round(d["world_scheduler"]["cycle_exec_ms"]["p99"], 3),
            "planner_latency_p99_ms": m["planner_latency_p99_ms"], "bus_load_peak": m["bus_load_peak"],
            "wall_s_with_startup": round(time.monotonic() - t0, 1), "loadavg_1min_before": round(load, 2)}


def _in_private_netns() -> bool:
    return multicast_route_device(DEFAULT_MULTICAST_GROUP) == "lo"


def _realtime_part(quick: bool, folder: Path) -> dict[str, Any]:
    duration = 5.0 if quick else 20.0
    if _in_private_netns():
        return {"interface": "udp_multicast (private netns)", "runs": [realtime(n, duration, folder) for n in REALTIME_CAVS]}
    if shutil.which("unshare") is None or subprocess.run(["unshare", "--net", "true"], capture_output=True, check=False).returncode:
        return {"skipped": "no private network namespace here (vcan_setup/netns-run.sh needs root and unshare)"}
    out = folder / "realtime.json"
    cmd = [str(REPO / "vcan_setup" / "netns-run.sh"), sys.executable, "-m", "hil_sim.sil.realtime.bench",
           "--realtime-part", str(out), *(["--quick"] if quick else [])]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1800, check=False)
    if proc.returncode != 0:
        return {"error": f"real-time part exited with {proc.returncode}: {proc.stderr[-2000:]}"}
    return json.loads(out.read_text())


def run(quick: bool = False) -> dict[str, Any]:
    sim_s = 2.0 if quick else 10.0
    with tempfile.TemporaryDirectory(prefix="uncap-fleet-bench-") as tmp:
        folder = Path(tmp)
        steps = [lockstep(n, sim_s, folder) for n in LOCKSTEP_CAVS]
        rt = _realtime_part(quick, folder)
    return {"machine": {"cpus": os.cpu_count(), "note": "shared machine: other work may run beside the bench"},
            "lockstep": {"scenario": "fleet (time limit cut)", "method": "uncap", "planner": "rules",
                         "perception": "sensor", "runs": steps},
            "realtime": rt}


def main(argv: list[str]) -> int:
    if argv[:1] != ["--realtime-part"] or len(argv) < 2:
        print("usage: python -m hil_sim.sil.realtime.bench --realtime-part OUT.json [--quick]", file=sys.stderr)
        return 2
    out = Path(argv[1])
    with tempfile.TemporaryDirectory(prefix="uncap-fleet-rt-") as tmp:
        result = _realtime_part("--quick" in argv, Path(tmp))
    out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
