"""The receive acceptance filter and the per-cycle receive budget (firmware_py/can/rx_filter.py,
VehicleNode._task_receive): refusals by ID cost no CMAC and no decode, change nothing, and a flood
neither starves the vehicle bus nor costs the node its state."""

from __future__ import annotations

import dataclasses
import random

import can
import pytest
from node_harness import make_fleet

from firmware_py.can.codec import Codec
from firmware_py.can.keys import sil_keyring
from firmware_py.can.messages import (
    Bare,
    EgoState,
    ObjectReport,
    SpareRequest,
    VehicleCommand,
)
from firmware_py.can.rejection import RejectReason
from firmware_py.can.rx_filter import AcceptanceFilter, Verdict
from firmware_py.can.secoc import Authenticator
from firmware_py.config import ConfigError, NodeConfig

CODEC = Codec()


def _babble(n: int, seed: int = 0) -> list[can.Message]:
    rng = random.Random(seed)
    return [can.Message(arbitration_id=0x0, is_extended_id=True, is_fd=True, bitrate_switch=True,
                        data=rng.randbytes(64)) for _ in range(n)]


def _state(node) -> tuple:
    tables = tuple(dict(t._entries) for t in (node.peers, node.peer_intents, node.peer_health, node.ego_state,
                                               node.ego_goal))
    return tables, node.verifier.state(), dict(node.codec.counters._last), tuple(node._requests)


# --- the filter alone ------------------------------------------------------------------------
def test_the_filter_takes_its_ids_from_the_dbc():
    f = AcceptanceFilter(CODEC, 1, own_vehicle_ids=(CODEC.dbc_message(VehicleCommand).frame_id,))
    assert f.v2x_keys == {m.frame_id & 0x1FFF0000 for m in CODEC.v2x_db.messages}
    assert f.vehicle_ids == {m.frame_id for m in CODEC.vehicle_db.messages} - {CODEC.dbc_message(VehicleCommand).frame_id}


@pytest.mark.parametrize(("frame", "bus", "verdict"), [
    (CODEC.encode(Bare(source=2)), "v2x", Verdict.ACCEPT),
    (CODEC.encode(SpareRequest(source=2, destination=1)), "v2x", Verdict.ACCEPT),
    (CODEC.encode(SpareRequest(source=2, destination=3)), "v2x", Verdict.NOT_FOR_US),
    (CODEC.encode(ObjectReport(source=3, destination=4)), "v2x", Verdict.NOT_FOR_US),
    (CODEC.encode(Bare(source=1)), "v2x", RejectReason.OWN_ADDRESS),
    (_babble(1)[0], "v2x", RejectReason.UNKNOWN_ID),
    (CODEC.encode(EgoState()), "v2x", RejectReason.WRONG_BUS),
    (CODEC.encode(EgoState()), "vehicle", Verdict.ACCEPT),
    (CODEC.encode(VehicleCommand()), "vehicle", RejectReason.NOT_ALLOWED),
    (can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False, is_fd=True), "vehicle",
     RejectReason.UNKNOWN_ID),
    (CODEC.encode(Bare(source=2)), "vehicle", RejectReason.WRONG_BUS),
])
def test_filter_verdicts(frame, bus, verdict):
    f = AcceptanceFilter(CODEC, 1, own_vehicle_ids=(CODEC.dbc_message(VehicleCommand).frame_id,))
    assert getattr(f, bus)(frame.arbitration_id, frame.is_extended_id) is verdict


# --- in the node -----------------------------------------------------------------------------
@pytest.fixture
def fleet():
    f = make_fleet(addresses=(1, 2, 3))
    f.step(3)
    yield f
    f.close()


def test_an_unknown_id_is_refused_before_the_verifier_and_changes_nothing(fleet):
    node = fleet.nodes[0]
    inject = fleet.injector()
    node._task_receive(fleet.clock.now())  # drain what the others sent: only the babble is left
    before, checks, decodes = _state(node), node.verifier.checks, node.codec.decodes
    for frame in _babble(50):
        inject.send(frame)
    node._task_receive(fleet.clock.now())
    assert node.rx_rejected == {"unknown_id": 50}
    assert _state(node) == before
    assert node.verifier.checks == checks and node.codec.decodes == decodes  # no CMAC, no decode
    assert node.bus_time._cycle_all > 50 * 600 / 2e6  # still bus load: 50 frames of over 600 bits


