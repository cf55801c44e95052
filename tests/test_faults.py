"""Fault injection: each fault type shows its effect on a stream of frames through a python-can
virtual bus (and on a short lock-step node run); attackers send the frames they claim to."""

from __future__ import annotations

import dataclasses
import itertools
import math
import subprocess
import sys

import can
import pytest
from node_harness import make_fleet

from firmware_py.can.codec import Codec
from firmware_py.can.counters import CounterTracker
from firmware_py.can.ids import MESSAGE_KEY_MASK
from firmware_py.can.keys import sil_keyring
from firmware_py.can.messages import Bare
from firmware_py.can.rejection import Rejection, RejectReason
from firmware_py.can.secoc import Authenticator, Verifier
from firmware_py.clock import SimulatedClock
from firmware_py.config import NodeConfig
from hil_sim.faults import FaultConfig, FaultConfigError, FaultyBus
from hil_sim.faults_attackers import BabblingNode, NodeKiller, Replayer, Spoofer, kill_pid, kill_process, phantom_bare
from hil_sim.faults_plan import FaultPlan

CODEC = Codec()
_channels = itertools.count()


class Line:
    """A sender and a faulty receiver on one virtual channel, on one simulated clock."""

    def __init__(self, faults: str | dict | FaultConfig, **kw) -> None:
        self.clock = SimulatedClock()
        channel = f"faults-{next(_channels)}"
        self.tx = can.Bus(interface="virtual", channel=channel)
        self.rx = FaultyBus(can.Bus(interface="virtual", channel=channel), faults, self.clock.now, **kw)

    def send(self, frames):
        for f in frames:
            self.tx.send(f)

    def recv_all(self) -> list[can.Message]:
        out = []
        while (m := self.rx.recv(timeout=0.0)) is not None:
            out.append(m)
        return out

    def close(self) -> None:
        self.tx.shutdown()
        self.rx.shutdown()


def numbered(n: int, start: int = 0) -> list[can.Message]:
    return [can.Message(arbitration_id=0x1234, is_extended_id=True, is_fd=True, data=i.to_bytes(4, "little") + bytes(4))
            for i in range(start, start + n)]


def index(frame: can.Message) -> int:
    return int.from_bytes(frame.data[:4], "little")


def run_stream(faults, n: int, **kw) -> tuple[list[int], FaultyBus]:
    line = Line(faults, **kw)
    got: list[int] = []
    for chunk in range(0, n, 500):  # the receiver reads as it goes, as a node does every cycle
        line.send(numbered(min(500, n - chunk), chunk))
        got += [index(f) for f in line.recv_all()]
    line.close()
    return got, line.rx


# --- configuration ------------------------------------------------------------------------------
def test_cli_string_and_dict_give_the_same_config():
    cli = FaultConfig.parse("drop=0.3,burst=5,delay=100ms,dup=5%,reorder=0.05,corrupt=0.01,seed=3")
    assert cli == FaultConfig.from_dict({"drop": 0.3, "burst": 5, "delay": 0.1, "dup": 0.05, "reorder": 0.05,
                                         "corrupt": 0.01, "seed": 3})
    assert FaultConfig.parse(cli.to_string()) == cli
    assert FaultConfig.parse("none") == FaultConfig()
    p, r = cli.gilbert_elliott()
    assert r == pytest.approx(0.2) and p / (p + r) == pytest.approx(0.3)  # stationary loss = drop


@pytest.mark.parametrize("text, message", [
    ("lose=0.3", "unknown key.*lose"), ("drop=abc", "drop='abc' is not a number"), ("drop=1.5", "in \\[0, 1\\]"),
    ("drop=0.9,burst=2", "impossible"), ("delay=-1", "seconds must be >= 0"), ("drop", "NAME=VALUE"),
])
def test_bad_fault_strings_name_the_problem(text, message):
    with pytest.raises(FaultConfigError, match=message):
        FaultConfig.parse(text)


