"""The real-time fleet SIL (hil_sim/sil/realtime): processes on udp_multicast in a private network
namespace (host), and on vcan0 + vcan1..3 inside the VM (marked socketcan). Real time is not
deterministic, so these check what must hold in any run: every key written, deadline statistics
present as numbers, every node's frames on both of its buses, the shared memory gone afterwards."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, run_cli

from firmware_py.can.bus import DEFAULT_MULTICAST_GROUP, multicast_route_device
from firmware_py.can.candump_log import read_candump
from firmware_py.can.codec import Codec
from firmware_py.commands.fleet import bare_senders
from firmware_py.perception.objects import PerceivedObject
from hil_sim.metric_keys import ALL_KEYS, FAULT_KEYS
from hil_sim.sil.realtime.buses import BusMap
from hil_sim.sil.realtime.shm_payloads import (
    pack_detections,
    unpack_detections,
    unpack_header,
)

EGO_STATE, VEHICLE_COMMAND = 0x100, 0x200


def _netns_works() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    return subprocess.run(["unshare", "--net", "true"], capture_output=True, check=False).returncode == 0


def _check_run(out: Path, cavs: set[int], faults: str = "none") -> dict:
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(ALL_KEYS + FAULT_KEYS) <= set(metrics) and metrics["faults"] == faults
    assert isinstance(metrics["deadline_misses"], int) and metrics["deadline_misses"] >= 0
    assert isinstance(metrics["cycle_jitter_p99_ms"], float) and metrics["cycle_jitter_p99_ms"] > 0.0
    assert metrics["planner_latency_p50_ms"] is not None and metrics["frames_sent"] > 0
    d = metrics["details"]
    assert d["mode"] == "realtime" and d["deterministic"] is False
    assert set(d["nodes"]) == {str(a) for a in cavs} and all(n["cycles"] >= 10 for n in d["nodes"].values())
    assert all(code == 0 for code in d["exit_codes"].values()), d["exit_codes"]
    assert all(d["commands_received"][str(a)] >= 5 for a in cavs)  # the world heard every node
    # every node's frames are in bus.log: its BARE on the cooperation bus, its commands on its vehicle bus
    assert bare_senders(out / "bus.log", Codec()) == cavs
    by_bus: dict[str, set[int]] = {}
    for frame in read_candump(out / "bus.log"):
        by_bus.setdefault(frame.channel, set()).add(frame.arbitration_id)
    for a in cavs:
        assert {EGO_STATE, VEHICLE_COMMAND} <= by_bus[f"veh{a}"], by_bus.get(f"veh{a}")
    run = json.loads((out / "run.json").read_text())
    assert not list(Path("/dev/shm").glob(f"uncap-{run['spec']['run_id']}-*"))  # shared memory removed
    return metrics


@pytest.mark.netns
@pytest.mark.skipif(not _netns_works(), reason="cannot create a network namespace here (needs root and unshare)")
def test_a_short_realtime_run_on_udp_multicast_writes_every_metric_and_both_buses(tmp_path):
    out = tmp_path / "rt"
    proc = subprocess.run([str(REPO / "vcan_setup" / "netns-run.sh"), sys.executable, "-m", "firmware_py.cli", "sim",
                           "hw_merge", "--realtime", "--planner", "rules", "--duration", "3", "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=240, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "not deterministic" in proc.stdout
    metrics = _check_run(out, {1, 2})
    assert metrics["details"]["sim_time_s"] == pytest.approx(3.0)
    nodes = metrics["details"]["nodes"]
    assert all(n["perceiver"]["kind"] == "sensor_model_shm" and n["perceiver"]["frames_read"] >= 10
               for n in nodes.values())


def test_realtime_flags_are_refused_without_realtime_and_on_the_virtual_bus():
    out = run_cli("sim", "hw_merge", "--duration", "3")
    assert out.returncode == 2 and "--realtime" in out.stderr
    out = run_cli("sim", "hw_merge", "--realtime", "--plots")
    assert out.returncode == 2 and "lock-step runs" in out.stderr
    with pytest.raises(ValueError, match="udp_multicast or socketcan"):
        BusMap("virtual", "x", (1, 2))


def test_outside_a_namespace_the_multicast_run_names_netns_run(tmp_path):
    if multicast_route_device(DEFAULT_MULTICAST_GROUP) == "lo":
        pytest.skip("multicast stays on lo here (a private namespace already)")
    out = run_cli("sim", "hw_merge", "--realtime", "--planner", "rules", "--duration", "1", "--out", str(tmp_path))
    assert out.returncode == 3 and "netns-run.sh" in out.stderr
    spec = json.loads((tmp_path / "rt" / "spec.json").read_text())
    assert not list(Path("/dev/shm").glob(f"uncap-{spec['run_id']}-*"))  # no shared memory left behind


def test_vehicle_buses_map_one_per_cav():
    udp = BusMap.default("udp_multicast", None, (1, 2, 5))
    assert udp.describe() == {"vcan0": "239.74.163.2:43113", "veh1": "239.74.163.2:43114",
                              "veh2": "239.74.163.2:43115", "veh5": "239.74.163.2:43116"}
    can_map = BusMap.default("socketcan", None, (1, 2, 5))
    assert [can_map.vehicle_channel(a) for a in (1, 2, 5)] == ["vcan1", "vcan2", "vcan3"]
    with pytest.raises(ValueError, match="CAV 9 is not in this run"):
        can_map.vehicle_channel(9)


def test_sensor_records_survive_the_shared_memory_payload():
    objs = [PerceivedObject(object_id=7 + i, class_conf=(0.7, 0.1, 0.1, 0.1), u_p=0.25, x_m=10.5 + i, y_m=-3.25,
                            length_m=4.5, width_m=1.75, yaw_rad=0.5, speed_mps=12.0, t_observed_s=0.0, source=1)
            for i in range(3)]
    data = pack_detections(4.2, (1.0, 2.0, 0.1), objs)
    header = unpack_header(data)
    assert (header["sim_t_s"], header["x_m"], header["heading_rad"]) == (4.2, 1.0, 0.1)
    back = unpack_detections(data, t_observed_s=123.0, source=3)
    assert [(o.object_id, o.x_m, o.y_m, o.source, o.t_observed_s) for o in back] == \
        [(7 + i, 10.5 + i, -3.25, 3, 123.0) for i in range(3)]
    assert back[0].class_conf == pytest.approx((0.7, 0.1, 0.1, 0.1)) and back[0].u_p == pytest.approx(0.25)
    with pytest.raises(ValueError, match="whole number"):
        unpack_detections(data[:-1], 0.0, 1)


@pytest.mark.socketcan
@pytest.mark.slow
def test_three_node_processes_on_vcan0_write_deadline_statistics(tmp_path):
    # CAV k's vehicle bus is vcan<k> (hil_sim/sil/realtime/buses.py): bring them up in the VM.
    for k in (1, 2, 3):
        subprocess.run(["bash", str(REPO / "vcan_setup" / "setup_vcan.sh"), f"vcan{k}"], check=True, timeout=60,
                       capture_output=True)
    out = tmp_path / "rt"
    proc = subprocess.run([sys.executable, "-m", "firmware_py.cli", "sim", "fleet", "--realtime", "--bus", "socketcan",
                           "--planner", "rules", "--param", "n_cavs=3", "--param", "n_traffic=4", "--duration", "3",
                           "--faults", "drop=10%", "--attacker", "kind=babbler,per_cycle=5", "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=540, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    metrics = _check_run(out, {1, 2, 3}, faults="drop=10%+babbler")
    # the fault layer in each node process and a babbler process of its own, on vcan0 too
    (babbler,) = metrics["details"]["faults"]["attackers"]
    assert metrics["fault_frames_dropped"] > 0 and babbler["sent"] > 0
    assert metrics["details"]["faults"]["rx_rejected_by_reason"]["unknown_id"] > 0
    assert json.loads((out / "run.json").read_text())["bus_map"]["veh3"] == "vcan3"
    # Nothing printed: pytest's capture file is an unlinked file on the VM's 9p root, and
    # truncating it once something was written there fails with ENOENT (seen in the VM).


def test_the_fleet_bench_is_registered_for_uncap_bench():
    from firmware_py.commands.bench import available
    assert available()["fleet"] == "hil_sim.sil.realtime.bench:run"
