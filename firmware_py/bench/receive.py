"""Receive-path cost: microseconds a node spends on one received cooperation frame, by kind of frame.

Kinds: `babble` (a babbling node's 64-byte frame with ID 0x0 and a random payload), `peer_bare` (a
genuine, authenticated BARE of a peer: accepted), `report_for_us` (a genuine OBJECT_REPORT for this
node: accepted), `report_for_other` (the same from one peer to another: not for this node), `bad_mac` (a spoofed BARE, fresh freshness, wrong MAC). Each is
timed two ways on a node built as in the SIL (SecOC on, deterministic keys, no log writer):

* `handle`: `VehicleNode._handle` per frame (the node's own work: checks, bus time, SecOC, codec);
* `receive_task`: the whole receive task over a python-can virtual bus holding the frames (adds
  `recv` and the task's own bookkeeping), divided by the frames;
* `bus_time_add`: the bus-time accounting alone (exact frame length, stuff bits walked), for the
  breakdown.

Frames are distinct (payloads, counters, freshness differ), so nothing is served from the
frame-length cache the way it is when the frame was timed already (`babble_cached`: the same babbled
frames again, as the second receiver in a lock-step process sees them). `babble_logged`: babbled
frames at a node that writes its candump log (`uncap node` does; the SIL's tap writes the log instead).
"""

from __future__ import annotations

import dataclasses
import itertools
import random
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from firmware_py.can.candump_log import CandumpWriter
from firmware_py.can.codec import Codec
from firmware_py.can.keys import sil_keyring
from firmware_py.can.messages import Bare, ObjectReport, ReportedObject
from firmware_py.can.secoc import Authenticator, trailer_layouts
from firmware_py.clock import SimulatedClock
from firmware_py.config import NodeConfig
from firmware_py.node import V2X, VehicleNode

_channels = itertools.count()
T0_S = 1000.0
# the senders' clock moves 0.5 ms between two frames: freshness rises, as on a bus, and a round's frames
# span 1 s, inside the verifier's 2 s resynchronisation tolerance when the receive task reads them at once
FRAME_DT_S = 0.0005


def _node(address: int = 1, room: int | None = None,
          log: CandumpWriter | None = None) -> tuple[VehicleNode, can.BusABC, list[can.BusABC]]:
    n = next(_channels)
    v2x_ch, veh_ch = f"bench-rx-v2x-{n}", f"bench-rx-veh-{n}"
    buses = [can.Bus(interface="virtual", channel=v2x_ch), can.Bus(interface="virtual", channel=veh_ch),
             can.Bus(interface="virtual", channel=v2x_ch)]
    # a receive budget with room for every frame: this measures the cost of a handled frame
    budget = ({"rx_max_frames_per_cycle": room}
              if room is not None and "rx_max_frames_per_cycle" in NodeConfig.__dataclass_fields__ else {})
    cfg = NodeConfig(address=address, sil_key_seed=0, **budget)
    node = VehicleNode(cfg, buses[0], buses[1], SimulatedClock(T0_S), log_writer=log)
    return node, buses[2], buses


def _babble(n: int, seed: int) -> list[tuple[can.Message, float]]:
    rng = random.Random(seed)
    return [(can.Message(arbitration_id=0x0, is_extended_id=True, is_fd=True, bitrate_switch=True,
                         data=rng.getrandbits(512).to_bytes(64, "little")), T0_S) for _ in range(n)]


def _signed(make: Callable[[int], Any], n: int, seed: int, *, flip: bool = False) -> list[tuple[can.Message, float]]:
    codec = Codec()
    auth = Authenticator(sil_keyring(0), layouts=trailer_layouts(codec.v2x_db))
    out = []
    for i in range(n):
        t = T0_S + 100.0 * seed + i * FRAME_DT_S  # another seed, other freshness values: other frames
        frame = auth.protect(codec.encode(make(i)), t)
        if flip:
            frame.data[1] ^= 0x01  # a payload bit: the MAC no longer matches
        out.append((frame, t))
    return out


def _obj(i: int) -> ReportedObject:
    return ReportedObject(object_id=i % 4096, class_conf=(0.81, 0.1, 0.05, 0.04), u_p=0.19, x_m=-209.5 + 0.01 * (i % 100),
                          y_m=240.1, length_m=4.6, width_m=1.9, yaw_rad=-0.1, speed_mps=9.6, age_s=0.1)


