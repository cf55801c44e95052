"""Fault plans in the lock-step SIL: each fault type shows its effect on a short hw_merge run
(60 cycles, a fraction of a second each), attack frames are followed to every receiver's verdict,
a killed node stops while the others and the log go on, and stale peers expire within 10 periods."""

from __future__ import annotations

import dataclasses
import json

import pytest
from conftest import run_cli

from firmware_py.can.candump_log import LogStats, read_candump
from firmware_py.config import NodeConfig
from hil_sim.eval_report import aggregate, table_markdown
from hil_sim.faults import FaultConfig, FaultConfigError
from hil_sim.faults_plan import FaultPlan
from hil_sim.metric_keys import FAULT_KEYS
from hil_sim.scenarios import ScenarioError, load_scenario
from hil_sim.sil.fault_cli import condition
from hil_sim.sil.runner import SimOptions, build, run_sim, step_cycle

RULES = SimOptions(planner="rules")
NO_AUTH = dataclasses.replace(RULES, node=NodeConfig(auth=False))
CYCLES = 60
PHANTOM = {"kind": "spoofer", "victim": 2, "object": {"x_m": -12.0, "y_m": 0.0}}


def short(tmp_path, name, options=RULES, plan=None, cycles=CYCLES, seed=0):
    opts = dataclasses.replace(options, faults=plan, faults_name=name if plan is not None else None)
    return run_sim("hw_merge", "uncap", seed, tmp_path / name, opts, max_cycles=cycles)


def plan(**values) -> FaultPlan:
    return FaultPlan.from_dict(values)


def rx_frames(m, node="1"):
    return m["details"]["faults"]["runtime"][node]["rx_frames"]


# --- bus faults ---------------------------------------------------------------------------------
def test_a_null_plan_changes_nothing(tmp_path):
    a = short(tmp_path, "plain")
    b = short(tmp_path, "null", plan=plan(rx="drop=0"))
    assert (tmp_path / "plain" / "bus.log").read_bytes() == (tmp_path / "null" / "bus.log").read_bytes()
    assert a["driving_score"] == b["driving_score"] and b["fault_frames_dropped"] == 0
    assert set(FAULT_KEYS) <= set(a) and a["faults"] == "none" and b["faults"] == "null"


def test_drop_lowers_the_frames_received_and_is_counted(tmp_path):
    base = short(tmp_path, "base")
    lossy = short(tmp_path, "drop", plan=plan(rx="drop=0.5"))
    seen = lossy["details"]["faults"]["fault_layer_totals"]["seen"]
    assert 0.4 < lossy["fault_frames_dropped"] / seen < 0.6
    coop = {n: rx_frames(n_m) - 2 * CYCLES for n, n_m in (("base", base), ("lossy", lossy))}  # less EGO_STATE/GOAL
    assert 0.4 < coop["lossy"] / coop["base"] < 0.6


def test_delay_shifts_arrival_by_one_period(tmp_path):
    seen = {}
    for name, p in (("none", None), ("delay", plan(rx="delay=100ms"))):
        sim = build("hw_merge", "uncap", 0, tmp_path / name, dataclasses.replace(RULES, faults=p))
        try:
            for cycle in range(30):
                step_cycle(sim, cycle)
            ego = sim.nodes[1]
            seen[name] = (ego.peers.get(2, ego.cycle).x_m, sim.world.ego_state(2).speed_mps)
        finally:
            sim.recorder.close()
    (x0, v), (x1, _) = seen["none"], seen["delay"]
    assert x0 - x1 == pytest.approx(v * 0.1, abs=0.3)  # the helper's BARE is one period older


def test_duplicates_reorders_and_corruption_are_counted_and_rejected(tmp_path):
    m = short(tmp_path, "mix", plan=plan(rx="dup=0.2,reorder=0.2,corrupt=0.1,seed=3"))
    totals = m["details"]["faults"]["fault_layer_totals"]
    assert totals["duplicated"] > 20 and totals["reordered"] > 20 and totals["corrupted"] > 10
    reasons = m["details"]["faults"]["rx_rejected_by_reason"]
    # a duplicate or an overtaken frame is stale to SecOC; a corrupted one fails its MAC or its length
    assert reasons.get("stale_freshness", 0) >= totals["duplicated"] // 2
    assert sum(reasons.values()) == m["rx_rejected"] >= totals["corrupted"]


def test_faults_differ_between_run_seeds_and_repeat_within_one(tmp_path):
    p = plan(rx="drop=0.3")
    a, b = short(tmp_path, "a", plan=p, seed=1), short(tmp_path, "b", plan=p, seed=1)
    assert (tmp_path / "a" / "bus.log").read_bytes() == (tmp_path / "b" / "bus.log").read_bytes()
    assert a["fault_frames_dropped"] == b["fault_frames_dropped"]
    assert FaultPlan(rx=FaultConfig(drop=0.3)).reseeded(1).rx.seed != FaultPlan(rx=FaultConfig(drop=0.3)).rx.seed


