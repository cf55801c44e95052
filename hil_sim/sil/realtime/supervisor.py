"""`uncap sim SCENARIO --realtime`: the parent of a real-time run.

It creates one shared-memory frame channel per CAV, opens its bus tap, starts the world process
and one node process per CAV (forked: see `Children`; each runs world_proc.main / node_proc.main,
which `python -m hil_sim.sil.realtime.world_proc SPEC` runs as well; logs in OUT/rt/), waits until every child says it is ready, gives them one start time, and waits for the
world to end the run. Then it sends SIGTERM to each node by its PID, waits for each (SIGKILL, to
its own children only, after `stop_timeout_s`), merges the stats files each process wrote into
OUT/metrics.json (hil_sim/sil/realtime/metrics.py), and removes the shared memory, whatever
happened. A fault plan (`--faults`, `--attacker`, or the scenario's `faults:` key) adds one
process per attacker (attacker_proc.py), puts each node's bus faults in that node's process
(node_faults.py), and has this parent SIGKILL node ADDR's process `at_s` seconds after go for
each `kill` entry: the rest run on, and the killed node is listed in details.killed. Real time is not deterministic: two runs with the same seed differ in timing, so in
which cycle a node sees a frame, and so possibly in what it decides.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import multiprocessing.process
import os
import secrets
import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from firmware_py.can.candump_log import CandumpWriter
from firmware_py.perception.shm_frames import create_channel, unlink_channel
from hil_sim.faults_attackers import kill_process
from hil_sim.faults_plan import FaultPlan
from hil_sim.scenarios import load_scenario
from hil_sim.sil.realtime import attacker_proc, node_proc, world_proc
from hil_sim.sil.realtime.metrics import assemble
from hil_sim.sil.realtime.publishers import slot_bytes
from hil_sim.sil.realtime.spec import RtSpec, write_json_atomic
from hil_sim.sil.realtime.tap import BusTap
from hil_sim.sil.realtime.udp_drops import socket_drops
from hil_sim.world.world import World


class RealtimeRunError(RuntimeError):
    """A child failed to start or the run could not finish; the message names the child and its log."""


def make_spec(scenario: str, method: str, seed: int, out_dir: Path, *, interface: str, channel: str | None,
              options: Any, duration_s: float | None) -> RtSpec:
    from hil_sim.sil.realtime.buses import BusMap
    sc = load_scenario(scenario, **options.params)
    world = World.from_scenario(sc, seed)
    cavs = world.cav_ids
    buses = BusMap.default(interface, channel, cavs)
    plan = getattr(options, "faults", None)  # --faults; else the scenario's own `faults:` key, as lock-step
    if plan is None and sc.faults:
        plan = FaultPlan.from_dict(sc.faults, f"{sc.path.name}: faults")
    if plan is not None and plan.attacker_specs:
        from firmware_py.can.codec import Codec
        plan.attackers(Codec())  # a bad attacker is refused here, with its key, not in its process
    for kill in plan.kills if plan is not None else ():
        if kill.node not in cavs:
            raise ValueError(f"faults.kill: node {kill.node} is not a CAV of this run (CAVs: {', '.join(map(str, cavs))})")
    name = getattr(options, "faults_name", None) or (plan.short_name() if plan is not None else "none")
    return RtSpec(scenario=scenario, method=method, seed=seed, out_dir=str(out_dir), interface=interface,
                  channel=buses.channel, cavs=cavs, egos=tuple(world.egos), run_id=f"{os.getpid()}-{secrets.token_hex(3)}",
                  perception=options.perception, planner=options.planner, helper_planner=options.helper_planner,
                  model=options.model, params=dict(options.params), duration_s=duration_s,
                  period_s=options.node.period_s, auth=options.node.auth,
                  faults=plan.reseeded(seed).describe() if plan is not None else None, faults_name=name)


def _tail(path: Path, n: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return "(no log)"


def _child(log: str, main: Callable[[list[str]], int], argv: list[str]) -> None:
    """A forked child: its output to its own log, then the process's main."""
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115 - for the life of the process
    sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, force=True,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    sys.exit(main(argv))


