"""Lock-step SIL: one process, one simulated clock, every CAV's node on one virtual CAN FD bus.

Each cycle (10 Hz): the SIL sends each CAV's EGO_STATE and EGO_GOAL on its vehicle bus (from the
world), every node runs one cycle (receive ... transmit), the attackers of a fault plan step, the
SIL reads each node's VEHICLE_COMMAND and hands it to the CAV's low-level control, and the world
steps. A bus tap records the cooperation bus and every vehicle bus into one candump log. A fault
plan (`SimOptions.faults`, or the scenario's `faults:` key) puts bus faults under the nodes,
attackers on the bus and kills nodes (hil_sim/sil/fault_wiring.py). Deterministic: the same
scenario, method, seed and plan give the same metrics and the same log bytes.
"""

from __future__ import annotations

import itertools
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from firmware_py.can.candump_log import CandumpWriter
from firmware_py.can.codec import Codec
from firmware_py.clock import SimulatedClock
from firmware_py.config import NodeConfig
from firmware_py.model_worker_child import WorkerSpec
from firmware_py.node import VehicleNode
from firmware_py.planning.async_planner import (
    WORKER_SPEC_FN,
    WORKER_SPEC_INIT,
    AsyncLlmPlanner,
)
from firmware_py.planning.config import PlannerConfig, PlannerKind
from firmware_py.planning.rules import RulesPlanner
from hil_sim.faults_plan import FaultPlan
from hil_sim.scenarios import load_scenario
from hil_sim.sil.fault_wiring import FaultWiring
from hil_sim.sil.lockstep_worker import LockstepWorker
from hil_sim.sil.methods import stages_for
from hil_sim.sil.perceivers import CameraPerceiver, SensorPerceiver
from hil_sim.sil.run_metrics import RunRecorder
from hil_sim.sil.vehicle_link import VehicleLink
from hil_sim.world.world import World

log = logging.getLogger(__name__)
_ids = itertools.count()


@dataclass(frozen=True)
class SimOptions:
    planner: str = "llm"  # "llm" (the GGUF model bounded by the rules) or "rules"
    model: str | None = None  # a GGUF path or known model name; None: the planner's default
    model_latency_s: float = 1.0  # lock-step: a model decision takes effect this long after it is asked
    perception: str = "sensor"  # "sensor" (ground-truth sensor model) or "camera" (renderer + ONNX detector)
    helper_planner: str = "rules"  # helpers (non-ego CAVs) run the rules planner: they are not scored
    node: NodeConfig = field(default_factory=NodeConfig)
    params: dict[str, float] = field(default_factory=dict)  # scenario parameters (e.g. fleet's n_cavs)
    faults: FaultPlan | None = None  # replaces the scenario's `faults:` plan; None: the scenario's (or none)
    faults_name: str | None = None  # the condition's name in metrics and eval tables (e.g. "drop=30%")


def _planner(options: SimOptions, address: int, is_ego: bool) -> Any:
    kind = options.planner if is_ego else options.helper_planner
    config = PlannerConfig(kind=PlannerKind(kind), ego_address=address,
                           **({"model": options.model} if options.model else {}))
    if config.kind is PlannerKind.RULES:
        return RulesPlanner(config.rules, config.targets, address)
    worker = LockstepWorker(WorkerSpec(WORKER_SPEC_FN, WORKER_SPEC_INIT, (config,)), options.model_latency_s)
    return AsyncLlmPlanner(config, worker=worker)


DETECTOR = Path(__file__).resolve().parents[2] / "models" / "detector" / "uncap_yolo.json"
CALIBRATION = Path(__file__).resolve().parents[2] / "models" / "calibration" / "scores.json"


def _perceiver(options: SimOptions, world: World, address: int, seed: int, out_dir: Path) -> Any:
    if options.perception == "camera":
        return CameraPerceiver(world, address, seed, DETECTOR, CALIBRATION)
    return SensorPerceiver(world, address, seed, record=out_dir / f"perception-{address}.jsonl")


def sil_node_config(options: SimOptions, address: int, method: str) -> NodeConfig:
    """A CAV's node configuration in the SIL (also what replay rebuilds): SecOC on, with
    deterministic keys from a seed unless a key file is given; text-stream role for broadcast_text."""
    base = options.node
    seed_keys = 0 if base.key_file is None and base.sil_key_seed is None else base.sil_key_seed
    return NodeConfig(**{**vars(base), "address": address, "vehicle_channel_name": f"veh{address}",
                         "role": "cav_text" if method == "broadcast_text" else base.role, "sil_key_seed": seed_keys})


@dataclass
class SimRun:
    world: World
    nodes: dict[int, VehicleNode]
    links: dict[int, VehicleLink]
    recorder: RunRecorder
    out_dir: Path
    wiring: FaultWiring