# --- drop ----------------------------------------------------------------------------------------------
def test_independent_drop_fraction_is_within_binomial_tolerance():
    n, p = 10_000, 0.3
    got, bus = run_stream({"drop": p, "seed": 1}, n)
    lost = n - len(got)
    assert abs(lost - n * p) < 4 * math.sqrt(n * p * (1 - p))  # 4 sigma
    assert bus.stats()["rx"]["dropped"] == lost and got == sorted(got)
    assert bus.stats()["rx"]["mean_burst_frames"] == pytest.approx(1 / (1 - p), abs=0.1)  # geometric runs


def test_gilbert_elliott_loses_in_bursts_of_the_configured_mean_length():
    n = 40_000
    got, bus = run_stream("drop=0.3,burst=5,seed=2", n)
    stats = bus.stats()["rx"]
    assert (n - len(got)) / n == pytest.approx(0.3, abs=0.03)
    assert stats["mean_burst_frames"] == pytest.approx(5.0, abs=0.5)
    assert max(int(k) for k in stats["burst_lengths"]) > 15  # long bursts occur, unlike independent loss


# --- delay, duplicates, reorder ----------------------------------------------------------------------
def test_delay_holds_frames_until_the_callers_clock_passes_their_due_time():
    line = Line("delay=0.1")
    line.send(numbered(3))
    assert line.recv_all() == []
    line.clock.advance(0.099)
    assert line.recv_all() == []  # the wall clock is not involved: nothing is due yet
    line.clock.advance(0.001)
    assert [index(f) for f in line.recv_all()] == [0, 1, 2]
    assert line.rx.stats()["rx"]["delayed"] == 3
    line.close()


def test_jitter_spreads_releases_within_delay_plus_jitter():
    line = Line("delay=0.05,jitter=0.02,seed=4")
    line.send(numbered(200))
    line.rx.poll()  # stamp their arrival now (t = 0)
    released = {}
    for step in range(1, 80):
        line.clock.sleep_until(step * 0.001)
        for f in line.recv_all():
            released[index(f)] = line.clock.now()
    assert len(released) == 200
    assert 0.05 <= min(released.values()) and max(released.values()) <= 0.0701
    assert max(released.values()) - min(released.values()) > 0.015
    line.close()


def test_tick_drives_time_when_there_is_no_clock():
    inner_channel = f"faults-{next(_channels)}"
    tx, inner = can.Bus(interface="virtual", channel=inner_channel), can.Bus(interface="virtual", channel=inner_channel)
    bus = FaultyBus(inner, "delay=1.0")
    tx.send(numbered(1)[0])
    bus.tick(0.0)  # it arrives now
    bus.tick(0.5)
    assert bus.recv(0.0) is None
    bus.tick(1.0)
    assert index(bus.recv(0.0)) == 0
    tx.shutdown(), bus.shutdown()


def test_duplicates_arrive_twice_and_adjacent():
    n = 5000
    got, bus = run_stream("dup=0.2,seed=5", n)
    extra = len(got) - n
    assert abs(extra - 0.2 * n) < 4 * math.sqrt(n * 0.2 * 0.8)
    assert bus.stats()["rx"]["duplicated"] == extra
    assert sorted(set(got)) == list(range(n)) and got == sorted(got)  # copies follow their original


def test_reorder_swaps_neighbours_and_a_lone_held_frame_comes_out_late():
    n = 5000
    got, bus = run_stream("reorder=0.1,seed=6", n)
    inversions = sum(1 for a, b in itertools.pairwise(got) if a > b)
    assert sorted(got) == list(range(n))
    assert inversions == bus.stats()["rx"]["reordered"]
    assert abs(inversions - 0.1 * n) < 4 * math.sqrt(n * 0.1 * 0.9) + 50  # a held frame's successor is not held
    line = Line("reorder=1.0,reorder_hold=0.2")
    line.send(numbered(1))
    assert line.recv_all() == []  # held: waiting for a frame to overtake it
    line.clock.advance(0.2)
    assert [index(f) for f in line.recv_all()] == [0]
    line.close()