def test_a_genuine_frame_for_another_node_is_passed_over_by_id_and_taken_by_its_destination(fleet):
    a, _, c = fleet.nodes
    for node in (a, c):
        node._task_receive(fleet.clock.now())
    auth = Authenticator(sil_keyring(0), fleet.clock)
    report = auth.protect(CODEC.encode(ObjectReport(source=2, destination=3, counter=200)), fleet.clock.now())
    fleet.injector().send(report)
    checks, decodes, before = a.verifier.checks, a.codec.decodes, _state(a)
    a._task_receive(fleet.clock.now())
    assert a.rx_counts["not_for_us"] == 1 and not a.rx_rejected
    assert a.verifier.checks == checks and a.codec.decodes == decodes and _state(a) == before
    assert (2, "OBJECT_REPORT") not in a.codec.counters._last
    c._task_receive(fleet.clock.now())  # the same frame at its destination: verified, decoded, taken
    assert c.rx_counts["OBJECT_REPORT"] == 1 and not c.rx_rejected
    assert c.codec.counters._last[(2, "OBJECT_REPORT")] == 200


def test_a_flood_of_decodable_ids_fills_the_budget_and_the_rest_is_dropped_unread():
    cfg = NodeConfig(rx_max_frames_per_cycle=8)
    f = make_fleet(addresses=(1, 2), config=cfg)
    try:
        f.step(3)
        ego, peer = f.nodes
        inject = f.injector()
        flood = [CODEC.encode(Bare(source=9, x_m=float(i), counter=i % 256)) for i in range(200)]  # no MAC
        for frame in flood:
            inject.send(frame)
        checks, vehicle_before = ego.verifier.checks, ego.rx_counts["EGO_STATE"] + ego.rx_counts["EGO_GOAL"]
        ego.step()
        vehicle = ego.rx_counts["EGO_STATE"] + ego.rx_counts["EGO_GOAL"] - vehicle_before
        m = ego.metrics()
        # admitted: its ego state and goal, the peer's BARE and PLAN_INTENT of last cycle, the flood
        assert vehicle == 2 and m["rx"]["admitted_max_per_cycle"] == 204
        assert m["rx"]["overflow"] == 204 - 8 == ego.rx_rejected["rx_overflow"] and m["rx"]["overflow_cycles"] == 1
        assert ego.ego_state._entries[-1].cycle == ego.cycle  # the vehicle bus came first
        assert ego.verifier.checks - checks == 8 - vehicle  # the rest of the budget, not one frame more
        assert 9 not in ego.peers._entries
        assert ego.buses["v2x"].recv(0.0) is None  # drained: the next cycle does not inherit the flood
        peer.step()
        ego.step()
        assert ego.rx_rejected["rx_overflow"] == 196  # no new overflow
        assert ego.metrics()["deadline_misses"] == 0
    finally:
        f.close()


def test_under_a_long_flood_the_ego_state_never_goes_stale():
    # the smallest budget and more flood than it, every cycle, for longer than the validity window:
    # the vehicle bus is read first, so the node keeps its ego state and keeps sending its BARE
    f = make_fleet(addresses=(1, 2), config=NodeConfig(rx_max_frames_per_cycle=4))
    try:
        ego = f.nodes[0]
        inject = f.injector()
        for cycle in range(15):
            for i in range(50):
                inject.send(CODEC.encode(Bare(source=9, x_m=float(i), counter=(50 * cycle + i) % 256)))
            f.step()
            assert ego._inputs is not None and ego.ego_state._entries[-1].cycle == ego.cycle
        assert ego.rx_rejected["rx_overflow"] >= 15 * 50
        assert ego.tx.counts["BARE"].sent == 15 and ego.fallback_cycles == 0
        assert ego.metrics()["deadline_misses"] == 0
    finally:
        f.close()


def test_the_receive_budget_must_leave_room_for_the_vehicle_bus():
    with pytest.raises(ConfigError, match="rx_max_frames_per_cycle"):
        dataclasses.replace(NodeConfig(), rx_max_frames_per_cycle=1).validate()