def build(scenario: str, method: str, seed: int, out_dir: Path, options: SimOptions = SimOptions()) -> SimRun:
    sc = load_scenario(scenario, **options.params)
    world = World.from_scenario(sc, seed)
    clock = SimulatedClock()
    tag = f"sil-{next(_ids)}"
    out_dir.mkdir(parents=True, exist_ok=True)
    writer = CandumpWriter(out_dir / "bus.log")
    tap = can.Bus(interface="virtual", channel=f"{tag}-v2x")
    buses: list[can.BusABC] = [tap]
    plan = options.faults if options.faults is not None else (
        FaultPlan.from_dict(sc.faults, f"{sc.path.name}: faults") if sc.faults else None)
    plan = plan.reseeded(seed) if plan is not None else None
    node_cfg = options.node
    wiring = FaultWiring(plan, f"{tag}-v2x", clock.now, node_cfg.period_s, node_cfg.nominal_bitrate,
                         node_cfg.data_bitrate)
    nodes: dict[int, VehicleNode] = {}
    links: dict[int, VehicleLink] = {}
    taps: dict[str, can.BusABC] = {"vcan0": tap}
    for cav_id in world.cav_ids:
        address = int(cav_id)
        cfg = sil_node_config(options, address, method)
        v2x = wiring.node_bus(address)
        vehicle_channel = f"{tag}-veh{address}"
        node_side, sim_side = (can.Bus(interface="virtual", channel=vehicle_channel) for _ in range(2))
        taps[f"veh{address}"] = can.Bus(interface="virtual", channel=vehicle_channel)
        buses += [node_side, sim_side]
        cooperation, fuser = stages_for(method, address)
        nodes[address] = VehicleNode(cfg, v2x, node_side, clock, cooperation=cooperation, fuser=fuser,
                                     perceiver=_perceiver(options, world, address, seed, out_dir),
                                     planner=_planner(options, address, address in world.egos))
        links[address] = VehicleLink(sim_side)
    wiring.add_attackers(Codec())
    for address, node in nodes.items():
        node.rx_observer = wiring.observer(address)
    buses += [b for name, b in taps.items() if name != "vcan0"]
    buses += wiring.buses()
    recorder = RunRecorder(scenario=sc.name, method=method, seed=seed, world=world, nodes=nodes, writer=writer,
                           taps=taps, buses=buses, clock=clock, options=options, wiring=wiring,
                           faults_name=options.faults_name or (plan.short_name() if plan is not None else "none"))
    return SimRun(world, nodes, links, recorder, out_dir, wiring)


def step_cycle(sim: SimRun, cycle: int) -> None:
    """One lock-step cycle: ego frames out, every live node, the attackers, the tap, commands, world."""
    world, wiring = sim.world, sim.wiring
    wiring.new_cycle(cycle)
    for address, link in sim.links.items():
        state, ctx = world.ego_state(address), world.route_context(address)
        link.publish(world.t_s, state.x_m, state.y_m, state.heading_rad, state.speed_mps, state.accel_mps2,
                     state.yaw_rate_radps, ctx.goal_xy_m, ctx.zone, ctx.zone_distance_m)
    for address, node in sim.nodes.items():
        if wiring.alive(address, world.t_s):
            t0 = time.perf_counter()
            node.step()
            sim.recorder.node_compute_s.setdefault(address, []).append(time.perf_counter() - t0)
        else:  # killed: it neither reads nor sends; its vehicle keeps the last command it got
            wiring.discard_input(address, node)
        wiring.after_sender(f"node{address}")
    wiring.step_attackers(world.t_s)
    wiring.end_cycle()
    sim.recorder.after_nodes()
    for address, link in sim.links.items():
        command = link.read_commands()
        if command is not None:
            world.apply_command(address, command)
    world.step(sim.nodes[next(iter(sim.nodes))].config.period_s)


def run_sim(scenario: str, method: str, seed: int, out_dir: Path, options: SimOptions = SimOptions(),
            plots: bool = False, max_cycles: int | None = None) -> dict[str, Any]:
    """A whole run (or its first `max_cycles` cycles: short test runs); writes OUT/metrics.json and the rest."""
    sim = build(scenario, method, seed, out_dir, options)
    try:
        cycle = 0
        while not sim.world.done and (max_cycles is None or cycle < max_cycles):
            step_cycle(sim, cycle)
            cycle += 1
        metrics = sim.recorder.finish()
        trace = {**sim.recorder.trace, "distance": sim.recorder.distance_traces()}
        (out_dir / "trace.json").write_text(json.dumps(trace) + "\n")
    finally:
        sim.recorder.close()
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=False) + "\n")
    (out_dir / "run.json").write_text(json.dumps({"scenario": scenario, "method": method, "seed": seed,
                                                  "options": _options_json(options)}, indent=2) + "\n")
    if plots:
        from hil_sim.sil.eval_plots import write_run_plots
        write_run_plots(out_dir, out_dir / "plots")
    return metrics


def _options_json(options: SimOptions) -> dict[str, Any]:
    return {"planner": options.planner, "model": options.model, "model_latency_s": options.model_latency_s,
            "perception": options.perception, "helper_planner": options.helper_planner, "params": options.params,
            "auth": options.node.auth, "faults": options.faults.describe() if options.faults is not None else None,
            "faults_name": options.faults_name}