class Children:
    """The processes this run started, by name; only these are ever signalled. They are forked
    from this process once it has imported the node and world code (a fresh interpreter per child
    costs seconds on the host and about half a minute in the VM); each child then opens its own
    buses and shared memory. Fork happens before the tap thread starts: no thread is copied."""

    def __init__(self, spec: RtSpec) -> None:
        self.spec = spec
        self.procs: dict[str, multiprocessing.process.BaseProcess] = {}
        self.logs: dict[str, Path] = {}
        self.killed: list[dict[str, Any]] = []  # the plan's kills, as they happened
        self._ctx = multiprocessing.get_context("fork")

    def start(self, name: str, main: Callable[[list[str]], int], *args: str) -> None:
        log = self.spec.rt_dir / f"{name}.log"
        sys.stdout.flush()
        sys.stderr.flush()
        p = self._ctx.Process(target=_child, args=(str(log), main, [str(self.spec.rt_dir / "spec.json"), *args]),
                              name=f"uncap-{name}")
        p.start()
        self.procs[name] = p
        self.logs[name] = log

    def failed(self) -> str | None:
        dead = {f"node-{k['node']}" for k in self.killed}
        for name, p in self.procs.items():
            if p.exitcode not in (None, 0) and name not in dead:
                return f"{name} (pid {p.pid}) exited with {p.exitcode}; its log {self.logs[name]}:\n{_tail(self.logs[name])}"
        return None

    def wait_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while True:
            missing = [n for n in self.procs if not (self.spec.rt_dir / f"ready-{n}").exists()]
            if not missing:
                return
            if (why := self.failed()) is not None:
                raise RealtimeRunError(f"a process failed while starting: {why}")
            if time.monotonic() > deadline:
                raise RealtimeRunError(f"not ready after {timeout_s:.0f} s: {', '.join(missing)} (logs in {self.spec.rt_dir})")
            time.sleep(0.05)

    def stop(self, names: list[str], timeout_s: float) -> None:
        for name in names:
            p = self.procs[name]
            if p.exitcode is None:
                p.terminate()  # SIGTERM to this child's PID
        deadline = time.monotonic() + timeout_s
        for name in names:
            p = self.procs[name]
            p.join(timeout=max(0.1, deadline - time.monotonic()))
            if p.exitcode is None:
                p.kill()  # SIGKILL, to this child only
                p.join(timeout=10)

    def kill_due(self, kills: list[tuple[float, int]], t_s: float) -> None:
        """SIGKILL (not SIGTERM: nothing of it runs after) each node whose time has come; reap it."""
        while kills and kills[0][0] <= t_s:
            at_s, address = kills.pop(0)
            record = kill_process(self.procs[f"node-{address}"], t_s)
            self.killed.append({"node": address, "at_s": at_s, "t_s": round(t_s, 4), "pid": record.pid,
                                "exit_code": record.exit_code})

    def exit_codes(self) -> dict[str, int | None]:
        return {name: p.exitcode for name, p in self.procs.items()}


