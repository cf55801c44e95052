"""The run description the parent hands every child process (a JSON file named on its command
line), and the start handshake: each child writes `ready-NAME` when its buses, shared memory and
models are open; the parent then writes `go.json` with a start time on the shared monotonic clock
(CLOCK_MONOTONIC is one clock for every process on a host), and every process starts its 10 Hz
schedule from that instant: the world on the grid, the nodes `node_phase_s` after it, so that a
node's cycle finds the state the world has just published."""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from hil_sim.faults_plan import FaultPlan
from hil_sim.sil.realtime.buses import BusMap


@dataclass(frozen=True)
class RtSpec:
    scenario: str
    method: str
    seed: int
    out_dir: str
    interface: str
    channel: str
    cavs: tuple[int, ...]
    egos: tuple[int, ...]
    run_id: str  # names this run's shared-memory segments
    perception: str = "sensor"
    planner: str = "rules"
    helper_planner: str = "rules"
    model: str | None = None
    params: dict[str, float] = field(default_factory=dict)
    duration_s: float | None = None  # None: until the scenario ends (time limit, or every CAV done)
    period_s: float = 0.1
    node_phase_s: float = 0.03
    auth: bool = True  # SecOC on every node (`--no-auth` turns it off)
    faults: dict[str, Any] | None = None  # the run's fault plan, FaultPlan.describe() (seeds already mixed)
    faults_name: str = "none"  # the condition's name in metrics.json

    @property
    def rt_dir(self) -> Path:
        return Path(self.out_dir) / "rt"

    @property
    def buses(self) -> BusMap:
        return BusMap(self.interface, self.channel, tuple(self.cavs))

    def fault_plan(self) -> FaultPlan | None:
        return FaultPlan.from_dict(self.faults, "spec.faults") if self.faults is not None else None

    def shm_name(self, address: int) -> str:
        return f"uncap-{self.run_id}-cav{address}"

    def write(self) -> Path:
        self.rt_dir.mkdir(parents=True, exist_ok=True)
        path = self.rt_dir / "spec.json"
        path.write_text(json.dumps(asdict(self), indent=2) + "\n")
        return path

    @classmethod
    def read(cls, path: Path) -> RtSpec:
        raw: dict[str, Any] = json.loads(Path(path).read_text())
        raw["cavs"], raw["egos"] = tuple(raw["cavs"]), tuple(raw["egos"])
        return cls(**raw)


def write_json_atomic(path: Path, value: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(value, indent=2) + "\n")
    os.replace(tmp, path)


def mark_ready(spec: RtSpec, name: str) -> None:
    write_json_atomic(spec.rt_dir / f"ready-{name}", {"pid": os.getpid()})


def wait_for_go(spec: RtSpec, stop: threading.Event | None = None, timeout_s: float = 600.0) -> float | None:
    """Block until the parent's go.json appears; return its start time (monotonic seconds), or
    None if `stop` is set first (the parent gave up on the run while this child waited)."""
    path = spec.rt_dir / "go.json"
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        if stop is not None and stop.is_set():
            return None
        if time.monotonic() > deadline:
            raise TimeoutError(f"no {path} after {timeout_s:.0f} s: the parent did not start the run")
        time.sleep(0.02)
    return float(json.loads(path.read_text())["t_go"])
