"""The node's planner: model queries at decision points in the worker process; rules every cycle.

`decide` never waits. Each cycle it collects a finished model result (if any), asks the model
again when a decision point is due (`DecisionPoints`) and nothing is outstanding (a zone or
intention change asks at once: the queued request makes the running one stale), and returns:

* with a model result for the current zone, no older than `max_result_age_s`: that result's
  probabilities, shielded by the rules on the *current* scene (the last decision stands, but the
  rules re-check it every cycle, so a merge gap that closes is caught at 10 Hz, not at 0.5 Hz);
* otherwise the rules planner's decision.

Without a model (file missing, package absent) it is the rules planner from the start, with the
reason in `fallback_reason` and in the log; a worker that turns out to have no model (a worker
given from outside, whose `worker_entry.init` found none) is closed at its first answer, with
the same result. Time is data: `inputs.t_s` is the caller's clock.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from firmware_py.can.messages import DecisionSource, WorkerState
from firmware_py.model_worker import ModelWorker, WorkerSpec
from firmware_py.planning.config import PlannerConfig, PlannerKind
from firmware_py.planning.decision_points import DecisionPoints
from firmware_py.planning.llm import ModelUnavailable, resolve_model
from firmware_py.planning.merge_progress import MergeProgress
from firmware_py.planning.planner import PlanOutcome
from firmware_py.planning.rules import RulesPlanner, evaluate, shield, to_decision
from firmware_py.planning.scene import PlanningScene, from_cycle
from firmware_py.planning.worker_entry import MODEL_UNAVAILABLE, PlanRequest
from firmware_py.stages import CycleInputs, Decision

log = logging.getLogger(__name__)

WORKER_SPEC_FN = "firmware_py.planning.worker_entry:work"
WORKER_SPEC_INIT = "firmware_py.planning.worker_entry:init"
_URGENT = {"first", "zone_entered", "intention_changed"}


class AsyncLlmPlanner:
    def __init__(self, config: PlannerConfig, *, worker: ModelWorker | None = None, request_deadline_s: float = 2.0,
                 max_result_age_s: float = 4.0, hang_timeout_s: float = 15.0, start_timeout_s: float = 120.0) -> None:
        self.config = config
        self.rules_planner = RulesPlanner(config.rules, config.targets, config.ego_address)
        self.progress = MergeProgress()  # the rules' memory of a merge begun (stamped on every scene)
        self.points = DecisionPoints(config.decision_points, config.semantic, config.rules)
        self.request_deadline_s, self.max_result_age_s = request_deadline_s, max_result_age_s
        self.fallback_reason = ""
        self.worker: ModelWorker | None = worker
        if worker is None and config.kind is PlannerKind.LLM:
            try:
                resolve_model(config.model, config.cache_dir)  # assembles once; fails fast in the parent
            except ModelUnavailable as exc:
                self.fallback_reason = f"planner model unavailable, using the rules planner: {exc}"
                log.warning("%s", self.fallback_reason)
            else:
                self.worker = ModelWorker(WorkerSpec(WORKER_SPEC_FN, WORKER_SPEC_INIT, (config,)),
                                          max_pending=2, hang_timeout_s=hang_timeout_s,
                                          start_timeout_s=start_timeout_s)
        elif config.kind is PlannerKind.RULES:
            self.fallback_reason = "configured as the rules planner"
        if self.worker is not None:
            self.worker.start()
        self.last: PlanOutcome | None = None
        self._last_t = -math.inf
        self._outstanding: tuple[int, float] | None = None  # request id, its deadline
        self._version = 0
        self.model_cycles = self.rules_cycles = self.override_cycles = 0

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()

    def decide(self, inputs: CycleInputs, scene: Any) -> Decision:
        t = inputs.t_s
        s = self.progress.update(from_cycle(inputs, scene, self.config.ego_address))
        if self.worker is not None:
            self._collect(t)
            self._maybe_query(t, s)
        return self._decision(t, s)

    def _collect(self, t: float) -> None:
        assert self.worker is not None
        for result in self.worker.poll(t, self._version):
            if self._outstanding is not None and result.request_id == self._outstanding[0]:
                self._outstanding = None
            if result.error is None and isinstance(result.value, PlanOutcome):
                self.last, self._last_t = result.value, result.submitted_at
            elif result.error is not None and result.error.startswith(MODEL_UNAVAILABLE):
                self._give_up_model(result.error.split(": ", 1)[-1])
                return
        if self._outstanding is not None and t > self._outstanding[1]:
            self._outstanding = None  # late or lost: the worker dropped it

    def _give_up_model(self, reason: str) -> None:
        """The worker has no model (worker_entry.Unavailable): the rules planner from now on."""
        self.fallback_reason = reason
        log.warning("%s", reason)
        if self.worker is not None:
            self.worker.close()
        self.worker, self._outstanding, self.last = None, None, None

    def _maybe_query(self, t: float, scene: PlanningScene) -> None:
        if self.worker is None:
            return
        reason = self.points.due(t, scene)
        if reason is None or (self._outstanding is not None and reason not in _URGENT):
            return
        deadline = t + self.request_deadline_s
        rid = self.worker.submit(PlanRequest(scene, reason), t, deadline, self._version + 1)
        if rid is not None:
            self._version += 1
            self._outstanding = (rid, deadline)
            self.points.asked(t, scene, reason)

    def _decision(self, t: float, scene: PlanningScene) -> Decision:
        last = self.last
        if last is None or last.zone is not scene.zone or t - self._last_t > self.max_result_age_s:
            self.rules_cycles += 1
            return self.rules_planner.decide_scene(scene)
        verdict = evaluate(scene, self.config.rules)
        shielded = shield(last.probs, verdict)
        self.model_cycles += 1
        self.override_cycles += int(shielded.override)
        if shielded.executed in last.probs:
            p = last.probs[shielded.executed]
            source, u_d = DecisionSource.MODEL, (-math.log(p) if p > 0.0 else math.inf)
        else:
            p, source, u_d = 1.0, DecisionSource.RULES, 0.0
        return to_decision(shielded.executed, scene, verdict, self.config.targets, probability=p, uncertainty=u_d,
                           source=source, override=shielded.override, helpers_used=len(last.used_helpers))

    # -- what the node reports --------------------------------------------------------------
    def worker_state(self) -> WorkerState:
        if self.worker is None:
            return WorkerState.DOWN if self.config.kind is PlannerKind.LLM else WorkerState.NONE
        if not self.worker.ready:
            return WorkerState.RESTARTING
        return WorkerState.BUSY if self._outstanding is not None else WorkerState.OK

    def metrics(self) -> dict[str, Any]:
        """The node's stage metrics: how the decisions were made, and why not by the model if not."""
        return {"kind": "llm", "model": self.config.model, "fallback_reason": self.fallback_reason,
                "model_cycles": self.model_cycles, "rules_cycles": self.rules_cycles,
                "override_cycles": self.override_cycles, "queries": dict(self.points.counts)}

    def worker_stats(self) -> dict[str, Any]:
        stats = self.worker.stats() if self.worker is not None else {}
        return {**stats, "model_cycles": self.model_cycles, "rules_cycles": self.rules_cycles,
                "override_cycles": self.override_cycles, "queries": dict(self.points.counts),
                "fallback_reason": self.fallback_reason}