def run_realtime(scenario: str, method: str, seed: int, out_dir: Path, options: Any, *, interface: str = "udp_multicast",
                 channel: str | None = None, duration_s: float | None = None, ready_timeout_s: float = 300.0,
                 stop_timeout_s: float = 30.0, start_delay_s: float = 0.5) -> dict[str, Any]:
    out_dir.mkdir(parents=True, exist_ok=True)
    spec = make_spec(scenario, method, seed, out_dir, interface=interface, channel=channel, options=options,
                     duration_s=duration_s)
    for old in spec.rt_dir.glob("*"):
        if old.is_file():
            old.unlink()  # an earlier run's ready files would start this one too early
    spec.write()
    channels = []
    tap: BusTap | None = None
    children = Children(spec)
    nodes = [f"node-{a}" for a in spec.cavs]
    plan = spec.fault_plan()
    attackers = [f"attacker-{i}" for i in range(len(plan.attacker_specs) if plan is not None else 0)]
    kills = sorted((k.at_s, k.node) for k in plan.kills) if plan is not None else []
    try:
        for a in spec.cavs:
            channels.append(create_channel(spec.shm_name(a), slot_bytes(spec.perception)))
        tap = BusTap(spec.buses, CandumpWriter(out_dir / "bus.log"))  # opened first: no frame is missed
        children.start("world", world_proc.main)
        for a in spec.cavs:
            children.start(f"node-{a}", node_proc.main, str(a))
        for i, name in enumerate(attackers):
            children.start(name, attacker_proc.main, str(i))
        tap.start()  # its thread only after every fork
        children.wait_ready(ready_timeout_s)
        t_go = time.monotonic() + start_delay_s
        tap.t_ref = t_go
        write_json_atomic(spec.rt_dir / "go.json", {"t_go": t_go})
        limit = (duration_s if duration_s is not None else load_scenario(scenario, **options.params).time_limit_s)
        world = children.procs["world"]
        end = t_go + limit * 3 + 60.0  # a world that misses every other release still ends well before this
        while world.exitcode is None:
            children.kill_due(kills, time.monotonic() - t_go)
            if (why := children.failed()) is not None:
                raise RealtimeRunError(f"a process failed during the run: {why}")
            if time.monotonic() > end:
                raise RealtimeRunError(f"the world did not end the run in {end - t_go:.0f} s")
            time.sleep(0.05)
        t_end = time.monotonic() - t_go
        if world.exitcode != 0:
            raise RealtimeRunError(f"the world exited with {world.exitcode}:\n{_tail(children.logs['world'])}")
        drops = socket_drops({"parent": os.getpid(), **{n: p.pid for n, p in children.procs.items()
                                                         if p.exitcode is None}}, inherited=os.getpid()) \
            if interface == "udp_multicast" else None
        children.stop(nodes + attackers, stop_timeout_s)
    finally:
        children.stop(list(children.procs), stop_timeout_s)  # no-op for those already gone
        if tap is not None:
            tap.stop()
        for shm in channels:
            unlink_channel(shm)
    codes = children.exit_codes()
    dead = {k["node"] for k in children.killed}
    node_stats = {}
    for a in spec.cavs:
        path = spec.rt_dir / f"node-{a}.json"
        if a in dead:
            continue  # SIGKILL: it wrote nothing, and said so in details.killed
        if not path.exists():
            raise RealtimeRunError(f"node {a} wrote no stats (exit {codes[f'node-{a}']}); its log:\n"
                                   f"{_tail(children.logs[f'node-{a}'])}")
        node_stats[a] = json.loads(path.read_text())
    attacker_stats = []
    for name in attackers:
        path = spec.rt_dir / f"{name}.json"
        if not path.exists():
            raise RealtimeRunError(f"{name} wrote no stats (exit {codes[name]}); its log:\n{_tail(children.logs[name])}")
        attacker_stats.append(json.loads(path.read_text()))
    world_result = json.loads((spec.rt_dir / "world.json").read_text())
    metrics = assemble(spec, {**world_result, "scenario": load_scenario(scenario, **options.params).name},
                       node_stats, {**tap.stats(t_end), "udp_drops": drops}, codes, attacker_stats, children.killed)  # type: ignore[union-attr]
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out_dir / "run.json").write_text(json.dumps({
        "scenario": scenario, "method": method, "seed": seed, "mode": "realtime", "deterministic": False,
        "bus_map": spec.buses.describe(), "spec": asdict(spec)}, indent=2) + "\n")
    return metrics