# --- corruption -------------------------------------------------------------------------------------
def test_corruption_damages_frames_and_authentication_rejects_every_one():
    clock = SimulatedClock(10.0)
    keys = sil_keyring(0)
    auth, verifier = Authenticator(keys, clock), Verifier(keys, clock)
    line = Line("corrupt=1.0,corrupt_length=0.3,seed=7")
    line.clock = clock
    line.rx._now = clock.now
    n = 400
    originals = []
    codec = Codec(counters=CounterTracker())
    for i in range(n):
        clock.advance(0.01)
        f = auth.protect(CODEC.encode(Bare(source=3, x_m=float(i), counter=i % 256)))
        originals.append(bytes(f.data))
        line.send([f])
    got = line.recv_all()
    stats = line.rx.stats()["rx"]
    assert len(got) == n and stats["corrupted"] == n
    assert all(bytes(g.data) != o for g, o in zip(got, originals))
    by_codec = [r.reason for g in got if isinstance(r := codec.decode_frame(g), Rejection)]
    length_rejections = sum(r in (RejectReason.LENGTH_MISMATCH, RejectReason.ILLEGAL_LENGTH) for r in by_codec)
    assert length_rejections == stats["corrupted_length"]
    assert len(by_codec) < n  # some bit flips decode as valid BARE frames: the codec alone cannot tell
    by_verifier = [verifier.verify(g) for g in got]
    assert all(isinstance(r, Rejection) for r in by_verifier)  # with SecOC, none gets through
    assert {r.reason for r in by_verifier} <= {RejectReason.AUTH_FAILED, RejectReason.STALE_FRESHNESS,
                                               RejectReason.LENGTH_MISMATCH, RejectReason.ILLEGAL_LENGTH}
    line.close()


# --- determinism and direction -------------------------------------------------------------------------
def test_the_same_seed_gives_the_same_faults():
    spec = "drop=0.2,burst=3,dup=0.1,reorder=0.1,seed=11"
    a, _ = run_stream(spec, 3000)
    b, _ = run_stream(spec, 3000)
    c, _ = run_stream(spec.replace("seed=11", "seed=12"), 3000)
    assert a == b and a != c


def test_transmit_faults_make_every_receiver_miss_the_same_frames():
    clock = SimulatedClock()
    channel = f"faults-{next(_channels)}"
    sender = FaultyBus(can.Bus(interface="virtual", channel=channel), "drop=0.3,seed=8", clock.now, rx=False, tx=True)
    receivers = [can.Bus(interface="virtual", channel=channel) for _ in range(2)]
    for f in numbered(1000):
        sender.send(f)
    heard = [[index(m) for m in iter(lambda r=r: r.recv(0.0), None)] for r in receivers]
    assert heard[0] == heard[1] and 600 < len(heard[0]) < 800
    assert sender.stats()["tx"]["dropped"] == 1000 - len(heard[0])
    for bus in (sender, *receivers):
        bus.shutdown()


# --- a short lock-step run ---------------------------------------------------------------------------------
def test_loss_and_delay_on_a_node_in_lock_step():
    fleet = make_fleet((1, 2))
    listener = fleet.nodes[0]
    listener.buses["v2x"] = FaultyBus(listener.buses["v2x"], "drop=0.5,seed=9", fleet.clock.now, shutdown_inner=False)
    fleet.step(60)
    heard = listener.rx_counts["BARE"]
    assert 15 < heard < 45  # about half of node 2's 59 BARE frames
    assert listener.codec.counters.lost_frames > 10  # the counter tracker saw the gaps
    assert fleet.nodes[1].rx_counts["BARE"] >= 58  # the other direction is clean
    fleet.close()

    lags = {}
    for delay in (0.0, 0.15):
        fleet = make_fleet((1, 2))
        listener = fleet.nodes[0]
        faulty = listener.buses["v2x"] = FaultyBus(listener.buses["v2x"], f"delay={delay}", fleet.clock.now,
                                                   shutdown_inner=False)
        for _ in range(20):
            for node in fleet.nodes:
                node.step()
                faulty.poll()  # arrival stamped when sent
        bare = listener.peers.get(2, listener._cycle)
        lags[delay] = (fleet.vehicles[1].x_m - bare.x_m) / 10.0  # node 2 drives at 10 m/s: lag in seconds
        fleet.close()
    assert lags[0.15] - lags[0.0] == pytest.approx(0.1, abs=0.01)  # 150 ms: one cycle later (released on a cycle)