def frame_sets(n: int, seed: int) -> dict[str, list[tuple[can.Message, float]]]:
    """The frames of each kind, with the receive time to pass (the sender's send time)."""
    bare = lambda i: Bare(source=2, x_m=-200.0 + 0.01 * (i % 1000), y_m=240.0, speed_mps=12.0, counter=i % 256)
    report = lambda i: ObjectReport(source=2, destination=3, tick=i % 256, objects=(_obj(i), _obj(i + 1)),
                                    counter=i % 256)
    for_us = lambda i: dataclasses.replace(report(i), destination=1)
    return {"babble": _babble(n, seed), "peer_bare": _signed(bare, n, seed), "report_for_us": _signed(for_us, n, seed),
            "report_for_other": _signed(report, n, seed), "bad_mac": _signed(bare, n, seed, flip=True)}


def _copy(frame: can.Message) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, data=bytearray(frame.data), is_extended_id=frame.is_extended_id,
                       is_fd=frame.is_fd, bitrate_switch=frame.bitrate_switch)


def _time_handle(frames: list[tuple[can.Message, float]], log_dir: Path | None = None) -> tuple[float, dict[str, Any]]:
    log = CandumpWriter(log_dir / "bus.log") if log_dir is not None else None
    node, _, buses = _node(log=log)
    node.clock.sleep_until(frames[0][1])
    try:
        t0 = time.perf_counter()
        for frame, t in frames:
            node._handle(V2X, frame, t)
        us = (time.perf_counter() - t0) / len(frames) * 1e6
        return us, {"rejected": dict(node.rx_rejected), "counts": dict(node.rx_counts)}
    finally:
        node.close()
        if log is not None:
            log.close()
        for bus in buses:
            bus.shutdown()


def _time_task(frames: list[tuple[can.Message, float]]) -> tuple[float, dict[str, Any]]:
    node, inject, buses = _node(room=len(frames))
    try:
        for frame, _ in frames:
            inject.send(_copy(frame))
        t = frames[-1][1]
        t0 = time.perf_counter()
        node._task_receive(t)
        us = (time.perf_counter() - t0) / len(frames) * 1e6
        return us, {"rejected": dict(node.rx_rejected), "counts": dict(node.rx_counts)}
    finally:
        node.close()
        for bus in buses:
            bus.shutdown()


def _time_bus_time(frames: list[tuple[can.Message, float]]) -> float:
    """`RollingBusTime.add` alone (the exact frame length of each received frame), for the breakdown."""
    node, _, buses = _node()
    try:
        t0 = time.perf_counter()
        for frame, _ in frames:
            node.bus_time.add(frame, own=False)
        return (time.perf_counter() - t0) / len(frames) * 1e6
    finally:
        node.close()
        for bus in buses:
            bus.shutdown()


def _summary(samples: list[float]) -> dict[str, float]:
    return {"median_us": round(statistics.median(samples), 2), "min_us": round(min(samples), 2)}


def run(quick: bool = False) -> dict[str, Any]:
    n, rounds = (300, 3) if quick else (2000, 5)
    out: dict[str, Any] = {"frames_per_round": n, "rounds": rounds, "kinds": {}}
    for r in range(rounds):
        # separate frames for each way of timing, so none finds another's frames in the frame-length cache
        sets, task_sets, bt_sets = frame_sets(n, seed=r), frame_sets(n, seed=1000 + r), frame_sets(n, seed=2000 + r)
        sets = {"babble": sets["babble"], "babble_cached": sets["babble"], **sets,  # right after: cached
                "babble_logged": frame_sets(n, seed=3000 + r)["babble"]}
        for kind, frames in sets.items():
            slot = out["kinds"].setdefault(kind, {"handle": [], "receive_task": [], "bus_time_add": []})
            with tempfile.TemporaryDirectory() as tmp:
                us, outcome = _time_handle(frames, Path(tmp) if kind == "babble_logged" else None)
            slot["handle"].append(us)
            slot["outcome_last_round"] = outcome
        for kind, frames in task_sets.items():
            slot = out["kinds"][kind]
            us, slot["receive_task_outcome_last_round"] = _time_task(frames)
            slot["receive_task"].append(us)
            slot["bus_time_add"].append(_time_bus_time(bt_sets[kind]))
    for kind, slot in out["kinds"].items():
        for way in ("handle", "receive_task", "bus_time_add"):
            slot[way] = _summary(slot[way]) if slot[way] else None
    base = out["kinds"]["peer_bare"]["handle"]["median_us"]
    out["ratio_to_peer_bare"] = {k: round(s["handle"]["median_us"] / base, 3) for k, s in out["kinds"].items()}
    return out


bench = run


if __name__ == "__main__":
    import json
    print(json.dumps(run(quick=True), indent=2))
