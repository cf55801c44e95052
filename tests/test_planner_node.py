"""The planner plugged into a vehicle node in lock-step (no model needed: the fallback path)."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from node_harness import make_fleet

from firmware_py.can.messages import (
    Action,
    DecisionSource,
    EgoGoal,
    EgoState,
    WorkerState,
    Zone,
)
from firmware_py.model_worker_child import WorkerSpec
from firmware_py.planning.async_planner import (
    WORKER_SPEC_FN,
    WORKER_SPEC_INIT,
    AsyncLlmPlanner,
)
from firmware_py.planning.config import PlannerConfig
from firmware_py.planning.planner import make_planner
from firmware_py.planning.rules import RulesPlanner
from firmware_py.stages import CycleInputs


def test_node_runs_the_rules_planner_that_make_planner_falls_back_to(tmp_path: Path) -> None:
    planner = make_planner(PlannerConfig(model=str(tmp_path / "missing.gguf"), ego_address=1), asynchronous=True)
    assert isinstance(planner, RulesPlanner)
    fleet = make_fleet(addresses=(1,), planner=planner)
    try:
        fleet.step(10)
        node = fleet.nodes[0]
        assert node.stage_names["planner"] == "RulesPlanner"
        # the stand-in vehicle drives east at 10 m/s with no zone ahead and nothing perceived: keep
        assert node.decision.action is Action.KEEP and node.decision.source is DecisionSource.RULES
        assert node.decision.target_speed_mps > 0.0 and node.metrics()["deadline_misses"] == 0
    finally:
        fleet.close()


def test_node_reports_why_its_planner_is_the_rules_planner(tmp_path: Path) -> None:
    planner = make_planner(PlannerConfig(model=str(tmp_path / "missing.gguf"), ego_address=1), asynchronous=True)
    fleet = make_fleet(addresses=(1,), planner=planner)
    try:
        fleet.step(2)
        reported = fleet.nodes[0].metrics()["stage_metrics"]["planner"]
        assert reported["kind"] == "rules" and "missing.gguf" in reported["fallback_reason"]
    finally:
        fleet.close()


def test_a_worker_without_its_model_hands_over_to_the_rules_with_the_reason(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    # the SIL builds the worker itself (lock-step) and gives it to the planner: no check in the parent
    from hil_sim.sil.lockstep_worker import LockstepWorker

    config = PlannerConfig(model=str(tmp_path / "missing.gguf"), ego_address=1)
    with caplog.at_level(logging.WARNING):
        worker = LockstepWorker(WorkerSpec(WORKER_SPEC_FN, WORKER_SPEC_INIT, (config,)), latency_s=0.0)
        planner = AsyncLlmPlanner(config, worker=worker)
        ego, goal = EgoState(speed_mps=10.0), EgoGoal(zone=Zone.URBAN)
        decisions = [planner.decide(CycleInputs(t_s=0.1 * k, cycle=k, ego=ego, goal=goal, peers={}), ())
                     for k in range(3)]
    assert all(d.source is DecisionSource.RULES and d.action is Action.KEEP for d in decisions)
    assert planner.worker is None and "missing.gguf" in planner.fallback_reason
    assert planner.metrics()["fallback_reason"] == planner.fallback_reason
    assert planner.worker_state() is WorkerState.DOWN
    assert any("missing.gguf" in r.getMessage() and r.name.endswith("async_planner") for r in caplog.records)
