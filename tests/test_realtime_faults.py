"""Fault plans in the real-time SIL (hil_sim/sil/realtime: node_faults.py, attacker_proc.py,
attack_match.py, fault_metrics.py, the supervisor's kills). The fault layer under a real
Notifier thread on python-can's virtual bus (host), then whole runs on udp_multicast in a private
network namespace, as tests/test_realtime_sil.py runs them. Real time is not deterministic, so the
run tests check what holds in any run."""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from conftest import REPO, run_cli
from test_realtime_sil import _netns_works

from firmware_py.can.candump_log import read_candump
from hil_sim.faults import FaultyBus
from hil_sim.sil.realtime.attack_match import attacker_verdicts, match
from hil_sim.sil.realtime.node_faults import RealtimeFaultyBus

netns = pytest.mark.skipif(not _netns_works(), reason="cannot create a network namespace here (needs root and unshare)")


class _Arrivals(can.Listener):
    def __init__(self) -> None:
        self.q: queue.SimpleQueue[tuple[float, can.Message]] = queue.SimpleQueue()

    def on_message_received(self, msg: can.Message) -> None:
        self.q.put((time.monotonic(), msg))


def _delivery_s(bus_cls: type[FaultyBus], faults: str, *, tx: bool, channel: str) -> float:
    """Send one frame through a faulty bus read by a Notifier thread (as VehicleNode's threaded
    receive reads it: timeout 0.05 s) on an otherwise idle bus; seconds until it reached the listener."""
    sender, receiver = (can.Bus(interface="virtual", channel=channel) for _ in range(2))
    if tx:
        faulty = bus_cls(sender, faults, time.monotonic, rx=False, tx=True, tx_faults=faults)
        reader, writer = receiver, faulty
    else:
        faulty = bus_cls(receiver, faults, time.monotonic)
        reader, writer = faulty, sender
    arrivals = _Arrivals()
    notifier = can.Notifier(reader, [arrivals], timeout=0.05)
    listen = can.Notifier(faulty, [], timeout=0.05) if tx else None  # a tx-faulty node's own Notifier
    try:
        time.sleep(0.12)  # the threads are waiting on the bus
        t0 = time.monotonic()
        writer.send(can.Message(arbitration_id=0x123, is_extended_id=True, data=b"\x01\x02"))
        t1, msg = arrivals.q.get(timeout=2.0)
        assert bytes(msg.data) == b"\x01\x02"
        return t1 - t0
    finally:
        for n in (notifier, listen):
            if n is not None:
                n.stop()
        faulty.shutdown()
        for bus in (sender, receiver):
            bus.shutdown()


def test_a_delayed_frame_leaves_the_fault_layer_when_due_under_the_receive_thread():
    got = [_delivery_s(RealtimeFaultyBus, "delay=80ms", tx=False, channel=f"rtf-rx-{i}") for i in range(3)]
    assert all(0.0795 <= d < 0.080 + 0.015 for d in got), got  # hold_poll_s 5 ms, plus a loaded machine
    tx = _delivery_s(RealtimeFaultyBus, "delay=80ms", tx=True, channel="rtf-tx")
    assert 0.0795 <= tx < 0.095, tx  # an own frame held by a tx delay goes out from the receive thread


def test_attack_matching_counts_the_copy_not_its_genuine_original():
    sent = [["aa", 10.0], ["bb", 10.1]]  # a replayer sent aa and bb at 10.0 s and 10.1 s
    received = [["aa", 9.05, "accepted"],  # the genuine aa, a second earlier
                ["aa", 10.03, "stale_freshness"], ["bb", 10.12, "counter_jump"], ["cc", 10.2, "accepted"]]
    assert match(sent, received) == {"stale_freshness": 1, "counter_jump": 1}
    lost = [["aa", 9.05, "accepted"]]  # the copy never arrived at this node
    v = attacker_verdicts(sent, {1: received, 2: lost})
    assert (v["delivered_to_nodes"], v["accepted_by_nodes"], v["fraction_rejected"]) == (2, 0, 1.0)
    assert v["by_receiver"] == {"1": {"counter_jump": 1, "stale_freshness": 1}, "2": {}}


def test_a_bad_fault_key_or_a_kill_of_no_such_node_is_refused_with_its_name(tmp_path):
    out = run_cli("sim", "hw_merge", "--realtime", "--faults", "dorp=0.1")
    assert out.returncode == 2 and "dorp" in out.stderr
    out = run_cli("sim", "hw_merge", "--realtime", "--attacker", "kind=spoofer,victim=2,mode=x,bare={x_m: 1, y_m: 2}")
    assert out.returncode == 2 and "spoofer mode 'x'" in out.stderr, out.stderr
    plan = tmp_path / "kill9.yaml"
    plan.write_text("faults:\n  kill:\n    - {node: 9, at_s: 1.0}\n")
    out = run_cli("sim", "hw_merge", "--realtime", "--faults", str(plan), "--out", str(tmp_path / "o"))
    assert out.returncode == 2 and "node 9 is not a CAV" in out.stderr