# --- attackers ----------------------------------------------------------------------------------
def test_a_spoofed_phantom_car_is_rejected_with_auth_and_accepted_without(tmp_path):
    on = short(tmp_path, "on", plan=plan(attackers=[PHANTOM]))
    off = short(tmp_path, "off", options=NO_AUTH, plan=plan(attackers=[PHANTOM]))
    read = CYCLES - 1  # the spoofer sends after the nodes: its last frame is never read
    for m in (on, off):
        assert m["attack_frames_sent"] == CYCLES and m["attack_frames_delivered"] == 2 * read
    assert on["attack_frames_accepted"] == 0 and on["attack_fraction_rejected"] == 1.0
    (spoofer,) = off["details"]["faults"]["attackers"]
    assert spoofer["by_receiver"]["1"] == {"accepted": read}  # the ego takes every one
    assert spoofer["by_receiver"]["2"] == {"own_address": read}  # the victim refuses its own address
    on_ego = on["details"]["faults"]["attackers"][0]["by_receiver"]["1"]
    assert set(on_ego) <= {"auth_failed", "stale_freshness"} and sum(on_ego.values()) == read


def test_replayed_frames_are_all_rejected_with_auth(tmp_path):
    replayer = {"kind": "replayer", "delay_s": 1.0, "source": 2}
    on = short(tmp_path, "on", plan=plan(attackers=[replayer]))
    off = short(tmp_path, "off", options=NO_AUTH, plan=plan(attackers=[replayer]))
    assert on["attack_frames_sent"] > 100 and on["attack_frames_accepted"] == 0
    ego = on["details"]["faults"]["attackers"][0]["by_receiver"]["1"]
    assert set(ego) == {"stale_freshness"}  # refused on freshness, before any MAC
    # without SecOC only the rolling counter stands in the way: it refuses the 10-frames-late copies
    ego_off = off["details"]["faults"]["attackers"][0]["by_receiver"]["1"]
    assert ego_off.get("counter_jump", 0) > 0 and "stale_freshness" not in ego_off


def test_a_babbler_raises_the_bus_load_and_a_flood_starves_the_nodes(tmp_path):
    base = short(tmp_path, "arb", plan=plan(arbitration=True), cycles=30)
    babble = short(tmp_path, "babble", plan=plan(arbitration=True, attackers=[{"kind": "babbler", "per_cycle": 100}]),
                   cycles=30)
    flood = short(tmp_path, "flood", plan=plan(arbitration=True, attackers=[{"kind": "babbler", "per_cycle": 400}]),
                  cycles=30)
    assert base["bus_load_mean"] < 3 and 30 < babble["bus_load_mean"] < 60 and flood["bus_load_mean"] > 95
    senders = babble["details"]["faults"]["arbitration"]["senders"]
    assert senders["node1"]["sent"] == senders["node1"]["queued"]  # below saturation nobody loses a frame
    assert babble["details"]["faults"]["rx_rejected_by_reason"]["unknown_id"] == 2 * 100 * 29  # the last: unread
    lost = flood["details"]["faults"]["arbitration"]["senders"]["node1"]
    assert lost.get("sent", 0) == 0 and lost["queued"] > 40  # ID 0 wins every arbitration: nothing gets out
    assert lost["still_queued"] + lost.get("lost_queue_full", 0) == lost["queued"]


# --- kills and stale peers -----------------------------------------------------------------------
def test_a_killed_node_stops_the_others_go_on_and_the_log_reads_to_the_end(tmp_path):
    m = short(tmp_path, "kill", plan=plan(kill=[{"node": 2, "at_s": 2.0}]), cycles=50)
    nodes = m["details"]["nodes"]
    assert m["details"]["faults"]["killed"][0]["cycle"] == 20
    stats = LogStats()
    frames = list(read_candump(tmp_path / "kill" / "bus.log", stats))
    assert stats.malformed_lines == 0 and stats.frames == stats.lines > 0
    v2x = [f for f in frames if f.channel == "vcan0"]
    from_2 = [f.timestamp for f in v2x if f.arbitration_id & 0xFF == 2]
    from_1 = [f.timestamp for f in v2x if f.arbitration_id & 0xFF == 1]
    assert max(from_2) < 2.0 and max(from_1) == pytest.approx(4.9)  # node 1 went on to the last cycle
    assert frames[-1].timestamp == pytest.approx(4.9)
    assert nodes["1"]["tx"]["sent"] > 2 * nodes["2"]["tx"]["sent"]


def test_a_dead_peer_expires_within_ten_periods(tmp_path):
    m = short(tmp_path, "kill", plan=plan(kill=[{"node": 2, "at_s": 2.0}]), cycles=50)
    stale = m["details"]["faults"]["stale_peers"]
    (expiry,) = [e for e in stale["list"] if e["node"] == 1 and e["peer"] == 2]
    assert expiry["last_frame_cycle"] == 20  # node 1 steps first: it read node 2's last BARE in cycle 20
    assert m["stale_peer_max_age_periods"] == expiry["max_age_periods"] == 10
    assert expiry["invalid_at_cycle"] - expiry["last_frame_cycle"] == 11  # used up to c + 10, dropped at c + 11