# --- attackers ----------------------------------------------------------------------------------------
@pytest.fixture
def bus_pair():
    channel = f"attack-{next(_channels)}"
    attacker, victim_side = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    yield attacker, victim_side
    attacker.shutdown(), victim_side.shutdown()


def _drain(bus):
    return list(iter(lambda: bus.recv(0.0), None))


def test_babbling_node_floods_high_priority_frames(bus_pair):
    attacker, listener = bus_pair
    babbler = BabblingNode(per_cycle=50, seed=1)
    for t in range(3):
        babbler.step(attacker, t * 0.1)
    frames = _drain(listener)
    assert len(frames) == 150 == babbler.stats()["sent"]
    assert all(f.arbitration_id == 0 and f.is_extended_id and len(f.data) == 64 for f in frames)
    assert len({bytes(f.data) for f in frames}) == 150  # random payloads
    assert all(CODEC.decode_frame(f).reason is RejectReason.UNKNOWN_ID for f in frames)


def _victim_frames(auth, clock, n, source=2):
    """The victim's authenticated BARE frames, one per 100 ms step of the clock (lazily: time moves on)."""
    for i in range(n):
        clock.sleep_until((i + 1) * 0.1)
        yield auth.protect(CODEC.encode(Bare(source=source, x_m=float(i), counter=i)))


@pytest.mark.parametrize("mode", ["no_mac", "old_mac"])
def test_spoofer_sends_as_the_victim_and_only_authentication_stops_it(bus_pair, mode):
    attacker_bus, listener = bus_pair
    victim_bus = can.Bus(interface="virtual", channel=attacker_bus.channel_id)
    clock, keys = SimulatedClock(), sil_keyring(0)
    auth, verifier = Authenticator(keys, clock), Verifier(keys, clock)
    codec = Codec(counters=CounterTracker())  # a receiver without authentication
    spoofer = Spoofer(victim=2, make_message=phantom_bare(500.0, 3.5), codec=Codec(), mode=mode)
    outcome = {("genuine", "codec"): 0, ("spoof", "codec"): 0, ("genuine", "secoc"): 0, ("spoof", "secoc"): 0}
    for frame in _victim_frames(auth, clock, 10):
        victim_bus.send(frame)
        spoofer.step(attacker_bus, clock.now())
        for f in _drain(listener):
            assert f.arbitration_id & 0xFF == 2  # every frame claims to come from node 2
            kind = "spoof" if CODEC.decode_frame(f).x_m == 500.0 else "genuine"
            outcome[(kind, "codec")] += not isinstance(codec.decode_frame(f), Rejection)
            outcome[(kind, "secoc")] += verifier.verify(f) is None
    victim_bus.shutdown()
    assert spoofer.stats()["sent"] == 10 and spoofer.stats()["captured"] == 10
    # without authentication: every spoof is taken, and it pushes the victim's next frame out as a repeat
    assert outcome[("spoof", "codec")] == 10 and outcome[("genuine", "codec")] == 1
    # with it: every genuine frame verifies, no spoof does
    assert outcome[("genuine", "secoc")] == 10 and outcome[("spoof", "secoc")] == 0


def test_spoofer_with_an_old_mac_copies_the_victims_last_trailer(bus_pair):
    attacker_bus, listener = bus_pair
    spoofer = Spoofer(victim=2, make_message=phantom_bare(500.0, 3.5), codec=Codec(), mode="old_mac")
    spoofer.step(attacker_bus, 0.0)
    assert spoofer.stats()["waiting_for_capture"] == 1 and _drain(listener) == []
    victim = Authenticator(sil_keyring(0), SimulatedClock(3.0)).protect(CODEC.encode(Bare(source=2, counter=7)))
    listener.send(victim)
    spoofer.step(attacker_bus, 0.1)
    (spoof,) = _drain(listener)
    assert bytes(spoof.data[18:]) == bytes(victim.data[18:]) and CODEC.decode_frame(spoof).counter == 8


