"""Entry points for the model worker process (`firmware_py.model_worker`).

    WorkerSpec(fn="firmware_py.planning.worker_entry:work",
               init="firmware_py.planning.worker_entry:init", init_args=(planner_config,))

`init` loads the model once per worker process. A model that cannot be had (file missing, not a
GGUF, prompt files missing) is not a transient fault: `init` logs the reason and returns an
`Unavailable` state instead of raising, and every `work` call then fails with that reason
(`MODEL_UNAVAILABLE` leads the error text), so the node's `AsyncLlmPlanner` switches to the rules
planner with the reason instead of the worker failing to start over and over. (The node checks
`llm.resolve_model` in the parent first where it can, which falls back at once.)
`work` takes a picklable `PlanRequest` and returns a picklable `PlanOutcome`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from firmware_py.planning.config import PlannerConfig
from firmware_py.planning.llm import ModelUnavailable
from firmware_py.planning.planner import LlmPlanner, PlanOutcome
from firmware_py.planning.prompts import PromptError
from firmware_py.planning.scene import PlanningScene

log = logging.getLogger(__name__)
MODEL_UNAVAILABLE = "ModelUnavailable"  # how a work error caused by an unavailable model begins


@dataclass(frozen=True, slots=True)
class PlanRequest:
    scene: PlanningScene
    query_reason: str = ""  # the decision point that asked (decision_points.DecisionPoints.due)


@dataclass(frozen=True, slots=True)
class Unavailable:
    reason: str


def init(config: PlannerConfig) -> LlmPlanner | Unavailable:
    try:
        return LlmPlanner(config)
    except (ModelUnavailable, PromptError) as exc:
        reason = f"planner model unavailable, using the rules planner: {exc}"
        log.warning("%s", reason)
        return Unavailable(reason)


def work(planner: LlmPlanner | Unavailable, request: PlanRequest) -> PlanOutcome:
    if isinstance(planner, Unavailable):
        raise ModelUnavailable(planner.reason)
    return planner.plan(request.scene)