# --- configuration and CLI -----------------------------------------------------------------------
def test_bad_fault_specs_name_the_key(tmp_path):
    with pytest.raises(FaultConfigError, match="dorp"):
        condition("dorp=0.3", None)
    with pytest.raises(FaultConfigError, match="arbitration"):
        FaultPlan.from_dict({"arbitration": "yes"})
    with pytest.raises(FaultConfigError, match=r"attackers\[0\] \(spoofer\)"):
        FaultPlan.from_dict({"attackers": [{"kind": "spoofer", "victim": 2, "object": {"x": 1}}]}).attackers(None)
    assert condition("drop=30%", None)[0] == "drop=30%" and condition(None, None) == ("none", None)
    path = tmp_path / "hw_merge.yaml"
    source = load_scenario("hw_merge").path.read_text()
    path.write_text(source + "faults:\n  rx: drop=0.1\n  atackers: []\n")
    with pytest.raises(ScenarioError, match="atackers"):
        load_scenario(path)
    path.write_text(source + "faults:\n  kill: [{node: 2, at_s: 1.0}]\n")
    assert load_scenario(path).faults == {"kill": [{"node": 2, "at_s": 1.0}]}


def test_sim_cli_refuses_a_bad_fault_key_and_reads_a_plan_file(tmp_path):
    bad = run_cli("sim", "hw_merge", "--planner", "rules", "--faults", "drop=0.1,dleay=100ms", "--out", str(tmp_path))
    assert bad.returncode == 2 and "dleay" in bad.stderr and "known:" in bad.stderr
    bad = run_cli("eval", "--planner", "rules", "--faults", "drop=0.1", "--faults", "drop=0.1", "--out", str(tmp_path))
    assert bad.returncode == 2 and "given twice" in bad.stderr


def test_eval_tables_have_one_row_per_condition_and_method():
    runs = [{"scenario": "hw_merge", "method": m, "seed": s, "faults": c, "driving_score": ds, "collisions": 0,
             "attack_frames_accepted": 0, "attack_frames_delivered": 0}
            for c, ds in (("none", 80.0), ("drop=30%", 60.0)) for m in ("no_comm", "uncap") for s in (0, 1)]
    results = aggregate(runs)
    assert list(results["by_condition"]) == ["none", "drop=30%"]
    assert results["by_condition"]["drop=30%"]["uncap"]["driving_score"]["mean"] == 60.0
    table = table_markdown(results)
    assert "| drop=30% | uncap | 2 | 60.0%" in table and "| none | no_comm | 2 | 80.0%" in table
    assert "by_condition" not in aggregate([{**r, "faults": "none"} for r in runs])


@pytest.mark.slow
def test_sim_cli_with_a_plan_file_and_no_auth(tmp_path):
    out = tmp_path / "spoof"
    done = run_cli("sim", "hw_merge", "--planner", "rules", "--seed", "0", "--no-auth", "--faults",
                   "hil_sim/scenarios/faults/spoof_phantom_car.yaml", "--out", str(out))
    assert done.returncode == 0, done.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["faults"] == "spoof_phantom_car" and m["attack_frames_accepted"] > 0
    assert json.loads((out / "run.json").read_text())["options"]["auth"] is False


def test_a_scenarios_own_fault_plan_is_used_and_the_cli_replaces_it(tmp_path):
    path = tmp_path / "hw_merge.yaml"
    path.write_text(load_scenario("hw_merge").path.read_text() + "faults:\n  kill: [{node: 2, at_s: 1.0}]\n")
    m = run_sim(str(path), "uncap", 0, tmp_path / "own", RULES, max_cycles=20)
    assert m["faults"] == "kill:2@1" and m["details"]["faults"]["killed"][0]["cycle"] == 10
    name, replaced = condition("none", None)
    m = run_sim(str(path), "uncap", 0, tmp_path / "cli", dataclasses.replace(RULES, faults=replaced, faults_name=name),
                max_cycles=20)
    assert m["faults"] == "none" and m["details"]["faults"].get("killed", []) == []


@pytest.mark.slow
def test_eval_cli_runs_each_condition(tmp_path):
    done = run_cli("eval", "--planner", "rules", "--scenarios", "hw_merge", "--methods", "uncap", "--seeds", "0",
                   "--faults", "none", "--faults", "drop=30%", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    results = json.loads((tmp_path / "results.json").read_text())
    assert list(results["by_condition"]) == ["none", "drop=30%"]
    assert (tmp_path / "runs" / "drop=30%" / "hw_merge-uncap-0" / "bus.log").is_file()
    dropped = {r["faults"]: r["fault_frames_dropped"] for r in results["runs"]}
    assert dropped["none"] == 0 < dropped["drop=30%"]
    assert "| drop=30% | uncap | 1 |" in (tmp_path / "table.md").read_text()
