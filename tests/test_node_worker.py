"""The node's planner in the asynchronous worker: a hung or crashed worker neither blocks a cycle
nor loses the node (real time, MonotonicClock); the rules decide meanwhile. That model decisions
arrive from a real worker is tested in tests/test_planner_worker.py."""

from __future__ import annotations

import pytest

from firmware_py.can.messages import DecisionSource
from firmware_py.clock import MonotonicClock
from firmware_py.config import NodeConfig
from firmware_py.model_worker import ModelWorker, WorkerSpec
from firmware_py.planning.async_planner import AsyncLlmPlanner
from firmware_py.planning.config import PlannerConfig
from node_harness import make_fleet


def _planner(fn: str) -> AsyncLlmPlanner:
    worker = ModelWorker(WorkerSpec(f"worker_fns:{fn}"), hang_timeout_s=0.5, backoff_s=(0.05, 0.2))
    planner = AsyncLlmPlanner(PlannerConfig(ego_address=1), worker=worker, request_deadline_s=0.3)
    assert worker.wait_ready(60.0)
    return planner


def _run_real_time(planner: AsyncLlmPlanner, cycles: int):
    fleet = make_fleet(addresses=(1,), config=NodeConfig(cycle_hz=10.0))
    node = fleet.nodes[0]
    node.planner = planner
    node.scheduler._clock = MonotonicClock()  # real time: misses would be real
    try:
        sources = []
        for _ in range(cycles):
            node.step()
            sources.append(node.decision.source)
        return node, sources
    finally:
        planner.close()
        fleet.close()


@pytest.mark.slow
@pytest.mark.parametrize("fn", ["hang_forever", "crash"])
def test_a_hung_or_crashed_worker_neither_blocks_nor_loses_the_node(fn):
    node, sources = _run_real_time(_planner(fn), 30)
    m = node.metrics()
    # Waiting on the worker would cost a plan task at least the 0.5 s hang timeout and miss releases
    # in a row; the bounds below sit far from that, so a loaded machine's scheduling noise passes.
    assert m["cycles"] == 30 and m["deadline_misses"] <= 2
    assert all(s is DecisionSource.RULES for s in sources)  # the rules decided every cycle
    stats = m["worker"]
    assert stats["restarts"] >= 1 and (stats["hangs"] if fn == "hang_forever" else stats["crashes"]) >= 1
    assert m["tasks"]["plan"]["exec_time_ms"]["max"] < 200.0