def test_replayer_resends_captured_frames_later_and_authentication_rejects_them(bus_pair):
    attacker_bus, listener = bus_pair
    victim_bus = can.Bus(interface="virtual", channel=attacker_bus.channel_id)
    clock, keys = SimulatedClock(), sil_keyring(0)
    auth, verifier = Authenticator(keys, clock), Verifier(keys, clock)
    replayer = Replayer(delay_s=0.45, source=2)
    heard: dict[bytes, list] = {}
    for frame in _victim_frames(auth, clock, 20):
        victim_bus.send(frame)
        replayer.step(attacker_bus, clock.now())
        for f in _drain(listener):
            heard.setdefault(bytes(f.data), []).append((clock.now(), verifier.verify(f)))
    victim_bus.shutdown()
    replayed = {data: copies for data, copies in heard.items() if len(copies) == 2}
    assert len(heard) == 20 and len(replayed) == replayer.stats()["sent"] == 15  # captured by 1.55 s
    for (t0, first), (t1, second) in replayed.values():
        assert t1 - t0 == pytest.approx(0.5)  # 0.45 s, at the next step
        assert first is None and second.reason is RejectReason.STALE_FRESHNESS


NODE_HAS_SECOC = "auth" in {f.name for f in dataclasses.fields(NodeConfig)}


def _phantom_cycles(config: NodeConfig | None) -> tuple[int, dict]:
    fleet = make_fleet((1, 2), config=config)
    spoofer = Spoofer(victim=2, make_message=phantom_bare(80.0, 3.5), codec=Codec())
    injector = fleet.injector()
    phantom_cycles = 0
    for _ in range(30):
        fleet.step(1)
        spoofer.step(injector, fleet.clock.now())
        seen = fleet.nodes[0].peers.get(2, fleet.nodes[0]._cycle)
        phantom_cycles += seen is not None and seen.x_m == pytest.approx(80.0)
    rejected = fleet.nodes[0].metrics()["rx"]["rejected_by_reason"]
    fleet.close()
    return phantom_cycles, rejected


def test_a_spoofed_phantom_vehicle_enters_a_node_without_authentication():
    phantom_cycles, _ = _phantom_cycles(NodeConfig(auth=False) if NODE_HAS_SECOC else None)
    assert phantom_cycles > 20  # node 1 believes node 2 stands at x = 80 m most of the time


@pytest.mark.skipif(not NODE_HAS_SECOC, reason="the node does not authenticate frames yet")
def test_with_authentication_the_phantom_never_enters():
    phantom_cycles, rejected = _phantom_cycles(NodeConfig(sil_key_seed=0))
    assert phantom_cycles == 0
    assert rejected.get("stale_freshness", 0) + rejected.get("auth_failed", 0) >= 29  # every spoof, counted


# --- killing -------------------------------------------------------------------------------------------
def test_kill_process_sigkills_a_started_process_and_refuses_others():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    record = kill_process(proc, 1.0)
    assert record.exit_code == -9 and record.pid == proc.pid
    with pytest.raises(PermissionError, match="not one of the processes this run started"):
        kill_pid(12345678, started_pids={proc.pid})
    killer = NodeKiller()
    victim = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    killer.schedule("node-3", victim, at_s=0.5)
    killer.step(None, 0.4)
    assert victim.poll() is None
    killer.step(None, 0.5)
    assert victim.wait(5) == -9 and killer.stats()["killed"][0]["node"] == "node-3"