def _run(out: Path, *args: str, duration: str = "3") -> dict:
    proc = subprocess.run([str(REPO / "vcan_setup" / "netns-run.sh"), sys.executable, "-m", "firmware_py.cli", "sim",
                           "hw_merge", "--realtime", "--planner", "rules", "--duration", duration, "--out", str(out),
                           *args], cwd=REPO, capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return json.loads((out / "metrics.json").read_text())


def _frames_read(m: dict) -> int:
    """Frames the nodes took in on both buses (the vehicle bus carries the same in every run)."""
    return sum(n["rx_frames"] for n in m["details"]["nodes"].values())


@pytest.mark.netns
@netns
def test_half_the_frames_dropped_in_real_time(tmp_path):
    base = _run(tmp_path / "none")
    drop = _run(tmp_path / "drop", "--faults", "drop=50%")
    assert base["faults"] == "none" and base["fault_frames_dropped"] == 0
    assert drop["faults"] == "drop=50%" and drop["details"]["faults"]["plan"]["rx"] == "drop=0.5"  # seed 0
    layer = drop["details"]["faults"]["fault_layer"]
    assert set(layer) == {"1", "2"}
    seen = sum(s["rx"]["seen"] for s in layer.values())
    assert drop["fault_frames_dropped"] == sum(s["rx"]["dropped"] for s in layer.values())
    assert 0.3 * seen < drop["fault_frames_dropped"] < 0.7 * seen, (drop["fault_frames_dropped"], seen)
    for s in layer.values():  # every frame the layer saw was dropped, released or is still held
        assert s["rx"]["released"] + s["pending"] == s["rx"]["seen"] - s["rx"]["dropped"]
    # half of `seen` is gone. Per cycle run: two real-time runs differ by a few cycles on a loaded machine
    cycles = {name: sum(n["cycles"] for n in m["details"]["nodes"].values()) for name, m in (("base", base), ("drop", drop))}
    assert _frames_read(drop) / cycles["drop"] < (_frames_read(base) - 0.2 * seen) / cycles["base"]
    assert drop["deadline_misses"] >= 0 and drop["stale_peer_max_age_periods"] in (None, *range(11))


@pytest.mark.netns
@netns
def test_a_node_process_killed_mid_run_is_gone_and_the_rest_run_to_the_end(tmp_path):
    plan = tmp_path / "kill.yaml"
    plan.write_text("faults:\n  kill:\n    - {node: 2, at_s: 1.5}\n")
    m = _run(tmp_path / "run", "--faults", str(plan), duration="4")
    d = m["details"]
    (kill,) = d["killed"]
    assert kill["node"] == 2 and kill["exit_code"] == -9 and 1.5 <= kill["t_s"] < 1.8
    assert d["exit_codes"]["node-2"] == -9 and d["exit_codes"]["node-1"] == 0
    with pytest.raises(ProcessLookupError):
        os.kill(kill["pid"], 0)  # reaped: no such process any more
    assert not (tmp_path / "run" / "rt" / "node-2.json").exists() and list(d["nodes"]) == ["1"]
    assert d["sim_time_s"] == pytest.approx(4.0) and d["nodes"]["1"]["cycles"] >= 35  # the ego ran to the end
    assert m["rx_rejected"] is None and d["faults"]["counts_lost_with"] == [2]  # its counts died with it
    # the ego used the dead helper's BARE for at most 10 periods, then marked it invalid
    (expiry,) = [e for e in d["faults"]["stale_peers"]["list"] if e["peer"] == 2]
    assert expiry["node"] == 1 and expiry["max_age_periods"] <= 10 and m["stale_peer_max_age_periods"] <= 10
    frames = list(read_candump(tmp_path / "run" / "bus.log"))  # parses to its last line
    helper = [f.timestamp for f in frames if f.channel == "vcan0" and f.arbitration_id & 0xFF == 2]
    ego = [f.timestamp for f in frames if f.channel == "vcan0" and f.arbitration_id & 0xFF == 1]
    assert helper and max(helper) < kill["t_s"] + 0.05 < 3.5 < max(ego)


@pytest.mark.netns
@netns
def test_a_babbler_and_a_spoofer_as_processes_of_their_own(tmp_path):
    plan = tmp_path / "attack.yaml"
    plan.write_text("faults:\n  attackers:\n    - {kind: babbler, per_cycle: 50}\n"
                    "    - {kind: spoofer, victim: 2, object: {x_m: -12.0, y_m: 0.0, speed_mps: 0.0}}\n")
    m = _run(tmp_path / "run", "--faults", str(plan))
    babbler, spoofer = m["details"]["faults"]["attackers"]
    assert babbler["kind"] == "babbler" and babbler["sent"] >= 0.8 * 50 * 30  # 50 a cycle for 3 s
    by_reason = m["details"]["faults"]["rx_rejected_by_reason"]
    assert by_reason.get("unknown_id", 0) >= babbler["sent"] and m["rx_rejected"] >= babbler["sent"]
    assert spoofer["kind"] == "spoofer" and m["attack_frames_sent"] == spoofer["sent"] >= 20
    # each spoofed frame reaches both nodes; SecOC refuses every one (the helper: its own address)
    assert spoofer["sent"] <= m["attack_frames_delivered"] <= 2 * spoofer["sent"]
    assert m["attack_frames_accepted"] == 0 and m["attack_fraction_rejected"] == 1.0
    assert set(spoofer["by_receiver"]["2"]) == {"own_address"}
    assert babbler["pid"] != spoofer["pid"] and m["details"]["exit_codes"]["attacker-0"] == 0
    drops = m["details"]["bus"]["udp_receive_buffer_drops"]  # each process's own sockets, not the tap's it inherited
    assert set(drops["node-1"]) == {"43113", "43114"} and set(drops["node-2"]) == {"43113", "43115"}
    assert set(drops["attacker-0"]) == {"43113"} and set(drops["parent"]) == {"43113", "43114", "43115"}
    frames = list(read_candump(tmp_path / "run" / "bus.log"))
    assert sum(f.arbitration_id == 0 for f in frames) >= 0.9 * babbler["sent"]  # the tap heard the flood
