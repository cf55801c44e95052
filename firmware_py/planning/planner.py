"""The neurosymbolic planner: the model scores the zone's actions, the rules bound the choice.

Per decision (`LlmPlanner.plan`):

1. each action's log-probability as the continuation of the prompt (`llm.ContinuationScorer`),
   divided by the temperature and normalised over the zone's action set;
2. planning PMI per helper, exclusion of helpers with PMI <= 0, re-decision (`pmi`);
3. the rules' admissible set on the full fused scene; the executed action is the most probable
   admissible one (`rules.shield`); every override is counted.

The rules always see every fused object, including those of excluded helpers: PMI decides what
the model is told, not what safety may ignore. Probability and u_d = -log p in the Decision are
the model's for the executed action; a rules escape action (nothing admissible) has source RULES,
probability 1 and u_d 0. Latency is measured with the injected `timer` (compute time, not
scheduled time).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from firmware_py.can.messages import Action, DecisionSource, Zone
from firmware_py.clock import ComputeTimer
from firmware_py.planning.actions import ACTION_WORDS, action_set
from firmware_py.planning.config import PlannerConfig, PlannerKind
from firmware_py.planning.llm import (
    ContinuationScorer,
    GgufModel,
    ModelUnavailable,
    resolve_model,
)
from firmware_py.planning.merge_progress import MergeProgress
from firmware_py.planning.pmi import decide_with_pmi
from firmware_py.planning.prompts import PromptError, Prompts
from firmware_py.planning.rules import (
    RulesPlanner,
    RuleVerdict,
    evaluate,
    shield,
    to_decision,
)
from firmware_py.planning.scene import PlanningScene, from_cycle
from firmware_py.sample_window import SampleWindow
from firmware_py.stages import CycleInputs, Decision

log = logging.getLogger(__name__)
DEFAULT_CONFIG = PlannerConfig()


class SceneScorer(Protocol):
    """Log-scores of actions for a scene; one instance per model."""

    def new_decision(self) -> None: ...

    def log_scores(self, scene: PlanningScene, actions: Sequence[Action]) -> tuple[float, ...]: ...

    def reason(self, scene: PlanningScene, action: Action) -> str: ...


class LlmSceneScorer:
    """Prompts plus a GGUF model; identical prompts are scored once per decision."""

    def __init__(self, model: GgufModel, prompts: Prompts, reason_max_tokens: int = 24) -> None:
        self.model, self.prompts = model, prompts
        self.scorer = ContinuationScorer(model)
        self.reason_max_tokens = reason_max_tokens
        self._memo: dict[tuple[str, str, tuple[Action, ...]], tuple[float, ...]] = {}
        self.prompt_evaluations = 0  # prompts actually run through the model
        self.last_prompt_tokens = 0

    def new_decision(self) -> None:
        self._memo.clear()
        self.scorer.new_decision()

    def log_scores(self, scene: PlanningScene, actions: Sequence[Action]) -> tuple[float, ...]:
        prompt = self.prompts.build(scene)
        key = (prompt.prefix, prompt.suffix, tuple(actions))
        if key not in self._memo:
            result = self.scorer.score(prompt.prefix, prompt.suffix, [" " + ACTION_WORDS[a] for a in actions])
            self._memo[key] = result.logprobs
            self.prompt_evaluations += 1
            self.last_prompt_tokens = result.prompt_tokens
        return self._memo[key]

    def reason(self, scene: PlanningScene, action: Action) -> str:
        prompt = self.prompts.build(scene)
        self.scorer.new_decision()  # the reason does not depend on what was scored before
        self.scorer.score(prompt.prefix, prompt.suffix, [" " + ACTION_WORDS[action]])
        # ", because" rather than a "reason:" line: after "reason:" Gemma 3 270M's greedy first token is a
        # newline (an empty reason); after ", because" it writes the clause.
        return self.scorer.generate_line(f" {ACTION_WORDS[action]}, because", self.reason_max_tokens)


def normalise(log_scores: Sequence[float], temperature: float) -> list[float]:
    z = [s / temperature for s in log_scores]
    top = max(z)
    e = [math.exp(x - top) for x in z]
    total = sum(e)
    return [x / total for x in e]


@dataclass(frozen=True)
class PlanOutcome:
    """Everything about one decision; picklable (the model worker returns it)."""

    zone: Zone
    decision: Decision  # the executed action and its targets
    model_action: Action  # the model's choice before the rules
    probs: dict[Action, float]  # the model's distribution (ego + used helpers)
    candidate: Action  # the plan whose PMI was measured (argmax with every helper)
    pmi: dict[int, float]
    used_helpers: tuple[int, ...]
    excluded_helpers: tuple[int, ...]
    admissible: tuple[Action, ...]
    override: bool
    override_reason: str
    evaluations: int  # prompts scored by the model for this decision
    latency_s: float
    reason: str | None = None

    @property
    def action(self) -> Action:
        return self.decision.action

    @property
    def probability(self) -> float:
        return self.decision.probability

    @property
    def u_d(self) -> float:
        return self.decision.decision_uncertainty


class LlmPlanner:
    """Synchronous neurosymbolic planner (what the model worker runs); a `stages.Planner`."""

    def __init__(self, config: PlannerConfig = DEFAULT_CONFIG, scorer: SceneScorer | None = None, *,
                 timer: ComputeTimer = time.perf_counter) -> None:
        self.config = config
        self.timer = timer
        if scorer is None:
            prompts = Prompts(config.prompt_dir, few_shot=config.few_shot, semantic=config.semantic,
                              rules=config.rules)
            path = resolve_model(config.model, config.cache_dir)
            model = GgufModel(path, n_ctx=config.n_ctx, n_threads=config.n_threads, n_batch=config.n_batch,
                              use_extra_buffers=config.use_extra_buffers, passive_wait=config.passive_wait)
            scorer = LlmSceneScorer(model, prompts, config.reason_max_tokens)
            log.info("planner model %s loaded from %s (%s)", config.model, path, model.info.description)
        self.scorer = scorer
        self.decisions = 0
        self.overrides = 0
        self.helpers_excluded = 0
        self.helpers_seen = 0
        self.errors = 0  # decisions the rules made because scoring failed
        self.latency = SampleWindow()
        self.last: PlanOutcome | None = None
        self.progress = MergeProgress()  # the rules' memory of a merge begun (stamped on every scene)

    def distribution(self, scene: PlanningScene) -> dict[Action, float]:
        actions = action_set(scene.zone)
        probs = normalise(self.scorer.log_scores(scene, actions), self.config.temperature)
        return dict(zip(actions, probs, strict=True))

    def plan(self, scene: PlanningScene) -> PlanOutcome:
        t0 = self.timer()
        self.scorer.new_decision()
        before = getattr(self.scorer, "prompt_evaluations", 0)
        verdict = evaluate(scene, self.config.rules)
        try:
            outcome = decide_with_pmi(scene, self.distribution)
        except (ValueError, RuntimeError) as exc:  # prompt too long for n_ctx, llama_decode failure
            return self._rules_outcome(scene, verdict, t0, f"model scoring failed: {exc}")
        evaluations = getattr(self.scorer, "prompt_evaluations", before + outcome.evaluations) - before
        shielded = shield(outcome.probs, verdict)
        executed = shielded.executed
        if executed in outcome.probs:
            p = outcome.probs[executed]
            source, u_d = DecisionSource.MODEL, (-math.log(p) if p > 0.0 else math.inf)
        else:
            p, source, u_d = 1.0, DecisionSource.RULES, 0.0
        decision = to_decision(executed, scene, verdict, self.config.targets, probability=p, uncertainty=u_d,
                               source=source, override=shielded.override, helpers_used=len(outcome.used))
        reason = self.scorer.reason(scene.with_helpers(outcome.used), executed) if (
            self.config.reason and source is DecisionSource.MODEL) else None
        latency = self.timer() - t0
        self.decisions += 1
        self.overrides += int(shielded.override)
        self.helpers_seen += len(outcome.pmi)
        self.helpers_excluded += len(outcome.excluded)
        self.latency.add(latency)
        if shielded.override:
            log.info("planner: rules overrode %s with %s (%s)", shielded.model_choice.name, executed.name,
                     shielded.reason or "nothing admissible")
        self.last = PlanOutcome(zone=scene.zone, decision=decision, model_action=shielded.model_choice,
                                probs=outcome.probs, candidate=outcome.candidate, pmi=outcome.pmi,
                                used_helpers=outcome.used, excluded_helpers=outcome.excluded,
                                admissible=verdict.admissible, override=shielded.override,
                                override_reason=shielded.reason, evaluations=evaluations, latency_s=latency,
                                reason=reason)
        return self.last

    def _rules_outcome(self, scene: PlanningScene, verdict: RuleVerdict, t0: float, why: str) -> PlanOutcome:
        self.errors += 1
        log.warning("planner: %s; the rules decide this time", why)
        label = verdict.label
        decision = to_decision(label, scene, verdict, self.config.targets, probability=1.0, uncertainty=0.0,
                               source=DecisionSource.RULES, override=False, helpers_used=0)
        latency = self.timer() - t0
        self.latency.add(latency)
        self.last = PlanOutcome(zone=scene.zone, decision=decision, model_action=label, probs={}, candidate=label,
                                pmi={}, used_helpers=(), excluded_helpers=(), admissible=verdict.admissible,
                                override=False, override_reason="", evaluations=0, latency_s=latency, reason=why)
        return self.last

    def decide(self, inputs: CycleInputs, scene: Any) -> Decision:
        return self.plan(self.progress.update(from_cycle(inputs, scene, self.config.ego_address))).decision

    def stats(self) -> dict[str, Any]:
        return {"decisions": self.decisions, "overrides": self.overrides, "errors": self.errors,
                "override_rate": self.overrides / self.decisions if self.decisions else 0.0,
                "helpers_seen": self.helpers_seen, "helpers_excluded": self.helpers_excluded,
                "latency_ms": self.latency.summary_ms("p50", "p99", "max")}


def make_planner(config: PlannerConfig = DEFAULT_CONFIG, *, asynchronous: bool = False) -> Any:
    """The configured planner; if the model cannot be had, the rules planner, with the reason logged.

    `asynchronous=True` gives the node's planner (`async_planner.AsyncLlmPlanner`, the model in a
    worker process); the model file and prompts are checked here first, so a missing model falls
    back at once instead of a worker failing to start over and over.
    """
    if config.kind is PlannerKind.RULES:
        return RulesPlanner(config.rules, config.targets, config.ego_address)
    try:
        if not asynchronous:
            return LlmPlanner(config)
        Prompts(config.prompt_dir, few_shot=config.few_shot, semantic=config.semantic, rules=config.rules)
        resolve_model(config.model, config.cache_dir)
    except (ModelUnavailable, PromptError) as exc:
        reason = f"planner model unavailable, using the rules planner: {exc}"
        log.warning("%s", reason)
        return RulesPlanner(config.rules, config.targets, config.ego_address, reason=reason)
    from firmware_py.planning.async_planner import (
        AsyncLlmPlanner,  # it imports this module
    )

    return AsyncLlmPlanner(config)