# --- plans ------------------------------------------------------------------------------------------------
def test_fault_plan_from_yaml_builds_buses_and_attackers(tmp_path):
    path = tmp_path / "scenario.yaml"
    path.write_text("faults:\n  rx: drop=0.3,burst=5\n  nodes: [2]\n  attackers:\n"
                    "    - {kind: babbler, per_cycle: 20}\n"
                    "    - {kind: spoofer, victim: 2, mode: old_mac, bare: {x_m: 40.0, y_m: 3.5}}\n"
                    "    - {kind: replayer, delay_s: 2.0, source: 2}\n"
                    "  kill:\n    - {node: 3, at_s: 5.0}\n")
    plan = FaultPlan.from_yaml(path)
    assert plan.rx == FaultConfig(drop=0.3, burst=5) and plan.kills[0].node == 3
    inner = can.Bus(interface="virtual", channel=f"plan-{next(_channels)}")
    assert plan.bus_for(1, inner, lambda: 0.0) is inner
    wrapped = plan.bus_for(2, inner, lambda: 0.0)
    assert isinstance(wrapped, FaultyBus) and wrapped.rx is not None and wrapped.tx is None
    kinds = [a.stats()["kind"] for a in plan.attackers(Codec())]
    assert kinds == ["babbler", "spoofer", "replayer"]
    wrapped.shutdown()
    cli = FaultPlan.from_cli("drop=0.1", attackers=["kind=babbler,per_cycle=5"])
    assert cli.rx == FaultConfig(drop=0.1) and cli.attackers(Codec())[0].per_cycle == 5
    with pytest.raises(FaultConfigError, match="kind must be one of"):
        FaultPlan.from_dict({"attackers": [{"kind": "jammer"}]})
    bare_key = CODEC.dbc_message(Bare).frame_id & MESSAGE_KEY_MASK
    assert FaultPlan.from_dict({"attackers": [{"kind": "replayer", "message_keys": [bare_key]}]}).attackers(
        Codec())[0].message_keys == {bare_key}


def test_a_frame_that_comes_during_a_blocking_wait_is_delayed_from_when_it_came():
    # real time reads with a blocking wait; the frame's delay must count from its arrival, not
    # from when the wait began. The clock is a variable the sending thread moves (deterministic).
    import threading

    clock = {"t": 0.0}
    channel = f"wait-{id(clock)}"
    sender, inner = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    bus = FaultyBus(inner, "delay=1.0", now=lambda: clock["t"])

    def send_later() -> None:
        clock["t"] = 5.0  # the frame comes 5 s into the wait
        sender.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))

    timer = threading.Timer(0.05, send_later)
    timer.start()
    try:
        assert bus.recv(timeout=2.0) is None  # it came, but its 1 s delay runs from 5.0
        clock["t"] = 5.5
        assert bus.recv(timeout=0.0) is None  # stamped at the wait's start (0.0) it would be out now
        clock["t"] = 6.0
        got = bus.recv(timeout=0.0)
        assert got is not None and got.arbitration_id == 0x123
    finally:
        timer.join()
        bus.shutdown()
        sender.shutdown()
        inner.shutdown()


def test_a_released_frame_the_node_has_not_read_yet_is_unread_not_pending():
    # stats at the end of a run: a frame out of the layer but not read yet was counted as both
    # released and pending, so released + pending exceeded what the layer saw less what it dropped
    channel = f"unread-{id(object())}"
    sender, inner = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    bus = FaultyBus(inner, "delay=0.5")  # time from tick()
    try:
        sender.send(can.Message(arbitration_id=0x1, data=b"\x01", is_extended_id=False))
        sender.send(can.Message(arbitration_id=0x2, data=b"\x02", is_extended_id=False))
        bus.tick(0.0)  # both held for 0.5 s
        bus.tick(0.6)  # both released into the layer's output, neither read
        assert bus.recv(timeout=0.0) is not None  # one read
        st = bus.stats()
        assert st["rx"]["seen"] == 2 and st["rx"]["released"] == 2 and st["pending"] == 0 and st["unread"] == 1
        assert st["rx"]["released"] + st["pending"] == st["rx"]["seen"] - st["rx"]["dropped"]
    finally:
        bus.shutdown()
        sender.shutdown()
